"""The stable-baselines3 adapter: VecEnv contract, equivalence with the single env, PPO."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from leakgym.envs.pipe_inspection import PipeInspectionEnv
from leakgym.sb3 import PipeInspectionSB3VecEnv

from conftest import SMALL, EnergyDetector


def make(n, **overrides):
    return PipeInspectionSB3VecEnv(n, **{**SMALL, **overrides}, detector=EnergyDetector())


def test_terminal_observation_and_time_limit_on_done_envs_only():
    venv = make(4, episode={"max_time_s": 4.0})
    venv.seed(3)
    venv.reset()
    commands = np.array([[1.0], [1.0], [0.05], [0.05]], dtype=np.float32)
    seen = {"terminated": False, "truncated": False}
    for _ in range(260):
        obs, rewards, dones, infos = venv.step(commands)
        assert rewards.dtype == np.float32 and dones.dtype == bool and len(infos) == 4
        for i, info in enumerate(infos):
            if dones[i]:
                assert venv.observation_space.contains(info["terminal_observation"])
                assert not np.array_equal(info["terminal_observation"], obs[i])  # obs is the reset one
                seen["truncated" if info["TimeLimit.truncated"] else "terminated"] = True
                assert info["episode"]["l"] > 0
            else:
                assert "terminal_observation" not in info and "TimeLimit.truncated" not in info
    assert seen == {"terminated": True, "truncated": True}


def test_adapter_episode_equals_single_env_episode():
    actions = np.clip(np.random.default_rng(0).normal(0.5, 0.5, size=(200, 2, 1)), -1, 1).astype(np.float32)
    venv = make(2)
    venv.seed(40)
    obs = venv.reset()
    singles = [PipeInspectionEnv(**SMALL, detector=EnergyDetector()) for _ in range(2)]
    ref = [env.reset(seed=40 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(ref))
    for a in actions:
        obs, rewards, dones, infos = venv.step(a)
        for i, env in enumerate(singles):
            o, r, terminated, truncated, _ = env.step(a[i])
            assert dones[i] == (terminated or truncated)
            assert rewards[i] == np.float32(r)
            if dones[i]:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == (truncated and not terminated)
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[i], o)


def test_attribute_and_method_lists_have_length_n():
    venv = make(3)
    venv.reset()
    assert venv.get_attr("config") == [venv.config] * 3
    assert len(venv.get_attr("render_mode", indices=[0, 2])) == 2
    assert venv.env_is_wrapped(object) == [False] * 3
    frames = venv.env_method("render", indices=[1])
    assert len(frames) == 1 and frames[0].dtype == np.uint8
    with pytest.raises(AttributeError, match="config"):
        venv.set_attr("config", None)
    with pytest.raises(TypeError, match="seed"):
        venv.seed("1")


@pytest.mark.slow
def test_short_ppo_run_learns_without_warnings():
    """Only the time cost counts on a short, feature-free section, so the best policy is
    full speed ahead; a few thousand PPO steps must raise the mean command clearly."""
    from stable_baselines3 import PPO

    kwargs = dict(
        scenario={
            "section_length": 2.0,
            "start_margin": 0.2,
            "joints": False,
            "deposits": False,
            "leak_count_range": [0, 0],
        },
        reward={"time_cost_per_s": 2.0, "false_alarm_penalty": 0.0},
        episode={"max_time_s": 8.0},
    )
    venv = PipeInspectionSB3VecEnv(16, **kwargs, detector=EnergyDetector(), seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=256, learning_rate=1e-3, seed=0, device="cpu")
        obs = venv.reset()
        before = float(model.predict(obs, deterministic=True)[0].mean())
        model.learn(total_timesteps=12_288)
        after = float(model.predict(venv.reset(), deterministic=True)[0].mean())
    assert after > before + 0.3 and after > 0.5
