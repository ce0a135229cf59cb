"""Evaluation of a LeakNet checkpoint beside the baselines and the Cramér-Rao bound.

Every method is run the way the environment runs a detector: on each of a trace's ``C``
successive calls (W-sample windows ``S`` samples apart). Per trace the strongest call gives
the method's event score, and its phi, size and lag (the environment raises one alarm at the
peak of consecutive above-threshold calls). On these event-level outputs:

* detection: ROC-AUC (leak traces against leak-free ones), detection rate at fixed
  false-positive rates per trace, and, at each method's own threshold, the detection rate
  and the false-positive rate per negative kind (the confusion breakdown);
* false alarms per km: each detector drives the native vector env of the dataset's env
  version at constant speed through leak-free sections with the default joints and deposits;
* estimation on all leak traces: phi MAE and RMSE (deg) overall and by diameter, pressure
  and speed bins; ``|F_z|`` error as the RMS of ``ln(F_z_hat / F_z)``; diameter (LeakNet);
  the event position error;
* the subset of leaks of at least 2 mm at 2 bar or more (the targets);
* the idealised split (white sensor noise only): phi error against the Cramér-Rao bound of
  :mod:`leakgym.estimation.crb` (numerical Fisher information of the simulator's noise-free
  window, computed for the window each method used), binned by that window's SNR
  ``sum |mu|^2 / sigma^2``; efficiency = bound RMS / RMSE;
* the genie-aided detection bound (:mod:`.genie`): the clairvoyant likelihood-ratio test
  that knows each trace's noise-free pass with and without its leak, with its ROC-AUC and its
  recall at each detector's false-positive rate beside the detectors', per bin of diameter,
  pressure and passing speed, and for recrossed leaks; under its noise model, the Cramér-Rao
  bounds on phi, ``F_z`` and diameter beside each detector's RMSE, per bin;
* inference windows per second (batched, this machine, the configured torch threads).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from leakgym.version import __version__
from leakgym.datasets.config import KIND_NAMES
from leakgym.datasets.storage import TraceSplit, load_dataset
from leakgym.detectors.scan import score_batches, window_outputs
from leakgym.envs.registry import env_id_for_version
from leakgym.io.integrity import sha256_file
from leakgym.io.jsonfiles import atomic_write_json, json_safe
from leakgym.io.locks import locks_output
from leakgym.learned.detector import TorchDetector
from leakgym.config.checks import NONNEGATIVE, POSITIVE, ConfigError, checked, integer, optional, validate
from leakgym.provenance import provenance

from leakgym.angles import angle_error

from .genie import GenieOptions, genie_metrics, genie_statistics
from .metrics import FIXED_RATES, bound_bins, detection_rate_at, error_summary, roc_auc, roc_curve
from .plots import write_plots

MODEL = "leaknet"
BASELINES = ("matched_filter", "input_reconstruction")
DIAMETER_BINS_MM = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
PRESSURE_BINS_BAR = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
# Edges the data's ranges are cut at (bin_edges): the diameter bins start at its smallest leak.
DIAMETER_CUTS_MM = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
PRESSURE_CUTS_BAR = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
SUBSET = {"min_diameter_mm": 2.0, "min_pressure_bar": 2.0}
# The speed and pressure bins again over the leaks from this diameter up, where the diameter
# bins' targets start (below it both detectors are near chance, and the bins measure luck).
BINNED_FROM_DIAMETER_MM = 1.5


@dataclass(frozen=True)
class EvaluationOptions:
    """What to evaluate (see ``train.py evaluate-detector --help``)."""

    splits: tuple[str, ...] = ("test", "ood", "policy")
    ideal_split: str = "ideal"
    max_traces: int = checked(0, integer(minimum=0))
    crb_traces: int = checked(1500, integer(minimum=0))
    km_distance: float = checked(2000.0, NONNEGATIVE)
    km_speed: float = checked(0.5, POSITIVE)
    km_envs: int = checked(32, integer(minimum=1))
    standstill_speed: float | None = checked(None, optional(NONNEGATIVE))
    baselines: tuple[str, ...] = BASELINES
    seed: int = checked(0, integer(minimum=0))
    plots: bool = True
    progress: bool = True
    genie: GenieOptions | None = field(default_factory=GenieOptions)

    def __post_init__(self) -> None:
        validate(self)
        if self.genie is not None and not isinstance(self.genie, GenieOptions):
            raise ConfigError(f"genie must be GenieOptions or None (off), got {type(self.genie).__name__}")
        unknown = sorted(set(self.baselines) - set(BASELINES))
        if unknown:
            raise ConfigError(f"baselines: unknown {unknown}; valid: {list(BASELINES)}")


def build_methods(detector: TorchDetector, params, window: int, baselines) -> tuple[dict[str, Any], dict[str, str]]:
    """The detectors to compare (name -> object meeting the detector protocol) and the
    baselines that could not be built (name -> reason)."""
    methods: dict[str, Any] = {MODEL: detector}
    missing: dict[str, str] = {}
    for name in baselines:
        try:
            if name == "matched_filter":
                from leakgym.detectors.matched_filter import MatchedFilterDetector

                methods[name] = MatchedFilterDetector(params, window_samples=window)
            else:
                from leakgym.estimation.input_reconstruction import InputReconstructor

                methods[name] = InputReconstructor(params, window_samples=window)
        except ImportError as exc:
            missing[name] = f"not importable: {exc}"
    return methods, missing


def _leaknet_outputs(detector: TorchDetector, forces, speed, pressure) -> dict[str, np.ndarray]:
    """LeakNet's protocol fields plus its diameter and 90 % angle interval."""
    pred = detector.predict(forces, speed, pressure)
    out = {
        "score": pred["score"],
        "phi": pred["phi"],
        "size": pred["fz"],
        "lag": pred["lag"],
        "diameter": pred["diameter"],
        "phi_half_width_90": pred["phi_half_width_90"],
    }
    if detector.model.params.centring_selects:
        out["selection"] = pred["selection"]
    return out


def score_calls(method, split: TraceSplit, rows: np.ndarray, chunk: int = 4096) -> dict[str, np.ndarray]:
    """Outputs of ``method`` on every call of the traces ``rows``: (n, C) arrays ``score``,
    ``phi``, ``size``, ``lag`` (and ``diameter`` for LeakNet), plus ``seconds`` spent scoring.

    The calls of ``chunk`` traces are scored per batch (:func:`leakgym.detectors.scan.score_batches`).
    """
    c = split.calls

    def windows(index):
        rr, kk = rows[index // c], index % c
        forces, speed = split.windows(rr, kk)
        pressure = np.asarray(split["pressure"][rr], dtype=np.float64)
        return forces.astype(np.float64), speed.astype(np.float64), pressure

    outputs = _leaknet_outputs if isinstance(method, TorchDetector) else window_outputs
    out, seconds = score_batches(method, rows.size * c, windows, chunk * c, outputs)
    result = {key: np.asarray(value, dtype=np.float64).reshape(rows.size, c) for key, value in out.items()}
    result["seconds"] = seconds
    return result


def events(calls: Mapping[str, np.ndarray], stride: int) -> dict[str, np.ndarray]:
    """Event-level outputs: the strongest call of each trace, its estimates, and its index;
    ``lag`` is converted to the trace's sample index (``lag + call S``). Where the method gives
    a ``selection`` (LeakNet with ``ModelParams.centring_use: selection``), the estimates come
    from the call with the highest selection and ``score`` is still the highest score."""
    best = np.argmax(calls.get("selection", calls["score"]), axis=1)
    pick = np.arange(best.size)
    out = {key: value[pick, best] for key, value in calls.items() if isinstance(value, np.ndarray)}
    out["score"] = np.max(calls["score"], axis=1)
    out["call"] = best
    out["event_sample"] = out["lag"] + best * stride
    return out


def _binned_phi(err: np.ndarray, values: np.ndarray, edges) -> list[dict[str, Any]]:
    out = []
    edges = list(edges)
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (values >= lo) & (values <= hi if hi == edges[-1] else values < hi)
        out.append({"range": [lo, hi], **error_summary(err[sel])})
    return out


def _size_errors(estimate: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    ok = np.isfinite(estimate) & (estimate > 0) & (truth > 0)
    if not ok.any():
        return {"n": 0, "log_rmse": float("nan"), "median_rel_error": float("nan")}
    ratio = estimate[ok] / truth[ok]
    return {
        "n": int(ok.sum()),
        "log_rmse": float(np.sqrt(np.mean(np.log(ratio) ** 2))),
        "median_rel_error": float(np.median(np.abs(ratio - 1.0))),
    }


def bin_edges(low: float, high: float, cuts) -> tuple[float, ...]:
    """Bin edges over the data's range ``[low, high]``: its ends and the ``cuts`` inside it."""
    inner = [float(c) for c in cuts if low < c < high]
    return (float(low), *inner, float(high))


def split_bins(config, split_name: str) -> dict[str, tuple[float, ...]]:
    """Diameter (mm) and pressure (bar) bin edges of a dataset split, from its scenario's
    leak-size and pressure ranges (the v1 leaks start at 0.5 mm, v0's at 1 mm)."""
    sc = config.split_params(split_name)[0].scenario
    return {
        "diameter_mm": bin_edges(*sc.leak_diameter_mm_range, DIAMETER_CUTS_MM),
        "pressure_bar": bin_edges(*sc.pressure_bar_range, PRESSURE_CUTS_BAR),
    }


def split_metrics(
    split: TraceSplit,
    rows: np.ndarray,
    ev: Mapping[str, np.ndarray],
    threshold: float,
    speed_range,
    sample_rate_hz: float,
    diameter_edges=DIAMETER_BINS_MM,
    pressure_edges=PRESSURE_BINS_BAR,
) -> dict[str, Any]:
    """Detection and estimation metrics of one method's event outputs on one split (phi by
    diameter, pressure and speed bins: ``diameter_edges`` mm, ``pressure_edges`` bar and five
    bins over ``speed_range``)."""
    leak = np.asarray(split["leak"][rows])
    kind = np.asarray(split["kind"][rows])
    score = ev["score"]
    pos, neg = score[leak], score[~leak]
    diameter_mm = np.asarray(split["diameter"][rows], dtype=np.float64) * 1e3
    pressure_bar = np.asarray(split["pressure"][rows], dtype=np.float64) / 1e5
    abs_speed = np.abs(np.asarray(split["speed"][rows][:, 0], dtype=np.float64))
    subset = leak & (diameter_mm >= SUBSET["min_diameter_mm"]) & (pressure_bar >= SUBSET["min_pressure_bar"])
    err = angle_error(ev["phi"], np.asarray(split["phi"][rows], dtype=np.float64))
    large = leak & (diameter_mm >= BINNED_FROM_DIAMETER_MM)
    fpr, tpr, _ = roc_curve(pos, neg)
    rates = {}
    for rate in FIXED_RATES:
        dr, thr = detection_rate_at(pos, neg, rate)
        rates[str(rate)] = {"detection_rate": dr, "threshold": thr}
    confusion = {"detection_rate": float(np.mean(pos >= threshold)) if pos.size else float("nan")}
    for k, name in enumerate(KIND_NAMES[1:], start=1):
        sel = kind == k
        confusion[f"false_positive_rate_{name}"] = (
            float(np.mean(score[sel] >= threshold)) if sel.any() else float("nan")
        )
        confusion[f"count_{name}"] = int(sel.sum())
    confusion["false_positive_rate"] = float(np.mean(neg >= threshold)) if neg.size else float("nan")
    fz = np.asarray(split["fz_peak"][rows], dtype=np.float64)
    position_error = np.abs(ev["event_sample"] - np.asarray(split["event_sample"][rows])) * abs_speed / sample_rate_hz
    speed_edges = np.linspace(speed_range[0], speed_range[1], 6)
    out = {
        "traces": int(rows.size),
        "leaks": int(leak.sum()),
        "roc_auc": roc_auc(pos, neg),
        "detection_rate_at_false_positive_rate": rates,
        "at_threshold": {"threshold": threshold, **confusion},
        "phi": {
            "all": error_summary(err[leak]),
            "by_diameter_mm": _binned_phi(err[leak], diameter_mm[leak], diameter_edges),
            "by_pressure_bar": _binned_phi(err[leak], pressure_bar[leak], pressure_edges),
            "by_speed_m_s": _binned_phi(err[leak], abs_speed[leak], speed_edges.round(4)),
            "from_diameter": {
                "min_diameter_mm": BINNED_FROM_DIAMETER_MM,
                "by_speed_m_s": _binned_phi(err[large], abs_speed[large], speed_edges.round(4)),
                "by_pressure_bar": _binned_phi(err[large], pressure_bar[large], pressure_edges),
            },
        },
        "fz": {"all": _size_errors(ev["size"][leak], fz[leak]), "subset": _size_errors(ev["size"][subset], fz[subset])},
        "position_error_m": {
            "mae": float(np.mean(position_error[leak])) if leak.any() else float("nan"),
            "median": float(np.median(position_error[leak])) if leak.any() else float("nan"),
        },
        "subset": {
            **SUBSET,
            "leaks": int(subset.sum()),
            "roc_auc": roc_auc(score[subset], neg),
            "phi": error_summary(err[subset]),
        },
        "_roc": (fpr, tpr),
    }
    if "phi_half_width_90" in ev:
        covered = err <= ev["phi_half_width_90"]
        out["phi_interval_90"] = {
            "coverage": float(np.mean(covered[leak])) if leak.any() else float("nan"),
            "median_half_width_deg": float(np.degrees(np.median(ev["phi_half_width_90"][leak])))
            if leak.any()
            else float("nan"),
            "by_diameter_mm": [
                {
                    "range": [lo, hi],
                    "n": int(sel.sum()),
                    "coverage": float(np.mean(covered[sel])) if sel.any() else float("nan"),
                }
                for lo, hi in zip(diameter_edges[:-1], diameter_edges[1:])
                for sel in [leak & (diameter_mm >= lo) & (diameter_mm < hi)]
            ],
        }
    if "diameter" in ev:
        d_hat = ev["diameter"] * 1e3
        out["diameter"] = {
            **_size_errors(d_hat[leak], diameter_mm[leak]),
            "mae_mm": float(np.mean(np.abs(d_hat[leak] - diameter_mm[leak]))) if leak.any() else float("nan"),
        }
    return out


def false_alarms_per_km(
    detector,
    sections: Mapping[str, Any],
    distance: float,
    speed: float,
    n_envs: int,
    seed: int,
    progress: bool = False,
    version: str = "v0",
) -> dict[str, float]:
    """Drive ``n_envs`` robots at constant ``speed`` through leak-free sections (the default
    joints and deposits) of the ``version`` environment's vector env until they have covered
    ``distance`` m together; every alarm is false. Returns alarms, km and alarms per km."""
    from leakgym.config.plain import merge
    from leakgym.envs.config import build_config
    from leakgym.envs.vector import PipeInspectionVectorEnv
    from leakgym.progress import progress_bar

    config = build_config(merge(dict(sections), {"scenario": {"leak_count_range": [0, 0]}}), version=version)
    env = PipeInspectionVectorEnv(n_envs, config=config, detector=detector)
    vmax = env.config.robot.max_speed
    if speed > vmax:
        raise ConfigError(f"km_speed={speed!r} exceeds robot.max_speed={vmax!r}")
    dt = env.config.timing.control_period_s
    action = np.full((n_envs, 1), speed / vmax, dtype=np.float32)
    env.reset(seed=seed)
    alarms, travelled = 0, 0.0
    bar = progress_bar(distance, desc="false alarms/km", unit="m", enabled=progress, leave=False, every=0.25)
    try:
        while travelled < distance:
            _, _, _, _, info = env.step(action)
            active = info["_alarm"]
            alarms += int(np.sum(info["alarm"][active]))
            step = float(np.sum(np.abs(info["speed"][active]))) * dt
            travelled += step
            bar.update(step)
    finally:
        bar.close()
        env.close()
    km = travelled / 1000.0
    return {"alarms": alarms, "km": km, "false_alarms_per_km": alarms / km, "speed_m_s": speed}


def ideal_metrics(
    split: TraceSplit, rows: np.ndarray, ev: Mapping[str, np.ndarray], params, window: int
) -> dict[str, Any]:
    """phi error against the Cramér-Rao bound of the window each trace's strongest call saw."""
    from leakgym.estimation.crb import efficiency_by_snr, leak_fisher

    true_lag = np.asarray(split["event_sample"][rows], dtype=np.int64) - ev["call"] * split.stride
    keep = (true_lag >= 0) & (true_lag < window) & np.asarray(split["leak"][rows])
    keep &= ~np.isfinite(np.asarray(split["confounder_size"][rows]))  # the bound models a leak alone, not at a joint
    rows, true_lag = rows[keep], true_lag[keep]
    phi = np.asarray(split["phi"][rows], dtype=np.float64)
    bound = leak_fisher(
        params,
        phi,
        np.asarray(split["fz_peak"][rows], dtype=np.float64),
        np.asarray(split["speed"][rows][:, 0], dtype=np.float64),
        np.asarray(split["diameter"][rows], dtype=np.float64),
        window_samples=window,
        event_sample=true_lag,
    )
    err = angle_error(ev["phi"][keep], phi)
    snr_db = 10.0 * np.log10(bound.snr)
    lo, hi = np.floor(np.percentile(snr_db, 2) / 3.0) * 3.0, np.ceil(np.percentile(snr_db, 98) / 3.0) * 3.0
    edges = np.arange(lo, hi + 3.0, 3.0)
    # The estimators know the speed and pressure but not when the hole passes (nor F_z).
    bins = efficiency_by_snr(bound.snr, bound.phi_std_unknown_time_rad, err, edges)
    median = float(np.median(snr_db))
    mid = int(np.clip(np.searchsorted(edges, median, side="right") - 1, 0, edges.size - 2))
    table = [
        {
            "snr_db": [float(edges[i]), float(edges[i + 1])],
            "n": int(bins.count[i]),
            "rmse_deg": float(np.degrees(bins.rmse[i])),
            "bound_rmse_deg": float(np.degrees(bins.bound_rms[i])),
            "efficiency": float(bins.efficiency[i]),
        }
        for i in range(edges.size - 1)
    ]
    return {
        "traces": int(rows.size),
        "median_snr_db": median,
        "bins": table,
        "mid_snr": table[mid],
        "by_bound_deg": bound_bins(np.degrees(bound.phi_std_unknown_time_rad), np.degrees(err)),
        "phi": error_summary(err),
        "bound_rmse_deg": float(np.degrees(np.sqrt(np.mean(bound.phi_std_unknown_time_rad**2)))),
        "_points": (snr_db, np.degrees(err), np.degrees(bound.phi_std_unknown_time_rad)),
    }


def refined_ideal_metrics(
    checkpoint, split: TraceSplit, rows: np.ndarray, params, window: int, matched_filter: bool = True
) -> dict[str, Any]:
    """:func:`ideal_metrics` of the estimators refined by local maximum likelihood
    (:mod:`leakgym.detectors.ml_refine`), for the same traces: the matched filter calibrated on
    the idealised split's own (white) noise, without (``matched_filter_white``) and with
    (``matched_filter_ml``) the refit of its strong windows, and LeakNet with every window
    refitted from its lag (``leaknet_ml``, ``refine_threshold=0``: its threshold is set for
    pipe noise, and faint leaks in white noise fall below it). The two filters only with
    ``matched_filter``."""
    from leakgym.detectors.matched_filter import MatchedFilterDetector

    methods = {
        "leaknet_ml": TorchDetector.from_checkpoint(checkpoint, params=params, refine_ml=True, refine_threshold=0.0)
    }
    if matched_filter:
        methods["matched_filter_white"] = MatchedFilterDetector(params, window_samples=window)
        methods["matched_filter_ml"] = MatchedFilterDetector(params, window_samples=window, refine_ml=True)
    out = {}
    for name, method in methods.items():
        m = ideal_metrics(split, rows, events(score_calls(method, split, rows), split.stride), params, window)
        m.pop("_points")
        out[name] = m
    return out


@locks_output("out_dir", command="evaluate-detector")
def evaluate_detector(
    checkpoint: str | os.PathLike,
    data: str | os.PathLike,
    out_dir: str | os.PathLike,
    options: EvaluationOptions = EvaluationOptions(),
) -> dict[str, Any]:
    """Evaluate ``checkpoint`` and the baselines on the dataset at ``data``; write
    ``out_dir/metrics.json`` and the PNG plots. Returns the metrics."""
    from leakgym.progress import is_terminal

    out_dir = Path(out_dir)
    TorchDetector.from_checkpoint(checkpoint, threshold=0.0)  # a bad checkpoint fails before any work
    dataset = load_dataset(data)
    config = dataset.config
    params = config.simulator_params(None)
    # standstill_speed None keeps the checkpoint's guard; 0 scores every window, as in training
    detector = TorchDetector.from_checkpoint(checkpoint, params=params, standstill_speed=options.standstill_speed)
    window = detector.window_samples
    if window != dataset.window_samples:
        raise ConfigError(f"checkpoint windows are {window} samples but the dataset's are {dataset.window_samples}")
    methods, missing = build_methods(detector, params, window, options.baselines)
    metrics: dict[str, Any] = {
        "leakgym_version": __version__,
        "provenance": provenance(env_id_for_version(config.env_version), params),
        "checkpoint": os.fspath(checkpoint),
        "checkpoint_sha256": sha256_file(checkpoint),
        "data": os.fspath(data),
        "threads": int(__import__("torch").get_num_threads()),
        "thresholds": {name: float(m.threshold) for name, m in methods.items()},
        # each detector's standstill guard (m/s; 0: off): windows whose |v| falls below it score 0
        "standstill_speed": {
            name: float(m.standstill_speed) for name, m in methods.items() if hasattr(m, "standstill_speed")
        },
        "unavailable_baselines": missing,
        "splits": {},
        "inference": {},
        "false_alarms_per_km": {},
        "training": {key: (detector.info.get("metrics") or {}).get(key) for key in ("epoch", "elapsed_s")},
    }
    plots: dict[str, Any] = {"roc": {}, "examples": None, "sample_rate_hz": dataset.sample_rate_hz}
    for split_name in options.splits:
        if split_name not in dataset.split_names:
            metrics["splits"][split_name] = {"skipped": "not in the dataset"}
            continue
        split = dataset.split(split_name)
        rows = np.arange(len(split) if options.max_traces == 0 else min(options.max_traces, len(split)))
        speed_range = dataset.config.split_params(split_name)[1].speed_range
        block = {"methods": {}}
        scores, estimates = {}, {}
        for name, method in _each(methods, split_name, options.progress and is_terminal()):
            calls = score_calls(method, split, rows)
            ev = events(calls, split.stride)
            scores[name] = (ev["score"], float(method.threshold))
            estimates[name] = {key: ev[key] for key in ("phi", "size", "diameter") if key in ev}
            m = split_metrics(
                split,
                rows,
                ev,
                float(method.threshold),
                speed_range,
                dataset.sample_rate_hz,
                **_edges(split_bins(dataset.config, split_name)),
            )
            plots["roc"].setdefault(split_name, {})[name] = m.pop("_roc")
            block["methods"][name] = m
            if name not in metrics["inference"]:
                n_windows = rows.size * split.calls
                metrics["inference"][name] = {
                    "windows": int(n_windows),
                    "seconds": calls["seconds"],
                    "windows_per_s": n_windows / max(calls["seconds"], 1e-12),
                    "split": split_name,
                }
            if split_name == options.splits[0]:
                plots.setdefault("events", {})[name] = ev
                plots["examples"] = (split, rows)
        if options.genie is not None:
            block["genie"] = _genie_block(dataset, split_name, rows, scores, speed_range, options.genie, estimates)
        metrics["splits"][split_name] = block
    if options.ideal_split in dataset.split_names and options.crb_traces > 0:
        split = dataset.split(options.ideal_split)
        ideal_params = dataset.config.simulator_params(options.ideal_split)
        leaks = np.flatnonzero(np.asarray(split["leak"]))
        rng = np.random.default_rng(options.seed)
        rows = np.sort(rng.choice(leaks, size=min(options.crb_traces, leaks.size), replace=False))
        block = {"methods": {}, "noise_std_N": ideal_params.noise.sensor_noise_std}
        for name, method in _each(methods, "ideal", options.progress and is_terminal()):
            ev = events(score_calls(method, split, rows), split.stride)
            m = ideal_metrics(split, rows, ev, ideal_params, window)
            plots.setdefault("ideal", {})[name] = m.pop("_points")
            block["methods"][name] = m
        block["refined"] = refined_ideal_metrics(
            checkpoint, split, rows, ideal_params, window, "matched_filter" in methods
        )
        metrics["ideal"] = block
    if options.km_distance > 0:
        sections = dict(config.simulator)
        for name, method in methods.items():
            metrics["false_alarms_per_km"][name] = false_alarms_per_km(
                method,
                sections,
                options.km_distance,
                options.km_speed,
                options.km_envs,
                options.seed,
                options.progress,
                version=config.env_version,
            )
    for split_name, block in metrics["splits"].items():
        for name, m in block.get("methods", {}).items():
            if name in metrics["false_alarms_per_km"]:
                m["false_alarms_per_km"] = metrics["false_alarms_per_km"][name]["false_alarms_per_km"]
    out_dir.mkdir(parents=True, exist_ok=True)
    if options.plots:
        metrics["plots"] = write_plots(out_dir, plots, metrics, detector)
    atomic_write_json(out_dir / "metrics.json", json_safe(metrics))
    return metrics


def _genie_block(
    dataset, split_name: str, rows: np.ndarray, scores, speed_range, options: GenieOptions, estimates=None
) -> dict:
    """The genie bound on the first ``options.traces`` of ``rows`` (all: 0), beside ``scores``
    (and the bounds on the angle and size beside ``estimates``)."""
    started = time.perf_counter()
    n = rows.size if options.traces == 0 else min(options.traces, rows.size)
    stats = genie_statistics(dataset, split_name, np.arange(n), options)
    bins = split_bins(dataset.config, split_name)
    out = genie_metrics(
        dataset.split(split_name),
        stats,
        scores,
        bins["diameter_mm"],
        bins["pressure_bar"],
        np.linspace(speed_range[0], speed_range[1], 6).round(4),
        estimates,
    )
    out["seconds"] = time.perf_counter() - started
    return out


def _edges(bins: Mapping[str, tuple]) -> dict[str, tuple]:
    return {"diameter_edges": bins["diameter_mm"], "pressure_edges": bins["pressure_bar"]}


# -- plots ---------------------------------------------------------------------------------
def _each(methods: Mapping[str, Any], desc: str, enabled: bool):
    """``methods.items()`` with a bar over the methods (on a terminal only)."""
    from tqdm.auto import tqdm

    return tqdm(methods.items(), desc=desc, disable=not enabled, leave=False)
