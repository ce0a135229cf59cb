"""The machine and checkout a result was produced on: CPU, cores, load, library versions, date, commit.

Result files (the benchmarks' and the leaderboard's rows) carry :func:`machine_block` and
:func:`git_commit` so that a figure can be traced to where and from what it was measured.
"""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

LIBRARIES = ("leakgym", "numpy", "scipy", "numba", "llvmlite", "torch", "gymnasium", "stable-baselines3", "rliable")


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


def git_commit(root: str | os.PathLike | None = None) -> str | None:
    """The commit of the git checkout at ``root`` (default: the one holding this package), with
    ``+dirty`` when tracked files differ from it; None outside git (an installed wheel)."""
    root = Path(__file__).resolve().parent.parent if root is None else Path(root)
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


__all__ = ["LIBRARIES", "cpu_model", "git_commit", "machine_block"]
