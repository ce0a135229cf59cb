"""Percentile bootstrap intervals of the standard metrics over a batch of episodes (the evaluate command's summary).

The metrics themselves are the benchmark's (:mod:`leakgym.benchmark.metrics`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from leakgym.benchmark.metrics import METRICS, EpisodeResults, metric_samples

METRIC_LABELS = {
    "return": "return",
    "recall": "recall",
    "false_alarms_per_km": "FA/km",
    "phi_mae_deg": "phi MAE deg",
    "effective_speed_m_s": "eff. speed m/s",
    "seconds_per_leak": "s per leak",
}
BOOTSTRAP = 2000
CONFIDENCE = 0.95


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
