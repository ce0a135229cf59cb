"""Result files of the benchmarks: the machine block and an atomic JSON write with the commit.

Every benchmark that reports a figure writes it with :func:`write_result` to
``benchmarks/results/<name>.json``; ``python -m benchmarks.report`` renders the README's
results table and the docs' results page from those files only.
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from leakgym.io.jsonfiles import atomic_write_json, json_safe

RESULTS = Path(__file__).resolve().parent / "results"
LIBRARIES = ("leakgym", "numpy", "scipy", "numba", "llvmlite", "torch", "gymnasium", "stable-baselines3")


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo``, else :func:`platform.processor`."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_block() -> dict[str, Any]:
    """The machine a figure was measured on: CPU model, cores, load average, library versions, date."""
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "python": platform.python_version(),
        "platform": platform.platform(),
        "libraries": versions,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def git_commit() -> str | None:
    """The checkout's commit (with ``+dirty`` when tracked files differ from it), or None outside git."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = (
            subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=root, capture_output=True, check=False).returncode
            != 0
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit + ("+dirty" if dirty else "")


def write_result(name: str, payload: dict[str, Any], command: str | None = None, directory: Path | None = None) -> Path:
    """Write ``payload`` (figures and intervals) to ``<directory>/<name>.json`` atomically.

    The file also names the ``command`` that produced it (default: this process's command
    line), the git commit and the :func:`machine_block`. Returns the path written.
    """
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"result name must be a plain file stem, got {name!r}")
    if command is None:
        command = " ".join(["python", *sys.argv])
    path = (directory or RESULTS) / f"{name}.json"
    record = {"name": name, "command": command, "commit": git_commit(), "machine": machine_block(), **payload}
    atomic_write_json(path, json_safe(record))
    return path
