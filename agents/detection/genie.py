"""The genie-aided detection bound in the detector evaluation: per-trace statistics and their metrics.

For each evaluated trace the dataset's pass is replayed noise-free with and without the leak
(:func:`leakgym.datasets.replay.leak_responses`); the noise model is an autoregression per
passing-speed bin fitted on noise-only traces of the split's noise setting, drawn on streams
of their own (:func:`leakgym.datasets.replay.noise_traces`); the statistic is the clairvoyant
likelihood-ratio test of :mod:`leakgym.detectors.genie`. The metrics put it beside each
detector: ROC-AUC, the recall the genie reaches at each detector's own false-positive rate,
and both per bin of diameter, pressure and passing speed, with the Gaussian-model values
(from the deflections alone) beside the genie's measured ones.

Under the same noise model, the replay's derivatives (:func:`leakgym.datasets.replay.leak_gradients`)
give each trace's Cramér-Rao bound on the angle, the diameter and ``F_z``
(:mod:`leakgym.estimation.pipe_crb`): :func:`estimation_metrics` sets each detector's RMSE
against it per bin of diameter x passing speed, pressure and the bound itself, with the
verdict on the cells where the angle's bound is 0.5-5 deg (RMSE within 1.5x of it).

Recrossed leaks, those a reversal takes the robot back over within the trace (the replay
counts the membrane centre's passes over the leak, :func:`leakgym.datasets.replay.crossings`),
get a block of their own (``recrossed``) beside the leaks passed once. Only speed profiles
that reverse make them (the policy split; none at constant speeds: the block is then empty).
On their reversal the speed passes through zero, and the detectors' standstill guard zeroes
every window that touches it: what they score are the windows of the passes either side.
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
from leakgym.datasets.replay import leak_gradients, leak_responses, noise_traces
from leakgym.datasets.storage import DatasetError, TraceDataset
from leakgym.detectors.genie import colour_blind_lrt, fit_whitener, gaussian_auc, gaussian_recall, lrt_binned
from leakgym.estimation.pipe_crb import leak_bounds, whitened_fisher

from leakgym.angles import angle_error

from .metrics import FIXED_RATES, bound_bins, roc_auc, threshold_for_rate

NAME = "genie"
# The angle's target: RMSE within PHI_MAX_RATIO of the bound in every cell whose bound is in this range.
PHI_TARGET_BOUND_DEG = (0.5, 5.0)
PHI_MAX_RATIO = 1.5
# Cells with fewer leaks get no verdict (their RMSE is too uncertain).
MIN_CELL_LEAKS = 10
# The bound's arrays in genie_statistics' output.
BOUND_FIELDS = ("phi_bound_deg", "phi_bound_known_position_deg", "diameter_bound_rel", "fz_bound_rel")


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
    crlb : bool
        Also the Cramér-Rao bounds on the angle and size under the same noise model (six more
        noise-free replays per trace).
    """

    traces: int = checked(16000, integer(minimum=0))
    noise_traces: int = checked(256, integer(minimum=8))
    speed_bins: int = checked(8, integer(minimum=1))
    order: int = checked(16, integer(minimum=0))
    seed: int = checked(0, integer(minimum=0))
    crlb: bool = True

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
    (:func:`~leakgym.detectors.genie.colour_blind_lrt`); ``crossings``, the membrane centre's
    passes over the (real or hypothetical) leak; and with ``options.crlb`` the Cramér-Rao
    bounds of :data:`BOUND_FIELDS` under the trace's noise model (deg; relative for the
    diameter and ``F_z``, as standard deviations of their logarithms), the position unknown
    too except in ``phi_bound_known_position_deg``.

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
    out["crossings"] = np.zeros(n, dtype=np.int64)
    gradients = leak_gradients(config, seed, split_name, stop=n) if options.crlb else None
    if options.crlb:
        out.update({key: np.full(n, np.nan) for key in BOUND_FIELDS})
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
        out["crossings"][r] = block["crossings"][k]
        if gradients is not None:
            grad = next(gradients)
            jacobian = grad["jacobian"][k]
            fisher = np.zeros((k.size, 3, 3))
            for b, model in enumerate(whiteners):
                sel = np.flatnonzero(bins == b)
                if sel.size:
                    fisher[sel] = whitened_fisher(jacobian[sel], model)
            bound = leak_bounds(fisher / factor**2, grad["log_fz_slope"][k])
            out["phi_bound_deg"][r] = np.degrees(bound.phi_std_rad)
            out["phi_bound_known_position_deg"][r] = np.degrees(bound.phi_std_known_position_rad)
            out["diameter_bound_rel"][r] = bound.log_diameter_std
            out["fz_bound_rel"][r] = bound.log_fz_std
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
    estimates: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> dict[str, Any]:
    """The genie's ROC-AUC and its recall at each detector's false-positive rate, beside the
    detectors', overall and per bin of diameter, pressure, passing speed, and diameter x
    passing speed, per speed profile and for recrossed leaks against those passed once (each
    group's leaks against all leak-free traces); with the bounds of ``genie``, each
    detector's estimates against them (:func:`estimation_metrics`, under ``estimation``).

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
    estimates : mapping of name to mapping, optional
        Each detector's event estimates on the same traces: ``phi`` (rad), ``size`` (``F_z``,
        N) and optionally ``diameter`` (m). They add the angle's MAE to the recrossed leaks'
        blocks and, with the bounds, the ``estimation`` block.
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

    phi_true = np.asarray(split["phi"][:n], dtype=np.float64)

    def with_phi(sel: np.ndarray) -> dict[str, Any]:
        """``block(sel)`` with each detector's angle MAE over the group's leaks."""
        out = block(sel)
        for name, est in (estimates or {}).items():
            if name in out["detectors"]:
                err = np.degrees(angle_error(np.asarray(est["phi"][:n], dtype=np.float64), phi_true))[sel & leak]
                out["detectors"][name]["phi_mae_deg"] = float(np.mean(err)) if err.size else float("nan")
        return out

    crossings = np.asarray(genie.get("crossings", np.ones(n)))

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
        # Leaks a reversal takes the robot back over (none without reversing profiles).
        "recrossed": with_phi(crossings >= 2),
        "crossed_once": with_phi(crossings == 1),
        "noise_model": genie["noise_model"],
        **(
            {"estimation": estimation_metrics(split, genie, estimates, diameter_edges, pressure_edges, speed_edges)}
            if estimates and all(key in genie for key in BOUND_FIELDS)
            else {}
        ),
    }


def _rms(values: np.ndarray) -> float:
    """RMS of the finite ``values`` (a detector without an estimate for a trace gives NaN)."""
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")


def estimation_metrics(
    split,
    genie: Mapping[str, np.ndarray],
    estimates: Mapping[str, Mapping[str, np.ndarray]],
    diameter_edges,
    pressure_edges,
    speed_edges,
) -> dict[str, Any]:
    """Each detector's angle, ``F_z`` and diameter errors against their Cramér-Rao bounds under the pipe noise.

    Over the leaks with a finite bound, per bin of diameter x passing speed, diameter,
    pressure, and the angle's bound: the RMS of the bounds (``phi_bound_rms_deg``; for the
    sizes the relative ``fz_bound_rms_rel``, ``diameter_bound_rms_rel``), each detector's RMSE
    (``phi_rmse_deg``; ``fz_log_rmse``, ``diameter_log_rmse``, of ``ln(estimate / truth)``) and
    its ratio to the bound (``*_ratio``, at least about 1 for an unbiased estimator). The
    verdict (``phi_verdict``): in every diameter x speed cell of at least
    :data:`MIN_CELL_LEAKS` leaks whose angle bound is within :data:`PHI_TARGET_BOUND_DEG`,
    the angle's ratio is at most :data:`PHI_MAX_RATIO`.

    Parameters
    ----------
    split, genie, diameter_edges, pressure_edges, speed_edges
        As :func:`genie_metrics` (``genie`` with :data:`BOUND_FIELDS`).
    estimates : mapping of name to mapping
        ``phi`` (rad), ``size`` (N) and optionally ``diameter`` (m) per detector.
    """
    n = genie["phi_bound_deg"].size
    leak = np.asarray(split["leak"][:n])
    phi_bound = np.asarray(genie["phi_bound_deg"], dtype=np.float64)
    ok = leak & np.isfinite(phi_bound)
    diameter_m = np.asarray(split["diameter"][:n], dtype=np.float64)
    pressure = np.asarray(split["pressure"][:n], dtype=np.float64) / 1e5
    speed = np.clip(genie["passing_speed"], float(speed_edges[0]), float(speed_edges[-1]))
    truth = {"size": np.asarray(split["fz_peak"][:n], dtype=np.float64), "diameter": diameter_m}
    bounds = {"size": genie["fz_bound_rel"], "diameter": genie["diameter_bound_rel"]}
    errors: dict[str, dict[str, np.ndarray]] = {}
    phi_true = np.asarray(split["phi"][:n], dtype=np.float64)
    for name, est in estimates.items():
        e = {"phi": np.degrees(angle_error(np.asarray(est["phi"][:n], dtype=np.float64), phi_true))}
        for key in ("size", "diameter"):
            if est.get(key) is not None:
                value = np.asarray(est[key][:n], dtype=np.float64)
                with np.errstate(divide="ignore", invalid="ignore"):
                    e[key] = np.where((value > 0) & (truth[key] > 0), np.log(value / truth[key]), np.nan)
        errors[name] = e
    labels = {"size": "fz", "diameter": "diameter"}

    def cell(sel: np.ndarray) -> dict[str, Any]:
        sel = sel & ok
        bound_rms = _rms(phi_bound[sel])
        out: dict[str, Any] = {
            "leaks": int(sel.sum()),
            "phi_bound_rms_deg": bound_rms,
            "phi_bound_known_position_rms_deg": _rms(genie["phi_bound_known_position_deg"][sel]),
            "fz_bound_rms_rel": _rms(bounds["size"][sel]),
            "diameter_bound_rms_rel": _rms(bounds["diameter"][sel]),
            "detectors": {},
        }
        for name, e in errors.items():
            rmse = _rms(e["phi"][sel])
            entry = {"phi_rmse_deg": rmse, "phi_ratio": rmse / bound_rms if bound_rms > 0 else float("nan")}
            for key, label in labels.items():
                if key in e:
                    valid = sel & np.isfinite(e[key]) & np.isfinite(bounds[key])
                    err_rms, b_rms = _rms(e[key][valid]), _rms(bounds[key][valid])
                    entry[f"{label}_log_rmse"] = err_rms
                    entry[f"{label}_ratio"] = err_rms / b_rms if b_rms > 0 else float("nan")
            out["detectors"][name] = entry
        return out

    def binned(values: np.ndarray, edges) -> list[dict[str, Any]]:
        return [{"range": [lo, hi], **cell(sel)} for lo, hi, sel in _ranges(values, edges)]

    diameter = diameter_m * 1e3
    by_cell = [
        {"diameter_mm": [lo, hi], "by_speed_m_s": binned(np.where(sel, speed, np.nan), speed_edges)}
        for lo, hi, sel in _ranges(diameter, diameter_edges)
    ]
    lo_deg, hi_deg = PHI_TARGET_BOUND_DEG
    judged = [
        {
            "diameter_mm": row["diameter_mm"],
            "speed_m_s": c["range"],
            "leaks": c["leaks"],
            "phi_bound_rms_deg": c["phi_bound_rms_deg"],
            "phi_ratio": {name: d["phi_ratio"] for name, d in c["detectors"].items()},
        }
        for row in by_cell
        for c in row["by_speed_m_s"]
        if c["leaks"] >= MIN_CELL_LEAKS and lo_deg <= c["phi_bound_rms_deg"] <= hi_deg
    ]
    verdict = {
        name: {
            "cells": len(judged),
            "within": sum(1 for c in judged if c["phi_ratio"][name] <= PHI_MAX_RATIO),
            "worst_ratio": max((c["phi_ratio"][name] for c in judged), default=float("nan")),
            "met": all(c["phi_ratio"][name] <= PHI_MAX_RATIO for c in judged) if judged else None,
        }
        for name in errors
    }
    return {
        **cell(np.ones(n, dtype=bool)),
        "by_diameter_mm": binned(diameter, diameter_edges),
        "by_pressure_bar": binned(pressure, pressure_edges),
        "by_diameter_speed": by_cell,
        "by_phi_bound_deg": {name: bound_bins(phi_bound[ok], e["phi"][ok]) for name, e in errors.items()},
        "phi_verdict": {
            "bound_range_deg": list(PHI_TARGET_BOUND_DEG),
            "max_ratio": PHI_MAX_RATIO,
            "min_leaks": MIN_CELL_LEAKS,
            "cells": judged,
            "detectors": verdict,
        },
    }
