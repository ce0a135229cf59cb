"""The detector protocol: what any leak detector must provide to run inside the environments.

A detector scores fixed-length windows of both force channels, batched over robots. The
environment scores each control step's most recent ``window_samples`` samples (once per
control step, or, in batch-invariant envs of few robots, the windows of all a decision's
control steps in one call) and turns threshold crossings into alarms (see
``leakgym.envs.core``). A detector's outputs for a window must not depend on the calls
before it. The model-based
matched filter (``MatchedFilterDetector``) and the learned ``leakgym.learned.TorchDetector`` both
meet it; so does any object with these attributes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class DetectorOutput:
    """Per-window detector outputs, each an array of shape (N,).

    Attributes
    ----------
    score : float64
        Evidence that a leak was under the membrane in the window; an alarm needs
        ``score >= detector.threshold``.
    phi : float64
        Estimated leak angle around the pipe, rad, in [0, 2 pi).
    size : float64
        Estimated peak tangential force ``|F_z|`` of the event, N (NaN if not estimated).
    lag : int64
        Index in the window (0 = oldest sample) of the sample at which the event was under
        the membrane centre; the environment maps it to an axial position.
    selection : float64 or None
        Optional: which of an alarm's windows reports it. While an alarm is armed, the
        environment keeps the estimates of the window with the highest selection (default
        None: the highest score). LeakNet's centring head sets it
        (``ModelParams.centring_use: selection``) so that the estimates come from the window
        in which the leak is centred, while the score alone decides the alarm.
    """

    score: np.ndarray
    phi: np.ndarray
    size: np.ndarray
    lag: np.ndarray
    selection: np.ndarray | None = None


@runtime_checkable
class LeakDetector(Protocol):
    """Structural type of a detector.

    Attributes
    ----------
    window_samples : int
        Samples per window the detector needs (at the simulator's sensor rate).
    threshold : float
        Score at or above which a window raises an alarm.
    """

    window_samples: int
    threshold: float

    def score_windows(self, forces: np.ndarray, speed: np.ndarray, pressure: np.ndarray) -> DetectorOutput:
        """Score windows.

        Parameters
        ----------
        forces : (N, window_samples, 2) float64
            Sensor readings y1, y2, N, oldest sample first.
        speed : (N, window_samples) float64
            Robot speed at each sample, m/s (negative when reversing).
        pressure : (N,) float64
            Line pressure, Pa (known on a real robot).
        """
        ...


def check_detector(detector) -> None:
    """Raise ``TypeError`` naming what is missing if ``detector`` does not meet the protocol."""
    missing = [name for name in ("window_samples", "threshold", "score_windows") if not hasattr(detector, name)]
    if missing:
        raise TypeError(
            f"detector {type(detector).__name__} lacks {', '.join(missing)} (see leakgym.detectors.LeakDetector)"
        )
    if not isinstance(detector.window_samples, (int, np.integer)) or detector.window_samples < 1:
        raise TypeError(f"detector.window_samples must be a positive int, got {detector.window_samples!r}")
