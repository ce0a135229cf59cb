"""The speed-policy targets measured on evaluation results: constant-speed front, heuristic, oracle gap, reward.

* :func:`dominance`: does a policy dominate the constant-speed front? Its effective speed
  against the fastest constant speed whose recall reaches the policy's (target: >= 1.2x),
  also against the front interpolated at the policy's recall and against the constant
  speed of best return; and its recall against the front at its own speed.
* :func:`versus`: mean return at or above the heuristic's, with a (speed, recall) point the
  heuristic's does not dominate (paired bootstrap interval of the return difference).
* :func:`oracle_gap`: the fraction of the heuristic-to-oracle return gap a policy closes.
* :func:`reward_consistency`: pairs of policies where one is better on recall, speed and
  false alarms but has the lower return (the reward weights would disagree with the task).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from leakgym.benchmark.metrics import EpisodeResults, metric_samples

from .metrics import CONFIDENCE, finite_or_none

SPEEDUP = 1.2


def _front_recall(speeds: np.ndarray, recalls: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Constant-speed recall interpolated linearly in effective speed (NaN outside the front)."""
    order = np.argsort(speeds, axis=-1)
    s = np.take_along_axis(speeds, order, axis=-1)
    r = np.take_along_axis(recalls, order, axis=-1)
    out = np.full(np.shape(at), np.nan)
    for i in np.ndindex(np.shape(at)):
        si, ri = s[i], r[i]
        if si[0] <= at[i] <= si[-1]:
            out[i] = np.interp(at[i], si, ri)
    return out


def dominance(
    results: dict[str, EpisodeResults], constants: Sequence[str], candidate: str, resamples: np.ndarray
) -> dict[str, Any]:
    """Does ``candidate`` dominate the constant-speed front? (see the module docstring)"""
    everything = np.arange(results[candidate].seeds.size)
    point = {name: metric_samples(results[name], everything) for name in (*constants, candidate)}
    best = max(constants, key=lambda name: point[name]["return"])
    mine = point[candidate]
    speed_ratio = mine["effective_speed_m_s"] / point[best]["effective_speed_m_s"]
    criterion_speed = bool(mine["recall"] >= point[best]["recall"] and speed_ratio >= SPEEDUP)
    boot = {name: metric_samples(results[name], resamples) for name in (*constants, candidate)}
    front_speeds = np.stack([boot[name]["effective_speed_m_s"] for name in constants], axis=-1)
    front_recalls = np.stack([boot[name]["recall"] for name in constants], axis=-1)
    at = np.full(resamples.shape[0], mine["effective_speed_m_s"])
    front = _front_recall(front_speeds, front_recalls, at)
    front_point = _front_recall(
        np.array([point[n]["effective_speed_m_s"] for n in constants]),
        np.array([point[n]["recall"] for n in constants]),
        np.asarray(mine["effective_speed_m_s"]),
    )
    # The dominance criterion: against the fastest constant speed whose recall is no lower
    # than the candidate's (or, if none reaches it, the constant speed of highest recall).
    reach = [n for n in constants if point[n]["recall"] >= mine["recall"]]
    ref = (
        max(reach, key=lambda n: point[n]["effective_speed_m_s"])
        if reach
        else max(constants, key=lambda n: point[n]["recall"])
    )
    ratio_ref = mine["effective_speed_m_s"] / point[ref]["effective_speed_m_s"]
    # The same against the front interpolated in recall: the constant-speed effective speed
    # that would give the candidate's recall (recall falls with speed along the front).
    speeds = np.array([point[n]["effective_speed_m_s"] for n in constants])
    recalls = np.array([point[n]["recall"] for n in constants])
    order = np.argsort(recalls)
    front_speed = (
        float(np.interp(mine["recall"], recalls[order], speeds[order]))
        if recalls.min() <= mine["recall"] <= recalls.max()
        else float("nan")
    )
    alpha = (1.0 - CONFIDENCE) / 2.0
    own = boot[candidate]["recall"]
    own_ci = np.nanquantile(own, [alpha, 1.0 - alpha])
    finite = np.isfinite(front)
    front_ci = np.nanquantile(front, [alpha, 1.0 - alpha]) if finite.mean() > 0.5 else np.array([np.nan, np.nan])
    criterion_recall = bool(np.isfinite(front_ci).all() and own_ci[0] > front_ci[1])
    return {
        "best_constant": best,
        "best_constant_return": float(point[best]["return"]),
        "best_constant_recall": float(point[best]["recall"]),
        "best_constant_effective_speed": float(point[best]["effective_speed_m_s"]),
        "recall": float(mine["recall"]),
        "effective_speed": float(mine["effective_speed_m_s"]),
        "speed_ratio_vs_best_constant": float(speed_ratio),
        "criterion_speed": criterion_speed,
        "front_recall_at_same_speed": finite_or_none(float(front_point)),
        "front_recall_ci": [finite_or_none(v) for v in front_ci],
        "recall_ci": [finite_or_none(v) for v in own_ci],
        "criterion_recall": criterion_recall,
        "front_reference": ref,
        "front_reference_recall": float(point[ref]["recall"]),
        "front_reference_effective_speed": float(point[ref]["effective_speed_m_s"]),
        "speed_ratio_vs_front_reference": float(ratio_ref),
        "front_speed_at_recall": finite_or_none(front_speed),
        "speed_ratio_vs_interpolated_front": finite_or_none(mine["effective_speed_m_s"] / front_speed),
        "speed_ratio_vs_best_return_constant": float(speed_ratio),
        "dominates": bool(ratio_ref >= SPEEDUP),
    }


def versus(results: dict[str, EpisodeResults], candidate: str, other: str, resamples: np.ndarray) -> dict[str, Any]:
    """Target 2 against ``other`` (the heuristic): mean return at or above its, and a (speed,
    recall) point it does not dominate; with the return difference's interval (paired: the
    same sections)."""
    everything = np.arange(results[candidate].seeds.size)
    me, it = metric_samples(results[candidate], everything), metric_samples(results[other], everything)
    diff = results[candidate].episode_return - results[other].episode_return
    boot = diff[resamples].mean(axis=-1)
    alpha = (1.0 - CONFIDENCE) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    dominated = bool(
        it["effective_speed_m_s"] >= me["effective_speed_m_s"]
        and it["recall"] >= me["recall"]
        and (it["effective_speed_m_s"] > me["effective_speed_m_s"] or it["recall"] > me["recall"])
    )
    return {
        "other": other,
        "return_difference": {"mean": float(diff.mean()), "low": float(low), "high": float(high)},
        "return_at_least": bool(me["return"] >= it["return"]),
        "point_dominated": dominated,
        "met": bool(me["return"] >= it["return"] and not dominated),
    }


def reward_consistency(summary: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Does the return rank policies as "more leaks found per hour, with few false alarms"
    does? For every pair where one policy is at least as good on recall, effective speed
    and false alarms per km, and better on one, its mean return should be the higher; the
    pairs where it is not are listed (an empty list: the reward weights agree)."""
    names = list(summary)
    value = {
        n: {k: summary[n][k]["mean"] for k in ("return", "recall", "effective_speed_m_s", "false_alarms_per_km")}
        for n in names
    }
    violations, pairs = [], 0
    for a in names:
        for b in names:
            va, vb = value[a], value[b]
            if a == b or None in va.values() or None in vb.values():
                continue
            ge = (
                va["recall"] >= vb["recall"]
                and va["effective_speed_m_s"] >= vb["effective_speed_m_s"]
                and va["false_alarms_per_km"] <= vb["false_alarms_per_km"]
            )
            strict = (
                va["recall"] > vb["recall"]
                or va["effective_speed_m_s"] > vb["effective_speed_m_s"]
                or va["false_alarms_per_km"] < vb["false_alarms_per_km"]
            )
            if ge and strict:
                pairs += 1
                if va["return"] < vb["return"]:
                    violations.append(
                        {"better": a, "worse": b, "return_better": va["return"], "return_worse": vb["return"]}
                    )
    return {"dominating_pairs": pairs, "violations": violations}


def oracle_gap(
    results: dict[str, EpisodeResults], resamples: np.ndarray, low_name: str = "heuristic", high_name: str = "oracle"
) -> dict[str, dict[str, float | None]]:
    """Each policy's place between the heuristic (0) and the oracle (1) by mean return."""
    lo, hi = results[low_name].episode_return, results[high_name].episode_return
    out = {}
    alpha = (1.0 - CONFIDENCE) / 2.0
    for name, r in results.items():
        point = (r.episode_return.mean() - lo.mean()) / (hi.mean() - lo.mean())
        num = (r.episode_return - lo)[resamples].mean(axis=-1)
        den = (hi - lo)[resamples].mean(axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            boot = num / den
        boot = boot[np.isfinite(boot)]
        ci = np.quantile(boot, [alpha, 1.0 - alpha]) if boot.size else (np.nan, np.nan)
        out[name] = {"mean": finite_or_none(point), "low": finite_or_none(ci[0]), "high": finite_or_none(ci[1])}
    return out


__all__ = ["dominance", "oracle_gap", "reward_consistency", "versus"]
