"""Validation of the window batches a detector is given (the arguments of ``score_windows``)."""

from __future__ import annotations

import numba
import numpy as np

# The bits of a float64 below its sign; an |x| at or above ``_INF`` (as int64) is inf or NaN.
_ABS = np.int64(0x7FFF_FFFF_FFFF_FFFF)


@numba.njit(cache=True, inline="always")
def _ordered(bits):
    """A float64's bits as an int64 key in the float's order (and back: the map is its own
    inverse). Integer min and max vectorise; float ones do not without fast-math."""
    return bits ^ ((bits >> 63) & _ABS)


# The bits of +inf: a non-negative float's bits are at or above them when it is inf or NaN.
_INF = np.int64(0x7FF0_0000_0000_0000)
# Bits of the status word of :func:`_scan_windows`: an input with a value it refuses.
FORCES_NOT_FINITE, SPEED_NOT_FINITE, PRESSURE_NOT_FINITE, PRESSURE_NEGATIVE = 1, 2, 4, 8


@numba.njit(cache=True)
def _scan_windows(forces, speed, pressure):
    """``(forces.min(), forces.max())`` and each row's largest and smallest ``|v|``, as
    NumPy's reductions give them for finite inputs (exact: a min or max does not round),
    in one (2 + 2N,) array (the range, then ``abs_max``, then ``abs_min``), and a status
    word of the checks that fail (0 when none). An input with inf or NaN gives a range or
    an ``|v|`` that is not finite too. The work runs on the integer keys of :func:`_ordered`."""
    x = forces.reshape(-1).view(np.int64)
    lo, hi = _ordered(_ABS), _ordered(np.int64(-1))  # the keys of +NaN and -NaN: the extremes
    for i in range(x.size):
        k = _ordered(x[i])
        lo = min(lo, k)
        hi = max(hi, k)
    n, w = speed.shape
    out = np.empty(2 + 2 * n, dtype=np.int64)
    out[0], out[1] = _ordered(lo), _ordered(hi)
    status = 0
    if (out[0] & _ABS) >= _INF or (out[1] & _ABS) >= _INF:
        status |= FORCES_NOT_FINITE
    bits = speed.view(np.int64)
    for i in range(n):
        top, bottom = np.int64(0), _ABS
        for t in range(w):
            b = bits[i, t] & _ABS  # |v|: non-negative floats order as their bits
            top = max(top, b)
            bottom = min(bottom, b)
        out[2 + i], out[2 + n + i] = top, bottom
        if top >= _INF:
            status |= SPEED_NOT_FINITE
    for i in range(pressure.size):
        p = pressure[i]
        if not np.isfinite(p):
            status |= PRESSURE_NOT_FINITE
        elif p < 0.0:
            status |= PRESSURE_NEGATIVE
    return out.view(np.float64), status


def check_window_batch(window_samples: int, forces, speed, pressure) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``forces (N, W, 2)``, ``speed (N, W)`` and ``pressure (N,)`` as float64 arrays.

    Raises ``ValueError`` naming the argument if a shape is wrong, a value is not finite or
    a pressure is negative.
    """
    return check_and_scan_windows(window_samples, forces, speed, pressure)[:3]


def check_and_scan_windows(window_samples: int, forces, speed, pressure):
    """:func:`check_window_batch`, plus the reductions its finiteness test is made of:
    ``(forces, speed, pressure, (force_min, force_max), abs_max, abs_min)``, with
    ``abs_max`` and ``abs_min`` each window's largest and smallest ``|v|`` (the force range
    is None for an empty batch).

    The min and max propagate NaN and keep inf, so they double as the finiteness test,
    which the matched filter then reuses: one compiled pass over C-contiguous batches
    (:func:`_scan_windows`, which also checks the pressures), NumPy's reductions otherwise;
    the error messages come from NumPy's tests either way.
    """
    w = window_samples
    forces = np.asarray(forces, dtype=np.float64)
    if forces.ndim != 3 or forces.shape[1:] != (w, 2):
        raise ValueError(f"forces must have shape (N, {w}, 2), got {forces.shape}")
    n = forces.shape[0]
    speed = np.asarray(speed, dtype=np.float64)
    if speed.shape != (n, w):
        raise ValueError(f"speed must have shape ({n}, {w}), got {speed.shape}")
    pressure = np.asarray(pressure, dtype=np.float64)
    if pressure.shape != (n,):
        raise ValueError(f"pressure must have shape ({n},), got {pressure.shape}")
    if n and w and forces.flags.c_contiguous and speed.flags.c_contiguous:
        # One compiled pass instead of about ten NumPy calls (and no |v| temporary).
        scan, status = _scan_windows(forces, speed, pressure)
        force_range, abs_max, abs_min = (scan[0], scan[1]), scan[2 : 2 + n], scan[2 + n :]
        if status == 0:
            return forces, speed, pressure, force_range, abs_max, abs_min
    else:
        force_range = (forces.min(), forces.max()) if n else None
        speed_abs = np.abs(speed)
        abs_max, abs_min = speed_abs.max(axis=1), speed_abs.min(axis=1)
    finite = {
        "forces": force_range is None or bool(np.isfinite(force_range[0]) and np.isfinite(force_range[1])),
        "speed": bool(np.isfinite(abs_max).all()),
        # One reduction first (finite inputs of physical size cannot overflow the sum).
        "pressure": bool(np.isfinite(pressure.sum()) or np.isfinite(pressure).all()),
    }
    for name, value in (("forces", forces), ("speed", speed), ("pressure", pressure)):
        if not finite[name]:
            where = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
            raise ValueError(f"{name}{list(where)} = {value[where]!r} is not finite")
    if np.any(pressure < 0.0):
        i = int(np.argmax(pressure < 0.0))
        raise ValueError(f"pressure[{i}] = {pressure[i]!r} Pa must be >= 0")
    return forces, speed, pressure, force_range, abs_max, abs_min
