"""Validation of the window batches a detector is given (the arguments of ``score_windows``)."""

from __future__ import annotations

import numpy as np


def check_window_batch(window_samples: int, forces, speed, pressure) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``forces (N, W, 2)``, ``speed (N, W)`` and ``pressure (N,)`` as float64 arrays.

    Raises ``ValueError`` naming the argument if a shape is wrong, a value is not finite or
    a pressure is negative.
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
    for name, value in (("forces", forces), ("speed", speed), ("pressure", pressure)):
        # One reduction first (finite inputs of physical size cannot overflow the sum).
        if not np.isfinite(value.sum()) and not np.isfinite(value).all():
            where = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
            raise ValueError(f"{name}{list(where)} = {value[where]!r} is not finite")
    if np.any(pressure < 0.0):
        i = int(np.argmax(pressure < 0.0))
        raise ValueError(f"pressure[{i}] = {pressure[i]!r} Pa must be >= 0")
    return forces, speed, pressure
