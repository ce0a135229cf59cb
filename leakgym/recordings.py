"""Recordings of a real (or simulated) drum: read CSV, NPZ, HDF5 and MATLAB files into one checked record.

A recording holds what a pipe robot logs: the time, the two force channels (sensor A and B
of Eq. 13), the travel speed (or an odometry position it is derived from), and optionally a
list of known leaks (axial position and angle ``phi``). Every reader returns the same frozen
:class:`Recording` in SI units, after checking it:

- each required column is present (a ``columns`` mapping renames the file's columns);
- units come from a column-name suffix (``force_a_N``, ``time_ms``, ``speed_m_s``) or, in a
  CSV, from a second header row of units; a unit other than SI (``force_a_kN``) is refused
  unless ``convert_units=True`` asks for the conversion;
- every value is a finite number, time increases strictly, the sampling is uniform (no
  gaps) and its rate plausible.

Any failure raises :class:`RecordingError` with one line naming the file, the column and
the row. :func:`resample` brings a recording to the simulator's rate
(``scipy.signal.resample_poly``).

Column names (case-insensitive, before the unit suffix): ``time``, ``force_a``, ``force_b``,
``speed`` or ``position``, and for leak annotations ``leak_position`` and ``leak_phi``
(in a CSV, the rows that hold a leak fill these two cells, the other rows leave them empty).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from .config.checks import ConfigError
from .io.atomic import atomic_open, atomic_write_bytes

# Signal fields of a recording, each with its SI unit and the units it may be converted from
# (factor to SI).
UNITS: dict[str, tuple[str, dict[str, float]]] = {
    "time": ("s", {"s": 1.0, "ms": 1e-3, "us": 1e-6}),
    "force_a": ("N", {"N": 1.0, "mN": 1e-3, "kN": 1e3}),
    "force_b": ("N", {"N": 1.0, "mN": 1e-3, "kN": 1e3}),
    "speed": ("m/s", {"m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2}),
    "position": ("m", {"m": 1.0, "mm": 1e-3, "cm": 1e-2}),
    "leak_position": ("m", {"m": 1.0, "mm": 1e-3, "cm": 1e-2}),
    "leak_phi": ("deg", {"deg": 1.0, "rad": 180.0 / math.pi}),
    "segment": ("", {"": 1.0}),
}
REQUIRED = ("time", "force_a", "force_b")
# Spellings of a unit in a column suffix or a unit row ("m_s" is how m/s reads in a name).
_UNIT_SPELLINGS = {
    "s": "s",
    "sec": "s",
    "ms": "ms",
    "us": "us",
    "n": "N",
    "mn": "mN",
    "kn": "kN",
    "m/s": "m/s",
    "m_s": "m/s",
    "mps": "m/s",
    "mm/s": "mm/s",
    "mm_s": "mm/s",
    "cm/s": "cm/s",
    "cm_s": "cm/s",
    "m": "m",
    "mm": "mm",
    "cm": "cm",
    "deg": "deg",
    "rad": "rad",
}
MIN_RATE_HZ, MAX_RATE_HZ = 50.0, 200_000.0
GAP_FACTOR = 1.5  # a step longer than this many sampling periods is a gap
RATE_TOLERANCE = 0.02  # relative jitter of the sampling period accepted


class RecordingError(ConfigError):
    """A recording file is missing, malformed or fails a check; the message names the file,
    the column and the row."""


@dataclass(frozen=True)
class Recording:
    """One checked recording in SI units (arrays are read-only copies).

    Parameters
    ----------
    time : numpy.ndarray, shape (T,)
        Sample times, s, strictly increasing and uniformly spaced.
    force_a, force_b : numpy.ndarray, shape (T,)
        Readings of sensor A and sensor B (Eq. 13), N.
    speed : numpy.ndarray, shape (T,)
        Travel speed, m/s (zeros for a recording at rest, e.g. an impulse test).
    leak_position : numpy.ndarray, shape (L,)
        Axial positions of known leaks, m (empty: none annotated).
    leak_phi_deg : numpy.ndarray, shape (L,)
        Their angles ``phi``, degrees.
    source : str
        The file it was read from (or a label), for messages.
    """

    time: np.ndarray
    force_a: np.ndarray
    force_b: np.ndarray
    speed: np.ndarray
    leak_position: np.ndarray = field(default_factory=lambda: np.zeros(0))
    leak_phi_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    source: str = "<memory>"

    def __post_init__(self) -> None:
        for name in ("time", "force_a", "force_b", "speed", "leak_position", "leak_phi_deg"):
            value = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        n = self.time.size
        for name in ("force_a", "force_b", "speed"):
            if getattr(self, name).size != n:
                raise RecordingError(
                    f"{self.source}: column {name!r} has {getattr(self, name).size} rows, time has {n}"
                )
        if self.leak_position.size != self.leak_phi_deg.size:
            raise RecordingError(
                f"{self.source}: {self.leak_position.size} leak positions but {self.leak_phi_deg.size} leak angles"
            )
        _check_signals(self)

    @property
    def sample_rate_hz(self) -> float:
        """Sampling rate, Hz (from the mean sampling period)."""
        return float((self.time.size - 1) / (self.time[-1] - self.time[0]))

    @property
    def duration_s(self) -> float:
        return float(self.time[-1] - self.time[0])

    @property
    def forces(self) -> np.ndarray:
        """``[force_a, force_b]`` stacked, shape (T, 2), N."""
        return np.stack([self.force_a, self.force_b], axis=1)

    @property
    def at_rest(self) -> bool:
        """True if the robot does not travel (median ``|speed|`` below 1 mm/s)."""
        return bool(np.median(np.abs(self.speed)) < 1e-3)

    def columns(self) -> dict[str, np.ndarray]:
        """The signals under their file column names (with unit suffixes), as the writers store them."""
        return {
            "time_s": self.time,
            "force_a_N": self.force_a,
            "force_b_N": self.force_b,
            "speed_m_s": self.speed,
            "leak_position_m": self.leak_position,
            "leak_phi_deg": self.leak_phi_deg,
        }


# -- checks -------------------------------------------------------------------------------


def _check_signals(rec: Recording) -> None:
    src = rec.source
    n = rec.time.size
    if n < 8:
        raise RecordingError(f"{src}: {n} rows; a recording needs at least 8 samples")
    for name in ("time", "force_a", "force_b", "speed", "leak_position", "leak_phi_deg"):
        bad = np.nonzero(~np.isfinite(getattr(rec, name)))[0]
        if bad.size:
            raise RecordingError(f"{src}, column {name!r}, row {bad[0] + 1}: value {getattr(rec, name)[bad[0]]!r}")
    dt = np.diff(rec.time)
    back = np.nonzero(dt <= 0.0)[0]
    if back.size:
        k = back[0]
        raise RecordingError(
            f"{src}, column 'time', row {k + 2}: time {rec.time[k + 1]!r} s is not after the previous "
            f"row's {rec.time[k]!r} s (time must increase)"
        )
    period = float(np.median(dt))
    gaps = np.nonzero(dt > GAP_FACTOR * period)[0]
    if gaps.size:
        k = gaps[0]
        raise RecordingError(
            f"{src}, column 'time', row {k + 2}: a gap of {dt[k]:.6g} s after t={rec.time[k]:.6g} s "
            f"(sampling period {period:.6g} s); split the recording at gaps"
        )
    jitter = np.nonzero(np.abs(dt - period) > RATE_TOLERANCE * period)[0]
    if jitter.size:
        k = jitter[0]
        raise RecordingError(
            f"{src}, column 'time', row {k + 2}: sampling step {dt[k]:.6g} s differs from the period "
            f"{period:.6g} s by more than {RATE_TOLERANCE:.0%} (uneven sampling)"
        )
    rate = 1.0 / period
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise RecordingError(
            f"{src}, column 'time': sampling rate {rate:.6g} Hz is outside [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz "
            "(is the time in seconds?)"
        )
    fast = np.nonzero(np.abs(rec.speed) > 10.0)[0]
    if fast.size:
        raise RecordingError(
            f"{src}, column 'speed', row {fast[0] + 1}: {rec.speed[fast[0]]!r} m/s is not a pipe robot's speed "
            "(is it in mm/s?)"
        )
    for name in ("force_a", "force_b"):
        big = np.nonzero(np.abs(getattr(rec, name)) > 1e3)[0]
        if big.size:
            raise RecordingError(
                f"{src}, column {name!r}, row {big[0] + 1}: {getattr(rec, name)[big[0]]!r} N is beyond any "
                "drum sensor (is it in mN?)"
            )


# -- column names and units ---------------------------------------------------------------


def _split_name(column: str) -> tuple[str, str | None]:
    """``"force_a_kN"`` -> ``("force_a", "kN")``; a name with no unit suffix -> ``(name, None)``."""
    name = column.strip()
    lowered = name.lower()
    for spelling in sorted(_UNIT_SPELLINGS, key=len, reverse=True):
        for sep in ("_", " ", "[", " ["):
            suffix = sep + spelling + ("]" if "[" in sep else "")
            if lowered.endswith(suffix) and len(lowered) > len(suffix):
                return lowered[: -len(suffix)].strip(), _UNIT_SPELLINGS[spelling]
    return lowered, None


def _resolve_columns(
    names: list[str], columns: Mapping[str, str] | None, src: str
) -> dict[str, tuple[str, str | None]]:
    """Map each field (``time``, ``force_a``, ...) to ``(file column, unit from its name)``."""
    columns = dict(columns or {})
    unknown = sorted(set(columns) - set(UNITS))
    if unknown:
        raise RecordingError(f"{src}: columns= names unknown field(s) {unknown}; valid: {', '.join(UNITS)}")
    found: dict[str, tuple[str, str | None]] = {}
    for fieldname, column in columns.items():
        if column not in names:
            raise RecordingError(
                f"{src}: columns={{{fieldname!r}: {column!r}}} names a column the file lacks "
                f"(columns: {', '.join(names)})"
            )
        found[fieldname] = (column, _split_name(column)[1])
    for column in names:
        base, unit = _split_name(column)
        if base in UNITS and base not in found and column not in columns.values():
            found[base] = (column, unit)
    missing = [f for f in REQUIRED if f not in found]
    if "speed" not in found and "position" not in found:
        missing.append("speed")
    if missing:
        raise RecordingError(
            f"{src}: missing column {missing[0]!r} (columns: {', '.join(names)}); name it {missing[0]}_<unit> "
            f"or map it with columns={{{missing[0]!r}: 'NAME'}}"
        )
    if ("leak_position" in found) != ("leak_phi" in found):
        have, lack = ("leak_position", "leak_phi") if "leak_position" in found else ("leak_phi", "leak_position")
        raise RecordingError(f"{src}: column {found[have][0]!r} needs a {lack!r} column too")
    return found


def _unit_factor(fieldname: str, column: str, unit: str | None, convert_units: bool, src: str) -> float:
    si, factors = UNITS[fieldname]
    if unit is None or unit == si:
        return 1.0
    if unit not in factors:
        raise RecordingError(
            f"{src}, column {column!r}: unit {unit!r} is not a unit of {fieldname} (use {', '.join(factors)})"
        )
    if not convert_units:
        raise RecordingError(
            f"{src}, column {column!r}: unit {unit!r} is not {si}; pass convert_units=True (--convert-units) "
            f"to convert it (x{factors[unit]:g}) or store {si}"
        )
    return factors[unit]


def _assemble(
    arrays: Mapping[str, np.ndarray],
    found: Mapping[str, tuple[str, str | None]],
    units: Mapping[str, str | None],
    convert_units: bool,
    src: str,
) -> tuple[Recording, ...]:
    values: dict[str, np.ndarray] = {}
    for fieldname, (column, name_unit) in found.items():
        unit = units.get(column) or name_unit
        factor = 1.0 if fieldname == "segment" else _unit_factor(fieldname, column, unit, convert_units, src)
        values[fieldname] = np.asarray(arrays[column], dtype=np.float64).reshape(-1) * factor
    for fieldname in ("time", "force_a", "force_b", "speed", "position", "segment"):
        if fieldname in values:
            bad = np.nonzero(~np.isfinite(values[fieldname]))[0]
            if bad.size:
                raise RecordingError(f"{src}, column {found[fieldname][0]!r}, row {bad[0] + 1}: value is not a number")
    segment = values.pop("segment", np.zeros(values["time"].size))
    leak_pos = values.pop("leak_position", np.zeros(0))
    leak_phi = values.pop("leak_phi", np.zeros(0))
    if leak_pos.size:
        pos_set, phi_set = np.isfinite(leak_pos), np.isfinite(leak_phi)
        odd = np.nonzero(pos_set != phi_set)[0]
        if odd.size:
            raise RecordingError(
                f"{src}, columns {found['leak_position'][0]!r}/{found['leak_phi'][0]!r}, row {odd[0] + 1}: "
                "a leak needs both its position and its phi"
            )
        leak_pos, leak_phi = leak_pos[pos_set], leak_phi[phi_set]
    labels = list(dict.fromkeys(segment.tolist()))
    out = []
    for label in labels:
        rows = np.nonzero(segment == label)[0]
        if rows.size and np.any(np.diff(rows) != 1):
            gap = rows[np.nonzero(np.diff(rows) != 1)[0][0] + 1]
            raise RecordingError(
                f"{src}, column {found['segment'][0]!r}, row {gap + 1}: segment {label:g} resumes after another "
                "segment (keep each segment's rows together)"
            )
        name = src if len(labels) == 1 else f"{src} [segment {label:g}]"
        time = values["time"][rows]
        if "speed" in values:
            speed = values["speed"][rows]
        elif time.size >= 2 and np.all(np.diff(time) > 0):  # odometry: the speed is its derivative
            speed = np.gradient(values["position"][rows], time)
        else:
            speed = np.zeros_like(time)  # the time check names the row
        try:
            out.append(
                Recording(
                    time=time,
                    force_a=values["force_a"][rows],
                    force_b=values["force_b"][rows],
                    speed=speed,
                    leak_position=leak_pos if len(labels) == 1 else np.zeros(0),
                    leak_phi_deg=leak_phi if len(labels) == 1 else np.zeros(0),
                    source=name,
                )
            )
        except RecordingError as exc:
            if len(labels) == 1 or rows[0] == 0:
                raise
            # Row numbers inside a segment, made file rows again.
            offset = int(rows[0])
            message = re.sub(r"row (\d+)", lambda m, k=offset: f"row {int(m.group(1)) + k}", str(exc), count=1)
            raise RecordingError(message) from None
    return tuple(out)


# -- readers ------------------------------------------------------------------------------


def read_csv(
    path: str | os.PathLike, columns: Mapping[str, str] | None = None, convert_units: bool = False
) -> tuple[Recording, ...]:
    """Read a CSV recording: a header row naming the columns, an optional row of units, then numbers.

    Lines starting with ``#`` before the header are comments (e.g. a note that the
    recording is simulated). Leak columns may be empty on rows without a leak.

    Parameters
    ----------
    path : str or os.PathLike
    columns : mapping, optional
        Field -> file column, for files whose names differ, e.g.
        ``{"force_a": "FSR1 [N]", "time": "t"}``. A mapped column's unit comes from its name
        suffix or the unit row.
    convert_units : bool
        Convert non-SI units (kN, mN, ms, mm/s, ...) instead of refusing them.

    Returns
    -------
    tuple of Recording
        One per value of a ``segment`` column (taps and runs in one file), else one.
    """
    src = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{src}: no such file") from None
    except UnicodeDecodeError:
        raise RecordingError(f"{src}: not UTF-8 text (is it a binary file?)") from None
    lines = text.splitlines()
    start = 0
    while start < len(lines) and (not lines[start].strip() or lines[start].lstrip().startswith("#")):
        start += 1
    rows = list(csv.reader(lines[start:]))
    if not rows:
        raise RecordingError(f"{src}: no header row")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    units: dict[str, str | None] = {}
    if body and body[0] and all(_is_unit_cell(c) for c in body[0]):
        for name, cell in zip(header, body[0]):
            cell = cell.strip().strip("[]")
            units[name] = _UNIT_SPELLINGS.get(cell.lower(), cell) if cell else None
        body = body[1:]
        first_line = start + 3
    else:
        first_line = start + 2
    found = _resolve_columns(header, columns, src)
    index = {name: i for i, name in enumerate(header)}
    leak_columns = {found[f][0] for f in ("leak_position", "leak_phi") if f in found}
    arrays: dict[str, np.ndarray] = {}
    for column, _ in found.values():
        j = index[column]
        out = np.empty(len(body))
        for r, row in enumerate(body):
            cell = row[j].strip() if j < len(row) else ""
            if cell == "" and column in leak_columns:
                out[r] = np.nan
                continue
            try:
                out[r] = float(cell)
            except ValueError:
                raise RecordingError(
                    f"{src}, column {column!r}, row {r + 1} (line {first_line + r}): {cell!r} is not a number"
                ) from None
            if not math.isfinite(out[r]):
                raise RecordingError(
                    f"{src}, column {column!r}, row {r + 1} (line {first_line + r}): {cell!r} is not a finite number"
                )
        arrays[column] = out
    return _assemble(arrays, found, units, convert_units, src)


def _is_unit_cell(cell: str) -> bool:
    cell = cell.strip().strip("[]").lower()
    return cell == "" or cell in _UNIT_SPELLINGS


def _read_arrays(
    arrays: Mapping[str, Any], units: Mapping[str, str | None], src: str, columns, convert_units: bool
) -> tuple[Recording, ...]:
    names = [k for k in arrays if not k.startswith("__")]
    found = _resolve_columns(names, columns, src)
    plain = {}
    for column, _ in found.values():
        value = np.asarray(arrays[column])
        if value.dtype.kind not in "fiu":
            raise RecordingError(f"{src}, column {column!r}: holds {value.dtype} values, not numbers")
        plain[column] = value.astype(np.float64).reshape(-1)
    return _assemble(plain, found, units, convert_units, src)


def read_npz(
    path: str | os.PathLike, columns: Mapping[str, str] | None = None, convert_units: bool = False
) -> tuple[Recording, ...]:
    """Read a NumPy ``.npz`` recording: one 1-D array per column, named as in a CSV header.

    Object arrays are refused (nothing is unpickled). Parameters as :func:`read_csv`.
    """
    src = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise RecordingError(f"{src}: no such file") from None
    except (ValueError, OSError) as exc:
        raise RecordingError(f"{src}: not a readable .npz file ({exc})") from None
    return _read_arrays(arrays, {}, src, columns, convert_units)


def read_mat(
    path: str | os.PathLike, columns: Mapping[str, str] | None = None, convert_units: bool = False
) -> tuple[Recording, ...]:
    """Read a MATLAB ``.mat`` recording (v4-v7.2, ``scipy.io.loadmat``): one vector per column.

    Parameters as :func:`read_csv`.
    """
    from scipy.io import loadmat

    src = os.fspath(path)
    try:
        data = loadmat(path, squeeze_me=True)
    except FileNotFoundError:
        raise RecordingError(f"{src}: no such file") from None
    except (ValueError, OSError, TypeError) as exc:  # NotImplementedError for v7.3 is below
        raise RecordingError(f"{src}: not a readable .mat file ({exc})") from None
    except NotImplementedError:
        raise RecordingError(
            f"{src}: MATLAB v7.3 files are HDF5; read them with read_hdf5 (pip install h5py)"
        ) from None
    return _read_arrays(data, {}, src, columns, convert_units)


def read_hdf5(
    path: str | os.PathLike,
    columns: Mapping[str, str] | None = None,
    convert_units: bool = False,
    group: str = "/",
) -> tuple[Recording, ...]:
    """Read an HDF5 recording (needs ``h5py``: ``pip install leakgym[hdf5]``).

    One 1-D dataset per column in ``group``; a dataset's ``unit`` (or ``units``) attribute
    gives its unit, else its name suffix. Other parameters as :func:`read_csv`.
    """
    src = os.fspath(path)
    try:
        import h5py
    except ImportError:
        raise RecordingError(f"{src}: reading HDF5 needs h5py (pip install 'leakgym[hdf5]')") from None
    try:
        with h5py.File(path, "r") as handle:
            if group not in handle:
                raise RecordingError(f"{src}: no group {group!r}")
            node = handle[group]
            arrays, units = {}, {}
            for name, item in node.items():
                if isinstance(item, h5py.Dataset):
                    arrays[name] = item[()]
                    unit = item.attrs.get("unit", item.attrs.get("units"))
                    if isinstance(unit, bytes):
                        unit = unit.decode()
                    units[name] = _UNIT_SPELLINGS.get(str(unit).lower(), str(unit)) if unit is not None else None
    except FileNotFoundError:
        raise RecordingError(f"{src}: no such file") from None
    except OSError as exc:
        raise RecordingError(f"{src}: not a readable HDF5 file ({exc})") from None
    return _read_arrays(arrays, units, src, columns, convert_units)


READERS = {".csv": read_csv, ".txt": read_csv, ".npz": read_npz, ".mat": read_mat, ".h5": read_hdf5, ".hdf5": read_hdf5}


def read_recordings(
    path: str | os.PathLike, columns: Mapping[str, str] | None = None, convert_units: bool = False
) -> tuple[Recording, ...]:
    """Read the recordings of a file (one per ``segment``), the reader chosen by its suffix (csv, npz, mat, h5).

    Parameters as :func:`read_csv`.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in READERS:
        raise RecordingError(f"{os.fspath(path)}: unknown recording format {suffix!r}; use {', '.join(READERS)}")
    return READERS[suffix](path, columns=columns, convert_units=convert_units)


# -- writers ------------------------------------------------------------------------------


def _table(recordings) -> dict[str, np.ndarray]:
    """The recordings as one table of columns (a ``segment`` column when there are several)."""
    recordings = [recordings] if isinstance(recordings, Recording) else list(recordings)
    if not recordings:
        raise ValueError("nothing to write: no recordings")
    cols = [r.columns() for r in recordings]
    table = {k: np.concatenate([c[k] for c in cols]) for k in ("time_s", "force_a_N", "force_b_N", "speed_m_s")}
    if len(recordings) > 1:
        table["segment"] = np.concatenate([np.full(r.time.size, float(i)) for i, r in enumerate(recordings)])
    leaks = [r for r in recordings if r.leak_position.size]
    if leaks and len(recordings) > 1:
        raise ValueError("leak annotations are written for a single recording only")
    table["leak_position_m"] = recordings[0].leak_position if leaks else np.zeros(0)
    table["leak_phi_deg"] = recordings[0].leak_phi_deg if leaks else np.zeros(0)
    return table


def write_csv(recordings, path: str | os.PathLike, comment: str = "", digits: int | None = None) -> None:
    """Write one or more recordings as a CSV with unit-suffixed column names (atomically).

    ``comment`` lines go first, each prefixed ``#``. Several recordings get a ``segment``
    column. Leak cells are filled on the first rows, one leak per row, empty below.
    ``digits`` rounds each value to that many decimals (default: every bit, ``repr``).
    """
    table = _table(recordings)
    n = table["time_s"].size
    if table["leak_position_m"].size > n:
        raise ValueError("more leaks than rows; write it as .npz")
    signals = [k for k in ("time_s", "force_a_N", "force_b_N", "speed_m_s", "segment") if k in table]
    buffer = io.StringIO()
    for line in comment.splitlines():
        buffer.write(f"# {line}\n")
    buffer.write(",".join(signals + ["leak_position_m", "leak_phi_deg"]) + "\n")
    fmt = repr if digits is None else (lambda v: f"{v:.{digits}f}")
    for r in range(n):
        row = [fmt(float(table[k][r])) if k != "segment" else str(int(table[k][r])) for k in signals]
        for k in ("leak_position_m", "leak_phi_deg"):
            row.append(repr(float(table[k][r])) if r < table[k].size else "")
        buffer.write(",".join(row) + "\n")
    with atomic_open(path, "w") as handle:
        handle.write(buffer.getvalue())


def write_npz(recordings, path: str | os.PathLike) -> None:
    """Write one or more recordings as ``.npz`` (one array per column, atomically)."""
    buffer = io.BytesIO()
    np.savez(buffer, **_table(recordings))
    atomic_write_bytes(path, buffer.getvalue())


def write_mat(recordings, path: str | os.PathLike) -> None:
    """Write one or more recordings as a MATLAB v5 ``.mat`` file (one vector per column, atomically)."""
    from scipy.io import savemat

    buffer = io.BytesIO()
    savemat(buffer, {k: np.asarray(v, dtype=np.float64) for k, v in _table(recordings).items()}, oned_as="column")
    atomic_write_bytes(path, buffer.getvalue())


# -- resampling ---------------------------------------------------------------------------


def resample(recording: Recording, rate_hz: float, max_denominator: int = 1000) -> Recording:
    """The recording at ``rate_hz`` (e.g. the simulator's ``timing.sample_rate_hz``).

    Polyphase resampling (``scipy.signal.resample_poly``, its anti-aliasing FIR filter) by
    the rational ratio nearest ``rate_hz / recording.sample_rate_hz`` with a denominator up
    to ``max_denominator``. A recording already at the rate (within 0.1 %) is returned as is.
    """
    from scipy.signal import resample_poly

    if not (isinstance(rate_hz, (int, float)) and rate_hz > 0 and math.isfinite(rate_hz)):
        raise ConfigError(f"rate_hz must be a positive number, got {rate_hz!r}")
    ratio = Fraction(rate_hz / recording.sample_rate_hz).limit_denominator(max_denominator)
    if abs(float(ratio) - 1.0) < 1e-3:
        return recording
    up, down = ratio.numerator, ratio.denominator
    signals = np.stack([recording.force_a, recording.force_b, recording.speed], axis=1)
    out = resample_poly(signals, up, down, axis=0, padtype="line")
    period = 1.0 / (recording.sample_rate_hz * up / down)
    time = recording.time[0] + period * np.arange(out.shape[0])
    return Recording(
        time=time,
        force_a=out[:, 0],
        force_b=out[:, 1],
        speed=out[:, 2],
        leak_position=recording.leak_position,
        leak_phi_deg=recording.leak_phi_deg,
        source=recording.source,
    )
