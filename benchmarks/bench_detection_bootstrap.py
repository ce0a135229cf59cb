"""Benchmark: are LeakNet's phi and ROC-AUC differences from the matched filter beyond noise?

Paired bootstrap over the traces of a dataset split (both detectors see the same traces, and
each resample draws traces, so the pairing is kept): the 95 % interval of LeakNet's minus the
filter's phi MAE in every speed, pressure and diameter bin over all leaks of the test split,
and of the phi MAE and ROC-AUC differences on the OOD split's leaks of 2 mm and up at 2 bar
and up (the OOD subset of the detector's targets).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_detection_bootstrap.py \\
        --checkpoint leakgym/pretrained/leaknet.pt --data data/default --json out.json

Figures depend only on the data and the seed, not on the machine.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def angle_errors_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs(np.angle(np.exp(1j * (estimate - truth)))))


def interval(values, level: float = 0.95) -> list[float]:
    return np.quantile(values, [(1 - level) / 2, (1 + level) / 2]).tolist()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="LeakNet best.pt")
    parser.add_argument("--data", required=True, help="dataset directory with test and ood splits")
    parser.add_argument("--resamples", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    from leakgym.datasets.storage import load_dataset
    from leakgym.detectors.matched_filter import MatchedFilterDetector
    from leakgym.learned.detector import TorchDetector
    from leakgym_agents.detection.evaluate import events, score_calls
    from leakgym_agents.detection.metrics import roc_auc

    dataset = load_dataset(args.data)
    params = dataset.config.simulator_params(None)
    learned = TorchDetector.from_checkpoint(args.checkpoint, params=params)
    methods = {
        "leaknet": learned,
        "matched_filter": MatchedFilterDetector(params, window_samples=learned.window_samples),
    }
    rng = np.random.default_rng(args.seed)
    out: dict = {"checkpoint": args.checkpoint, "data": args.data, "resamples": args.resamples, "bins": {}}

    split = dataset.split("test")
    rows = np.flatnonzero(np.asarray(split["leak"]))
    phi = np.asarray(split["phi"])[rows]
    speed = np.abs(np.asarray(split["speed"])[rows])
    speed = speed.mean(axis=1) if speed.ndim == 2 else speed
    pressure_bar = np.asarray(split["pressure"])[rows] / 1e5
    diameter_mm = np.asarray(split["diameter"])[rows] * 1e3
    err = {
        name: angle_errors_deg(events(score_calls(m, split, rows), split.stride)["phi"], phi)
        for name, m in methods.items()
    }
    bins = [
        ("speed m/s", speed, [0.1, 0.3, 0.5, 0.7, 0.9, 1.1]),
        ("pressure bar", pressure_bar, [2, 3, 4, 5, 6.0001]),
        ("diameter mm", diameter_mm, [0.5, 1, 1.5, 2, 3.0001]),
    ]
    print(f"{'test split, all leaks':24s} {'n':>5s} {'LeakNet':>8s} {'MF':>8s} {'diff':>7s}  95 % interval")
    for label, values, edges in bins:
        for lo, hi in zip(edges[:-1], edges[1:]):
            keep = np.flatnonzero((values >= lo) & (values < hi))
            diff = err["leaknet"][keep] - err["matched_filter"][keep]
            boot = [diff[rng.integers(0, keep.size, keep.size)].mean() for _ in range(args.resamples)]
            lo_ci, hi_ci = interval(boot)
            name = f"{label} {lo:g}-{min(hi, edges[-1]):.3g}"
            out["bins"][name] = {
                "n": int(keep.size),
                "leaknet": float(err["leaknet"][keep].mean()),
                "matched_filter": float(err["matched_filter"][keep].mean()),
                "difference": float(diff.mean()),
                "ci95": [lo_ci, hi_ci],
            }
            print(
                f"{name:24s} {keep.size:5d} {err['leaknet'][keep].mean():8.2f} "
                f"{err['matched_filter'][keep].mean():8.2f} "
                f"{diff.mean():+7.2f}  [{lo_ci:+.2f}, {hi_ci:+.2f}]",
                flush=True,
            )

    split = dataset.split("ood")
    rows = np.arange(len(split))
    leak = np.asarray(split["leak"])
    subset = leak & (np.asarray(split["diameter"]) >= 2e-3) & (np.asarray(split["pressure"]) >= 2e5)
    ev = {name: events(score_calls(m, split, rows), split.stride) for name, m in methods.items()}
    pos, neg = np.flatnonzero(subset), np.flatnonzero(~leak)
    phi = np.asarray(split["phi"])[pos]
    e = {name: angle_errors_deg(v["phi"][pos], phi) for name, v in ev.items()}
    d_phi, d_auc = [], []
    for _ in range(args.resamples):
        i, j = rng.integers(0, pos.size, pos.size), rng.choice(neg, neg.size)
        d_phi.append(e["leaknet"][i].mean() - e["matched_filter"][i].mean())
        d_auc.append(
            roc_auc(ev["leaknet"]["score"][pos[i]], ev["leaknet"]["score"][j])
            - roc_auc(ev["matched_filter"]["score"][pos[i]], ev["matched_filter"]["score"][j])
        )
    auc = {name: roc_auc(v["score"][pos], v["score"][neg]) for name, v in ev.items()}
    out["ood_subset"] = {
        "leaks": int(pos.size),
        "phi_mae": {k: float(v.mean()) for k, v in e.items()},
        "phi_difference_ci95": interval(d_phi),
        "roc_auc": auc,
        "roc_auc_difference_ci95": interval(d_auc),
    }
    o = out["ood_subset"]
    print(
        f"OOD, >= 2 mm at >= 2 bar (n {pos.size}): phi MAE {o['phi_mae']['leaknet']:.2f} / "
        f"{o['phi_mae']['matched_filter']:.2f}, "
        f"difference 95 % [{o['phi_difference_ci95'][0]:+.2f}, {o['phi_difference_ci95'][1]:+.2f}]; ROC-AUC "
        f"{auc['leaknet']:.4f} / {auc['matched_filter']:.4f}, difference 95 % "
        f"[{o['roc_auc_difference_ci95'][0]:+.4f}, {o['roc_auc_difference_ci95'][1]:+.4f}]"
    )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(out, handle, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
