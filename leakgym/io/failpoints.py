"""Fault injection for the tests: ``LEAKGYM_FAILPOINTS`` makes a process ``SIGKILL`` itself at a named point."""

from __future__ import annotations

import fnmatch
import os
import re
import signal

FAILPOINTS_ENV = "LEAKGYM_FAILPOINTS"


_failpoint_hits: dict[str, int] = {}


def failpoint(name: str, tag: str = "") -> None:
    """``SIGKILL`` this process here if ``LEAKGYM_FAILPOINTS`` asks for it (tests only).

    The variable holds comma-separated ``NAME[:PATTERN][@N]``: kill at the ``N``-th (default
    first) time the point ``NAME`` is reached with a tag matching the glob ``PATTERN``
    (``atomic.written:best_model.zip@2``). Unset, this is one dictionary lookup.
    """
    spec = os.environ.get(FAILPOINTS_ENV)
    if not spec:
        return
    for item in spec.split(","):
        match = re.fullmatch(r"\s*([\w.]+)(?::([^@]*))?(?:@(\d+))?\s*", item)
        if not match or match.group(1) != name or not fnmatch.fnmatchcase(tag, match.group(2) or "*"):
            continue
        _failpoint_hits[item] = _failpoint_hits.get(item, 0) + 1
        if _failpoint_hits[item] == int(match.group(3) or 1):
            os.kill(os.getpid(), signal.SIGKILL)
