"""Atomic file writes: a temporary sibling, fsynced and moved into place, so nothing is half-written.

Every file leakgym writes goes to a temporary file in the destination's directory and is
moved into place with ``os.replace``, so a reader (or an interrupted run) sees either the
old file or the complete new one. Temporary files carry their writer's PID and host in their
name (``.NAME.<random>.<pid>@<host>.tmp``); one left by a killed writer is removed by the
next write into that directory, and only if that PID no longer runs on this host.
"""

from __future__ import annotations

import contextlib
import errno
import io
import logging
import os
import re
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError, write_failure
from .failpoints import failpoint
from .owner import pid_running

log = logging.getLogger("leakgym")


def current_umask() -> int:
    """The process umask, read without changing it where Linux allows (``/proc/self/status``)."""
    with contextlib.suppress(OSError, ValueError), open("/proc/self/status", encoding="ascii") as handle:
        for line in handle:
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    umask = os.umask(0o022)  # no /proc: the classic (racy) swap
    os.umask(umask)
    return umask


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


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[io.IOBase]:
    """Open a temporary sibling of ``path`` for writing; on success fsync and move it into place.

    The file gets the permissions a plain ``open()`` would give (``0666 & ~umask``). On any
    error the temporary file is removed and ``path`` is untouched; an ``OSError`` (a full
    disk, ...), or torch's ``RuntimeError`` for a failed write, is re-raised as
    :class:`OutputError` naming ``path``. After the rename the directory is fsynced too, so
    the new file survives a power loss.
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
        fsync_directory(path.parent)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        failure = write_error(exc)
        if failure is not None:
            raise write_failure(path, failure) from exc
        raise


# torch.save reports a failed write of its zip writer as a RuntimeError ("[enforce fail at
# inline_container.cc:...] unexpected pos ...", "PytorchStreamWriter failed writing ...").
_TORCH_WRITE_FAILURE = re.compile(r"inline_container|PytorchStreamWriter|file write failed")


def write_error(exc: BaseException) -> BaseException | None:
    """The write failure behind ``exc``, or None if ``exc`` is not one.

    An ``OSError`` is one (an :class:`OutputError` already names its file, so it is not); so
    is a ``RuntimeError`` from torch's zip writer, whose ``OSError`` (a full disk) is found
    in its context when the write went through Python.
    """
    if isinstance(exc, OutputError):
        return None
    if isinstance(exc, OSError):
        return exc
    if isinstance(exc, RuntimeError):
        inner = exc.__cause__ or exc.__context__
        if isinstance(inner, OSError) and not isinstance(inner, OutputError):
            return inner
        if _TORCH_WRITE_FAILURE.search(str(exc)):
            return exc
    return None


def fsync_directory(directory: str | os.PathLike) -> None:
    """fsync ``directory``, so that a rename into it survives a power loss (POSIX; a no-op
    where directories cannot be opened, as on Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except (PermissionError, IsADirectoryError):
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.EBADF):  # a file system without directory fsync
            raise
    finally:
        os.close(fd)


def move_into_place(source: str | os.PathLike, target: str | os.PathLike) -> None:
    """Rename the finished file ``source`` to ``target`` durably: fsync the file, rename it,
    fsync the directory (for a file that another library wrote, such as SB3's ``.npz``)."""
    fd = os.open(source, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(source, target)
    fsync_directory(Path(target).parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as handle:
        handle.write(data)
