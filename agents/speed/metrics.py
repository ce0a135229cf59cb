"""Evaluation metrics of a batch of episodes and their percentile bootstrap intervals."""

from __future__ import annotations

from typing import Any

import numpy as np


from .rollout import EpisodeResults


METRICS = ("return", "recall", "effective_speed_m_s", "false_alarms_per_km", "phi_mae_deg", "seconds_per_leak")


METRIC_LABELS = {
    "return": "return",
    "recall": "recall",
    "false_alarms_per_km": "FA/km",
    "phi_mae_deg": "phi MAE deg",
    "effective_speed_m_s": "eff. speed m/s",
    "seconds_per_leak": "s per leak",
}


BOOTSTRAP = 2000


# -- metrics -----------------------------------------------------------------------------
def _ratio(num: np.ndarray, den: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """sum(num[idx]) / sum(den[idx]) for each resample row of ``idx`` (NaN where 0 / 0)."""
    n, d = num[idx].sum(axis=-1), den[idx].sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, n / np.where(d > 0, d, 1.0), np.nan)


def metric_samples(results: EpisodeResults, idx: np.ndarray) -> dict[str, np.ndarray]:
    """Every metric for each row of episode indices ``idx`` (shape (..., E))."""
    errors = np.nan_to_num(results.phi_errors, nan=0.0).sum(axis=1)
    counts = np.isfinite(results.phi_errors).sum(axis=1)
    km = results.distance / 1000.0
    return {
        "return": results.episode_return[idx].mean(axis=-1),
        "recall": _ratio(results.leaks_found, results.leaks_total, idx),
        "false_alarms_per_km": _ratio(results.false_alarms, km, idx),
        "phi_mae_deg": np.degrees(_ratio(errors, counts, idx)),
        "effective_speed_m_s": _ratio(results.distance, results.mission_time, idx),
        "seconds_per_leak": _ratio(results.mission_time, results.leaks_found, idx),
    }


def finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def summarize(results: EpisodeResults, resamples: np.ndarray) -> dict[str, Any]:
    """Point estimates with percentile bootstrap intervals, plus episode counts."""
    everything = np.arange(results.seeds.size)
    point = metric_samples(results, everything)
    boot = metric_samples(results, resamples)
    alpha = (1.0 - CONFIDENCE) / 2.0
    out: dict[str, Any] = {}
    for key in METRICS:
        samples = boot[key][np.isfinite(boot[key])]
        low, high = np.quantile(samples, [alpha, 1.0 - alpha]) if samples.size else (np.nan, np.nan)
        out[key] = {"mean": finite_or_none(point[key]), "low": finite_or_none(low), "high": finite_or_none(high)}
    out["counts"] = {
        "episodes": int(results.seeds.size),
        "leaks_total": int(results.leaks_total.sum()),
        "leaks_found": int(results.leaks_found.sum()),
        "false_alarms": int(results.false_alarms.sum()),
        "completed_sections": int(results.terminated.sum()),
        "reversals": int(results.reversals.sum()),
        "rechecks": int(results.rechecks.sum()),
        "pipe_m": float(results.distance.sum()),
        "mission_time_s": float(results.mission_time.sum()),
    }
    return out


CONFIDENCE = 0.95
