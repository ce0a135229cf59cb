"""Validation of the window batches a detector is given (the arguments of ``score_windows``)."""

from __future__ import annotations

import numpy as np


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

    NumPy's min and max propagate NaN and keep inf, so they double as the finiteness test:
    one SIMD pass per reduction, which the matched filter then reuses.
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
    force_range = (forces.min(), forces.max()) if n else None
    speed_abs = np.abs(speed)
    abs_max, abs_min = speed_abs.max(axis=1), speed_abs.min(axis=1)
    finite = {"forces": force_range is None or bool(np.isfinite(force_range[0]) and np.isfinite(force_range[1])),
              "speed": bool(np.isfinite(abs_max).all()),
              # One reduction first (finite inputs of physical size cannot overflow the sum).
              "pressure": bool(np.isfinite(pressure.sum()) or np.isfinite(pressure).all())}
    for name, value in (("forces", forces), ("speed", speed), ("pressure", pressure)):
        if not finite[name]:
            where = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
            raise ValueError(f"{name}{list(where)} = {value[where]!r} is not finite")
    if np.any(pressure < 0.0):
        i = int(np.argmax(pressure < 0.0))
        raise ValueError(f"pressure[{i}] = {pressure[i]!r} Pa must be >= 0")
    return forces, speed, pressure, force_range, abs_max, abs_min
