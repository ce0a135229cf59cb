"""Speed-policy training: strict rl-zoo3-style configs, overrides, and self-contained checkpoints."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

import leakgym
from leakgym_agents.speed import checkpoint
from leakgym.io.errors import CheckpointError
from leakgym_agents.speed.checkpoint import ObservationNormalizer, load_model, read_meta
from leakgym_agents.speed.config import ENV_ID, ENV_NAME, PPOParams, SACParams, TrainConfig, load_train_config
from leakgym.config.overrides import parse_override
from leakgym_agents.speed.training import train_policy
from leakgym.envs.layout import SCALAR_FEATURES
from leakgym.config.checks import ConfigError

from conftest import QuietDetector

CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "policy"


@pytest.mark.parametrize("name, algo", [("ppo", "ppo"), ("sac", "sac"), ("small", "ppo"), ("tiny", "ppo")])
def test_shipped_configs_load(name, algo):
    cfg = load_train_config(CONFIGS / f"{name}.yaml")
    assert isinstance(cfg, TrainConfig) and cfg.algo == algo
    assert isinstance(cfg.hyperparams, PPOParams if algo == "ppo" else SACParams)
    assert cfg.n_timesteps > 0 and cfg.n_envs >= 1


def test_overrides_are_applied_with_yaml_types():
    cfg = load_train_config(
        CONFIGS / "ppo.yaml",
        [
            "n_timesteps=200000",
            "policy_kwargs.net_arch=[8, 8]",
            "learning_rate=1e-3",
            "env_kwargs.reward.time_cost_per_s=0.5",
            "normalize=false",
            "gamma=0.99",
        ],
    )
    assert cfg.n_timesteps == 200000
    assert cfg.policy_kwargs.net_arch == (8, 8)
    assert cfg.hyperparams.learning_rate == pytest.approx(1e-3)
    assert cfg.hyperparams.gamma == pytest.approx(0.99)
    assert cfg.env_kwargs["reward"] == {"time_cost_per_s": 0.5}
    assert cfg.normalize.enabled is False
    assert parse_override("env_kwargs.detector=runs/x/best.pt") == (["env_kwargs", "detector"], "runs/x/best.pt")


def test_resolved_block_round_trips():
    cfg = load_train_config(CONFIGS / "sac.yaml", ["ent_coef=0.05", "buffer_size=5000"])
    again = load_train_config({ENV_ID: cfg.to_block()})
    assert again == cfg


@pytest.mark.parametrize(
    "overrides, field",
    [
        (["n_timestep=5"], "n_timestep"),
        (["buffer_size=1000"], "buffer_size"),  # a SAC key in a PPO config
        (["n_envs=four"], "n_envs"),
        (["gamma=1.5"], "gamma"),
        (["batch_size=100000"], "batch_size"),
        (["policy_kwargs.activation_fn=sigmoid"], "activation_fn"),
        (["policy_kwargs.depth=3"], "policy_kwargs.depth"),
        (["env_kwargs.rewards.time_cost_per_s=1"], "rewards"),
        (["env_kwargs.reward.found=3"], "reward.found"),
        (["env_kwargs.reward.found_reward=-3"], "found_reward"),
        (["env_kwargs.detector=fancy"], "detector"),
        (["algo=dqn"], "algo"),
        (["normalize=3"], "normalize"),
        (["initial_command=2"], "initial_command"),
        (["n_timesteps.value=3"], "n_timesteps"),
        (["n_timesteps"], "key=value"),
    ],
)
def test_config_errors_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_train_config(CONFIGS / "ppo.yaml", overrides)


def test_config_must_be_keyed_by_env_id(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("CartPole-v1:\n  n_envs: 2\n")
    with pytest.raises(ConfigError, match="CartPole-v1"):
        load_train_config(path)
    with pytest.raises(ConfigError, match="does not exist"):
        load_train_config(tmp_path / "missing.yaml")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_run")
    final = train_policy(CONFIGS / "tiny.yaml", out, progress=False, overrides=["eval_freq=0", "save_freq=0"])
    return out, final


def _obs_space(meta, delta=0):
    n = meta["observation_shape"][0] + delta
    return spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)


def test_checkpoint_carries_metadata_and_its_normalisation(tiny_run):
    out, final = tiny_run
    assert final == out / f"{ENV_NAME}.zip"
    meta = read_meta(final)
    assert meta["leakgym_version"] == leakgym.__version__
    assert meta["format"] == "leakgym.policy/2" and meta["provenance"]["env_id"] == meta["env_id"]
    assert set(meta["provenance"]) == {"leakgym_version", "env_id", "implementation_options", "physics_digest"}
    # The tiny run is on v4, whose observation (configs/env/v1.yaml) is the scalar features only:
    # the v0 features, a score history of 3 bins each side and the pass counts.
    history = [f"score_history_{k:+d}" for k in range(-3, 4)]
    expected = [*SCALAR_FEATURES, *history, "passes_behind", "passes_ahead"]
    assert meta["env_id"] == "leakgym/PipeInspection-v4" and not meta["residual"]
    assert meta["scalar_features"] == expected and meta["observation_shape"] == [len(expected)]
    assert meta["num_timesteps"] == 2048 and meta["status"] == "completed"
    model, meta = load_model(final, _obs_space(meta))
    # The stored statistics reproduce SB3's VecNormalize transform.
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    space = _obs_space(meta)
    dummy = DummyVecEnv([lambda: gym.make(meta["env_id"], detector=QuietDetector())])
    vec = VecNormalize(dummy, training=False)
    checkpoint.restore_normalization(vec, meta["normalization"])
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, space.shape[0])).astype(np.float32)
    np.testing.assert_allclose(ObservationNormalizer(meta["normalization"])(obs), vec.normalize_obs(obs), rtol=1e-6)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (5, 1) and np.all(np.abs(actions) <= 1.0)


def _rewrite_meta(src: Path, dst: Path, **changes) -> None:
    with zipfile.ZipFile(src) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data[checkpoint.META_KEY].update(changes)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as archive:
        for name, blob in entries.items():
            archive.writestr(name, blob)


def test_mismatched_or_corrupt_checkpoints_are_refused(tiny_run, tmp_path):
    out, final = tiny_run
    meta = read_meta(final)
    with pytest.raises(CheckpointError, match="shape"):
        load_model(final, _obs_space(meta, delta=4))
    old = tmp_path / "old.zip"
    _rewrite_meta(final, old, leakgym_version="0.0.1")
    load_model(old, _obs_space(meta))  # another package version: the format decides
    _rewrite_meta(final, old, format="leakgym.policy/9", format_version=9, format_compatible=[9, 9])
    with pytest.raises(CheckpointError, match="format leakgym.policy/9"):
        load_model(old, _obs_space(meta))
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(final.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="not a zip"):
        load_model(truncated, _obs_space(meta))
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "none.zip", _obs_space(meta))
    # A stable-baselines3 zip not written by leakgym.
    from stable_baselines3 import PPO

    foreign = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64)
    buffer = io.BytesIO()
    foreign.save(buffer)
    other = tmp_path / "foreign.zip"
    other.write_bytes(buffer.getvalue())
    with pytest.raises(CheckpointError, match="no leakgym metadata"):
        load_model(other, _obs_space(meta))


def test_loading_never_unpickles(tiny_run, monkeypatch):
    import cloudpickle

    def refuse(*args, **kwargs):
        raise AssertionError("cloudpickle.loads called while loading a policy")

    monkeypatch.setattr(cloudpickle, "loads", refuse)
    out, final = tiny_run
    model, _ = load_model(final, _obs_space(read_meta(final)))
    assert model.num_timesteps == 2048


def test_sac_trains_and_reloads(tmp_path):
    final = train_policy(
        CONFIGS / "sac.yaml",
        tmp_path / "sac",
        progress=False,
        overrides=[
            "n_envs=2",
            "n_timesteps=256",
            "learning_starts=128",
            "buffer_size=1000",
            "batch_size=32",
            "eval_freq=0",
            "save_freq=0",
            "policy_kwargs.net_arch=[16]",
            "env_kwargs.detector={kind: matched_filter, calibration_samples: 6000, speed_bins: 6}",
            "env_kwargs.scenario={section_length: 4.0, joint_spacing: 2.0, start_margin: 0.5, min_feature_gap: 0.3}",
            "env_kwargs.episode.max_time_s=4.0",
        ],
    )
    meta = read_meta(final)
    assert meta["algo"] == "sac" and meta["num_timesteps"] == 256
    model, _ = load_model(final, _obs_space(meta))
    actions, _ = model.predict(np.zeros((3, meta["observation_shape"][0]), dtype=np.float32), deterministic=True)
    assert actions.shape == (3, 1) and np.all(np.abs(actions) <= 1.0)


def test_pretraining_clones_the_heuristic(tmp_path):
    from leakgym_agents.speed.baselines import HeuristicParams, HeuristicPolicy
    from leakgym_agents.speed.trained_policy import SB3Policy
    from leakgym_agents.speed.rollout import run_episodes

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config

    final = train_policy(
        CONFIGS / "tiny.yaml",
        tmp_path / "bc",
        progress=False,
        overrides=[
            # v4 decides every 0.06 s: 32 sections give about 4000 demonstrations (6 were too few to generalise)
            "pretrain_episodes=32",
            "pretrain_epochs=40",
            "n_timesteps=1",
            "eval_freq=0",
            "save_freq=0",
            "policy_kwargs.net_arch=[64, 64]",
            "learning_rate=1e-6",
        ],
    )
    model, meta = load_model(final, _obs_space(read_meta(final)))
    config = build_config(meta["env_config"])
    detector = make_detector(meta["detector"], config.simulator)
    clone = SB3Policy(model, ObservationNormalizer(meta["normalization"]), "bc")
    teacher = HeuristicPolicy(config, HeuristicParams(rechecks=False))  # the teacher pretraining clones
    gaps = []

    def compare(obs, actions, reward, active, done):
        mine, _ = clone.predict(obs)
        gaps.append(np.abs(mine[active, 0] - np.asarray(actions)[active]))

    # Unseen sections, driven by the teacher: the clone's commands follow the teacher's.
    run_episodes(config, detector, teacher, range(7000, 7004), on_step=compare)
    gaps = np.concatenate(gaps)
    assert np.median(gaps) < 0.05 and np.mean(gaps) < 0.15
