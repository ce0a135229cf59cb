"""``train.py sweep`` and its backends: end to end on the tiny profile, resume, retries of
dead workers, Ray against the local pool, and the aggregate statistics."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from leakgym.config.checks import ConfigError
from leakgym_agents.distributed import Backend, ray_available, run_tasks
from leakgym_agents.sweep import run_sweep
from leakgym_agents.sweep_trials import grid_trials, load_sweep_config
from leakgym_agents.sweep_stats import bootstrap_interval, iqm

ROOT = Path(__file__).resolve().parent.parent
BACKENDS = ["local"] + (["ray"] if ray_available() else [])


def square_or_die(x: int, marker: str) -> int:
    """Kills its own worker process the first time it sees ``marker`` missing."""
    if x == 1 and not os.path.exists(marker):
        Path(marker).write_text("died once")
        os._exit(1)
    return x * x


@pytest.mark.slow
@pytest.mark.parametrize("kind", BACKENDS)
def test_a_task_whose_worker_dies_is_retried(kind, tmp_path):
    if kind == "ray":  # Ray's workers cannot import this test module: ship the function by value
        import sys

        from ray import cloudpickle

        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    backend = Backend(kind=kind, workers=2, max_retries=1)
    assert run_tasks(square_or_die, [(i, str(tmp_path / f"{kind}.marker")) for i in range(4)], backend) == [0, 1, 4, 9]
    assert (tmp_path / f"{kind}.marker").is_file()


def test_iqm_and_bootstrap_against_hand_computed_values():
    values = np.array([1.0, 2.0, 3.0, 4.0, 100.0, -50.0, 5.0, 6.0])
    middle = np.sort(values)[2:6]  # the middle half of 8 values
    assert iqm(values) == pytest.approx(middle.mean())
    low, high = bootstrap_interval(values, iqm, np.random.default_rng(0))
    assert low <= iqm(values) <= high
    assert bootstrap_interval(np.full(5, 3.0), iqm, np.random.default_rng(0)) == (3.0, 3.0)


def test_grid_config_expands_every_point_with_every_seed(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text("policy_config: configs/policy/tiny.yaml\nseeds: [0, 1]\ngrid: {n_epochs: [1, 2], gamma: [0.99]}\n")
    trials = grid_trials(load_sweep_config(path))
    assert len(trials) == 4 and len({t.trial_id for t in trials}) == 4
    assert {t.config_key for t in trials} == {"gamma=0.99 n_epochs=1", "gamma=0.99 n_epochs=2"}
    path.write_text("seeds: []\n")
    with pytest.raises(ConfigError, match="seeds"):
        load_sweep_config(path)
    path.write_text("seeds: [0]\nbogus: 1\n")
    with pytest.raises(ConfigError, match="bogus"):
        load_sweep_config(path)


@pytest.fixture(scope="module")
def tiny_sweeps(tmp_path_factory):
    cfg = load_sweep_config(ROOT / "configs" / "sweep" / "tiny.yaml")
    out = {}
    for kind in BACKENDS:
        folder = tmp_path_factory.mktemp(f"sweep_{kind}")
        run_sweep(cfg, folder, Backend(kind=kind, workers=2, max_retries=1), log=lambda *_: None)
        out[kind] = folder
    return cfg, out


@pytest.mark.slow
def test_tiny_sweep_aggregate_matches_the_per_trial_evaluations(tiny_sweeps):
    cfg, folders = tiny_sweeps
    folder = folders["local"]
    summary = json.loads((folder / "summary.json").read_text())
    evaluations = [json.loads(p.read_text()) for p in sorted(folder.glob("trials/*/evaluation/evaluation.json"))]
    assert len(evaluations) == len(cfg.seeds) == 2
    returns = []
    for report in evaluations:
        entry = report["policies"]["PPO"]["return"]
        returns.append(entry.get("mean", entry.get("value")))
    stats = summary["configs"]["default"]["metrics"]["return"]
    assert sorted(stats["per_seed"]) == pytest.approx(sorted(returns))
    assert stats["mean"]["value"] == pytest.approx(np.mean(returns))
    assert stats["iqm"]["value"] == pytest.approx(iqm(np.array(returns)))
    assert (folder / "seeds.png").read_bytes()[:4] == b"\x89PNG"
    assert "| default | 2 |" in (folder / "summary.md").read_text()


@pytest.mark.slow
def test_rerun_resumes_without_redoing_finished_trials(tiny_sweeps):
    cfg, folders = tiny_sweeps
    folder = folders["local"]
    stamps = {p: p.stat().st_mtime_ns for p in folder.glob("trials/*/result.json")}
    lines: list[str] = []
    run_sweep(cfg, folder, Backend(kind="local", workers=2), log=lines.append)
    assert "2 already finished, 0 to run" in lines[0]
    assert {p: p.stat().st_mtime_ns for p in folder.glob("trials/*/result.json")} == stamps


@pytest.mark.slow
@pytest.mark.skipif(not ray_available(), reason="Ray is not installed (pip install -e '.[distributed]')")
def test_ray_and_local_backends_give_the_same_results(tiny_sweeps):
    _, folders = tiny_sweeps
    local = json.loads((folders["local"] / "summary.json").read_text())
    ray = json.loads((folders["ray"] / "summary.json").read_text())
    assert ray["configs"]["default"]["metrics"] == local["configs"]["default"]["metrics"]


@pytest.fixture(autouse=True, scope="module")
def _stop_ray_after_module():
    """Leave no Ray instance running for the tests after this module."""
    yield
    if ray_available():
        import ray

        ray.shutdown()


@pytest.mark.slow
@pytest.mark.parametrize("kind", BACKENDS)
def test_search_resumes_to_exactly_its_trial_count(kind, tmp_path):
    """An Optuna search of 1 trial, then the same search asked for 2: one new trial runs, the
    finished one is kept as it was, and the sampler's trials lie inside the space."""
    path = tmp_path / "search.yaml"
    text = (ROOT / "configs" / "sweep" / "tiny.yaml").read_text().replace(
        "seeds: [0, 1]", "seeds: [0]"
    ) + "search:\n  trials: {n}\n  metric: return\n  space:\n    learning_rate: [loguniform, 1.0e-4, 1.0e-3]\n"
    path.write_text(text.format(n=1))
    backend = Backend(kind=kind, workers=1, max_retries=0)
    run_sweep(load_sweep_config(path), tmp_path / "out", backend, log=lambda *_: None)
    first = {p: p.stat().st_mtime_ns for p in (tmp_path / "out").glob("trials/*/result.json")}
    assert len(first) == 1
    path.write_text(text.format(n=2))
    lines: list[str] = []
    run_sweep(load_sweep_config(path), tmp_path / "out", backend, log=lines.append)
    results = sorted((tmp_path / "out").glob("trials/*/result.json"))
    assert len(results) == 2
    assert all(p.stat().st_mtime_ns == first[p] for p in first)
    rates = [json.loads(p.read_text())["search_params"]["learning_rate"] for p in results]
    assert all(1e-4 <= r <= 1e-3 for r in rates) and rates[0] != rates[1]
