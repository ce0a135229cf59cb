"""Env ids: the recommended ids raise no warning, deprecated aliases warn once and keep their bits,
every id passes the checkers, and the docs' table of ids is the registry's."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from conftest import SMALL, EnergyDetector
from gymnasium.vector import SyncVectorEnv

import leakgym
from leakgym.envs.registry import ENV_IDS, ENV_TABLE, PAPER_ENV_ID, RECOMMENDED_ENV_ID, env_info
from leakgym.envs.config import build_config
from leakgym.envs import registry
from leakgym.envs.pipe_inspection import PipeInspectionEnv
from leakgym.shipped import config_dir
from leakgym.config.checks import ConfigError


def _make_recording(env_id: str, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id, **kwargs)
    return env, caught


def shipped_env_ids() -> set[str]:
    """Every env id a shipped config uses: the keys of the policy and rl-zoo3 configs, and the
    id of each dataset config's settings version."""
    ids = set()
    for kind in ("policy", "rl_zoo3"):
        for path in (config_dir() / kind).glob("*.yaml"):
            ids |= set(yaml.safe_load(path.read_text()))
    for path in (config_dir() / "dataset").glob("*.yaml"):
        ids.add(registry.env_id_for_version(yaml.safe_load(path.read_text()).get("env_version", "v0")))
    return ids


def readme_block_env_ids() -> set[str]:
    """Every env id named in a fenced code block of the README (any language)."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", text, re.MULTILINE | re.DOTALL)
    return {found for block in blocks for found in re.findall(r"leakgym/[A-Za-z]+-v\d+", block)}


def test_every_env_id_in_the_readmes_code_makes_without_a_deprecation_warning():
    used = readme_block_env_ids()
    assert RECOMMENDED_ENV_ID in used and used <= set(ENV_IDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        for env_id in sorted(used):
            gym.make(env_id, detector=EnergyDetector(), **SMALL).reset(seed=0)


def test_recommended_ids_and_every_shipped_config_id_make_without_any_warning():
    used = shipped_env_ids()
    assert RECOMMENDED_ENV_ID in used and used <= set(ENV_IDS)
    for env_id in sorted(used | {RECOMMENDED_ENV_ID, PAPER_ENV_ID}):
        assert not env_info(env_id).deprecated, env_id
        _, caught = _make_recording(env_id, detector=EnergyDetector(), **SMALL)
        assert [str(w.message) for w in caught] == [], env_id
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            gym.make_vec(env_id, num_envs=2, detector=EnergyDetector(), **SMALL)
        assert [str(w.message) for w in caught] == [], env_id


@pytest.mark.parametrize("env_id", [info.env_id for info in ENV_TABLE if info.deprecated])
def test_a_deprecated_id_warns_once_per_process_naming_its_replacement(env_id, monkeypatch):
    monkeypatch.setattr(registry, "_WARNED", set())
    info = env_info(env_id)
    _, first = _make_recording(env_id, detector=EnergyDetector(), **SMALL)
    ours = [
        w for w in first if issubclass(w.category, DeprecationWarning) and "removed in leakgym 0.3.0" in str(w.message)
    ]
    assert len(ours) == 1 and info.replacement in str(ours[0].message)
    assert ours[0].filename == __file__  # attributed to the caller of gym.make
    _, second = _make_recording(env_id, detector=EnergyDetector(), **SMALL)
    assert not [w for w in second if "removed in leakgym 0.3.0" in str(w.message)]


@pytest.mark.parametrize("env_id", [info.env_id for info in ENV_TABLE if info.deprecated])
def test_a_deprecated_id_is_its_replacement_with_its_options(env_id):
    """Same config, so the same bits: the alias's settings are the recommended id's with the
    implementation options of the table."""
    info = env_info(env_id)
    replacement = env_info(info.replacement)
    alias = build_config(version=info.version)
    assert alias == build_config(version=replacement.version, **info.option_kwargs())
    assert registry.implementation_options(alias) == dict(info.options)
    assert info.task == replacement.task


def test_the_paper_task_and_its_old_name_play_the_same_episodes():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old = gym.make("leakgym/PipeInspection-v0", detector=EnergyDetector(), **SMALL)
    new = gym.make(PAPER_ENV_ID, detector=EnergyDetector(), **SMALL)
    for env in (old, new):
        env.reset(seed=11)
    for k in range(60):
        a = np.array([0.6 if k % 20 < 15 else -0.3], dtype=np.float32)
        for x, y in zip(old.step(a)[:4], new.step(a)[:4]):
            np.testing.assert_array_equal(x, y)


def test_recommended_options_are_the_fastest_and_the_task_is_v1s():
    config = build_config(version="v4")
    assert registry.implementation_options(config) == {
        "episode.batch_invariant": True,
        "noise.normal_generator": "ziggurat",
        "timing.kernel_layout": "robots_innermost",
    }
    plain = {"episode": {"batch_invariant": False}, "noise": {"normal_generator": "box_muller"}}
    assert build_config(version="v1") == build_config(version="v4", timing={"kernel_layout": "per_robot"}, **plain)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_id_passes_the_env_checkers_and_the_vector_checks(env_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    kwargs = {**SMALL, "detector": EnergyDetector()}
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped, warn=True)
    native = gym.make_vec(env_id, num_envs=3, **kwargs)
    reference_kwargs = dict(gym.spec(env_id).kwargs)
    reference_kwargs.pop("deprecated_id", None)
    reference = SyncVectorEnv([lambda: PipeInspectionEnv(**kwargs, **reference_kwargs) for _ in range(3)])
    assert native.single_observation_space == env.observation_space
    assert native.single_action_space == env.action_space
    obs_n, _ = native.reset(seed=7)
    obs_r, _ = reference.reset(seed=7)
    np.testing.assert_array_equal(obs_n, obs_r)
    assert native.observation_space.contains(obs_n)
    actions = np.random.default_rng(0).uniform(-0.4, 1.0, size=(25, 3, 1)).astype(np.float32)
    for a in actions:
        out_n, out_r = native.step(a), reference.step(a)
        for x, y in zip(out_n[:4], out_r[:4]):
            np.testing.assert_array_equal(x, y)
        assert native.observation_space.contains(out_n[0])


def test_the_docstring_lists_every_id_as_the_table_does():
    doc = PipeInspectionEnv.__doc__
    assert "## Version History" in doc
    table = registry.table_markdown()
    assert "\n".join(line.strip() for line in table.splitlines()) in "\n".join(
        line.strip() for line in doc.splitlines()
    )
    for info in ENV_TABLE:
        assert info.status in ("recommended", "kept for reproducibility")
        assert info.env_id in doc


def test_unknown_ids_are_refused_by_name():
    with pytest.raises(ConfigError, match="leakgym/PipeInspection-v9"):
        env_info("leakgym/PipeInspection-v9")
    assert leakgym.envs.ENV_TABLE is ENV_TABLE


def test_the_quickstart_and_tiny_profile_env_creation_meets_no_deprecation_warning():
    """What the README's commands build: each profile's policy env id and dataset settings, the
    tiny profile's env itself and the inspect command's default, all under
    ``simplefilter("error")``; the v0 profile reruns the paper's task under its new name."""
    from leakgym_agents.pipeline import PROFILES
    from leakgym_agents.speed.config import load_train_config

    from leakgym.datasets.config import dataset_config
    from leakgym.envs.config import LATEST_VERSION

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for profile in PROFILES.values():
            train = load_train_config(config_dir() / profile.policy)
            assert not env_info(train.env_id).deprecated, profile.policy
            dataset = dataset_config(config_dir() / profile.dataset)
            assert not env_info(registry.env_id_for_version(dataset.env_version)).deprecated, profile.dataset
        tiny = load_train_config(config_dir() / PROFILES["tiny"].policy)
        env = gym.make(tiny.env_id, detector=EnergyDetector(), **SMALL)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert registry.env_id_for_version(LATEST_VERSION) == RECOMMENDED_ENV_ID  # train.py inspect's default
