"""One writer per output: an exclusive ``flock`` beside the output that names its holder.

Outputs that a whole command writes (a dataset, a run directory) are guarded by
:func:`output_lock`: a second command writing the same output fails at once with a message
naming the first, instead of interleaving its files with the first one's.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import inspect
import json
import os
import stat
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from .errors import OutputBusyError, OutputError, write_failure
from .owner import describe_owner, owner_record, read_owner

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
            # O_NOFOLLOW: a planted symlink must not make us lock (and empty) its target.
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise OutputError(
                    errno.ELOOP,
                    f"the lock file {os.fspath(lock)!r} is a symbolic link; leakgym does not follow it "
                    "(remove it if you did not make it); nothing was written",
                ) from None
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
    try:
        _check_lock_file(fd, lock)
    except BaseException:
        os.close(fd)
        raise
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


def _check_lock_file(fd: int, lock: Path) -> None:
    """Refuse to reuse ``lock`` unless it is what :func:`output_lock` leaves: a plain file,
    with no other name, empty or holding an owner record (a stale lock of a killed run)."""
    st = os.fstat(fd)
    problem = None
    if not stat.S_ISREG(st.st_mode):
        problem = "is not a regular file"
    elif st.st_nlink != 1:
        problem = f"has {st.st_nlink} names (a hard link to another file?)"
    elif st.st_size:
        try:
            record = json.loads(os.pread(fd, min(st.st_size, 1 << 16), 0))
        except (OSError, ValueError):
            record = None
        if not (isinstance(record, dict) and "pid" in record):
            problem = "holds something other than a leakgym owner record"
    if problem:
        raise OutputError(
            errno.EEXIST,
            f"the lock file {os.fspath(lock)!r} {problem}; leakgym leaves it as it is "
            "(remove it if it is not yours); nothing was written",
        )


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
