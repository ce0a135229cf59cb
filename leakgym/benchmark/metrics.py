"""The standard per-episode results of an inspection and the metrics pooled over episodes.

:class:`EpisodeResults` holds what each episode of a batch of sections ended with;
:func:`metric_samples` turns it into the figures every evaluation reports, for all
episodes or for each row of bootstrap resample indices:

* ``return``: mean undiscounted episode return;
* ``recall``: leaks found / leaks present, :math:`\\sum_e f_e / \\sum_e n_e`;
* ``false_alarms_per_km``: false alarms per km of pipe inspected;
* ``phi_mae_deg``: mean absolute angle error of the found leaks, degrees;
* ``effective_speed_m_s``: pipe inspected per second of mission time,
  :math:`\\sum_e d_e / \\sum_e T_e` (m/s), with :math:`d_e` the farthest position reached;
* ``seconds_per_leak``: mission time per leak found, :math:`\\sum_e T_e / \\sum_e f_e`.

The ratios pool the episodes (a sum over a sum), so an episode without leaks or a short
one weighs by what it holds. A ratio of 0 / 0 is NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METRICS = ("return", "recall", "effective_speed_m_s", "false_alarms_per_km", "phi_mae_deg", "seconds_per_leak")


@dataclass(frozen=True)
class EpisodeResults:
    """Outcome of each episode of a rollout, arrays of shape (E,) unless noted.

    Attributes
    ----------
    seeds : int64
    episode_return : float64
        Undiscounted sum of rewards.
    mission_time : float64
        s.
    distance : float64
        Pipe inspected: the farthest position reached, m.
    leaks_total, leaks_found, false_alarms, alarms, rechecks, reversals, steps : int64
    terminated : bool
        Reached the end of the section (else truncated by the time limit).
    phi_errors : (E, L) float64
        Angle error of each found leak, rad (NaN where not found or absent).
    """

    seeds: np.ndarray
    episode_return: np.ndarray
    mission_time: np.ndarray
    distance: np.ndarray
    leaks_total: np.ndarray
    leaks_found: np.ndarray
    false_alarms: np.ndarray
    alarms: np.ndarray
    rechecks: np.ndarray
    reversals: np.ndarray
    steps: np.ndarray
    terminated: np.ndarray
    phi_errors: np.ndarray


def pooled_ratio(num: np.ndarray, den: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``sum(num[idx]) / sum(den[idx])`` over the last axis of ``idx`` (NaN where 0 / 0)."""
    n, d = num[idx].sum(axis=-1), den[idx].sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, n / np.where(d > 0, d, 1.0), np.nan)


def metric_samples(results: EpisodeResults, idx: np.ndarray) -> dict[str, np.ndarray]:
    """Every metric of :data:`METRICS` for each row of episode indices ``idx`` (shape (..., E))."""
    errors = np.nan_to_num(results.phi_errors, nan=0.0).sum(axis=1)
    counts = np.isfinite(results.phi_errors).sum(axis=1)
    km = results.distance / 1000.0
    return {
        "return": results.episode_return[idx].mean(axis=-1),
        "recall": pooled_ratio(results.leaks_found, results.leaks_total, idx),
        "false_alarms_per_km": pooled_ratio(results.false_alarms, km, idx),
        "phi_mae_deg": np.degrees(pooled_ratio(errors, counts, idx)),
        "effective_speed_m_s": pooled_ratio(results.distance, results.mission_time, idx),
        "seconds_per_leak": pooled_ratio(results.mission_time, results.leaks_found, idx),
    }


def point_metrics(results: EpisodeResults) -> dict[str, float | None]:
    """Every metric over all episodes, as floats (None where undefined, e.g. no leak found)."""
    values = metric_samples(results, np.arange(results.seeds.size))
    return {k: (float(values[k]) if np.isfinite(values[k]) else None) for k in METRICS}


__all__ = ["METRICS", "EpisodeResults", "metric_samples", "point_metrics", "pooled_ratio"]
