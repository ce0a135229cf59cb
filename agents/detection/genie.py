"""The genie-aided detection bound in the detector evaluation: per-trace statistics and their metrics.

For each evaluated trace the dataset's pass is replayed noise-free with and without the leak
(:func:`leakgym.datasets.replay.leak_responses`); the noise model is an autoregression per
passing-speed bin fitted on noise-only traces of the split's noise setting, drawn on streams
of their own (:func:`leakgym.datasets.replay.noise_traces`); the statistic is the clairvoyant
likelihood-ratio test of :mod:`leakgym.detectors.genie`. The metrics put it beside each
detector: ROC-AUC, the recall the genie reaches at each detector's own false-positive rate,
and both per bin of diameter, pressure and passing speed, with the Gaussian-model values
(from the deflections alone) beside the genie's measured ones.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from leakgym.config.checks import ConfigError, checked, integer, validate
from leakgym.datasets.config import KIND_NAMES
from leakgym.datasets.generate import split_factors
from leakgym.datasets.profiles import PROFILE_NAMES
from leakgym.datasets.replay import leak_responses, noise_traces
from leakgym.datasets.storage import DatasetError, TraceDataset
from leakgym.detectors.genie import colour_blind_lrt, fit_whitener, gaussian_auc, gaussian_recall, lrt_binned

from .metrics import FIXED_RATES, roc_auc, threshold_for_rate

NAME = "genie"


@dataclass(frozen=True)
class GenieOptions:
    """How the genie bound is computed.

    Parameters
    ----------
    traces : int
        The first this many evaluated traces of each split get the bound (0: all of them).
    noise_traces : int
        Noise-only traces simulated per passing-speed bin to fit the noise model.
    speed_bins : int
        Passing-speed bins over the split's speed range, one noise model each.
    order : int
        Order of the autoregressive whitening filter.
    seed : int
        Seed of the noise-only traces (their streams are never the dataset's).
    """

    traces: int = checked(16000, integer(minimum=0))
    noise_traces: int = checked(256, integer(minimum=8))
    speed_bins: int = checked(8, integer(minimum=1))
    order: int = checked(16, integer(minimum=0))
    seed: int = checked(0, integer(minimum=0))

    def __post_init__(self) -> None:
        validate(self)


def speed_bin_index(speed: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Bin of each ``|v|`` among ``edges`` (speeds outside fall in the end bins)."""
    return np.clip(np.searchsorted(edges, np.abs(speed), side="right") - 1, 0, edges.size - 2)


def genie_statistics(
    dataset: TraceDataset, split_name: str, rows: np.ndarray, options: GenieOptions = GenieOptions()
) -> dict[str, Any]:
    """The genie's statistic ``z`` and deflection ``d`` for traces ``rows`` (a prefix
    ``0 .. n-1`` of the split), with each trace's passing speed (m/s) and noise-model bin, and
    ``z_white``, ``d_white``: the clairvoyant test that ignores the noise's colour
    (:func:`~leakgym.detectors.genie.colour_blind_lrt`).

    Raises
    ------
    DatasetError
        When the replay does not give back the stored labels (a dataset made by another
        leakgym version or simulator, whose passes this one cannot replay).
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.size and not np.array_equal(rows, np.arange(rows.size)):
        raise ConfigError("genie_statistics: rows must be 0 .. n-1")
    config, seed = dataset.config, int(dataset.manifest["seed"])
    split = dataset.split(split_name)
    sampling = config.split_params(split_name)[1]
    edges = np.linspace(*sampling.speed_range, options.speed_bins + 1)
    whiteners, noises = [], []
    for b in range(options.speed_bins):
        noises.append(
            noise_traces(config, split_name, (edges[b], edges[b + 1]), options.noise_traces, options.seed, stream=b)
        )
        whiteners.append(fit_whitener(noises[-1], options.order))
    _, scales, _ = split_factors(config, seed, split_name)
    n = rows.size
    out = {key: np.zeros(n) for key in ("z", "d", "z_white", "d_white", "passing_speed")}
    out["speed_bin"] = np.zeros(n, dtype=np.int64)
    for batch, block in enumerate(leak_responses(config, seed, split_name, stop=n)):
        r = block["rows"][block["rows"] < n]
        k = r - block["rows"][0]
        stored = (np.asarray(split["kind"][r]), np.asarray(split["event_sample"][r]))
        if not (np.array_equal(block["kind"][k], stored[0]) and np.array_equal(block["event_sample"][k], stored[1])):
            raise DatasetError(
                f"split {split_name!r}: the replay of traces {r[0]}..{r[-1]} does not give back their stored "
                f"labels; the dataset (leakgym {dataset.manifest.get('leakgym_version')}) cannot be replayed by "
                "this version, so it has no genie bound (regenerate it, or evaluate with the bound off)"
            )
        residual = np.asarray(split["forces"][r], dtype=np.float64) - block["quiet"][k]
        bins = speed_bin_index(block["passing_speed"][k], edges)
        # A batch whose noise was scaled by f has f^2 the covariance: d scales by 1/f, z not at all.
        factor = 1.0 if scales is None else scales[batch]
        z, d = lrt_binned(block["response"][k], residual, whiteners, bins)
        out["z"][r], out["d"][r] = z, d / factor
        z, d = lrt_binned(block["response"][k], residual, noises, bins, test=colour_blind_lrt)
        out["z_white"][r], out["d_white"][r] = z, d / factor
        out["passing_speed"][r], out["speed_bin"][r] = block["passing_speed"][k], bins
    out["noise_model"] = {
        "speed_edges_m_s": [float(e) for e in edges],
        "order": options.order,
        "noise_traces_per_bin": options.noise_traces,
        "innovation_std_N": [np.sqrt(np.diag(w.innovation_cov)).tolist() for w in whiteners],
    }
    return out


def _ranges(values: np.ndarray, edges) -> list[tuple[float, float, np.ndarray]]:
    edges = [float(e) for e in edges]
    return [
        (lo, hi, (values >= lo) & ((values <= hi) if hi == edges[-1] else (values < hi))) for lo, hi in pairwise(edges)
    ]


def genie_metrics(
    split,
    genie: Mapping[str, np.ndarray],
    detectors: Mapping[str, tuple[np.ndarray, float]],
    diameter_edges,
    pressure_edges,
    speed_edges,
) -> dict[str, Any]:
    """The genie's ROC-AUC and its recall at each detector's false-positive rate, beside the
    detectors', overall and per bin of diameter, pressure, passing speed, and diameter x
    passing speed, and per speed profile (each profile's leaks against all leak-free traces).

    Parameters
    ----------
    split : TraceSplit
    genie : mapping
        :func:`genie_statistics` of the traces ``0 .. n-1``.
    detectors : mapping of name to (scores, threshold)
        Each detector's event scores on the same traces and its own threshold.
    diameter_edges, pressure_edges, speed_edges
        Bin edges, mm, bar and m/s (the speed is the passing speed; speeds outside the
        edges count in the end bins).
    """
    z, d, z_white, d_white = genie["z"], genie["d"], genie["z_white"], genie["d_white"]
    # A speed profile may pass its leak faster or slower than the split's range: its end bins.
    speed = np.clip(genie["passing_speed"], float(speed_edges[0]), float(speed_edges[-1]))
    n = z.size
    leak = np.asarray(split["leak"][:n])
    kind = np.asarray(split["kind"][:n])
    profile = np.asarray(split["profile"][:n])
    diameter = np.asarray(split["diameter"][:n], dtype=np.float64) * 1e3
    pressure = np.asarray(split["pressure"][:n], dtype=np.float64) / 1e5
    z_neg = z[~leak]
    operating = {}
    for name, (score, threshold) in detectors.items():
        fpr = float(np.mean(score[:n][~leak] >= threshold)) if (~leak).any() else float("nan")
        # The genie's threshold for the same false-positive rate; a rate of 0 (or 1) on these
        # traces is taken as half a trace from it, so the Gaussian value stays defined.
        half = 0.5 / max(z_neg.size, 1)
        rate = float(np.clip(fpr, half, 1.0 - half)) if np.isfinite(fpr) else float("nan")
        operating[name] = {
            "false_positive_rate": fpr,
            "genie_threshold": threshold_for_rate(z_neg, fpr) if z_neg.size else float("nan"),
            "gaussian_rate": rate,
        }

    def block(sel: np.ndarray) -> dict[str, Any]:
        pos = sel & leak
        out: dict[str, Any] = {
            "leaks": int(pos.sum()),
            "roc_auc": roc_auc(z[pos], z_neg),
            "gaussian_roc_auc": gaussian_auc(d[pos]),
            "median_deflection": float(np.median(d[pos])) if pos.any() else float("nan"),
            # The clairvoyant matched filter that ignores the noise's colour, and how much the
            # whitening buys over it (deflection with it over without).
            "white_roc_auc": roc_auc(z_white[pos], z_white[~leak]),
            "white_gaussian_roc_auc": gaussian_auc(d_white[pos]),
            "median_colour_gain": float(np.median(d[pos] / np.maximum(d_white[pos], 1e-300)))
            if pos.any()
            else float("nan"),
            "detectors": {},
        }
        for name, (score, threshold) in detectors.items():
            op = operating[name]
            s = score[:n]
            out["detectors"][name] = {
                "roc_auc": roc_auc(s[pos], s[~leak]),
                "recall": float(np.mean(s[pos] >= threshold)) if pos.any() else float("nan"),
                "genie_recall": float(np.mean(z[pos] >= op["genie_threshold"])) if pos.any() else float("nan"),
                "gaussian_recall": gaussian_recall(d[pos], op["gaussian_rate"])
                if pos.any() and np.isfinite(op["gaussian_rate"])
                else float("nan"),
            }
        return out

    def binned(values: np.ndarray, edges) -> list[dict[str, Any]]:
        return [{"range": [lo, hi], **block(sel)} for lo, hi, sel in _ranges(values, edges)]

    everything = np.ones(n, dtype=bool)
    negatives = {
        name: {"n": int(sel.sum()), "z_mean": float(np.mean(z[sel])), "z_std": float(np.std(z[sel]))}
        for k, name in enumerate(KIND_NAMES)
        if k > 0
        for sel in [kind == k]
        if sel.any()
    }
    nan = float("nan")
    shift = z[leak] - d[leak]
    # Faint leaks (d 1-5), where the operating points sit: a large d magnifies any departure
    # of the leak's reading in noise from the noise-free response s (the FSR is nonlinear).
    faint = shift[(d[leak] >= 1.0) & (d[leak] <= 5.0)]
    return {
        "traces": int(n),
        **block(everything),
        "operating_points": operating,
        "detection_rate_at_false_positive_rate": {
            str(rate): {
                "detection_rate": float(np.mean(z[leak] >= threshold_for_rate(z_neg, rate))) if leak.any() else nan,
                "gaussian": gaussian_recall(d[leak], rate) if leak.any() else nan,
            }
            for rate in FIXED_RATES
            if z_neg.size
        },
        # Under the Gaussian model z is N(0, 1) without a leak and N(d, 1) with it.
        "checks": {
            "negatives_z_mean": float(np.mean(z_neg)) if z_neg.size else float("nan"),
            "negatives_z_std": float(np.std(z_neg)) if z_neg.size else float("nan"),
            "negatives_above_3_09": float(np.mean(z_neg >= 3.09)) if z_neg.size else float("nan"),
            "leaks_z_minus_d_mean": float(np.mean(shift)) if shift.size else float("nan"),
            "leaks_z_minus_d_std": float(np.std(shift)) if shift.size else float("nan"),
            "faint_leaks": int(faint.size),
            "faint_leaks_z_minus_d_mean": float(np.mean(faint)) if faint.size else float("nan"),
            "faint_leaks_z_minus_d_std": float(np.std(faint)) if faint.size else float("nan"),
            "by_negative_kind": negatives,
        },
        "by_diameter_mm": binned(diameter, diameter_edges),
        "by_pressure_bar": binned(pressure, pressure_edges),
        "by_speed_m_s": binned(speed, speed_edges),
        # Speed profiles (the policy split): a reversal takes the robot back over its leak.
        "by_profile": {
            name: block(sel) for p, name in enumerate(PROFILE_NAMES) for sel in [profile == p] if (sel & leak).any()
        },
        "by_diameter_speed": [
            {"diameter_mm": [lo, hi], "by_speed_m_s": binned(np.where(sel, speed, np.nan), speed_edges)}
            for lo, hi, sel in _ranges(diameter, diameter_edges)
        ],
        "noise_model": genie["noise_model"],
    }
