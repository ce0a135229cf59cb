"""RecurrentPPO speed policies: config, the LSTM state carried across decisions and reset at
episode starts, and a tiny run entering ``train.py evaluate`` and ``train.py benchmark``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from leakgym.config.checks import ConfigError  # noqa: E402
from leakgym_agents.speed.config import ENV_ID, PPOParams, load_train_config  # noqa: E402
from leakgym_agents.speed.recurrent import ModelStep, is_recurrent  # noqa: E402

CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "policy"
RECURRENT = ["algo=recurrent_ppo", "policy=MlpLstmPolicy"]


def test_shipped_recurrent_config_loads_and_builds_an_lstm_policy():
    cfg = load_train_config(CONFIGS / "recurrent_ppo_leaknet.yaml")
    assert (cfg.algo, cfg.policy, cfg.residual, cfg.env_id) == ("recurrent_ppo", "MlpLstmPolicy", True, ENV_ID)
    assert isinstance(cfg.hyperparams, PPOParams)
    kwargs = cfg.policy_kwargs.for_sb3(cfg.algo)
    assert (kwargs["lstm_hidden_size"], kwargs["n_lstm_layers"], kwargs["enable_critic_lstm"]) == (64, 1, True)
    assert "shared_lstm" not in kwargs  # unset: sb3-contrib's default
    assert load_train_config({ENV_ID: cfg.to_block()}) == cfg
    # The LeakNet PPO config but for the algorithm and its LSTM.
    ppo = load_train_config(CONFIGS / "ppo_leaknet.yaml")
    assert cfg.hyperparams == ppo.hyperparams and cfg.env_kwargs == ppo.env_kwargs


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["policy_kwargs.lstm_hidden_size=8"], "lstm_hidden_size is an LSTM setting"),
        ([*RECURRENT, "policy_kwargs.lstm_hidden_size=0"], "lstm_hidden_size"),
        ([*RECURRENT, "policy_kwargs.shared_lstm=true"], "enable_critic_lstm: false"),
        (["algo=recurrent_ppo"], "MlpPolicy' is not a policy of recurrent_ppo"),
        (["policy_kwargs.n_lstm_layers=2"], "n_lstm_layers is an LSTM setting"),
    ],
)
def test_recurrent_config_errors_name_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_train_config(CONFIGS / "tiny.yaml", overrides)


@pytest.fixture(scope="module")
def lstm_model():
    from sb3_contrib import RecurrentPPO

    import torch

    model = RecurrentPPO("MlpLstmPolicy", "Pendulum-v1", n_steps=16, batch_size=16, seed=0, device="cpu")
    with torch.no_grad():  # a fresh action head is near zero (gain 0.01): make the LSTM's output show
        model.policy.action_net.weight.normal_(0.0, 1.0, generator=torch.Generator().manual_seed(0))
    return model


def _by_hand(model, observations, starts):
    """SB3's own recurrent loop: the state handed back every call, episode starts marked."""
    state, out = None, []
    for obs, start in zip(observations, starts):
        actions, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        out.append(actions)
    return np.array(out)


def test_model_step_carries_the_lstm_state_and_resets_it_at_episode_starts(lstm_model):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, 3, 3)).astype(np.float32)  # 6 decisions of 3 robots
    starts = np.zeros((6, 3), dtype=bool)
    starts[0] = True
    starts[3, 1] = True  # robot 1 starts a new episode at decision 3
    step = ModelStep(lstm_model)
    assert step.recurrent and is_recurrent(lstm_model)
    got = np.array([step(o, s) for o, s in zip(obs, starts)])
    np.testing.assert_allclose(got, _by_hand(lstm_model, obs, starts), rtol=1e-5, atol=1e-6)
    # The state matters (a memoryless run differs), and a reset row forgets its past: robot 1
    # from decision 3 acts as a fresh robot seeing the same observations would.
    fresh = np.array([ModelStep(lstm_model)(o[None], None)[0] for o in obs[:, 1]])
    assert np.abs(got[1:3, 1] - fresh[1:3]).max() > 1e-3
    np.testing.assert_allclose(
        got[3:, 1],
        _by_hand(lstm_model, obs[3:, 1:2], starts[3:, 1:2] | (np.arange(3) == 0)[:, None])[:, 0],
        rtol=1e-5,
        atol=1e-6,
    )
    # A batch of another size is new episodes; the first call starts from zero states.
    again = ModelStep(lstm_model)
    again(obs[0], starts[0])
    np.testing.assert_allclose(
        again(obs[0, :2], None), _by_hand(lstm_model, obs[:1, :2], [[True, True]])[0], rtol=1e-5, atol=1e-6
    )


def test_model_step_of_a_feed_forward_model_is_its_predict():
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16, seed=0, device="cpu")
    step = ModelStep(model)
    obs = np.ones((2, 3), dtype=np.float32)
    assert not step.recurrent
    np.testing.assert_array_equal(step(obs, None), model.predict(obs, deterministic=True)[0])


# -- a tiny recurrent residual run, end to end ----------------------------------------
@pytest.fixture(scope="module")
def tiny_recurrent(tmp_path_factory):
    from leakgym_agents.speed.training import train_policy

    out = tmp_path_factory.mktemp("recurrent")
    overrides = [*RECURRENT, "residual=true", "policy_kwargs.lstm_hidden_size=8", "eval_freq=0", "save_freq=0"]
    return out, train_policy(CONFIGS / "tiny.yaml", out, overrides=overrides, progress=False)


def _sb3_returns(path, config, detector, seeds):
    """Reference: SB3's ``evaluate_policy`` (its own LSTM-state loop) on the SB3 adapter with the
    residual wrapper and frozen VecNormalize statistics, one episode per sub-env."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecNormalize

    from leakgym.sb3 import PipeInspectionSB3VecEnv
    from leakgym_agents.speed.baselines import HeuristicPolicy
    from leakgym_agents.speed.checkpoint import load_model, read_meta, restore_normalization
    from leakgym_agents.speed.residual import ResidualVecEnv

    meta = read_meta(path)
    n = len(seeds)
    env = PipeInspectionSB3VecEnv(n, config=config, detector=detector, seed=int(seeds[0]))
    env = VecNormalize(ResidualVecEnv(env, HeuristicPolicy(config)), training=False, norm_reward=False)
    restore_normalization(env, meta["normalization"])
    model, _ = load_model(path, env.observation_space)
    returns, _ = evaluate_policy(
        model, env, n_eval_episodes=n, deterministic=True, return_episode_rewards=True, warn=False
    )
    return sorted(returns)


@pytest.mark.slow
def test_tiny_recurrent_run_plays_as_sb3_evaluates_it_in_evaluate_and_benchmark(tiny_recurrent, tmp_path):
    from leakgym.benchmark.protocol import BenchmarkProtocol, read_row
    from leakgym.envs.build import env_detector
    from leakgym.envs.config import build_config
    from leakgym_agents.benchmark_cli import main as benchmark_main
    from leakgym_agents.speed.checkpoint import read_meta
    from leakgym_agents.speed.cli import evaluate_main

    out, final = tiny_recurrent
    meta = read_meta(final)
    assert (meta["algo"], meta["policy"], meta["residual"]) == ("recurrent_ppo", "MlpLstmPolicy", True)
    # train.py evaluate: the run's own config and detector.
    assert evaluate_main(["--policy", str(out), "--episodes", "3", "--seed", "40", "--no-progress"]) == 0
    (report,) = out.glob("eval_40_3/evaluation.json")
    report = json.loads(report.read_text())
    assert "RECURRENT_PPO" in report["policies"] and report["policy"] == str(final)
    config = build_config(meta["env_config"])
    detector = env_detector(meta["detector"], config)
    reference = _sb3_returns(final, config, detector, np.arange(40, 43))
    from leakgym_agents.speed.rollout import run_episodes
    from leakgym_agents.speed.trained_policy import trained_policy

    policy, _ = trained_policy(final, config, detector)
    results, _ = run_episodes(config, detector, policy, np.arange(40, 43))
    assert sorted(results.episode_return.tolist()) == pytest.approx(reference)
    mean = report["policies"]["RECURRENT_PPO"]["return"]
    assert mean.get("mean", mean.get("value")) == pytest.approx(np.mean(reference))
    # train.py benchmark: a row on the protocol's sections, as SB3 plays them.
    args = ["--policy", str(out), "--sections", "2", "--detector", "matched_filter", "--no-progress"]
    assert benchmark_main([*args, "--out", str(tmp_path)]) == 0
    row = read_row(tmp_path / "recurrent-ppo-residual-seed0.json")
    protocol = BenchmarkProtocol(sections=2, detector="matched_filter")
    pconfig = protocol.config()
    expected = _sb3_returns(final, pconfig, env_detector("matched_filter", pconfig), protocol.seeds)
    assert sorted(row["episodes"]["return"]) == pytest.approx(expected)
    assert row["details"]["algo"] == "recurrent_ppo"
