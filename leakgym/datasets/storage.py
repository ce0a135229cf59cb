"""Dataset storage: chunk-appended ``.npy`` files, the manifest, loading and verification.

A dataset is a directory (DESIGN.md Sec. 5)::

    NAME/
      manifest.json          seed, config, leakgym version, fields with units, checksums
      train/forces.npy       one memory-mappable array per field and split
      train/speed.npy
      ...

Arrays are written chunk by chunk into a temporary sibling directory: the ``.npy`` header
(whose shape is known in advance) first, then each chunk's raw bytes, hashed as they are
written, so memory does not grow with the dataset. The manifest is written last and the
directory is renamed into place only then; an interrupted run leaves at most a hidden
``.NAME.*.partial`` directory without a manifest, never a directory that looks complete.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from ..io import atomic_write_json, load_npy, sha256_file
from ..validation import ConfigError

MANIFEST = "manifest.json"
FORMAT = "leakgym.traces/1"


class DatasetError(ValueError):
    """A dataset directory is missing, incomplete, corrupt or of another format."""


class NpyAppender:
    """Write one ``.npy`` array of known shape by appending chunks along axis 0.

    Parameters
    ----------
    path : Path
    dtype : numpy dtype
    shape : tuple of int
        Final shape; ``shape[0]`` rows must be appended in total.
    """

    def __init__(self, path: Path, dtype, shape: tuple[int, ...]) -> None:
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        self.shape = tuple(int(s) for s in shape)
        self.rows = 0
        self.digest = hashlib.sha256()
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {
            "descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape})
        self.handle = open(self.path, "xb")
        self._write(header.getvalue())

    def _write(self, data: bytes) -> None:
        self.handle.write(data)
        self.digest.update(data)

    def append(self, chunk: np.ndarray) -> None:
        chunk = np.ascontiguousarray(chunk, dtype=self.dtype)
        if chunk.shape[1:] != self.shape[1:]:
            raise ValueError(f"{self.path.name}: chunk rows have shape {chunk.shape[1:]}, expected {self.shape[1:]}")
        if self.rows + chunk.shape[0] > self.shape[0]:
            raise ValueError(f"{self.path.name}: more than {self.shape[0]} rows appended")
        self._write(chunk.tobytes())
        self.rows += chunk.shape[0]

    def close(self) -> str:
        """Flush and fsync; return the SHA-256 of the whole file."""
        if self.rows != self.shape[0]:
            raise ValueError(f"{self.path.name}: {self.rows} rows written, {self.shape[0]} expected")
        self.handle.flush()
        os.fsync(self.handle.fileno())
        self.handle.close()
        return self.digest.hexdigest()

    def abort(self) -> None:
        with contextlib.suppress(OSError):
            self.handle.close()


@contextlib.contextmanager
def staging_directory(out_dir: Path, overwrite: bool) -> Iterator[Path]:
    """A hidden temporary sibling of ``out_dir`` that becomes ``out_dir`` on success.

    The caller writes everything (manifest last) into the yielded directory. On an
    exception it is removed; on success it is renamed to ``out_dir`` (an existing
    ``out_dir`` is replaced only if ``overwrite``).
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not overwrite:
        raise FileExistsError(f"{os.fspath(out_dir)!r} exists; choose another --out or pass --overwrite")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=out_dir.parent))
    try:
        yield staging
        if not (staging / MANIFEST).is_file():
            raise RuntimeError("internal error: the dataset has no manifest")
        old = None
        if out_dir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".old", dir=out_dir.parent))
            os.replace(out_dir, old / "data")
        os.replace(staging, out_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def write_manifest(directory: Path, manifest: Mapping[str, Any]) -> None:
    atomic_write_json(Path(directory) / MANIFEST, dict(manifest))


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of the dataset at ``path``, checked for format."""
    path = Path(path)
    file = path / MANIFEST
    if not path.is_dir():
        raise DatasetError(f"dataset {os.fspath(path)!r} does not exist (or is not a directory)")
    if not file.is_file():
        raise DatasetError(f"{os.fspath(path)!r} has no {MANIFEST}: it is not a dataset or its generation "
                           "did not finish")
    try:
        manifest = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{os.fspath(file)!r} is not readable JSON: {exc}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(f"{os.fspath(file)!r} is not a {FORMAT} manifest "
                           f"(format={manifest.get('format') if isinstance(manifest, dict) else None!r})")
    return manifest


def verify_dataset(path: str | os.PathLike) -> None:
    """Check every array of the dataset against the manifest's SHA-256; raise naming the file."""
    path = Path(path)
    manifest = read_manifest(path)
    for split, info in manifest["splits"].items():
        for name, entry in info["files"].items():
            file = path / entry["path"]
            if not file.is_file():
                raise DatasetError(f"dataset file {os.fspath(file)!r} (split {split!r}, field {name!r}) is missing")
            digest = sha256_file(file)
            if digest != entry["sha256"]:
                raise DatasetError(f"dataset file {os.fspath(file)!r} (split {split!r}, field {name!r}) fails "
                                   f"its checksum: sha256 {digest} != manifest {entry['sha256']}")


@dataclass(frozen=True)
class TraceSplit:
    """One split of a dataset: memory-mapped arrays plus the trace layout.

    Attributes
    ----------
    name : str
    arrays : dict of str to ndarray
        Read-only memory maps, one per field (see ``manifest["fields"]``).
    window_samples, stride, calls : int
        W, S and C: call ``k`` of a trace is samples ``k S .. k S + W - 1``.
    """

    name: str
    arrays: Mapping[str, np.ndarray]
    window_samples: int
    stride: int
    calls: int

    def __len__(self) -> int:
        return int(self.arrays["kind"].shape[0])

    def __getitem__(self, field: str) -> np.ndarray:
        try:
            return self.arrays[field]
        except KeyError:
            raise KeyError(f"split {self.name!r} has no field {field!r}; fields: {sorted(self.arrays)}") from None

    def __contains__(self, field: str) -> bool:
        return field in self.arrays

    def call_lag(self, call: np.ndarray | int) -> np.ndarray:
        """Lag of the event in call ``call`` of every trace (``event_sample - call S``; -1 without
        an event). A lag outside ``[0, W)`` means the event is not in that call's window."""
        event = np.asarray(self.arrays["event_sample"], dtype=np.int64)
        lag = event - np.asarray(call, dtype=np.int64) * self.stride
        return np.where(event >= 0, lag, -1)

    def windows(self, rows: np.ndarray, calls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forces ``(n, W, 2)`` and speeds ``(n, W)`` of call ``calls[i]`` of trace ``rows[i]`` (copies)."""
        rows = np.asarray(rows, dtype=np.int64)
        calls = np.asarray(calls, dtype=np.int64)
        idx = calls[:, None] * self.stride + np.arange(self.window_samples)[None, :]
        order = np.argsort(rows, kind="stable")  # sorted reads are kinder to memory maps
        forces = np.empty((rows.size, self.window_samples, 2), dtype=self.arrays["forces"].dtype)
        speed = np.empty((rows.size, self.window_samples), dtype=self.arrays["speed"].dtype)
        forces[order] = self.arrays["forces"][rows[order]][np.arange(rows.size)[:, None], idx[order]]
        speed[order] = self.arrays["speed"][rows[order]][np.arange(rows.size)[:, None], idx[order]]
        return forces, speed


class TraceDataset:
    """A dataset directory opened for reading (arrays memory-mapped, nothing unpickled).

    Parameters
    ----------
    path : path
    verify : bool
        Check every file's SHA-256 against the manifest first.
    """

    def __init__(self, path: str | os.PathLike, verify: bool = False) -> None:
        self.path = Path(path)
        self.manifest = read_manifest(self.path)
        if verify:
            verify_dataset(self.path)
        self._splits: dict[str, TraceSplit] = {}

    @property
    def split_names(self) -> list[str]:
        return list(self.manifest["splits"])

    @property
    def window_samples(self) -> int:
        return int(self.manifest["layout"]["window_samples"])

    @property
    def sample_rate_hz(self) -> float:
        return float(self.manifest["layout"]["sample_rate_hz"])

    @property
    def config(self):
        """The :class:`~leakgym.datasets.DatasetConfig` the dataset was generated from."""
        from .config import dataset_config

        return dataset_config(self.manifest["config"])

    def split(self, name: str) -> TraceSplit:
        if name not in self.manifest["splits"]:
            raise DatasetError(f"dataset {os.fspath(self.path)!r} has no split {name!r}; splits: {self.split_names}")
        if name not in self._splits:
            info = self.manifest["splits"][name]
            arrays = {}
            for field, entry in info["files"].items():
                file = self.path / entry["path"]
                try:
                    array = load_npy(file, mmap=True)
                except (OSError, ValueError) as exc:
                    raise DatasetError(f"dataset file {os.fspath(file)!r} cannot be read: {exc}") from None
                if list(array.shape) != list(entry["shape"]) or str(array.dtype) != entry["dtype"]:
                    raise DatasetError(f"dataset file {os.fspath(file)!r} has shape {array.shape} dtype "
                                       f"{array.dtype}, manifest says {entry['shape']} {entry['dtype']}")
                arrays[field] = array
            layout = info["layout"]
            self._splits[name] = TraceSplit(name, arrays, int(layout["window_samples"]), int(layout["stride"]),
                                            int(layout["calls"]))
        return self._splits[name]

    def simulator_params(self, split: str):
        """The simulator parameters the split was drawn with."""
        return self.config.simulator_params(split)


def load_dataset(path: str | os.PathLike, verify: bool = False) -> TraceDataset:
    """Open the dataset directory at ``path`` (see :class:`TraceDataset`)."""
    try:
        return TraceDataset(path, verify=verify)
    except ConfigError as exc:
        raise DatasetError(f"dataset {os.fspath(path)!r} has an invalid config: {exc}") from None
