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
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from .errors import OutputBusyError, write_failure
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
