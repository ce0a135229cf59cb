"""The quickstart pipeline: inspection, dataset, classifier, speed policy, evaluation, summary.

``python train.py`` (no arguments) runs every stage on small configs shipped in
``configs/`` and writes everything under ``runs/quickstart/``:

1. a constant-speed inspection with the matched filter (detections vs ground truth, figure);
2. a window dataset from the batched simulator;
3. the torch classifier/regressor trained on it;
4. the classifier evaluated against the matched filter, the input reconstruction and the
   Cramér–Rao bound;
5. a PPO speed policy trained with the classifier in the loop;
6. the policy evaluated against constant-speed and heuristic baselines on held-out seeds;

then prints one summary table and where the report and figures are.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from leakgym.progname import program_name
from leakgym.shipped import config_path


@dataclass(frozen=True)
class Profile:
    """Which shipped configs a pipeline run uses, and how long its evaluations are."""

    dataset: str
    classifier: str
    policy: str
    policy_episodes: int
    false_alarm_distance: float  # m of leak-free pipe for the false-alarms-per-km figure
    crb_traces: int  # idealised-split traces compared with the Cramér-Rao bound
    policy_overrides: tuple[str, ...] = ()


PROFILES = {
    # The quickstart that python train.py runs: about ten minutes on a 2-core machine.
    "small": Profile("dataset/small.yaml", "classifier/small.yaml", "policy/small.yaml", 30, 400.0, 200),
    # A minute-long smoke run of every stage (the CLI test uses it).
    "tiny": Profile("dataset/tiny.yaml", "classifier/tiny.yaml", "policy/tiny.yaml", 4, 100.0, 50),
    # The quickstart as it was on the paper's task (PaperInspection-v0), before v1: reruns the earlier figures.
    "v0": Profile("dataset/v0_small.yaml", "classifier/small.yaml", "policy/v0_small.yaml", 30, 400.0, 200),
}


def _config(relative: str) -> Path:
    return config_path(relative)


def _stage(index: int, total: int, title: str) -> float:
    print(f"\n[{index}/{total}] {title}", flush=True)
    return time.perf_counter()


def _done(start: float) -> None:
    print(f"      done in {time.perf_counter() - start:.0f} s", flush=True)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def run_pipeline(out: Path, profile: Profile, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Run every stage into ``out`` and return the summary (also written as summary.json)."""
    from leakgym.datasets.generate import generate_dataset
    from leakgym.inspection import (
        detection_table,
        first_seed_with_leaks,
        plot_inspection,
        run_inspection,
    )
    from leakgym.io.jsonfiles import atomic_write_json

    from .detection.evaluate import EvaluationOptions, evaluate_detector
    from .detection.train import train_classifier
    from .speed.evaluation import evaluate_policies
    from .speed.tables import format_table
    from .speed.training import train_policy

    out.mkdir(parents=True, exist_ok=True)
    total, summary = 6, {"profile": profile.__dict__, "seed": seed}

    start = _stage(1, total, "constant-speed inspection with the matched-filter detector")
    section = first_seed_with_leaks(seed)
    record = run_inspection(0.4, section)
    print(detection_table(record, 0.15))
    figure = plot_inspection(record, out / "inspection.png", f"constant speed 0.52 m/s, section seed {section}")
    info = record.final_info
    summary["inspection"] = {
        "leaks_found": info["leaks_found"],
        "leaks_total": info["leaks_total"],
        "false_alarms": info["false_alarms"],
        "figure": str(figure),
    }
    _done(start)

    start = _stage(2, total, "window dataset from the batched simulator")
    data_dir = out / "data"
    generate_dataset(_config(profile.dataset), data_dir, seed=seed, progress=progress, overwrite=True)
    _done(start)

    start = _stage(3, total, "torch classifier/regressor")
    clf_dir = out / "classifier"
    train_classifier(_config(profile.classifier), data_dir, clf_dir, progress=progress)
    checkpoint = clf_dir / "best.pt"
    _done(start)

    start = _stage(4, total, "classifier vs matched filter, input reconstruction and the Cramér-Rao bound")
    metrics = evaluate_detector(
        checkpoint,
        data_dir,
        clf_dir / "eval",
        EvaluationOptions(km_distance=profile.false_alarm_distance, crb_traces=profile.crb_traces, progress=progress),
    )
    summary["detection"] = _detection_summary(metrics)
    _done(start)

    start = _stage(5, total, "PPO speed policy with the classifier in the loop")
    overrides = (f"env_kwargs.detector={checkpoint}", *profile.policy_overrides)
    model_path = train_policy(
        _config(profile.policy), out / "policy", overrides=overrides, seed=seed, progress=progress
    )
    _done(start)

    start = _stage(6, total, f"policy vs baselines on {profile.policy_episodes} held-out seeds")
    report = evaluate_policies(
        model_path,
        profile.policy_episodes,
        1000 + seed,
        out / "evaluation",
        detector=str(checkpoint),
        progress=progress,
    )
    summary["policies"] = report["policies"]
    _done(start)

    print("\n=== Summary ===")
    print(
        f"Inspection (section seed {section}): found {info['leaks_found']}/{info['leaks_total']} leaks, "
        f"{info['false_alarms']} false alarms"
    )
    print("\nLeak detection on the test split (windows):")
    print(f"  {'method':<22} {'ROC-AUC':>8} {'phi MAE deg':>12} {'windows/s':>11}")
    for name, row in summary["detection"].items():
        print(
            f"  {name:<22} {_fmt(row['roc_auc']):>8} {_fmt(row['phi_mae_deg'], 1):>12} "
            f"{_fmt(row['windows_per_s'], 0):>11}"
        )
    print("\nSpeed policies (mean [95% CI]):")
    print(format_table(report["policies"]))
    summary["versus_heuristic"] = heuristic_verdict(report, profile.policy_episodes)
    print(summary["versus_heuristic"]["line"])
    summary["outputs"] = {
        "inspection figure": str(figure),
        "detector metrics": str(clf_dir / "eval" / "metrics.json"),
        "detector plots": str(clf_dir / "eval"),
        "policy run": str(out / "policy"),
        "policy report": str(out / "evaluation"),
    }
    atomic_write_json(out / "summary.json", summary)
    print("\nOutputs:")
    for what, where in summary["outputs"].items():
        print(f"  {what:<18} {where}")
    print(f"  {'summary':<18} {out / 'summary.json'}")
    return summary


def heuristic_verdict(report: dict[str, Any], episodes: int) -> dict[str, Any]:
    """The trained policy against the heuristic, said only as strongly as the evidence allows.

    The paired 95 % interval of the return difference (same sections) covers the evaluation
    sections only, not the training run. At the quickstart's budget the trained policy
    depends on the run: another CPU's rounding trains another policy, which can land on the
    other side of the heuristic. So a win or a loss is claimed only when the interval excludes
    zero, and always for this run on these sections, with the caveat in the line.
    """
    diff = report["versus_heuristic"]["return_difference"]
    mean, low, high = diff["mean"], diff["low"], diff["high"]
    if low > 0:
        verdict = f"better than the heuristic on these {episodes} sections, for this training run only"
    elif high < 0:
        verdict = f"worse than the heuristic on these {episodes} sections, for this training run only"
    else:
        verdict = f"not distinguishable from the heuristic on {episodes} sections (the interval spans 0)"
    caveat = (
        "The interval is over evaluation sections, not training runs: at this small budget another CPU "
        "or seed trains another policy, which may land on the other side of the heuristic "
        "(`train.py sweep` measures over training seeds)."
    )
    line = (
        f"PPO return minus the heuristic's, paired 95% interval: {mean:+.2f} [{low:+.2f}, {high:+.2f}]: {verdict}.\n"
        f"{caveat}"
    )
    return {"mean": mean, "low": low, "high": high, "verdict": verdict, "caveat": caveat, "line": line}


def _detection_summary(metrics: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """ROC-AUC, phi MAE and throughput per method on the test split."""
    test = metrics["splits"].get("test", {}).get("methods", {})
    rows = {}
    for name, m in test.items():
        phi = (m.get("phi") or {}).get("all") or {}
        rows[name] = {
            "roc_auc": m.get("roc_auc"),
            "phi_mae_deg": phi.get("mae_deg"),
            "windows_per_s": (metrics["inference"].get(name) or {}).get("windows_per_s"),
        }
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=program_name("[quickstart]"),
        description="Run the whole leakgym pipeline on small configs: inspection, dataset, classifier, "
        "classifier evaluation, PPO speed policy with the classifier in the loop, policy "
        "evaluation against baselines, and a summary table.",
    )
    parser.add_argument("--out", default="runs/quickstart", help="output directory (default runs/quickstart)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every stage (default 0)")
    parser.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default="small",
        help="'small' (default, ~5 min), 'tiny' (a smoke run of every stage) or 'v0' "
        "(the quickstart on PaperInspection-v0, the paper's task: reproduces the v0 figures)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    run_pipeline(Path(args.out), PROFILES[args.profile], args.seed, progress=not args.no_progress)
    print(f"\nquickstart finished in {(time.perf_counter() - start) / 60:.1f} min")
    return 0
