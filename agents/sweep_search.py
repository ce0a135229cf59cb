"""The Optuna search of ``train.py sweep``: Ray Tune's ``OptunaSearch`` on Ray, or Optuna
itself in this process; finished trials of an interrupted search are fed back, not rerun."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .distributed import Backend, init_ray
from .sweep_trials import SweepConfig, Trial, finished, point_value, run_trial
from leakgym.io.jsonfiles import atomic_write_json


def _trial(cfg: SweepConfig, params: dict[str, Any]) -> Trial:
    extra = tuple(f"{k}={json.dumps(params[k])}" for k in sorted(params))
    return Trial(tuple(cfg.overrides) + extra, cfg.seeds[0])


def _score(cfg: SweepConfig, result: dict[str, Any]) -> float:
    return point_value(result["policies"][result["policy"]][cfg.search.metric])


def _previous(cfg: SweepConfig, out: Path) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(params, result) of every finished search trial under ``out``."""
    found = []
    for path in sorted((out / "trials").glob("*/result.json")):
        result = json.loads(path.read_text(encoding="utf-8"))
        params = result.get("search_params")
        if params is not None and set(params) == set(cfg.search.space):
            found.append((params, result))
    return found


def _evaluate(cfg: SweepConfig, out: Path, params: dict[str, Any]) -> dict[str, Any]:
    trial = _trial(cfg, params)
    result = finished(out, trial)
    if result is None:
        result = run_trial(
            cfg.policy_config,
            trial,
            os.fspath(out / "trials" / trial.trial_id),
            cfg.evaluation.episodes,
            cfg.evaluation.seed,
        )
        result["search_params"] = params

        atomic_write_json(out / "trials" / trial.trial_id / "result.json", result)
    return result


def run_search(cfg: SweepConfig, out: Path, backend: Backend, log: Callable[[str], None]) -> list[dict[str, Any]]:
    previous = _previous(cfg, out)
    remaining = max(cfg.search.trials - len(previous), 0)
    log(
        f"search: {cfg.search.trials} trials, {len(previous)} already finished, {remaining} to run "
        f"on {backend.resolved}"
    )
    if remaining and backend.resolved == "ray":
        _search_ray(cfg, out, backend, previous, remaining)
    elif remaining:
        _search_local(cfg, out, previous, remaining, log)
    return [result for _, result in _previous(cfg, out)]


def _search_local(cfg, out, previous, remaining, log) -> None:
    import optuna

    distributions = {k: _optuna_distribution(spec) for k, spec in cfg.search.space.items()}
    # The sampler's seed moves on with every finished trial: a resumed search would otherwise
    # draw its first points again, and find them finished.
    sampler = optuna.samplers.TPESampler(seed=cfg.seeds[0] + len(previous))
    study = optuna.create_study(direction="maximize", sampler=sampler)
    for params, result in previous:
        study.add_trial(
            optuna.trial.create_trial(params=params, distributions=distributions, value=_score(cfg, result))
        )
    for _ in range(remaining):
        trial = study.ask(distributions)
        result = _evaluate(cfg, out, dict(trial.params))
        study.tell(trial, _score(cfg, result))
        log(f"  trial {trial.number}: {trial.params} -> {cfg.search.metric} {_score(cfg, result):+.3f}")


def _optuna_distribution(spec):
    import optuna

    kind, *args = spec
    if kind == "uniform":
        return optuna.distributions.FloatDistribution(float(args[0]), float(args[1]))
    if kind == "loguniform":
        return optuna.distributions.FloatDistribution(float(args[0]), float(args[1]), log=True)
    if kind == "int":
        return optuna.distributions.IntDistribution(int(args[0]), int(args[1]))
    return optuna.distributions.CategoricalDistribution(list(args))


def _tune_space(spec):
    from ray import tune

    kind, *args = spec
    return {
        "uniform": lambda: tune.uniform(*args),
        "loguniform": lambda: tune.loguniform(*args),
        "int": lambda: tune.randint(int(args[0]), int(args[1]) + 1),
        "choice": lambda: tune.choice(list(args)),
    }[kind]()


def _search_ray(cfg, out, backend, previous, remaining) -> None:
    init_ray(backend)
    from ray import tune
    from ray.tune.search.optuna import OptunaSearch

    metric = cfg.search.metric
    # Finished trials are enqueued as trials again: each returns its stored result at once, and
    # Tune tells the sampler. They count towards num_samples, so the search still ends at
    # ``trials`` in all (passing them as evaluated_rewards made Tune rerun them as well, and
    # ran that many trials too few).
    searcher = OptunaSearch(
        metric=metric,
        mode="max",
        seed=cfg.seeds[0] + len(previous),
        points_to_evaluate=[p for p, _ in previous] or None,
    )
    out_abs = out.resolve()

    def trainable(params: dict[str, Any]) -> dict[str, float]:
        result = _evaluate(cfg, out_abs, {k: params[k] for k in cfg.search.space})
        return {metric: _score(cfg, result)}

    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": 1}),
        param_space={k: _tune_space(spec) for k, spec in cfg.search.space.items()},
        tune_config=tune.TuneConfig(
            search_alg=searcher, num_samples=len(previous) + remaining, max_concurrent_trials=backend.parallelism
        ),
        run_config=tune.RunConfig(
            storage_path=os.fspath(out_abs / "tune"),
            name="search",
            verbose=0,
            failure_config=tune.FailureConfig(max_failures=backend.max_retries),
        ),
    )
    tuner.fit()
