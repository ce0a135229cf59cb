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
import hashlib
import itertools
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from leakgym.config import ConfigError, checked, each, from_dict, integer, validate
from leakgym.io.atomic import atomic_open
from leakgym.io.errors import OutputError
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.locks import locks_output, output_lock
from leakgym.progname import program_name

from .distributed import Backend, run_tasks
from .sweep_stats import aggregate, format_markdown, seeds_figure

SPACE_KINDS = ("uniform", "loguniform", "int", "choice")


@dataclass(frozen=True)
class EvaluationParams:
    """Held-out evaluation of every trial: ``episodes`` sections from seed ``seed`` on."""

    episodes: int = checked(200, integer(minimum=1))
    seed: int = checked(5000, integer(minimum=0))

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class SearchParams:
    """An Optuna search over ``space`` (``key: [kind, ...]``), ``trials`` configs, each
    trained with the sweep's first seed, maximising the policy's mean ``metric``."""

    trials: int = checked(8, integer(minimum=1))
    metric: str = "return"
    space: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(self)
        if not self.space:
            raise ConfigError("search.space must name at least one key, e.g. {learning_rate: [loguniform, 1e-4, 1e-3]}")
        for key, spec in self.space.items():
            if not isinstance(spec, (list, tuple)) or not spec or spec[0] not in SPACE_KINDS:
                raise ConfigError(f"search.space.{key}={spec!r} must be [kind, ...] with kind in {SPACE_KINDS}")
            if spec[0] != "choice" and len(spec) != 3:
                raise ConfigError(f"search.space.{key}={spec!r} must be [{spec[0]}, low, high]")


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs (``configs/sweep/*.yaml``; every key is checked)."""

    policy_config: str = "configs/policy/ppo.yaml"
    seeds: tuple[int, ...] = checked((0, 1, 2, 3, 4), each(integer(minimum=0)))
    overrides: tuple[str, ...] = ()
    grid: dict = field(default_factory=dict)
    search: SearchParams | None = None
    evaluation: EvaluationParams = field(default_factory=EvaluationParams)
    backend: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ConfigError("SweepConfig.seeds must list at least one seed")
        validate(self)
        for key, values in self.grid.items():
            if not isinstance(values, (list, tuple)) or not values:
                raise ConfigError(f"grid.{key}={values!r} must be a non-empty list of values")
        if self.search is not None and self.grid:
            raise ConfigError("a sweep has either a grid or a search, not both")


@dataclass(frozen=True)
class Trial:
    """One training run: the overrides that make its config, and its seed."""

    overrides: tuple[str, ...]
    seed: int

    @property
    def config_key(self) -> str:
        return " ".join(self.overrides) or "default"

    @property
    def trial_id(self) -> str:
        digest = hashlib.sha256(json.dumps([self.overrides, self.seed]).encode()).hexdigest()[:10]
        return f"seed{self.seed}-{digest}"


def load_sweep_config(path: str | os.PathLike, overrides: Sequence[str] = ()) -> SweepConfig:
    from leakgym.config import apply_overrides, load_yaml

    return from_dict(SweepConfig, apply_overrides(load_yaml(path), overrides))


def grid_trials(cfg: SweepConfig) -> list[Trial]:
    """Every grid point (or the base config) with every seed."""
    keys = sorted(cfg.grid)
    points = itertools.product(*(cfg.grid[k] for k in keys)) if keys else [()]
    trials = []
    for point in points:
        extra = tuple(f"{k}={json.dumps(v)}" for k, v in zip(keys, point))
        trials.extend(Trial(tuple(cfg.overrides) + extra, seed) for seed in cfg.seeds)
    return trials


def run_trial(policy_config: str, trial: Trial, out_dir: str, episodes: int, eval_seed: int) -> dict[str, Any]:
    """Train and evaluate one trial into ``out_dir`` (cleaned first); returns its result.

    Runs in a worker process (module-level, so Ray and the process pool can import it).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    folder = Path(out_dir)
    # The trial's lock (beside its folder) says no other process is writing it: only then are
    # a dead run's leftovers removed. A trial still running elsewhere fails here, untouched.
    with output_lock(folder, command=f"sweep trial {trial.trial_id}"):
        if folder.exists():
            shutil.rmtree(folder)  # a dead worker's leftovers: start clean
        return _train_and_evaluate(policy_config, trial, folder, episodes, eval_seed)


def _train_and_evaluate(
    policy_config: str, trial: Trial, folder: Path, episodes: int, eval_seed: int
) -> dict[str, Any]:
    from .speed.evaluation import evaluate_policies
    from .speed.training import load_train_config, train_policy

    started = time.perf_counter()
    model = train_policy(
        policy_config, folder / "policy", overrides=list(trial.overrides), seed=trial.seed, progress=False
    )
    trained_s = time.perf_counter() - started
    report = evaluate_policies(model.parent, episodes, eval_seed, folder / "evaluation", progress=False)
    algo = load_train_config(policy_config, list(trial.overrides)).algo.upper()
    result = {
        "trial_id": trial.trial_id,
        "config": trial.config_key,
        "overrides": list(trial.overrides),
        "seed": trial.seed,
        "policy": algo,
        "train_s": trained_s,
        "policies": report["policies"],
        "evaluation": {"episodes": episodes, "seed": eval_seed},
    }
    atomic_write_json(folder / "result.json", result)
    return result


def finished(out: Path, trial: Trial) -> dict[str, Any] | None:
    """The stored result of ``trial``, if a previous run finished it."""
    path = out / "trials" / trial.trial_id / "result.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None  # torn by a crash before the atomic write landed: rerun it


@locks_output("out", command="sweep")
def run_sweep(cfg: SweepConfig, out: Path, backend: Backend, log=print) -> dict[str, Any]:
    """Run every unfinished trial, then aggregate all of them into ``out``.

    ``out`` is locked (:func:`leakgym.io.locks.output_lock`): a second sweep into it fails at
    once, naming the first. Each trial locks its own folder too (:func:`run_trial`).
    """
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "sweep.json", {"config": _plain(cfg), "backend": backend.resolved})
    if cfg.search is not None:
        from .sweep_search import run_search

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
                f"{_point(result['policies'][result['policy']]['return']):+.2f}, trained in {result['train_s']:.0f} s"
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


def _point(entry: Mapping[str, Any]) -> float:
    value = entry.get("mean", entry.get("value"))
    return math.nan if value is None else float(value)


def _plain(cfg: SweepConfig) -> dict[str, Any]:
    from leakgym.validation import to_dict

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
