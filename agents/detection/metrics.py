"""Detection and estimation metrics: ROC, AUC, rates at fixed false-alarm rates, angle errors.

Plain NumPy, so the evaluation needs no extra dependency.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.stats


# False-positive rates per trace at which the evaluation reports each method's detection rate.
FIXED_RATES = (0.1, 0.01, 0.001)
# Bins of a Cramer-Rao bound on phi (deg); the target bins are 0.5-5 deg.
BOUND_BINS_DEG = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 180.0)


def roc_auc(scores_pos: np.ndarray, scores_neg: np.ndarray) -> float:
    """Area under the ROC curve, the Mann-Whitney statistic with ties counted half.

    .. math:: \\mathrm{AUC} = P(s^+ > s^-) + \\tfrac12 P(s^+ = s^-)
              = \\frac{R^+ - n^+ (n^+ + 1) / 2}{n^+ n^-}

    with ``R^+`` the sum of the positives' mid-ranks in the pooled sample.
    """
    pos = np.asarray(scores_pos, dtype=np.float64).ravel()
    neg = np.asarray(scores_neg, dtype=np.float64).ravel()
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    ranks = scipy.stats.rankdata(np.concatenate([pos, neg]))
    return float((ranks[: pos.size].sum() - pos.size * (pos.size + 1) / 2.0) / (pos.size * neg.size))


def roc_curve(scores_pos: np.ndarray, scores_neg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(false-positive rate, true-positive rate, thresholds)`` at every distinct score
    (alarm when ``score >= threshold``), from (0, 0) to (1, 1)."""
    pos = np.asarray(scores_pos, dtype=np.float64).ravel()
    neg = np.asarray(scores_neg, dtype=np.float64).ravel()
    thresholds = np.unique(np.concatenate([pos, neg]))[::-1]
    pos_sorted, neg_sorted = np.sort(pos), np.sort(neg)
    tp = pos.size - np.searchsorted(pos_sorted, thresholds, side="left")
    fp = neg.size - np.searchsorted(neg_sorted, thresholds, side="left")
    tpr = np.concatenate([[0.0], tp / max(pos.size, 1)])
    fpr = np.concatenate([[0.0], fp / max(neg.size, 1)])
    return fpr, tpr, np.concatenate([[np.inf], thresholds])


def threshold_for_rate(scores_neg: np.ndarray, rate: float) -> float:
    """Smallest threshold whose exceedance rate (``score >= threshold``) over the negatives is
    at most ``rate``: the next representable value above the ``(1 - rate)`` order statistic."""
    neg = np.sort(np.asarray(scores_neg, dtype=np.float64).ravel())
    if neg.size == 0:
        raise ValueError("no negative scores to set a threshold from")
    allowed = int(np.floor(rate * neg.size))  # negatives allowed at or above the threshold
    if allowed >= neg.size:
        return float(neg[0])
    return float(np.nextafter(neg[neg.size - allowed - 1], np.inf))


def detection_rate_at(scores_pos: np.ndarray, scores_neg: np.ndarray, rate: float) -> tuple[float, float]:
    """``(true-positive rate, threshold)`` at a false-positive rate of at most ``rate``."""
    threshold = threshold_for_rate(scores_neg, rate)
    return float(np.mean(np.asarray(scores_pos) >= threshold)), threshold


def error_summary(errors_rad: np.ndarray) -> dict[str, float]:
    """MAE, RMSE and median of angle errors, in degrees, with the count."""
    deg = np.degrees(np.asarray(errors_rad, dtype=np.float64))
    if deg.size == 0:
        return {"n": 0, "mae_deg": float("nan"), "rmse_deg": float("nan"), "median_deg": float("nan")}
    return {
        "n": int(deg.size),
        "mae_deg": float(np.mean(deg)),
        "rmse_deg": float(np.sqrt(np.mean(deg**2))),
        "median_deg": float(np.median(deg)),
    }


def bound_bins(bound_deg: np.ndarray, err_deg: np.ndarray, edges=BOUND_BINS_DEG) -> list[dict[str, Any]]:
    """phi RMSE against the Cramér-Rao bound, per bin of the bound (deg). ``efficiency`` is
    ``bound_rms / rmse`` (as :func:`leakgym.estimation.crb.efficiency`), ``variance_efficiency``
    its square, the ratio of variances (0.5: RMSE 1.41x the bound)."""
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (bound_deg >= lo) & (bound_deg < hi)
        n = int(sel.sum())
        rmse = float(np.sqrt(np.mean(err_deg[sel] ** 2))) if n else float("nan")
        bound_rms = float(np.sqrt(np.mean(bound_deg[sel] ** 2))) if n else float("nan")
        eff = bound_rms / rmse if n and rmse > 0 else float("nan")
        out.append(
            {
                "bound_deg": [float(lo), float(hi)],
                "n": n,
                "rmse_deg": rmse,
                "bound_rmse_deg": bound_rms,
                "efficiency": eff,
                "variance_efficiency": eff**2,
            }
        )
    return out
