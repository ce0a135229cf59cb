"""Residual PPO and the oracle: a fresh residual policy is the heuristic exactly; the oracle
slows only at leaks; a residual run trains, saves and evaluates through the CLI."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from leakgym.envs.layout import observation_columns
from leakgym_agents.speed.baselines import HeuristicPolicy, OracleParams, OraclePolicy
from leakgym_agents.speed.checkpoint import ObservationNormalizer, normalization_meta
from leakgym_agents.speed.cli import evaluate_main, policy_main
from leakgym_agents.speed.residual import ResidualPolicy, zero_action_head
from leakgym_agents.speed.rollout import run_episodes
from leakgym_agents.speed.config import load_train_config
from leakgym_agents.speed.envs import make_env

TINY_ENV = {
    "detector": {"kind": "matched_filter", "calibration_samples": 6000, "speed_bins": 6},
    "scenario": {"section_length": 4.0, "joint_spacing": 2.0, "start_margin": 0.5, "min_feature_gap": 0.3},
    "episode": {"max_time_s": 8.0},
}
BLOCK = {
    "algo": "ppo",
    "n_envs": 4,
    "n_timesteps": 512,
    "residual": True,
    "env_kwargs": TINY_ENV,
    "n_steps": 64,
    "batch_size": 128,
    "n_epochs": 1,
    "eval_freq": 256,
    "n_eval_episodes": 2,
    "save_freq": 0,
    "policy_kwargs": {"net_arch": [16], "log_std_init": -2.0},
}
CONFIG = {"leakgym/PipeInspection-v1": BLOCK}


@pytest.fixture(scope="module")
def detector():
    cfg = load_train_config(CONFIG)
    env = make_env(cfg, 2, 0, training=True)
    return env.get_attr("detector")[0]


def test_untrained_residual_policy_is_the_heuristic(detector):
    from stable_baselines3 import PPO

    cfg = load_train_config(CONFIG)
    env = make_env(cfg, 4, 0, training=True, detector=detector)
    model = PPO(
        cfg.policy, env, seed=0, policy_kwargs=cfg.policy_kwargs.for_sb3("ppo"), **dataclasses.asdict(cfg.hyperparams)
    )
    zero_action_head(model)
    config = env.get_attr("config")[0]
    residual = ResidualPolicy(
        model,
        ObservationNormalizer(normalization_meta(model.get_vec_normalize_env())),
        HeuristicPolicy(config),
        "residual",
    )
    seeds = range(40, 46)
    a, _ = run_episodes(config, detector, residual, seeds)
    b, _ = run_episodes(config, detector, HeuristicPolicy(config), seeds)
    np.testing.assert_array_equal(a.episode_return, b.episode_return)
    np.testing.assert_array_equal(a.mission_time, b.mission_time)
    assert config.decision_steps == 3 and config.observation.mode == "features"


def test_oracle_slows_exactly_in_the_leak_zones(detector):
    cfg = load_train_config(CONFIG)
    config = make_env(cfg, 1, 0, training=False, detector=detector).get_attr("config")[0]
    params = OracleParams(cruise_command=1.0, finding_command=0.3, before_m=0.5, after_m=0.2)
    oracle = OraclePolicy(config, params)
    log = []
    res, _ = run_episodes(
        config,
        detector,
        oracle,
        range(5),
        on_step=lambda obs, actions, reward, active, done: log.append(
            (obs[:, observation_columns(config)["progress"]].copy(), actions.copy(), active)
        ),
    )
    core = oracle.core
    assert core is not None and res.reversals.sum() == 0
    leaks = core.leak_position
    checked = 0
    for progress, actions, active in log:
        position = progress.astype(np.float64)[:, None] * config.scenario.section_length
        with np.errstate(invalid="ignore"):
            dist = position - leaks
            inside = ((dist >= -0.5 + 1e-4) & (dist <= 0.2 - 1e-4)).any(axis=1)
            outside = ~((dist >= -0.5 - 1e-4) & (dist <= 0.2 + 1e-4)).any(axis=1)
        rows = active & (inside | outside) & (progress < 1.0)
        expected = np.where(inside, 0.3, 1.0)
        np.testing.assert_allclose(actions[rows], expected[rows], rtol=0, atol=1e-6)
        checked += rows.sum()
    assert checked > 100 and (np.concatenate([a[m] for _, a, m in log]) == np.float32(0.3)).any()


@pytest.mark.slow
def test_residual_run_trains_and_evaluates_through_the_cli(tmp_path, detector):
    import yaml

    path = tmp_path / "residual.yaml"
    path.write_text(yaml.safe_dump(CONFIG))
    run = tmp_path / "run"
    assert policy_main(["--config", os.fspath(path), "--out", os.fspath(run), "--no-progress"]) == 0
    assert (run / "leakgym-PipeInspection-v1.zip").is_file()
    out = tmp_path / "eval"
    assert (
        evaluate_main(
            ["--policy", os.fspath(run), "--episodes", "3", "--seed", "50", "--out", os.fspath(out), "--no-progress"]
        )
        == 0
    )
    report = json.loads((out / "evaluation.json").read_text())
    assert report["residual"] is True and {"PPO", "heuristic", "oracle"} <= set(report["policies"])
    assert report["versus_heuristic"]["other"] == "heuristic"
    assert (out / "pareto.png").is_file() and (out / "example_episode.png").is_file()


def test_the_residual_penalty_charges_the_square_of_the_correction_in_training_only(detector):
    from leakgym.sb3 import PipeInspectionSB3VecEnv
    from leakgym_agents.speed.residual import ResidualVecEnv

    cfg = load_train_config(CONFIG)
    config = make_env(cfg, 2, 0, training=True, detector=detector).get_attr("config")[0]
    plain = ResidualVecEnv(
        PipeInspectionSB3VecEnv(3, config=config, detector=detector, seed=5), HeuristicPolicy(config)
    )
    charged = ResidualVecEnv(
        PipeInspectionSB3VecEnv(3, config=config, detector=detector, seed=5), HeuristicPolicy(config), penalty=0.25
    )
    plain.reset(), charged.reset()
    rng = np.random.default_rng(2)
    for _ in range(20):
        delta = rng.uniform(-0.4, 0.4, (3, 1)).astype(np.float32)
        _, r_plain, _, _ = plain.step(delta)
        _, r_charged, _, _ = charged.step(delta)
        expected = r_plain - 0.25 * np.square(delta[:, 0].astype(np.float64))
        np.testing.assert_allclose(r_charged, expected.astype(r_plain.dtype), rtol=1e-6)
        assert np.all(r_charged < r_plain)
    # Only the training env is charged: evaluation returns are the environment's.
    block = {**BLOCK, "residual_penalty": 0.25}
    penalised = load_train_config({"leakgym/PipeInspection-v1": block})
    envs = {training: make_env(penalised, 2, 0, training=training, detector=detector) for training in (True, False)}
    for training, env in envs.items():
        inner = env
        while not isinstance(inner, ResidualVecEnv):
            inner = inner.venv
        assert inner.penalty == (0.25 if training else 0.0)


def test_a_residual_penalty_needs_a_residual_policy():
    from leakgym.config.checks import ConfigError

    with pytest.raises(ConfigError, match="residual_penalty=0.1 needs residual"):
        load_train_config({"leakgym/PipeInspection-v1": {**BLOCK, "residual": False, "residual_penalty": 0.1}})
    with pytest.raises(ConfigError, match="residual_penalty"):
        load_train_config({"leakgym/PipeInspection-v1": {**BLOCK, "residual_penalty": -1.0}})
