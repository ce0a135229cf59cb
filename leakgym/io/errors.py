"""The errors of reading and writing files: a bad checkpoint, a failed or busy output."""

from __future__ import annotations

import errno
import os


class CheckpointError(ValueError):
    """A checkpoint (a classifier's or a policy's) is missing, unreadable, unsafe, of another
    format or version, or does not match the environment it is loaded for."""


class OutputError(OSError):
    """Writing an output failed (full disk, permissions, ...); the previous output is intact."""

    def __str__(self) -> str:
        return str(self.args[-1]) if self.args else ""


class OutputBusyError(OutputError):
    """Another live process is writing the same output."""


def write_failure(path: str | os.PathLike, exc: BaseException, what: str = "") -> OutputError:
    """An :class:`OutputError` that names the file, the cause and what was kept.

    ``exc`` is usually an ``OSError``; another exception (torch's ``RuntimeError`` from a
    failed write, say) is named by the first line of its message.
    """
    number = getattr(exc, "errno", None) if isinstance(exc, OSError) else None
    # an OutputError's message already ends its cause with the errno's name
    name = errno.errorcode.get(number, "") if number and not isinstance(exc, OutputError) else ""
    text = (exc.strerror if isinstance(exc, OSError) else None) or str(exc).strip()
    cause = (text.splitlines()[0] if text else type(exc).__name__) + (f" ({name})" if name else "")
    return OutputError(
        number,
        f"writing {os.fspath(path)!r} failed: {cause}; {what or 'the file there (if any) was left as it was'}",
    )
