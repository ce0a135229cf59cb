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


def _this_command() -> str:
    """This process's command as a user would retype it: ``python -m benchmarks.X`` for a module
    run, a repository-relative script path otherwise (never this machine's absolute paths)."""
    script = Path(sys.argv[0]).resolve()
    root = Path(__file__).resolve().parent.parent
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        head = ["python", "-m", spec.name]
    elif script.is_relative_to(root):
        head = ["python", script.relative_to(root).as_posix()]
    else:
        head = ["python", sys.argv[0]]
    return " ".join([*head, *sys.argv[1:]])


def write_result(name: str, payload: dict[str, Any], command: str | None = None, directory: Path | None = None) -> Path:
    """Write ``payload`` (figures and intervals) to ``<directory>/<name>.json`` atomically.

    The file also names the ``command`` that produced it (default: this process's command
    line), the git commit and the :func:`leakgym.machine.machine_block`. Returns the path written.
    """
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"result name must be a plain file stem, got {name!r}")
    if command is None:
        command = _this_command()
    path = (directory or RESULTS) / f"{name}.json"
    record = {"name": name, "command": command, "commit": git_commit(), "machine": machine_block(), **payload}
    atomic_write_json(path, json_safe(record))
    return path
