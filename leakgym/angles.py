"""Angle arithmetic shared by the environments, the detectors' evaluation and the bounds."""

from __future__ import annotations

import numpy as np


def angle_error(estimate, truth) -> np.ndarray:
    """Absolute wrapped difference of two angles, rad, in [0, pi]."""
    return np.abs((np.asarray(estimate) - np.asarray(truth) + np.pi) % (2.0 * np.pi) - np.pi)


def signed_angle_error(estimate, truth) -> np.ndarray:
    """Wrapped difference ``estimate - truth`` in (-pi, pi], rad."""
    return np.angle(np.exp(1j * (np.asarray(estimate, dtype=np.float64) - np.asarray(truth, dtype=np.float64))))
