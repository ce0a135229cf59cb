"""Result files of the benchmarks: the machine block and an atomic JSON write with the commit.

Every benchmark that reports a figure writes it with :func:`write_result` to
``benchmarks/results/<name>.json``; ``python -m benchmarks.report`` renders the README's
results table and the docs' results page from those files only.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from leakgym.io.jsonfiles import atomic_write_json, json_safe
from leakgym.machine import git_commit, machine_block

RESULTS = Path(__file__).resolve().parent / "results"


def write_result(name: str, payload: dict[str, Any], command: str | None = None, directory: Path | None = None) -> Path:
    """Write ``payload`` (figures and intervals) to ``<directory>/<name>.json`` atomically.

    The file also names the ``command`` that produced it (default: this process's command
    line), the git commit and the :func:`leakgym.machine.machine_block`. Returns the path written.
    """
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"result name must be a plain file stem, got {name!r}")
    if command is None:
        command = " ".join(["python", *sys.argv])
    path = (directory or RESULTS) / f"{name}.json"
    record = {"name": name, "command": command, "commit": git_commit(), "machine": machine_block(), **payload}
    atomic_write_json(path, json_safe(record))
    return path
