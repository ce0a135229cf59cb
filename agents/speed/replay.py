"""An off-policy run's replay buffer saved beside its checkpoint as plain arrays, and restored on resume.

SB3's own ``save_replay_buffer`` pickles the buffer, and leakgym unpickles nothing it reads;
so the buffer's arrays (the filled rows only) go into ``NAME.replay.npz`` beside
``NAME.zip``, written atomically and read with ``allow_pickle=False``. A resumed SAC run then
continues with the transitions it had, instead of refilling an empty buffer.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from leakgym.io.atomic import atomic_open
from leakgym.io.errors import CheckpointError

FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def replay_path(checkpoint: str | os.PathLike) -> Path:
    """``RUN/NAME.zip`` -> ``RUN/NAME.replay.npz``."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.name.removesuffix(".zip") + ".replay.npz")


def save_replay(buffer, path: str | os.PathLike) -> Path:
    """Write the filled rows of an SB3 ``ReplayBuffer`` (and its position) to ``path``."""
    rows = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {name: getattr(buffer, name)[:rows] for name in FIELDS if getattr(buffer, name, None) is not None}
    with atomic_open(path, "wb") as handle:
        np.savez(handle, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)
    return Path(path)


def load_replay(buffer, path: str | os.PathLike) -> None:
    """Fill an SB3 ``ReplayBuffer`` of the same shapes from ``path`` (see :func:`save_replay`).

    Raises
    ------
    CheckpointError
        If the file is unreadable or its arrays do not fit ``buffer``, naming the file.
    """
    name = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            pos, full = int(data["pos"]), bool(data["full"])
            rows = buffer.buffer_size if full else pos
            if not 0 <= pos <= buffer.buffer_size or (full and pos == buffer.buffer_size):
                raise ValueError(f"position {pos} does not fit a buffer of {buffer.buffer_size}")
            arrays = {}
            for field in FIELDS:
                target = getattr(buffer, field, None)
                if target is None:
                    continue
                array = data[field]
                if array.shape != (rows, *target.shape[1:]) or array.dtype != target.dtype:
                    raise ValueError(
                        f"{field} has shape {array.shape} dtype {array.dtype}, the buffer needs "
                        f"{(rows, *target.shape[1:])} {target.dtype}"
                    )
                arrays[field] = array
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise CheckpointError(f"replay buffer {name!r} cannot be restored: {exc}") from None
    for field, array in arrays.items():
        getattr(buffer, field)[:rows] = array
    buffer.pos, buffer.full = pos, full
