"""``.npy`` arrays: saved atomically and loaded without pickles."""

from __future__ import annotations

import os

import numpy as np

from .atomic import atomic_open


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
