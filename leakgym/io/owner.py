"""Who owns an output: the record a writer leaves (PID, host, boot, start) and whether it still runs."""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path
from typing import Any


def _process_start(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot (``/proc/<pid>/stat`` field 22), or None."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as handle:
            stat = handle.read()
        return int(stat[stat.rindex(")") + 2 :].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def _boot_id() -> str | None:
    try:
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as handle:
            return handle.read().strip()
    except OSError:
        return None


def owner_record() -> dict[str, Any]:
    """Who this process is: PID, host, boot, process start (ticks) and wall-clock start."""
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "boot_id": _boot_id(),
        "process_start": _process_start(os.getpid()),
        "created": time.time(),
    }


def pid_running(pid: int) -> bool:
    """Whether a process with this PID exists on this host (any owner)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def owner_state(record: Any) -> str:
    """``"dead"``, ``"alive"`` or ``"unknown"`` for an :func:`owner_record`.

    Dead only on evidence: the same host and either another boot, no process with that PID,
    or a process with that PID that started at another time (the PID was reused). Another
    host, or a record that cannot be read, is ``"unknown"``.
    """
    if not isinstance(record, dict) or not isinstance(record.get("pid"), int):
        return "unknown"
    if record.get("host") != socket.gethostname():
        return "unknown"
    boot = _boot_id()
    if record.get("boot_id") and boot and record["boot_id"] != boot:
        return "dead"
    pid = record["pid"]
    if pid == os.getpid():
        return "alive"
    if not pid_running(pid):
        return "dead"
    start = _process_start(pid)
    if record.get("process_start") is not None and start is not None and start != record["process_start"]:
        return "dead"
    return "alive"


def describe_owner(record: Any) -> str:
    if not isinstance(record, dict):
        return "an unknown process"
    created = record.get("created")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(created)) if isinstance(created, (int, float)) else "?"
    return f"pid {record.get('pid')} on host {record.get('host')!r}, started {when}"


def read_owner(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None
