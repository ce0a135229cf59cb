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


# -- from a sweep's folders to leaderboard rows ----------------------------------------
def _fake_trial(root: Path, name: str, seed: int, config: str = "default", finished: bool = True) -> Path:
    folder = root / "trials" / name
    (folder / "policy").mkdir(parents=True)
    if finished:
        (folder / "result.json").write_text(json.dumps({"trial_id": name, "seed": seed, "config": config}))
    return folder


def test_sweep_runs_lists_finished_trials_by_seed_and_refuses_what_is_not_one_agent(tmp_path, capsys):
    from leakgym_agents.benchmark_cli import main
    from leakgym_agents.sweep_trials import sweep_runs

    _fake_trial(tmp_path, "seed1-bbb", 1)
    _fake_trial(tmp_path, "seed0-aaa", 0)
    runs = sweep_runs(tmp_path)
    assert [(r.seed, r.trial_id, r.config) for r in runs] == [(0, "seed0-aaa", "default"), (1, "seed1-bbb", "default")]
    assert runs[0].run_dir == tmp_path / "trials" / "seed0-aaa" / "policy"
    with pytest.raises(FileNotFoundError, match="no trials/ folder"):
        sweep_runs(tmp_path / "trials")
    _fake_trial(tmp_path, "seed2-ccc", 2, finished=False)
    with pytest.raises(ValueError, match=r"unfinished trials \(seed2-ccc\)"):
        sweep_runs(tmp_path)
    (tmp_path / "trials" / "seed2-ccc" / "result.json").write_text('{"seed": 2, "con')  # torn
    with pytest.raises(ValueError, match="unfinished"):
        sweep_runs(tmp_path)
    (tmp_path / "trials" / "seed2-ccc" / "result.json").write_text('{"seed": 2, "config": "gamma=0.9"}')
    with pytest.raises(ValueError, match="2 configs"):
        sweep_runs(tmp_path)
    (tmp_path / "trials" / "seed2-ccc" / "result.json").write_text('{"seed": 1, "config": "default"}')
    with pytest.raises(ValueError, match="two trials of one seed"):
        sweep_runs(tmp_path)
    (tmp_path / "trials" / "seed2-ccc" / "policy").rmdir()
    with pytest.raises(ValueError, match="no policy/ folder"):
        sweep_runs(tmp_path)

    args = ["--detector", "matched_filter", "--sections", "1", "--no-progress", "--out", str(tmp_path / "rows")]
    assert main(["--sweep", str(tmp_path), *args]) == 2
    assert "no policy/ folder" in capsys.readouterr().err
    assert main(["--sweep", str(tmp_path / "none"), *args]) == 2
    assert "not a sweep folder" in capsys.readouterr().err
    assert main(["--sweep", str(tmp_path), "--training-seed", "3", *args]) == 2
    assert "--training-seed is not for --sweep" in capsys.readouterr().err
    assert main(["--policy", "a", "b", "--training-seed", "3", *args]) == 2
    assert "2 policies were given" in capsys.readouterr().err
    assert not (tmp_path / "rows").exists()
    with pytest.raises(SystemExit):
        main(["--sweep", str(tmp_path), "--policy", "a"])


@pytest.mark.slow
def test_benchmark_turns_every_seed_of_a_sweep_into_a_row_and_aggregates_them(tiny_sweeps, tmp_path, capsys):
    from leakgym.benchmark.aggregate import aggregate
    from leakgym.benchmark.protocol import BenchmarkProtocol, evaluate_agent, read_rows
    from leakgym.envs.build import env_detector
    from leakgym_agents.benchmark_cli import main
    from leakgym_agents.speed.trained_policy import resolve_policy_path, trained_policy

    cfg, folders = tiny_sweeps
    sweep = folders["local"]
    out = tmp_path / "rows"
    args = ["--detector", "matched_filter", "--sections", "2", "--no-progress", "--out", str(out)]
    assert main(["--baselines", "heuristic", "oracle", *args]) == 0
    assert main(["--sweep", str(sweep), "--name", "ppo-tiny", *args]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["heuristic.json", "oracle.json", *(f"ppo-tiny-seed{s}.json" for s in sorted(cfg.seeds))]
    rows = {(r["agent"], r["training_seed"]): r for r in read_rows([out])}
    protocol = BenchmarkProtocol(sections=2, detector="matched_filter")
    config = protocol.config()
    detector = env_detector(protocol.detector, config)
    for seed in cfg.seeds:
        (trial,) = [
            json.loads(p.read_text()) for p in sweep.glob("trials/*/result.json") if f"seed{seed}-" in p.parent.name
        ]
        row = rows[("ppo-tiny", seed)]
        checkpoint = Path(row["details"]["checkpoint"])
        assert checkpoint.parent.parent.name == trial["trial_id"] and checkpoint.parent.name == "policy"
        # The row is the trial's policy played on the protocol's sections, evaluated here on its own.
        policy, _ = trained_policy(resolve_policy_path(checkpoint.parent), config, detector)
        own = evaluate_agent(policy, protocol)
        assert row["episodes"]["return"] == pytest.approx(own.episode_return.tolist())
    capsys.readouterr()
    assert main(["--aggregate", str(out), "--json", str(tmp_path / "agg.json")]) == 0
    printed = capsys.readouterr().out
    assert "ppo-tiny" in printed and "median score" in printed
    agg = json.loads((tmp_path / "agg.json").read_text())["agents"]["ppo-tiny"]
    assert agg["runs"] == len(cfg.seeds) and agg["seeds"] == sorted(cfg.seeds)
    assert agg["fraction_above_low"] == pytest.approx(agg["runs_above_low"] / agg["runs"])
    assert agg == aggregate(read_rows([out]))["agents"]["ppo-tiny"]


# -- checkpoint selection on the sweep's validation sections ---------------------------
def test_selection_lists_every_checkpoint_and_refuses_what_cannot_be_validated(tmp_path, capsys):
    from leakgym.benchmark.protocol import BenchmarkProtocol
    from leakgym_agents.benchmark_cli import main
    from leakgym_agents.selection import candidates, validation_protocol

    policy = _fake_trial(tmp_path, "seed0-aaa", 0) / "policy"
    with pytest.raises(ValueError, match="no checkpoint"):
        candidates(policy)
    for name in [
        "rl_model_10240_steps.zip",
        "best_model.zip",
        "rl_model_2048_steps.zip",
        "rl_model_vecnormalize_2048_steps.pkl",
    ]:
        (policy / name).write_bytes(b"")
    assert [(c.name, c.path.name) for c in candidates(policy)] == [
        ("best", "best_model.zip"),
        ("steps_2048", "rl_model_2048_steps.zip"),
        ("steps_10240", "rl_model_10240_steps.zip"),
    ]
    (policy / "leakgym-PipeInspection-v4.zip").write_bytes(b"")
    assert [c.name for c in candidates(policy)] == ["final", "best", "steps_2048", "steps_10240"]

    protocol = BenchmarkProtocol(sections=3, detector="matched_filter")
    validation = validation_protocol(protocol, {"seed": 5000, "episodes": 200}, 100, "trial t")
    assert (validation.first_seed, validation.sections, validation.detector) == (5000, 100, "matched_filter")
    assert validation.env_id == protocol.env_id
    for episodes in (0, 201, True):
        with pytest.raises(ValueError, match="--validation-episodes must be an integer in 1..200"):
            validation_protocol(protocol, {"seed": 5000, "episodes": 200}, episodes, "trial t")
    with pytest.raises(ValueError, match="trial t names no evaluation sections"):
        validation_protocol(protocol, None, 100, "trial t")
    with pytest.raises(ValueError, match="share 2 with the protocol"):
        validation_protocol(protocol, {"seed": protocol.first_seed + 1, "episodes": 5}, 5, "trial t")

    args = ["--detector", "matched_filter", "--sections", "1", "--no-progress", "--out", str(tmp_path / "rows")]
    assert main(["--policy", str(policy), "--select", "validation", *args]) == 2
    assert "--select validation is for --sweep" in capsys.readouterr().err
    assert main(["--sweep", str(tmp_path), "--select", "validation", "--best", *args]) == 2
    assert "leave out --best" in capsys.readouterr().err
    assert main(["--sweep", str(tmp_path), "--select", "validation", *args]) == 2
    assert "names no evaluation sections" in capsys.readouterr().err  # the fake trial recorded none
    (tmp_path / "sweep.json").write_text(json.dumps({"config": {"evaluation": {"episodes": 50, "seed": 5000}}}))
    assert main(["--sweep", str(tmp_path), "--select", "validation", *args]) == 2
    assert "in 1..50" in capsys.readouterr().err  # sweep.json's 50 sections, fewer than the default 100
    assert not (tmp_path / "rows").exists()


@pytest.mark.slow
def test_select_validation_enters_each_trials_best_checkpoint_on_validation(tiny_sweeps, tmp_path, monkeypatch, capsys):
    import shutil

    import leakgym.benchmark.protocol as protocol_module
    from leakgym.benchmark.protocol import BenchmarkProtocol, read_rows
    from leakgym.envs.build import env_detector
    from leakgym_agents import selection
    from leakgym_agents.benchmark_cli import main
    from leakgym_agents.speed.trained_policy import trained_policy

    cfg, folders = tiny_sweeps
    sweep = tmp_path / "sweep"
    shutil.copytree(folders["local"], sweep)  # the shared fixture stays as it is
    real = protocol_module.evaluate_agent
    played: list[int] = []

    def counted(agent, protocol=None, **kwargs):
        played.append(protocol.first_seed)
        return real(agent, protocol, **kwargs)

    monkeypatch.setattr(protocol_module, "evaluate_agent", counted)
    trials = sorted((sweep / "trials").iterdir())
    found = {t.name: selection.candidates(t / "policy") for t in trials}
    assert all({"final", "best"} < {c.name for c in cands} and len(cands) >= 3 for cands in found.values())
    n_candidates = sum(len(c) for c in found.values())

    def run(out):
        played.clear()
        args = ["--sweep", str(sweep), "--select", "validation", "--validation-episodes", "2"]
        args += ["--detector", "matched_filter", "--sections", "1", "--no-progress", "--out", str(out)]
        assert main(args) == 0
        return {r["training_seed"]: r for r in read_rows([out])}, capsys.readouterr().out

    rows, printed = run(tmp_path / "rows")
    # Every candidate plays the validation sections once; only the chosen one plays the protocol's.
    assert sorted(played) == [cfg.evaluation.seed] * n_candidates + [protocol_module.FIRST_SEED] * len(trials)
    assert sorted(rows) == sorted(cfg.seeds) and "chosen:" in printed
    validation = BenchmarkProtocol(first_seed=cfg.evaluation.seed, sections=2, detector="matched_filter")
    protocol = BenchmarkProtocol(sections=1, detector="matched_filter")
    config = protocol.config()
    detector = env_detector(protocol.detector, config)
    for trial in trials:
        (row,) = [r for r in rows.values() if Path(r["details"]["checkpoint"]).parent.parent == trial]
        assert row["agent"].endswith("-selected")
        chosen = row["details"]["selection"]
        assert [c["checkpoint"] for c in chosen["candidates"]] == [str(c.path) for c in found[trial.name]]
        means = [c["validation_return"] for c in chosen["candidates"]]
        assert chosen["validation_return"] == max(means)
        assert chosen["chosen"] == chosen["candidates"][means.index(max(means))]["name"]
        assert row["details"]["checkpoint"] == chosen["candidates"][means.index(max(means))]["checkpoint"]
        assert chosen["validation"] == validation.to_dict() and chosen["cache"] == str(trial / "validation.json")
        # Each validation return and the row itself, played again here.
        for cand, mean in zip(found[trial.name], means):
            own = real(trained_policy(cand.path, config, detector)[0], validation)
            assert mean == pytest.approx(float(np.mean(own.episode_return)))
        own = real(trained_policy(row["details"]["checkpoint"], config, detector)[0], protocol)
        assert row["episodes"]["return"] == pytest.approx(own.episode_return.tolist())

    # A rerun reads the cached validation returns and plays only the protocol's sections.
    again, printed = run(tmp_path / "rows")
    assert played == [protocol_module.FIRST_SEED] * len(trials) and "(cached)" in printed
    assert {s: r["details"]["selection"] for s, r in again.items()} == {
        s: r["details"]["selection"] for s, r in rows.items()
    }

    # A trial folder that cannot be written keeps its cache under --out instead.
    for trial in trials:
        (trial / "validation.json").unlink()
    monkeypatch.setattr(selection, "_writable", lambda folder: False)
    elsewhere, _ = run(tmp_path / "rows2")
    assert sorted(played) == [cfg.evaluation.seed] * n_candidates + [protocol_module.FIRST_SEED] * len(trials)
    assert not any((t / "validation.json").exists() for t in trials)
    assert sorted(p.name for p in (tmp_path / "rows2" / "validation").iterdir()) == [f"{t.name}.json" for t in trials]
    for seed, row in elsewhere.items():
        moved = {k: v for k, v in row["details"]["selection"].items() if k != "cache"}
        assert moved == {k: v for k, v in rows[seed]["details"]["selection"].items() if k != "cache"}
    _, printed = run(tmp_path / "rows2")
    assert played == [protocol_module.FIRST_SEED] * len(trials) and "(cached)" in printed
