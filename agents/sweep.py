"""``train.py sweep``: many policy-training trials (seeds, a grid, or an Optuna search), each
trained and evaluated on held-out sections, aggregated the way the RL literature asks.

A trial is one ``train.py policy`` run followed by ``train.py evaluate``, in its own folder
``OUT/trials/<id>/`` whose ``result.json`` is written last and atomically: a trial with one
is finished, and an interrupted sweep rerun with the same ``--out`` skips it. A trial whose
worker died is retried (Ray's ``max_retries``, or the local pool's own retries) from a clean
folder. Across seeds, each config's score is summarised by its mean, median and
interquartile mean (IQM) with stratified bootstrap confidence intervals (Agarwal et al.
2021, "Deep RL at the edge of the statistical precipice"; one task, so the strata are the
seeds), in ``summary.json``, ``summary.md`` and ``seeds.png``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from leakgym.io.atomic import atomic_open
from leakgym.io.errors import OutputError
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.locks import locks_output
from leakgym.progname import program_name
from leakgym.config.checks import ConfigError
from leakgym.config.build import from_dict, to_dict

from .distributed import Backend, run_tasks
from .sweep_search import run_search
from .sweep_stats import aggregate, format_markdown, seeds_figure
from .sweep_trials import SweepConfig, finished, grid_trials, load_sweep_config, point_value, run_trial


@locks_output("out", command="sweep")
def run_sweep(cfg: SweepConfig, out: Path, backend: Backend, log=print) -> dict[str, Any]:
    """Run every unfinished trial, then aggregate all of them into ``out``.

    ``out`` is locked (:func:`leakgym.io.locks.output_lock`): a second sweep into it fails at
    once, naming the first. Each trial locks its own folder too (:func:`run_trial`).
    """
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "sweep.json", {"config": _plain(cfg), "backend": backend.resolved})
    if cfg.search is not None:
        results = run_search(cfg, out, backend, log)
    else:
        trials = grid_trials(cfg)
        results = [finished(out, t) for t in trials]
        todo = [i for i, r in enumerate(results) if r is None]
        log(
            f"{len(trials)} trials, {len(trials) - len(todo)} already finished, {len(todo)} to run "
            f"on {backend.resolved} ({backend.parallelism} workers)"
        )
        tasks = [
            (
                cfg.policy_config,
                trials[i],
                os.fspath(out / "trials" / trials[i].trial_id),
                cfg.evaluation.episodes,
                cfg.evaluation.seed,
            )
            for i in todo
        ]

        def done(k: int, result: dict[str, Any]) -> None:
            log(
                f"  finished {result['trial_id']} ({result['config']}): return "
                f"{point_value(result['policies'][result['policy']]['return']):+.2f}, "
                f"trained in {result['train_s']:.0f} s"
            )

        names = [trials[i].trial_id for i in todo]
        for i, result in zip(todo, run_tasks(run_trial, tasks, backend, on_done=done, names=names)):
            results[i] = result
    summary = aggregate(results, seed=cfg.evaluation.seed)
    atomic_write_json(out / "summary.json", summary)
    with atomic_open(out / "summary.md", "w") as handle:
        handle.write(format_markdown(summary))
    seeds_figure(summary, results, out / "seeds.png")
    return summary


def _plain(cfg: SweepConfig) -> dict[str, Any]:
    return to_dict(cfg)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=program_name("sweep"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train and evaluate many policy trials (seeds, a grid or an Optuna search) and aggregate "
        "them across seeds (mean, median, IQM, stratified bootstrap CIs).",
        epilog="examples:\n"
        "  python train.py sweep --config configs/sweep/ppo_seeds.yaml\n"
        "  python train.py sweep --config configs/sweep/ppo_seeds.yaml --address auto   # a Ray cluster\n"
        "  python train.py sweep --config configs/sweep/ppo_seeds.yaml --backend local --workers 2",
    )
    p.add_argument("--config", required=True, help="sweep YAML (configs/sweep/*.yaml)")
    p.add_argument("--out", default=None, help="output folder (default runs/sweep/<config name>); rerun to resume")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a sweep key")
    p.add_argument(
        "--backend",
        choices=("auto", "ray", "local"),
        default=None,
        help="auto (default): Ray if installed, else a local process pool",
    )
    p.add_argument("--address", default=None, help="Ray cluster address: auto or ray://host:port")
    p.add_argument("--workers", type=int, default=None, help="parallel trials (default: the machine's cores)")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    try:
        cfg = load_sweep_config(args.config, args.set)
        spec = {**cfg.backend}
        for key, value in (("kind", args.backend), ("address", args.address), ("workers", args.workers)):
            if value is not None:
                spec[key] = value
        backend = from_dict(Backend, spec, prefix="backend.")
    except (ConfigError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / "sweep" / Path(args.config).stem
    started = time.perf_counter()
    try:
        summary = run_sweep(cfg, out, backend)
    except OutputError as exc:  # another sweep holds the folder, a full disk, ...
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(format_markdown(summary))
    print(
        f"sweep finished in {(time.perf_counter() - started) / 60:.1f} min; "
        f"{out / 'summary.json'}, {out / 'summary.md'}, {out / 'seeds.png'}"
    )
    return 0
