"""Dataset storage: chunk-appended ``.npy`` files, the manifest, loading and verification.

A dataset is a directory (its write and verification guarantees: ``docs/reliability.md``)::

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
The partial directory records its writer's PID, host and start; the next run for the same
``NAME`` removes it once that writer is known dead (never on a guess).

Reading checks what it reads (:class:`TraceDataset`): the manifest against its own
SHA-256, every array's header and size when the dataset is opened (cheap), and every
array's SHA-256 when its split is first used (a full read, about 1 GB/s, which training
and evaluation pay anyway when they read the split), so a flipped byte is an error naming
the file, not silently different data.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import os
import re
import shlex
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np

from ..io.atomic import current_umask, fsync_directory
from ..io.errors import OutputError, write_failure
from ..io.failpoints import failpoint
from ..io.integrity import sha256_file
from ..io.jsonfiles import atomic_write_json, canonical_json
from ..io.locks import output_lock
from ..io.owner import describe_owner, owner_record, owner_state, read_owner
from ..config.checks import ConfigError
from .config import dataset_config

log = logging.getLogger("leakgym.datasets")

MANIFEST = "manifest.json"
MANIFEST_CHECKSUM = "manifest_sha256"
FORMAT = "leakgym.traces/1"
VERIFY_MODES = ("on_use", "all", "none")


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
        np.lib.format.write_array_header_1_0(
            header, {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        )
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
        failpoint("npy.append", self.path.name)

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


OWNER = ".owner.json"  # in a partial directory: who is writing it


def _siblings(out_dir: Path, suffix: str) -> list[Path]:
    """Hidden ``.NAME.<random>.<suffix>`` directories beside ``out_dir`` (ours, by name)."""
    pattern = re.compile(rf"^\.{re.escape(out_dir.name)}\.[A-Za-z0-9_]{{8}}\.{suffix}$")
    with contextlib.suppress(OSError):
        return sorted(p for p in out_dir.parent.iterdir() if pattern.match(p.name) and p.is_dir())
    return []


def clean_stale_partials(out_dir: str | os.PathLike) -> list[Path]:
    """Remove the partial directories of ``out_dir`` whose writer is dead; report the others.

    A partial directory (``.NAME.<random>.partial``, or ``.NAME.<random>.old`` holding the
    previous dataset during a replace) records its writer (:func:`leakgym.io.owner.owner_record`).
    It is removed only if that writer is known dead (:func:`leakgym.io.owner.owner_state`); one
    without a readable record, or from another host, is reported as a warning with the
    command that removes it. A ``.old`` directory whose replace was cut short before the new
    dataset was moved in (``out_dir`` missing) is moved back to ``out_dir``, not removed.

    Returns the directories removed or restored.
    """
    out_dir = Path(out_dir)
    done = []
    for suffix in ("partial", "old"):
        for folder in _siblings(out_dir, suffix):
            record = read_owner(folder / OWNER)
            state = owner_state(record)
            if state == "dead":
                previous = folder / "data"
                if suffix == "old" and not out_dir.exists() and (previous / MANIFEST).is_file():
                    os.replace(previous, out_dir)
                    log.warning(
                        "restored the dataset %s from %s: the run replacing it (%s) died before the new "
                        "one was moved in",
                        os.fspath(out_dir),
                        os.fspath(folder),
                        describe_owner(record),
                    )
                else:
                    log.warning(
                        "removed the stale partial directory %s (left by %s, which no longer runs)",
                        os.fspath(folder),
                        describe_owner(record),
                    )
                shutil.rmtree(folder, ignore_errors=True)
                done.append(folder)
            elif state == "unknown":
                log.warning(
                    "partial directory %s was left by %s, which cannot be checked from here; if no run is "
                    "writing it, remove it with: rm -rf %s",
                    os.fspath(folder),
                    describe_owner(record),
                    shlex.quote(os.fspath(folder)),
                )
            else:
                log.warning(
                    "partial directory %s belongs to a running process (%s)", os.fspath(folder), describe_owner(record)
                )
    return done


def _make_private_dir(parent: Path, prefix: str, suffix: str) -> Path:
    """A fresh hidden directory with the umask's permissions and this process's owner record."""
    folder = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=parent))
    try:
        os.chmod(folder, 0o777 & ~current_umask())  # mkdtemp makes 0700
        atomic_write_json(folder / OWNER, owner_record())
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)  # without its record no later run could tell it was ours
        raise
    return folder


def _not_a_dataset(out_dir: Path) -> str | None:
    """Why ``out_dir`` is not provably a leakgym dataset (None if it is one): it must be a
    real directory with a leakgym manifest and hold nothing but that manifest, the files the
    manifest lists and their folders."""
    if out_dir.is_symlink() or not out_dir.is_dir():
        return "it is not a directory"
    try:
        manifest = json.loads((out_dir / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return f"it has no readable {MANIFEST}"
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return f"its {MANIFEST} is not a {FORMAT} manifest"
    allowed = {MANIFEST}
    try:
        for info in manifest["splits"].values():
            for entry in info["files"].values():
                parts = PurePosixPath(entry["path"]).parts
                allowed.update("/".join(parts[: i + 1]) for i in range(len(parts)))
    except (KeyError, TypeError, AttributeError):
        return f"its {MANIFEST} does not list its files"
    for item in sorted(out_dir.rglob("*")):
        name = item.relative_to(out_dir).as_posix()
        if name not in allowed:
            return f"it holds {name!r}, which is not a file of the dataset its manifest describes"
    return None


@contextlib.contextmanager
def staging_directory(out_dir: Path, overwrite: bool) -> Iterator[Path]:
    """A hidden temporary sibling of ``out_dir`` that becomes ``out_dir`` on success.

    The caller writes everything (manifest last) into the yielded directory. While it does,
    ``out_dir`` is locked (:func:`leakgym.io.locks.output_lock`): a second run for the same
    directory fails at once. Stale partial directories of dead runs are cleaned first
    (:func:`clean_stale_partials`). On an exception the staging directory is removed (an
    ``OSError`` such as a full disk becomes :class:`~leakgym.io.errors.OutputError` naming
    ``out_dir``); on success it is renamed to ``out_dir`` (an existing ``out_dir`` is
    replaced only if ``overwrite``). The result has the umask's permissions.
    """
    out_dir = Path(out_dir)
    with output_lock(out_dir, command="dataset"):
        clean_stale_partials(out_dir)
        if out_dir.exists() and not overwrite:
            raise FileExistsError(f"{os.fspath(out_dir)!r} exists; choose another --out or pass --overwrite")
        if out_dir.exists() or out_dir.is_symlink():
            refusal = _not_a_dataset(out_dir)
            if refusal:
                raise FileExistsError(
                    f"--overwrite refuses {os.fspath(out_dir)!r}: {refusal}; only a leakgym dataset "
                    "(its manifest and the files it lists) is replaced. Choose another --out"
                )
        try:
            staging = _make_private_dir(out_dir.parent, f".{out_dir.name}.", ".partial")
        except OSError as exc:
            raise write_failure(out_dir, exc, "nothing was written") from exc
        try:
            yield staging
            if not (staging / MANIFEST).is_file():
                raise RuntimeError("internal error: the dataset has no manifest")
            old = None
            if out_dir.exists():
                old = _make_private_dir(out_dir.parent, f".{out_dir.name}.", ".old")
                os.replace(out_dir, old / "data")
                failpoint("dataset.swap", out_dir.name)
            os.replace(staging, out_dir)
            with contextlib.suppress(FileNotFoundError):
                os.unlink(out_dir / OWNER)  # the record belongs to the partial directory only
            fsync_directory(out_dir)
            fsync_directory(out_dir.parent)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException as exc:
            shutil.rmtree(staging, ignore_errors=True)
            if isinstance(exc, OSError) and not isinstance(exc, OutputError):
                kept = (
                    f"the dataset at {os.fspath(out_dir)!r} was left as it was"
                    if out_dir.exists()
                    else "nothing was written there"
                )
                raise write_failure(out_dir, exc, f"{kept} and the partial output was removed") from exc
            raise


def write_manifest(directory: Path, manifest: Mapping[str, Any]) -> None:
    """Write ``manifest.json`` with its own checksum (``manifest_sha256``, over the rest)."""
    body = {k: v for k, v in manifest.items() if k != MANIFEST_CHECKSUM}
    atomic_write_json(
        Path(directory) / MANIFEST, {**body, MANIFEST_CHECKSUM: hashlib.sha256(canonical_json(body)).hexdigest()}
    )


def _interrupted_replace_hint(path: Path) -> str:
    for folder in _siblings(path, "old"):
        if (folder / "data" / MANIFEST).is_file():
            return (
                f"; a replace of it was interrupted and the previous dataset is in {os.fspath(folder / 'data')!r} "
                f"(rerun the dataset command for {os.fspath(path)!r} to restore it)"
            )
    return ""


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """The manifest of the dataset at ``path``, checked for format and its own checksum."""
    path = Path(path)
    file = path / MANIFEST
    if not path.is_dir():
        raise DatasetError(
            f"dataset {os.fspath(path)!r} does not exist (or is not a directory){_interrupted_replace_hint(path)}"
        )
    if not file.is_file():
        raise DatasetError(
            f"{os.fspath(path)!r} has no {MANIFEST}: it is not a dataset or its generation did not finish"
        )
    try:
        manifest = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{os.fspath(file)!r} is not readable JSON (corrupt or truncated): {exc}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(
            f"{os.fspath(file)!r} is not a {FORMAT} manifest "
            f"(format={manifest.get('format') if isinstance(manifest, dict) else None!r})"
        )
    stored = manifest.pop(MANIFEST_CHECKSUM, None)
    if not isinstance(stored, str):
        raise DatasetError(
            f"{os.fspath(file)!r} has no {MANIFEST_CHECKSUM} (written by an older leakgym, or "
            "damaged); regenerate the dataset"
        )
    try:
        actual = hashlib.sha256(canonical_json(manifest)).hexdigest()
    except ValueError as exc:
        raise DatasetError(f"{os.fspath(file)!r} holds values that are not JSON: {exc}") from None
    if actual != stored:
        raise DatasetError(
            f"{os.fspath(file)!r} fails its checksum (its content was changed or damaged): "
            f"sha256 {actual} != stored {stored}"
        )
    try:
        for split, info in manifest["splits"].items():
            for name, entry in info["files"].items():
                if not (
                    isinstance(entry["path"], str)
                    and isinstance(entry["sha256"], str)
                    and isinstance(entry["dtype"], str)
                    and isinstance(entry["shape"], list)
                ):
                    raise TypeError(f"split {split!r} field {name!r}")
                _check_relative(file, split, name, entry["path"])
                info["layout"]["window_samples"], info["layout"]["stride"], info["layout"]["calls"]
        manifest["layout"]["window_samples"], manifest["layout"]["sample_rate_hz"]
    except (KeyError, TypeError, AttributeError) as exc:
        raise DatasetError(f"{os.fspath(file)!r} lacks an entry or has one of the wrong type ({exc})") from None
    return manifest


def _check_relative(file: Path, split: str, field: str, path: str) -> None:
    """Refuse a manifest ``path`` that could leave the dataset directory (absolute, ``..``)."""
    posix = PurePosixPath(path.replace("\\", "/"))
    if not path or posix.is_absolute() or PureWindowsPath(path).drive or ".." in posix.parts:
        raise DatasetError(
            f"{os.fspath(file)!r}: split {split!r} field {field!r} has path {path!r}, which leaves the "
            "dataset directory (an absolute path or '..'); a dataset names only its own files"
        )


def check_array_file(path: Path, entry: Mapping[str, Any]) -> None:
    """Cheap structural check of one ``.npy`` file against its manifest entry: readable
    header, the manifest's dtype and shape, and exactly the size they imply (a truncated or
    extended file is caught without reading the data)."""
    name = os.fspath(path)
    if not path.is_file():
        raise DatasetError(f"dataset file {name!r} is missing")
    try:
        with open(path, "rb") as handle:
            version = np.lib.format.read_magic(handle)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
            else:
                raise ValueError(f"unsupported .npy version {version}")
            offset = handle.tell()
    except Exception as exc:  # numpy parses the header with ast/tokenize: anything can come out
        raise DatasetError(
            f"dataset file {name!r} has no valid .npy header (corrupt or not an array): "
            f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
        ) from None
    if list(shape) != list(entry["shape"]) or str(dtype) != entry["dtype"] or fortran or dtype.hasobject:
        raise DatasetError(
            f"dataset file {name!r} holds shape {tuple(shape)} dtype {dtype}"
            f"{' (Fortran order)' if fortran else ''}, the manifest says {tuple(entry['shape'])} "
            f"{entry['dtype']}"
        )
    expected = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    size = path.stat().st_size
    if size != expected:
        raise DatasetError(
            f"dataset file {name!r} is {'truncated' if size < expected else 'too long'}: "
            f"{size} bytes, its header and the manifest say {expected}"
        )


def _check_checksum(path: Path, entry: Mapping[str, Any], where: str) -> None:
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise DatasetError(
            f"dataset file {os.fspath(path)!r} ({where}) fails its checksum: its bytes were "
            f"changed or damaged (sha256 {digest} != manifest {entry['sha256']})"
        )


def map_array(path: Path, entry: Mapping[str, Any], where: str, checksum: bool = True) -> np.memmap:
    """Memory-map the ``.npy`` file at ``path`` read-only, checking it against its manifest
    ``entry``: its header's dtype and shape, and (``checksum``) the SHA-256 of its bytes.

    The file is opened once: the header is read, and the data mapped, from that one open
    file, and the checksum is taken over the header read and the mapped data themselves, so
    the bytes checked are the bytes used even if the file is replaced meanwhile.
    """
    name = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            version = np.lib.format.read_magic(handle)
            read_header = (
                np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            )
            shape, fortran, dtype = read_header(handle)
            offset = handle.tell()
            if list(shape) != list(entry["shape"]) or str(dtype) != entry["dtype"] or fortran or dtype.hasobject:
                raise DatasetError(
                    f"dataset file {name!r} ({where}) has shape {tuple(shape)} dtype {dtype}, "
                    f"manifest says {entry['shape']} {entry['dtype']}"
                )
            if int(np.prod(shape, dtype=np.int64)) == 0:  # nothing to map
                array = np.zeros(shape, dtype)
                array.flags.writeable = False
            else:
                array = np.memmap(handle, dtype=dtype, mode="r", offset=offset, shape=tuple(shape))
            if checksum:
                handle.seek(0)
                digest = hashlib.sha256(handle.read(offset))
                digest.update(np.ascontiguousarray(array).reshape(-1).view(np.uint8))
                if digest.hexdigest() != entry["sha256"]:
                    raise DatasetError(
                        f"dataset file {name!r} ({where}) fails its checksum: its bytes were changed or "
                        f"damaged (sha256 {digest.hexdigest()} != manifest {entry['sha256']})"
                    )
    except DatasetError:
        raise
    except (OSError, ValueError) as exc:
        raise DatasetError(f"dataset file {name!r} ({where}) cannot be read: {exc}") from None
    return array


def verify_dataset(path: str | os.PathLike) -> None:
    """Check every array of the dataset (header, size, SHA-256) against the manifest; raise naming the file."""
    path = Path(path)
    manifest = read_manifest(path)
    for split, info in manifest["splits"].items():
        for name, entry in info["files"].items():
            file = path / entry["path"]
            where = f"split {split!r}, field {name!r}"
            try:
                check_array_file(file, entry)
            except DatasetError as exc:
                raise DatasetError(f"{exc} ({where})") from None
            _check_checksum(file, entry, where)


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
    verify : {"on_use", "all", "none"} or bool
        Every file's header and size are always checked against the manifest on opening.
        ``"on_use"`` (default): a split's SHA-256 checksums are checked the first time the
        split is opened; ``"all"`` (or True): every file's, now; ``"none"`` (or False): none.

    Raises
    ------
    DatasetError
        Naming the file and what is wrong with it (missing, truncated, another shape,
        failed checksum, ...).
    """

    def __init__(self, path: str | os.PathLike, verify: bool | str = "on_use") -> None:
        self.path = Path(path)
        if verify is True:
            verify = "all"
        elif verify is False:
            verify = "none"
        if verify not in VERIFY_MODES:
            raise ValueError(f"verify must be True, False or one of {VERIFY_MODES}, got {verify!r}")
        self.verify = verify
        self.manifest = read_manifest(self.path)
        for split, info in self.manifest["splits"].items():
            for field, entry in info["files"].items():
                try:
                    check_array_file(self.path / entry["path"], entry)
                except DatasetError as exc:
                    raise DatasetError(f"{exc} (split {split!r}, field {field!r})") from None
        if verify == "all":
            verify_dataset(self.path)
        self._checked = set(self.manifest["splits"]) if verify != "on_use" else set()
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

        return dataset_config(self.manifest["config"])

    def split(self, name: str) -> TraceSplit:
        if name not in self.manifest["splits"]:
            raise DatasetError(f"dataset {os.fspath(self.path)!r} has no split {name!r}; splits: {self.split_names}")
        if name not in self._splits:
            info = self.manifest["splits"][name]
            arrays = {}
            for field, entry in info["files"].items():
                where = f"split {name!r}, field {field!r}"
                array = map_array(self.path / entry["path"], entry, where, checksum=name not in self._checked)
                arrays[field] = array
            layout = info["layout"]
            self._splits[name] = TraceSplit(
                name, arrays, int(layout["window_samples"]), int(layout["stride"]), int(layout["calls"])
            )
            self._checked.add(name)
        return self._splits[name]

    def simulator_params(self, split: str):
        """The simulator parameters the split was drawn with."""
        return self.config.simulator_params(split)


def load_dataset(path: str | os.PathLike, verify: bool | str = "on_use") -> TraceDataset:
    """Open the dataset directory at ``path`` (see :class:`TraceDataset`)."""
    try:
        return TraceDataset(path, verify=verify)
    except ConfigError as exc:
        raise DatasetError(f"dataset {os.fspath(path)!r} has an invalid config: {exc}") from None
