"""phi RMSE against the Cramér-Rao bound on a white-noise split, per bin of the bound.

The target: in the white-noise split, efficiency ``bound / RMSE >= 1/sqrt(2)`` (RMSE
within 1.41x the bound, variance efficiency 0.5) in the bins where the bound is 0.5-5 deg.

The script draws a small idealised split in memory (``leakgym.datasets.generate.simulate_batch``
with the ``ideal`` split's settings of a dataset config), optionally with some of its
per-section randomisation switched back on or off (``--variant``), scores every call of each
trace with each estimator, keeps each trace's strongest call (as
``leakgym_agents.detection.evaluate`` does) and prints, per bin of the bound, the RMSE over
the bound (``rmse / bound_rms``; 1.41 is the target) for:

* ``mf_common``: the matched filter calibrated on the dataset's common simulator settings
  (what ``evaluate-detector`` runs on the ideal split);
* ``mf_ideal``: the matched filter calibrated on the ideal split's own settings;
* ``mf_refined``: ``mf_ideal`` with the local maximum-likelihood refinement of phi
  (``MatchedFilterDetector(refine_ml=True)``);
* ``leaknet`` (``--checkpoint``) and ``leaknet_refined`` (``TorchDetector(refine_ml=True)``).

Two bounds are printed: with the passing time known (``leak_fisher(...).phi_std_rad``) and with
it unknown (``phi_std_unknown_time_rad``: the estimators do not know when the hole passes; the
speed and pressure are known). The ratio is always to the unknown-time bound unless
``--known-time``.

    python benchmarks/bench_phi_efficiency.py --traces 2000 \
        --variant section_draws --variant fixed --checkpoint leakgym/pretrained/leaknet.pt
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

BOUND_BINS_DEG = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 180.0)

# Ideal-split variants: overrides of the split's simulator sections (on top of the config's).
VARIANTS = {
    "config": {},  # the ideal split exactly as the config has it
    "section_draws": {
        "scenario": {
            "friction_coefficient_range": [0.3, 0.8],
            "seal_time_variation": 0.3,
            "sensor_gain_variation": 0.052,
        },
        "noise": {"stick_slip": True},
    },  # v1's per-section draws and stick-slip, which the ideal split no longer has
    "no_gain": {
        "scenario": {
            "friction_coefficient_range": [0.3, 0.8],
            "seal_time_variation": 0.3,
            "sensor_gain_variation": 0.0,
        },
        "noise": {"stick_slip": True},
    },
    "no_section": {
        "scenario": {"friction_coefficient_range": None, "seal_time_variation": 0.0, "sensor_gain_variation": 0.0},
        "noise": {"stick_slip": True},
    },
    "fixed": {
        "scenario": {"friction_coefficient_range": None, "seal_time_variation": 0.0, "sensor_gain_variation": 0.0},
        "noise": {"stick_slip": False},
    },
}


def ideal_split(config_path: str, split: str, variant: str, noise_std: float | None):
    """``(params, sampling, dataset config)`` of the split with the variant's overrides."""
    from leakgym.config.plain import merge
    from leakgym.datasets.config import dataset_config

    config = dataset_config(config_path)
    spec = config.to_dict()
    over = dict(VARIANTS[variant])
    if noise_std is not None:
        over = merge(over, {"noise": {"sensor_noise_std": noise_std}})
    spec["splits"] = {
        split: merge(spec["splits"][split], {"simulator": merge(spec["splits"][split]["simulator"], over)})
    }
    config = dataset_config(spec)
    params, sampling = config.split_params(split)
    return params, sampling, config


def draw(params, sampling, config, n: int, seed: int) -> dict:
    from leakgym.datasets.generate import simulate_batch

    parts = []
    rng = np.random.default_rng(seed)
    for first in range(0, n, config.batch_size):
        parts.append(simulate_batch(params, sampling, config, min(config.batch_size, n - first), rng))
    keys = ("forces", "speed", "pressure", "leak", "event_sample", "phi", "diameter", "fz_peak", "confounder_size")
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def strongest_calls(method, data: dict, window: int, stride: int, calls: int, chunk: int = 2048) -> dict:
    """Each trace's strongest call: its score, phi, call index (as evaluate.events)."""
    n = data["forces"].shape[0]
    idx = np.arange(calls)[:, None] * stride + np.arange(window)[None, :]  # (C, W)
    score = np.empty((n, calls))
    phi = np.empty((n, calls))
    seconds = 0.0
    for first in range(0, n, chunk):
        rows = slice(first, min(first + chunk, n))
        f = data["forces"][rows][:, idx].astype(np.float64)  # (m, C, W, 2)
        v = data["speed"][rows][:, idx].astype(np.float64)
        m = f.shape[0]
        p = np.repeat(data["pressure"][rows].astype(np.float64), calls)
        t0 = time.perf_counter()
        out = method.score_windows(f.reshape(m * calls, window, 2), v.reshape(m * calls, window), p)
        seconds += time.perf_counter() - t0
        score[rows] = out.score.reshape(m, calls)
        phi[rows] = out.phi.reshape(m, calls)
    best = np.argmax(score, axis=1)
    pick = np.arange(n)
    return {"score": score[pick, best], "phi": phi[pick, best], "call": best, "seconds": seconds, "windows": n * calls}


def bounds_for(params, data: dict, call: np.ndarray, window: int, stride: int):
    """Cramér-Rao bounds of each trace's chosen window (rows with the event inside it)."""
    from leakgym.estimation.crb import leak_fisher

    lag = data["event_sample"].astype(np.int64) - call * stride
    keep = (lag >= 0) & (lag < window) & data["leak"] & ~np.isfinite(data["confounder_size"])
    rows = np.flatnonzero(keep)
    b = leak_fisher(
        params,
        data["phi"][rows].astype(np.float64),
        data["fz_peak"][rows].astype(np.float64),
        data["speed"][rows, 0].astype(np.float64),
        data["diameter"][rows].astype(np.float64),
        window_samples=window,
        event_sample=lag[rows],
    )
    return rows, b


def angle_error(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2.0 * np.pi) - np.pi)


def bin_table(bound_deg: np.ndarray, err_deg: np.ndarray, edges=BOUND_BINS_DEG) -> list[dict]:
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (bound_deg >= lo) & (bound_deg < hi)
        n = int(sel.sum())
        rmse = float(np.sqrt(np.mean(err_deg[sel] ** 2))) if n else float("nan")
        brms = float(np.sqrt(np.mean(bound_deg[sel] ** 2))) if n else float("nan")
        far = int(np.sum(err_deg[sel] > 90.0)) if n else 0
        out.append(
            {
                "bound_deg": [lo, hi],
                "n": n,
                "rmse_deg": rmse,
                "bound_rmse_deg": brms,
                "ratio": rmse / brms if n else float("nan"),
                "errors_over_90deg": far,
                "median_err_deg": float(np.median(err_deg[sel])) if n else float("nan"),
            }
        )
    return out


def build_methods(
    names,
    params,
    common,
    window: int,
    checkpoint: str | None,
    refine_threshold: float | None = None,
    refine_search: float = 4.0,
) -> dict:
    from leakgym.detectors.matched_filter import MatchedFilterDetector

    methods = {}
    for name in names:
        if name == "mf_common":
            methods[name] = MatchedFilterDetector(common, window_samples=window)
        elif name == "mf_ideal":
            methods[name] = MatchedFilterDetector(params, window_samples=window)
        elif name == "mf_refined":
            methods[name] = MatchedFilterDetector(params, window_samples=window, refine_ml=True)
        elif name in ("leaknet", "leaknet_refined"):
            from leakgym.learned.detector import TorchDetector

            if checkpoint is None:
                continue
            extra = (
                {"refine_ml": True, "refine_threshold": refine_threshold, "refine_search": refine_search}
                if name == "leaknet_refined"
                else {}
            )
            methods[name] = TorchDetector.from_checkpoint(checkpoint, params=params, **extra)
        else:
            raise SystemExit(f"unknown method {name!r}")
    return methods


def throughput(checkpoint: str, params, windows: int = 100_000, batch: int = 4096, threads: int = 2) -> dict:
    """Windows/s of the TorchDetector with and without ``refine_ml`` (refit above its own
    threshold) on leak-free v1 pipe-noise windows: the environment's common case, where the
    refit costs nothing but the comparison with the threshold."""
    import torch

    from leakgym.detectors.calibration import simulate_leak_free
    from leakgym.learned.detector import TorchDetector

    torch.set_num_threads(threads)
    w = 128
    rng = np.random.default_rng(0)
    trace = simulate_leak_free(params, np.array([0.5]), windows + w, rng)[0]
    forces = np.lib.stride_tricks.sliding_window_view(trace, w, axis=0)[:windows].transpose(0, 2, 1).copy()
    speed = np.full((windows, w), 0.5)
    pressure = np.full(windows, 3e5)
    out = {}
    for refine in (False, True):
        det = TorchDetector.from_checkpoint(checkpoint, params=params, batch_size=batch, refine_ml=refine)
        det.score_windows(forces[:batch], speed[:batch], pressure[:batch])
        best = 0.0
        for _ in range(3):
            t0 = time.perf_counter()
            res = det.score_windows(forces, speed, pressure)
            best = max(best, windows / (time.perf_counter() - t0))
        out["refine_ml" if refine else "plain"] = {
            "windows_per_s": best,
            "above_threshold": int(np.sum(res.score >= det.threshold)),
        }
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="configs/dataset/default.yaml")
    parser.add_argument("--split", default="ideal")
    parser.add_argument(
        "--variant", action="append", choices=sorted(VARIANTS), help="ideal-split variant(s) (default: config)"
    )
    parser.add_argument("--traces", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--noise-std", type=float, default=None, help="override sensor_noise_std, N")
    parser.add_argument("--methods", default="mf_common,mf_ideal,mf_refined,leaknet,leaknet_refined")
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument(
        "--refine-threshold",
        type=float,
        default=None,
        help="LeakNet score from which its estimates are refitted (default: its threshold)",
    )
    parser.add_argument(
        "--refine-search", type=float, default=4.0, help="samples LeakNet's refit searches on each side of its lag"
    )
    parser.add_argument("--known-time", action="store_true", help="ratio to the known-passing-time bound")
    parser.add_argument("--json", default=None, help="write the tables here")
    parser.add_argument(
        "--throughput",
        action="store_true",
        help="only measure the checkpoint's windows/s with and without the refit (2 threads)",
    )
    args = parser.parse_args(argv)
    if args.throughput:
        from leakgym.datasets.config import dataset_config

        rates = throughput(args.checkpoint, dataset_config(args.config).simulator_params(None))
        print(f"load average {os.getloadavg()}")
        for name, r in rates.items():
            print(f"{name}: {r['windows_per_s']:,.0f} windows/s ({r['above_threshold']} above the threshold)")
        return
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    results = {"load_average": os.getloadavg(), "args": vars(args), "variants": {}}
    print(f"load average {os.getloadavg()}")
    for variant in args.variant or ["config"]:
        params, sampling, config = ideal_split(args.config, args.split, variant, args.noise_std)
        common = config.simulator_params(None)
        window, stride, calls = config.window_samples, params.timing.samples_per_control_step, config.calls_per_trace
        t0 = time.perf_counter()
        data = draw(params, sampling, config, args.traces, args.seed)
        print(
            f"\n== variant {variant}: {args.traces} traces drawn in {time.perf_counter() - t0:.1f} s "
            f"(noise {params.noise.sensor_noise_std} N, gains {params.scenario.sensor_gain_variation}, "
            f"mu range {params.scenario.friction_coefficient_range}, "
            f"seal spread {params.scenario.seal_time_variation}, stick-slip {params.noise.stick_slip})"
        )
        methods = build_methods(
            args.methods.split(","), params, common, window, args.checkpoint, args.refine_threshold, args.refine_search
        )
        block = {}
        for name, method in methods.items():
            ev = strongest_calls(method, data, window, stride, calls)
            rows, bound = bounds_for(params, data, ev["call"], window, stride)
            err = np.degrees(angle_error(ev["phi"][rows], data["phi"][rows]))
            b_known = np.degrees(bound.phi_std_rad)
            b_unknown = np.degrees(bound.phi_std_unknown_time_rad)
            b = b_known if args.known_time else b_unknown
            table = bin_table(b, err)
            block[name] = {
                "bins": table,
                "windows_per_s": ev["windows"] / max(ev["seconds"], 1e-9),
                "unknown_over_known_median": float(np.median(b_unknown / b_known)),
            }
            print(
                f"-- {name}: {ev['windows'] / max(ev['seconds'], 1e-9):,.0f} windows/s, "
                f"bound(unknown t0)/bound(known t0) median {np.median(b_unknown / b_known):.3f}"
            )
            print("   bound bin deg   n   RMSE deg  bound deg  RMSE/bound  >90deg  median err")
            for r in table:
                if r["n"]:
                    print(
                        f"   {r['bound_deg'][0]:5.2f}-{r['bound_deg'][1]:<6.2f} {r['n']:5d} {r['rmse_deg']:9.3f} "
                        f"{r['bound_rmse_deg']:9.3f} {r['ratio']:10.2f} {r['errors_over_90deg']:7d} "
                        f"{r['median_err_deg']:9.3f}"
                    )
        results["variants"][variant] = block
    print(f"\nload average {os.getloadavg()}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
