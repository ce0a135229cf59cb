"""Atomic file writing and safe loading: nothing half-written, nothing unpickled, no silent clash.

Every file leakgym writes goes to a temporary file in the destination's directory and is
moved into place with ``os.replace``, so a reader (or an interrupted run) sees either the
old file or the complete new one. Temporary files carry their writer's PID and host in their
name (``.NAME.<random>.<pid>@<host>.tmp``); one left by a killed writer is removed by the
next write into that directory, and only if that PID no longer runs on this host.

Outputs that a whole command writes (a dataset, a run directory) are guarded by
:func:`output_lock`: a second command writing the same output fails at once with a message
naming the first, instead of interleaving its files with the first one's.

Fault injection: ``LEAKGYM_FAILPOINTS`` (see :func:`failpoint`) makes a process ``SIGKILL``
itself at a named point, so the tests can kill a command at an exact place.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import functools
import hashlib
import inspect
import io
import json
import logging
import math
import os
import re
import signal
import socket
import tempfile
import time
import zipfile
import zlib
from pathlib import Path
from typing import Any, Callable, Iterator, TypeVar

import numpy as np

log = logging.getLogger("leakgym")

FAILPOINTS_ENV = "LEAKGYM_FAILPOINTS"


class CheckpointError(ValueError):
    """A checkpoint (a classifier's or a policy's) is missing, unreadable, unsafe, of another
    format or version, or does not match the environment it is loaded for."""


class OutputError(OSError):
    """Writing an output failed (full disk, permissions, ...); the previous output is intact."""

    def __str__(self) -> str:
        return str(self.args[-1]) if self.args else ""


class OutputBusyError(OutputError):
    """Another live process is writing the same output."""


# -- the process and its owner record ---------------------------------------------------
def current_umask() -> int:
    """The process umask, read without changing it where Linux allows (``/proc/self/status``)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    umask = os.umask(0o022)  # no /proc: the classic (racy) swap
    os.umask(umask)
    return umask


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


# -- fault injection ----------------------------------------------------------------------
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


# -- atomic files -----------------------------------------------------------------------
_TEMP = re.compile(r"^\.(?P<target>.+)\.[a-z0-9_]{8}\.(?P<pid>\d+)@(?P<host>.+)\.tmp$")
_swept: set[str] = set()


def remove_dead_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Remove temporary files of :func:`atomic_open` left in ``directory`` by writers that no
    longer run (same host, PID gone); returns what was removed."""
    removed = []
    host = socket.gethostname()
    with contextlib.suppress(OSError):
        for entry in os.scandir(directory):
            match = _TEMP.match(entry.name)
            if match and match["host"] == host and not pid_running(int(match["pid"])):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
                    log.info("removed %s, left by a writer that no longer runs", entry.path)
    return removed


def write_failure(path: str | os.PathLike, exc: OSError, what: str = "") -> OutputError:
    """An :class:`OutputError` that names the file, the cause and what was kept."""
    name = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    cause = f"{exc.strerror or exc}" + (f" ({name})" if name else "")
    return OutputError(
        exc.errno,
        f"writing {os.fspath(path)!r} failed: {cause}; {what or 'the file there (if any) was left as it was'}",
    )


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[io.IOBase]:
    """Open a temporary sibling of ``path`` for writing; on success fsync and move it into place.

    The file gets the permissions a plain ``open()`` would give (``0666 & ~umask``). On any
    error the temporary file is removed and ``path`` is untouched; an ``OSError`` (a full
    disk, ...) is re-raised as :class:`OutputError` naming ``path``.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        parent = os.fspath(path.parent.resolve())
        if parent not in _swept:
            _swept.add(parent)
            remove_dead_temporaries(parent)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.", suffix=f".{os.getpid()}@{socket.gethostname()}.tmp", dir=path.parent
        )
    except OSError as exc:
        raise write_failure(path, exc) from exc
    try:
        os.fchmod(fd, 0o666 & ~current_umask())  # mkstemp creates 0600
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as handle:
            failpoint("atomic.opened", path.name)
            yield handle
            handle.flush()
            failpoint("atomic.written", path.name)
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise write_failure(path, exc) from exc
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as handle:
        handle.write(data)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON (NaN refused: it is not JSON)."""
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False, default=_json_default)
    with atomic_open(path, "w") as handle:
        handle.write(text + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def json_safe(value: Any) -> Any:
    """A copy of nested dicts, lists and tuples for :func:`atomic_write_json` with NaN and
    infinities as None (JSON has no NaN) and numpy scalars as Python ones."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def canonical_json(obj: Any) -> bytes:
    """The bytes a checksum of JSON data is taken over: sorted keys, no spaces, as JSON reads
    it back (so the checksum of what was written equals that of what is read)."""
    plain = json.loads(json.dumps(obj, allow_nan=False, default=_json_default))
    return json.dumps(plain, sort_keys=True, separators=(",", ":"), allow_nan=False).encode("utf-8")


def atomic_save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    """Save ``array`` as ``.npy`` atomically (no pickled objects allowed)."""
    array = np.asarray(array)
    if array.dtype.hasobject:
        raise TypeError(f"refusing to save an object array to {os.fspath(path)!r}")
    with atomic_open(path, "wb") as handle:
        np.save(handle, array, allow_pickle=False)


def load_npy(path: str | os.PathLike, mmap: bool = False) -> np.ndarray:
    """Load a ``.npy`` file with ``allow_pickle=False`` (optionally memory-mapped)."""
    return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def zip_damage(path: str | os.PathLike) -> str | None:
    """What is wrong with the zip archive at ``path`` (None: every entry reads back and matches
    its CRC-32). ``torch.save`` files and stable-baselines3 models are zips, and neither
    ``torch.load`` nor SB3 checks the CRCs, so a flipped byte would otherwise load silently."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except zipfile.BadZipFile as exc:
        return f"not a readable zip archive ({exc})"
    except (OSError, EOFError, ValueError, zlib.error, NotImplementedError) as exc:
        return f"a damaged zip archive ({type(exc).__name__}: {exc})"
    if bad is not None:
        return f"damaged: its entry {bad!r} fails its CRC-32 check"
    return None


# -- one writer per output ----------------------------------------------------------------
_held: set[str] = set()


@contextlib.contextmanager
def output_lock(path: str | os.PathLike, command: str = "") -> Iterator[Path]:
    """Hold an exclusive lock on the output ``path`` (a file or directory, existing or not).

    The lock is ``flock`` on ``.NAME.lock`` beside ``path``, which holds the owner's record
    and is removed on release. The kernel drops a flock when its holder exits, however it
    dies, so a killed run never blocks the next one (its lock file is reused).

    Raises
    ------
    OutputBusyError
        If another process holds it; the message names that process.
    """
    import fcntl  # POSIX only: imported here so that leakgym.io itself imports anywhere

    path = Path(path)
    lock = path.parent / f".{path.name}.lock"
    key = os.fspath(lock.absolute())
    if key in _held:  # re-entrant within a process (flock would refuse our own second open)
        yield lock
        return
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise write_failure(lock, exc, "nothing was written") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            # The holder writes its record just after taking the lock: give it a moment,
            # so the message can name it.
            other = read_owner(lock)
            for _ in range(50):
                if other is not None:
                    break
                time.sleep(0.02)
                other = read_owner(lock)
            raise OutputBusyError(
                errno.EBUSY,
                f"{os.fspath(path)!r} is being written by another run "
                f"({describe_owner(other)}"
                f"{', ' + other['command'] if other and other.get('command') else ''}"
                "); wait for it to finish or choose another output",
            ) from None
        # The holder before us may have removed the file between our open and our lock:
        # then we hold a lock on a file nobody else can see, and must take the new one.
        with contextlib.suppress(FileNotFoundError):
            st, now = os.fstat(fd), os.stat(lock)
            if (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino):
                break
        os.close(fd)
    _held.add(key)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({**owner_record(), "command": command}).encode(), 0)
        yield lock
    finally:
        _held.discard(key)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)  # releases the flock


F = TypeVar("F", bound=Callable[..., Any])


def locks_output(argument: str, command: str) -> Callable[[F], F]:
    """Decorator: run the function under :func:`output_lock` on its output-path ``argument``,
    so two commands writing the same output never interleave (the second fails at once)."""

    def decorate(function: F) -> F:
        signature = inspect.signature(function)

        @functools.wraps(function)
        def locked(*args: Any, **kwargs: Any) -> Any:
            out = signature.bind(*args, **kwargs).arguments[argument]
            with output_lock(out, command=command):
                return function(*args, **kwargs)

        return locked  # type: ignore[return-value]

    return decorate
