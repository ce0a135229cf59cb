"""Observation layout of the inspection task: which entries an observation holds, in order, with bounds.

The layout depends only on the configuration (``observation`` section), never on the
detector, so policies (the heuristic, a trained model) can find their inputs by name.

* ``mode: both`` (v0): the force windows of both sensors, then the scalar features;
* ``mode: traces``: the force windows only;
* ``mode: features`` (v1): the scalar features only.

The scalar features are :data:`SCALAR_FEATURES`, then (``observation.history_bins`` = H > 0)
the score history ``score_history_-H .. score_history_+H`` (bins behind the robot first),
then (``observation.pass_features``) ``passes_behind`` and ``passes_ahead``.
"""

from __future__ import annotations

import numpy as np

from .config import InspectionConfig

# Scalar observation features of v0, in order (after the two force windows).
SCALAR_FEATURES = (
    "speed",  # v / v_max, in [-1, 1]
    "last_command",  # previous normalised action, in [-1, 1]
    "detector_score",  # score / threshold, clipped to [0, 4]
    "detector_cos_phi",  # cos(phi_hat), scaled by min(1, score / threshold)
    "detector_sin_phi",  # sin(phi_hat), scaled likewise
    "recent_peak_score",  # strongest score / threshold in the recent memory, clipped to [0, 4]
    "recent_peak_offset",  # (position - position of that peak) / 1 m, clipped to [-1, 1]
    "next_joint_distance",  # (next joint ahead - position) / joint spacing, clipped to [0, 1]
    "last_joint_distance",  # (position - last joint behind) / joint spacing, clipped to [0, 1]
    "progress",  # position / section length, in [0, 1]
    "time_fraction",  # mission time / time limit, in [0, 1]
    "alarms",  # alarms raised so far / 5, clipped to [0, 1]
    "pressure",  # line pressure / 6 bar, clipped to [0, 2]
)
SCALAR_BOUNDS = {
    "speed": (-1.0, 1.0),
    "last_command": (-1.0, 1.0),
    "detector_score": (0.0, 4.0),
    "detector_cos_phi": (-1.0, 1.0),
    "detector_sin_phi": (-1.0, 1.0),
    "recent_peak_score": (0.0, 4.0),
    "recent_peak_offset": (-1.0, 1.0),
    "next_joint_distance": (0.0, 1.0),
    "last_joint_distance": (0.0, 1.0),
    "progress": (0.0, 1.0),
    "time_fraction": (0.0, 1.0),
    "alarms": (0.0, 1.0),
    "pressure": (0.0, 2.0),
}
SCORE_HISTORY_MAX = 4.0  # score / threshold clip of the score history
PASSES_SCALE = 4.0  # pass counts are divided by this and clipped to [0, 1]
PASS_FEATURES = ("passes_behind", "passes_ahead")


def history_names(bins: int) -> tuple[str, ...]:
    """Names of the score-history features for ``bins`` bins each side."""
    return tuple(f"score_history_{k:+d}" for k in range(-bins, bins + 1)) if bins else ()


def feature_names(config: InspectionConfig) -> tuple[str, ...]:
    """The scalar features in an observation of ``config``, in order (empty for ``traces``)."""
    obs = config.observation
    if obs.mode == "traces":
        return ()
    return SCALAR_FEATURES + history_names(obs.history_bins) + (PASS_FEATURES if obs.pass_features else ())


def trace_size(config: InspectionConfig) -> int:
    """Entries taken by the force windows (0 in ``features`` mode)."""
    return 0 if config.observation.mode == "features" else 2 * config.observation.window_samples


def observation_size(config: InspectionConfig) -> int:
    return trace_size(config) + len(feature_names(config))


def observation_columns(config: InspectionConfig) -> dict[str, int]:
    """Column of each scalar feature in an observation of ``config``."""
    start = trace_size(config)
    return {name: start + i for i, name in enumerate(feature_names(config))}


def feature_bounds(name: str) -> tuple[float, float]:
    if name in SCALAR_BOUNDS:
        return SCALAR_BOUNDS[name]
    if name.startswith("score_history_"):
        return (0.0, SCORE_HISTORY_MAX)
    if name in PASS_FEATURES:
        return (0.0, 1.0)
    raise KeyError(name)


def observation_bounds(config: InspectionConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 arrays of the observation space."""
    clip = config.observation.force_clip
    n = trace_size(config)
    names = feature_names(config)
    low = np.concatenate([np.full(n, -clip), [feature_bounds(k)[0] for k in names]])
    high = np.concatenate([np.full(n, clip), [feature_bounds(k)[1] for k in names]])
    return low.astype(np.float32), high.astype(np.float32)
