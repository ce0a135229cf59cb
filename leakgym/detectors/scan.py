"""Offline scoring of many calls with any detector: batched window scoring and the trace scan.

:func:`score_batches` scores a long run of windows in batches through the detector protocol
(``score_windows``); :func:`scan_trace` uses it to emulate the environment's calls along one
long trace, and ``leakgym_agents.detection.evaluate.score_calls`` to score a dataset split.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Mapping

import numpy as np

from ..config.checks import ConfigError, require_int

# A batch of windows for the flat indices it is given: forces (n, W, 2), speed (n, W), pressure (n,).
WindowSource = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def window_outputs(detector, forces: np.ndarray, speed: np.ndarray, pressure: np.ndarray) -> dict[str, np.ndarray]:
    """The :class:`~leakgym.detectors.DetectorOutput` fields of one batch as a dict."""
    out = detector.score_windows(forces, speed, pressure)
    return {"score": out.score, "phi": out.phi, "size": out.size, "lag": out.lag}


def score_batches(
    detector,
    count: int,
    windows: WindowSource,
    chunk: int = 4096,
    outputs: Callable[..., Mapping[str, np.ndarray]] = window_outputs,
) -> tuple[dict[str, np.ndarray], float]:
    """Score ``count`` windows, ``chunk`` at a time.

    Parameters
    ----------
    detector : LeakDetector
    count : int
        Number of windows; window ``i`` is read by ``windows`` for flat index ``i``.
    windows : callable
        ``windows(index) -> (forces, speed, pressure)`` for an int64 array of flat indices.
    chunk : int
        Windows per call of the detector.
    outputs : callable
        ``outputs(detector, forces, speed, pressure) -> {name: (n,) array}``; defaults to
        :func:`window_outputs` (the detector protocol's fields).

    Returns
    -------
    outputs : dict of (count,) arrays
        Each output concatenated over the batches (empty when ``count`` is 0).
    seconds : float
        Time spent in ``outputs`` (the scoring, not the reading of windows).
    """
    parts: dict[str, list] = {}
    seconds = 0.0
    for first in range(0, count, chunk):
        index = np.arange(first, min(first + chunk, count), dtype=np.int64)
        forces, speed, pressure = windows(index)
        t0 = time.perf_counter()
        res = outputs(detector, forces, speed, pressure)
        seconds += time.perf_counter() - t0
        for key, value in res.items():
            parts.setdefault(key, []).append(value)
    return {key: np.concatenate(value) for key, value in parts.items()}, seconds


@dataclasses.dataclass(frozen=True)
class TraceScan:
    """Detector outputs along one long trace, one entry per emulated call.

    Attributes
    ----------
    end : (K,) int64
        Index of the newest sample of each window.
    event : (K,) int64
        Sample index of the estimated event, ``end - W + 1 + lag``.
    score, phi, size : (K,) float64
        As in :class:`~leakgym.detectors.DetectorOutput`.
    """

    end: np.ndarray
    event: np.ndarray
    score: np.ndarray
    phi: np.ndarray
    size: np.ndarray

    def alarms(self, threshold: float) -> np.ndarray:
        """Calls that would raise alarms: the strongest call of each run of consecutive calls
        at or above ``threshold`` (the environment's alarm logic without its hold limit)."""
        above = np.append(self.score >= threshold, False)
        starts = np.flatnonzero(above[:-1] & ~np.concatenate([[False], above[:-2]]))
        stops = np.flatnonzero(above[:-1] & ~above[1:]) + 1
        return np.asarray([a + int(np.argmax(self.score[a:b])) for a, b in zip(starts, stops)], dtype=np.int64)


def scan_trace(
    detector, forces: np.ndarray, speed: np.ndarray, pressure: float, stride: int | None = None, chunk: int = 4096
) -> TraceScan:
    """Score a whole trace offline as the environment would, one window every ``stride`` samples.

    Parameters
    ----------
    detector : LeakDetector
        Any detector meeting the protocol (``MatchedFilterDetector``, ``TorchDetector``, ...).
    forces : (T, 2) float64
        Sensor readings, N.
    speed : (T,) float64
        Robot speed per sample, m/s.
    pressure : float
        Line pressure, Pa.
    stride : int, optional
        Samples between windows; defaults to the control step ``samples_per_control_step``
        of ``detector.params`` (each event time is then tested once, as in the environment).
        Required for a detector without ``params``.
    chunk : int
        Windows scored per batch.

    Returns
    -------
    TraceScan
    """
    forces = np.asarray(forces, dtype=np.float64)
    speed = np.asarray(speed, dtype=np.float64)
    w = detector.window_samples
    if forces.ndim != 2 or forces.shape[1] != 2 or forces.shape[0] < w:
        raise ValueError(f"forces must have shape (T, 2) with T >= {w}, got {forces.shape}")
    if speed.shape != forces.shape[:1]:
        raise ValueError(f"speed must have shape ({forces.shape[0]},), got {speed.shape}")
    if stride is None:
        params = getattr(detector, "params", None)
        if params is None:
            raise ConfigError(f"scan_trace: {type(detector).__name__} has no params; pass stride=")
        stride = params.timing.samples_per_control_step
    else:
        stride = require_int("stride", stride, minimum=1)
    ends = np.arange(w - 1, forces.shape[0], stride)
    f_view = np.lib.stride_tricks.sliding_window_view(forces, w, axis=0)  # (T - W + 1, 2, W)
    v_view = np.lib.stride_tricks.sliding_window_view(speed, w)

    def windows(index):
        rows = ends[index] - w + 1
        return f_view[rows].transpose(0, 2, 1), v_view[rows], np.full(rows.size, float(pressure))

    cat, _ = score_batches(detector, ends.size, windows, chunk)
    return TraceScan(end=ends, event=ends - w + 1 + cat["lag"], score=cat["score"], phi=cat["phi"], size=cat["size"])
