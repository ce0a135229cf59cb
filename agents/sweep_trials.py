"""The trials of a sweep: its config, the trial list, one trial's run and its stored result.

A trial is one ``train.py policy`` run followed by ``train.py evaluate``, in its own folder
``OUT/trials/<id>/`` whose ``result.json`` is written last and atomically: a trial with one
is finished (:func:`finished`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from leakgym.io.jsonfiles import atomic_write_json
from leakgym.io.locks import output_lock
from leakgym.config.checks import ConfigError, checked, each, integer, validate
from leakgym.config.build import from_dict
from leakgym.config.files import load_yaml
from leakgym.config.overrides import apply_overrides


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
    from .speed.config import load_train_config
    from .speed.training import train_policy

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


@dataclass(frozen=True)
class TrialRun:
    """A finished trial of a stored sweep: its policy's run folder, training seed and config,
    and the held-out sections it was evaluated on (``{"episodes", "seed"}``, None if unrecorded)."""

    trial_id: str
    run_dir: Path
    seed: int
    config: str
    evaluation: dict[str, Any] | None = None


def sweep_runs(out: str | os.PathLike) -> list[TrialRun]:
    """The finished trials of the sweep folder ``out`` (``OUT/trials/<id>/``), by seed.

    Raises
    ------
    FileNotFoundError
        ``out`` has no ``trials/`` folder (not a sweep's output).
    ValueError
        A trial is unfinished (no ``result.json``, or a torn one) or its policy folder is
        missing, or the sweep holds several configs (a grid or a search): a row set is one
        agent, so the rows of one config are made from its folders with ``--policy``.
    """
    root = Path(out)
    trials = root / "trials"
    if not trials.is_dir():
        raise FileNotFoundError(f"{os.fspath(root)!r} is not a sweep folder: it has no trials/ folder")
    runs, unfinished = [], []
    swept = _sweep_evaluation(root)
    for folder in sorted(p for p in trials.iterdir() if p.is_dir()):
        try:
            result = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            unfinished.append(folder.name)
            continue
        run_dir = folder / "policy"
        if not run_dir.is_dir():
            raise ValueError(f"trial {os.fspath(folder)!r} is finished but has no policy/ folder")
        evaluation = result.get("evaluation", swept)
        runs.append(TrialRun(folder.name, run_dir, int(result["seed"]), str(result["config"]), evaluation))
    if unfinished:
        raise ValueError(
            f"sweep {os.fspath(root)!r} has unfinished trials ({', '.join(unfinished)}): "
            "rerun the sweep with the same --out to finish them"
        )
    if not runs:
        raise ValueError(f"sweep {os.fspath(root)!r} has no trials")
    configs = sorted({r.config for r in runs})
    if len(configs) > 1:
        raise ValueError(
            f"sweep {os.fspath(root)!r} holds {len(configs)} configs ({'; '.join(configs)}): rows are "
            "per agent, so pass one config's run folders (trials/<id>/policy) with --policy"
        )
    seeds = [r.seed for r in runs]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"sweep {os.fspath(root)!r} has two trials of one seed: {sorted(seeds)}")
    return sorted(runs, key=lambda r: r.seed)


def _sweep_evaluation(root: Path) -> dict[str, Any] | None:
    """The ``evaluation`` block of the sweep's ``sweep.json`` (None if absent or unreadable)."""
    try:
        return json.loads((root / "sweep.json").read_text(encoding="utf-8"))["config"]["evaluation"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        return None


def point_value(entry: Mapping[str, Any]) -> float:
    value = entry.get("mean", entry.get("value"))
    return math.nan if value is None else float(value)
