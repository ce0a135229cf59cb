"""The benchmark protocol: determinism, every kind of agent, rows, rliable's aggregate, bad input."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

import leakgym  # noqa: F401
from leakgym.benchmark.aggregate import aggregate, format_aggregate
from leakgym.benchmark.metrics import EpisodeResults
from leakgym.benchmark.protocol import (
    BenchmarkProtocol,
    evaluate_agent,
    leaderboard_row,
    read_row,
    read_rows,
    results_from_row,
    write_row,
)
from leakgym.config.checks import ConfigError
from leakgym.io.jsonfiles import json_safe
from leakgym.wrappers import cruise_action, cruise_command

SMALL = BenchmarkProtocol(sections=2, detector="matched_filter")


def constant(obs):
    return [0.8]


def test_protocol_defaults_and_seeds():
    p = BenchmarkProtocol()
    assert (p.env_id, p.sections, p.detector) == ("leakgym/PipeInspection-v4", 200, "pretrained")
    assert p.seeds[0] == 300_000 and p.seeds[-1] == 300_199
    assert p.quick(3).seeds.tolist() == [300_000, 300_001, 300_002]
    assert BenchmarkProtocol.from_dict(p.to_dict()) == p


@pytest.mark.slow
def test_rows_match_the_single_env_played_by_hand():
    """The batched protocol plays each section as ``gym.make(id).reset(seed=s)`` does."""
    results = evaluate_agent(constant, SMALL)
    env = gym.make(SMALL.env_id, detector=SMALL.detector)
    for i, seed in enumerate(SMALL.seeds):
        env.reset(seed=int(seed))
        total, done, info = 0.0, False, {}
        while not done:
            _, reward, terminated, truncated, info = env.step(np.array([0.8], dtype=np.float32))
            total += reward
            done = terminated or truncated
        assert results.episode_return[i] == pytest.approx(total, abs=1e-9)
        assert results.episode_return[i] == info["episode_return"]
        assert results.leaks_found[i] == info["leaks_found"] and results.false_alarms[i] == info["false_alarms"]
        assert results.mission_time[i] == info["time"]
    env.close()


def test_same_agent_same_rows(tmp_path):
    a = leaderboard_row("const", evaluate_agent(constant, SMALL), SMALL, kind="baseline")
    b = leaderboard_row("const", evaluate_agent(constant, SMALL), SMALL, kind="baseline")
    assert json_safe(a) == json_safe(b)  # NaN (no angle error) compares unequal to itself
    path = write_row(a, tmp_path, command="python make_row.py")
    row = read_row(path)
    assert row["command"] == "python make_row.py" and "cpu_model" in row["machine"] and "commit" in row
    assert row["episodes"] == json.loads(json.dumps(a["episodes"]).replace("NaN", "null"))
    back = results_from_row(row)
    assert np.array_equal(back.episode_return, a["episodes"]["return"])


class Recurrent:
    """An SB3-style agent whose state must come back to it."""

    def __init__(self):
        self.calls = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        assert deterministic
        if self.calls == 0:
            assert state is None and episode_start.all()
        else:
            assert state == self.calls and not episode_start.any()
        self.calls += 1
        return np.full((obs.shape[0], 1), 0.8, dtype=np.float32), self.calls


def test_callable_batched_and_predict_agents_agree():
    single = evaluate_agent(constant, SMALL)
    batched = evaluate_agent(lambda obs: np.full((obs.shape[0], 1), 0.8), SMALL, batched=True)
    recurrent = Recurrent()
    predicted = evaluate_agent(recurrent, SMALL)
    assert recurrent.calls > 10
    for other in (batched, predicted):
        assert np.array_equal(single.episode_return, other.episode_return)
        assert np.array_equal(single.distance, other.distance)


@pytest.mark.slow
def test_sb3_model_enters():
    from stable_baselines3 import PPO

    env = gym.make(SMALL.env_id, detector=SMALL.detector)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")
    protocol = SMALL.quick(1)
    via_predict = evaluate_agent(model, protocol)
    via_callable = evaluate_agent(lambda o: model.predict(o, deterministic=True)[0], protocol, batched=True)
    assert np.array_equal(via_predict.episode_return, via_callable.episode_return)


def test_privileged_agent_is_attached():
    seen = {}

    class Peeker:
        def attach(self, core):
            seen["core"] = core

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.full((obs.shape[0], 1), 0.8), None

    evaluate_agent(Peeker(), SMALL.quick(1))
    assert seen["core"].n == 1


def test_bad_agents_and_protocols():
    with pytest.raises(ConfigError, match="env_id"):
        BenchmarkProtocol(env_id="leakgym/NoSuchEnv-v0")
    with pytest.raises(ConfigError, match="sections"):
        BenchmarkProtocol(sections=0)
    with pytest.raises(ConfigError, match="first_seed"):
        BenchmarkProtocol(first_seed=-1)
    with pytest.raises(TypeError, match="predict method"):
        evaluate_agent(42, SMALL)
    with pytest.raises(ValueError, match="one action"):
        evaluate_agent(lambda o: [0.5, 0.5], SMALL)
    with pytest.raises(ValueError, match="shape"):
        evaluate_agent(lambda o: np.zeros(3), SMALL, batched=True)
    results = evaluate_agent(constant, SMALL.quick(1))
    with pytest.raises(ValueError, match="seeds differ"):
        leaderboard_row("x", results, SMALL)
    with pytest.raises(ValueError, match="agent name"):
        leaderboard_row("a b", results, SMALL.quick(1))


# -- the aggregate --------------------------------------------------------------------
TOY = BenchmarkProtocol(sections=2, detector="matched_filter")


def toy_row(agent, seed, mean_return):
    n = TOY.sections
    z = np.zeros(n, dtype=np.int64)
    results = EpisodeResults(
        seeds=TOY.seeds,
        episode_return=np.full(n, float(mean_return)),
        mission_time=np.full(n, 30.0),
        distance=np.full(n, 24.0),
        leaks_total=np.ones(n, dtype=np.int64),
        leaks_found=np.ones(n, dtype=np.int64),
        false_alarms=z,
        alarms=np.ones(n, dtype=np.int64),
        rechecks=z,
        reversals=z,
        steps=np.full(n, 500, dtype=np.int64),
        terminated=np.ones(n, dtype=bool),
        phi_errors=np.full((n, 3), np.nan),
    )
    kind = "baseline" if seed is None else "trained"
    return leaderboard_row(agent, results, TOY, training_seed=seed, kind=kind, privileged=agent == "oracle")


def toy_rows():
    # heuristic -10, oracle 0: the score of a run is (R + 10) / 10.
    agent = [toy_row("ppo", s, r) for s, r in enumerate([-12.0, -9.0, -8.0, -7.0, -6.0, -5.0, -4.0, 1.0])]
    return [toy_row("heuristic", None, -10.0), toy_row("oracle", None, 0.0), *agent]


def test_aggregate_matches_a_hand_check():
    result = aggregate(toy_rows(), reps=200)
    e = result["agents"]["ppo"]
    scores = np.array([-0.2, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 1.1])
    assert e["scores"] == pytest.approx(scores.tolist())
    # IQM of 8 runs: the mean of the middle four.
    assert e["score_iqm"]["mean"] == pytest.approx(np.mean([0.2, 0.3, 0.4, 0.5]))
    assert e["score_iqm"]["mean"] == pytest.approx(stats.trim_mean(scores, 0.25))
    assert e["return_iqm"]["mean"] == pytest.approx(np.mean([-8.0, -7.0, -6.0, -5.0]))
    assert e["score_median"]["mean"] == pytest.approx(0.35)
    assert e["score_mean"]["mean"] == pytest.approx(0.375)
    # Optimality gap: mean shortfall below 1, runs above 1 count as 1.
    assert e["optimality_gap"]["mean"] == pytest.approx(np.mean(1 - np.minimum(scores, 1.0)))
    # Against one heuristic run at 0: 7 of 8 seeds above it.
    assert e["probability_of_improvement"]["mean"] == pytest.approx(7 / 8)
    assert e["runs_above_low"] == 7 and e["runs"] == 8
    assert result["agents"]["heuristic"]["score_iqm"]["low"] is None  # one run: no interval
    for key in ("score_iqm", "return_iqm", "optimality_gap", "probability_of_improvement"):
        assert e[key]["low"] <= e[key]["mean"] <= e[key]["high"]
    assert aggregate(toy_rows(), reps=200) == result  # a seeded bootstrap
    assert "ppo" in format_aggregate(result)


def test_aggregate_calls_rliable(monkeypatch):
    from rliable import metrics

    calls = []
    real = metrics.aggregate_iqm

    def spy(scores):
        calls.append(np.shape(scores))
        return real(scores)

    monkeypatch.setattr(metrics, "aggregate_iqm", spy)
    aggregate(toy_rows(), reps=50)
    assert (8, 1) in calls  # rliable's (runs, tasks) layout


def test_aggregate_interval_agrees_with_rliable_where_its_bootstrap_runs():
    try:
        from rliable import library

        library.StratifiedBootstrap(np.zeros((3, 1)))
    except (ImportError, TypeError, AttributeError) as exc:  # arch/pandas versions rliable 1.2 cannot run with
        pytest.skip(f"rliable.library unusable here: {exc}")
    from rliable import metrics

    scores = np.array(toy_rows()[2:], dtype=object)
    s = np.array([(np.mean(r["episodes"]["return"]) + 10) / 10 for r in scores])
    _, ci = library.get_interval_estimates(
        {"ppo": s[:, None]}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=4000
    )
    mine = aggregate(toy_rows(), reps=4000)["agents"]["ppo"]["score_iqm"]
    assert mine["low"] == pytest.approx(ci["ppo"][0][0], abs=0.05)
    assert mine["high"] == pytest.approx(ci["ppo"][1][0], abs=0.05)


def test_aggregate_bad_input(tmp_path):
    rows = toy_rows()
    with pytest.raises(ValueError, match="low anchor 'heuristic'"):
        aggregate(rows[1:])
    with pytest.raises(ValueError, match="appears twice"):
        aggregate([*rows, rows[-1]])
    other = BenchmarkProtocol(sections=2, detector="matched_filter", first_seed=7)
    odd = dict(rows[-1], protocol=other.to_dict(), agent="odd")
    with pytest.raises(ValueError, match="one protocol"):
        aggregate([*rows, odd])
    with pytest.raises(ValueError, match="must beat"):
        aggregate(rows, low="oracle", high="heuristic")
    with pytest.raises(ValueError, match="no leaderboard rows"):
        aggregate([])
    bad = tmp_path / "broken.json"
    bad.write_text('{"schema": "leakgym-leaderboard-row/1", "agent": ')
    with pytest.raises(ValueError, match="broken.json.*not valid JSON"):
        read_rows([tmp_path])
    bad.write_text('{"schema": "something-else"}')
    with pytest.raises(ValueError, match="not a leaderboard row"):
        read_rows([bad])
    with pytest.raises(FileNotFoundError, match="missing.json"):
        read_rows([tmp_path / "missing.json"])


def test_leaderboard_block_renders_rows(tmp_path):
    from benchmarks import report

    for row in toy_rows():
        write_row(row, tmp_path, command="python toy.py")
    block = report.rows_block(report.load_rows(tmp_path), reps=200)
    assert block[0].startswith("### `leakgym/PipeInspection-v4`, 2 sections (seeds 300000-300001)")
    lines = {line.split(" | ")[0]: line for line in block if line.startswith("| `")}
    ppo = lines["| `ppo`"].split(" | ")
    # 8 seeds, mean return over them and their range; IQM score = mean of the middle four scores.
    assert ppo[1:4] == ["trained", "8", "-6.25 (-12.00 to 1.00)"]
    assert ppo[8].startswith("-6.50 [") and ppo[9].startswith("0.35 [") and ppo[10] == "7 of 8"
    assert lines["| `oracle`"].split(" | ")[1] == "baseline, privileged"
    assert lines["| `heuristic`"].split(" | ")[3] == "-10.00"
    assert "| `ppo-seed0.json` | `python toy.py` |" in "\n".join(block)
    assert report.rows_block([]) == ["No rows yet: see *How to add a row* below."]
    assert report.load_rows(tmp_path / "none") == []


# -- the env's documented start for agents learning from scratch ---------------------
def test_cruise_action_makes_zero_a_cruising_speed():
    envs = cruise_action(gym.make_vec(SMALL.env_id, num_envs=2, detector=SMALL.detector), 0.5)
    assert envs.single_action_space.low[0] == pytest.approx(-1.5) and envs.single_action_space.high[0] == 0.5
    envs.reset(seed=0)
    envs.step(np.zeros((2, 1), dtype=np.float32))
    assert envs.unwrapped.core.last_command.tolist() == [0.5, 0.5]
    envs.step(np.full((2, 1), -1.5, dtype=np.float32))
    assert envs.unwrapped.core.last_command.tolist() == [-1.0, -1.0]  # full reverse stays reachable
    env = cruise_action(gym.make(SMALL.env_id, detector=SMALL.detector), 0.25)
    env.reset(seed=0)
    env.step(np.zeros(1, dtype=np.float32))
    assert env.unwrapped.core.last_command[0] == 0.25
    assert cruise_command([[0.0], [0.9], [-2.0]], 0.5).ravel().tolist() == [0.5, 1.0, -1.0]
    with pytest.raises(ValueError, match="zero_command"):
        cruise_action(env, 1.0)


def test_benchmark_command_writes_rows_and_aggregates(tmp_path, capsys):
    from leakgym_agents.benchmark_cli import main

    out = tmp_path / "rows"
    args = ["--sections", "1", "--detector", "matched_filter", "--out", str(out), "--no-progress"]
    assert main(["--baselines", "heuristic", "oracle", *args]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["heuristic.json", "oracle.json"]
    row = read_row(out / "oracle.json")
    assert row["privileged"] and row["command"].startswith("python train.py benchmark --baselines")
    assert main(["--aggregate", str(out), "--json", str(tmp_path / "agg.json")]) == 0
    assert json.loads((tmp_path / "agg.json").read_text())["anchors"]["low"] == "heuristic"
    assert main(["--policy", str(tmp_path / "nothing"), *args]) == 2
    assert "neither a run directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--baselines", "--aggregate", str(out)])


@pytest.mark.slow
def test_benchmark_command_enters_the_shipped_policy(tmp_path):
    from leakgym_agents.benchmark_cli import main

    args = ["--policy", "pretrained", "--sections", "1", "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0
    (path,) = tmp_path.iterdir()
    row = read_row(path)
    assert path.name == f"ppo-residual-seed{row['training_seed']}.json"
    assert (row["kind"], row["details"]["residual"], row["protocol"]["detector"]) == ("trained", True, "pretrained")
    assert row["metrics"]["return"] == pytest.approx(row["episodes"]["return"][0])
