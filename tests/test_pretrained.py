"""The trained models shipped in the package: pinned by the manifest, free of pickled training
state, loadable by leakgym and by plain stable-baselines3, recording their detector, and the
shipped policy beats the worst constant speed (a cheap guard, not the policy's target)."""

from __future__ import annotations

import json
import shutil
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from leakgym_agents.speed.checkpoint import _pickled_fields, load_model, read_meta
from leakgym_agents.speed.evaluation import evaluate_policies
from leakgym_agents.speed.residual import augmented_space
from leakgym_agents.speed.trained_policy import model_hashes

import leakgym  # noqa: F401  (registers the environments)
from leakgym.envs.registry import IMPLEMENTATION_OPTIONS, RECOMMENDED_ENV_ID
from leakgym.io.errors import CheckpointError
from leakgym.io.integrity import sha256_file
from leakgym.learned.detector import TorchDetector
from leakgym.shipped import PRETRAINED, pretrained_dir, pretrained_path, read_pretrained_manifest, verify_pretrained


def _make(env_id, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the shipped models use the recommended id
        return gym.make(env_id, **kwargs)


def test_the_package_ships_one_leaknet_and_one_policy_each_pinned_by_the_manifest():
    files = sorted(p.name for p in pretrained_dir().iterdir() if p.suffix in (".pt", ".zip"))
    assert files == sorted(PRETRAINED.values())
    manifest = read_pretrained_manifest()
    assert sorted(manifest["files"]) == files
    for name, entry in manifest["files"].items():
        assert entry["sha256"] == sha256_file(pretrained_dir() / name)
        assert entry["bytes"] == (pretrained_dir() / name).stat().st_size
        assert entry["env_id"] == RECOMMENDED_ENV_ID
        assert set(entry["implementation_options"]) == set(IMPLEMENTATION_OPTIONS)
        assert {"commit", "config", "results"} <= set(entry["card"])
    assert manifest["files"]["ppo.zip"]["detector_sha256"] == manifest["files"]["leaknet.pt"]["sha256"]


def test_a_shipped_file_that_does_not_match_its_manifest_is_refused_by_name(tmp_path):
    for name in ("leaknet.pt", "manifest.json"):
        shutil.copy(pretrained_dir() / name, tmp_path / name)
    damaged = tmp_path / "leaknet.pt"
    verify_pretrained(damaged)
    blob = bytearray(damaged.read_bytes())
    blob[-100] ^= 0xFF
    damaged.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match=r"leaknet\.pt.*SHA-256 .* manifest pins"):
        verify_pretrained(damaged)
    other = tmp_path / "other.pt"
    shutil.copy(pretrained_dir() / "leaknet.pt", other)
    with pytest.raises(CheckpointError, match=r"other\.pt.* has no entry"):
        verify_pretrained(other)


def test_shipped_classifier_is_the_pretrained_detector():
    entry = read_pretrained_manifest()["files"]["leaknet.pt"]
    env = _make(entry["env_id"], detector="pretrained")
    detector = env.unwrapped.detector
    assert isinstance(detector, TorchDetector)
    assert detector.window_samples > 0 and np.isfinite(detector.threshold) and detector.threshold > 0
    assert detector.threshold == pytest.approx(entry["threshold"])
    obs, _ = env.reset(seed=3)
    for _ in range(50):
        obs, *_ = env.step(np.array([0.5], dtype=np.float32))
    assert env.observation_space.contains(obs)


def test_shipped_policy_loads_with_the_environments_spaces_and_records_its_detector():
    path = pretrained_path("policy")
    meta = read_meta(path)
    assert meta.get("detector") == "pretrained"
    assert meta["detector_sha256"] == sha256_file(pretrained_path("classifier"))
    assert meta["format"] == "leakgym.policy/2" and meta["provenance"]["env_id"] == meta["env_id"]
    env = _make(meta["env_id"], detector="pretrained")
    space = augmented_space(env.observation_space) if meta.get("residual") else env.observation_space
    model, _ = load_model(path, space)
    assert model.action_space.shape == env.action_space.shape == (1,)
    assert model.observation_space.shape == space.shape


def test_shipped_policy_carries_only_the_pickles_plain_sb3_needs_and_loads_with_plain_ppo_load():
    from stable_baselines3 import PPO

    path = pretrained_path("policy")
    assert sorted(_pickled_fields(path.read_bytes())) == ["action_space", "observation_space", "policy_class"]
    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
    assert isinstance(data["policy_kwargs"], dict) and ":serialized:" not in data["policy_kwargs"]
    for key in ("_last_obs", "ep_info_buffer", "rollout_buffer_class"):
        assert data[key] is None
    plain = PPO.load(path, device="cpu")
    ours, _ = load_model(path, plain.observation_space)
    obs = plain.observation_space.sample()
    np.testing.assert_array_equal(plain.predict(obs, deterministic=True)[0], ours.predict(obs, deterministic=True)[0])


def test_a_policy_run_with_another_detector_is_flagged_naming_both_hashes(tmp_path):
    path = pretrained_path("policy")
    meta = read_meta(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same = model_hashes(path, meta, "pretrained")
    assert same["detector_sha256"] == same["recorded_detector_sha256"] == meta["detector_sha256"]
    other = tmp_path / "other.pt"
    blob = bytearray(pretrained_path("classifier").read_bytes())
    other.write_bytes(bytes(blob) + b"")  # same bytes, other file: not flagged
    assert model_hashes(path, meta, str(other))["detector_sha256"] == meta["detector_sha256"]
    from leakgym.learned.checkpoint import read_checkpoint, save_checkpoint

    data = read_checkpoint(pretrained_path("classifier"))
    data["detector"] = {**data["detector"], "threshold": data["detector"]["threshold"] * 1.01}
    save_checkpoint(other, data)
    with pytest.warns(UserWarning, match=rf"{meta['detector_sha256']}.*{sha256_file(other)}.*other\.pt"):
        model_hashes(path, meta, str(other))
    with pytest.warns(UserWarning, match="no detector file"):
        model_hashes(path, meta, "matched_filter")


@pytest.mark.slow
def test_the_ship_tool_reships_the_shipped_models_to_the_same_pins(tmp_path):
    """Shipping the shipped files again (into another folder) strips nothing more and pins the
    same bytes: the mechanism is a fixed point."""
    from leakgym_agents.ship import ship_classifier, ship_policy

    ship_classifier(pretrained_path("classifier"), tmp_path, card={"config": "c"})
    ship_policy(pretrained_path("policy"), tmp_path, card={"config": "p"})
    ours, theirs = read_pretrained_manifest(tmp_path)["files"], read_pretrained_manifest()["files"]
    assert ours["leaknet.pt"]["sha256"] == theirs["leaknet.pt"]["sha256"]
    assert ours["ppo.zip"]["sha256"] == theirs["ppo.zip"]["sha256"]
    assert ours["ppo.zip"]["detector_sha256"] == theirs["leaknet.pt"]["sha256"]
    assert read_meta(tmp_path / "ppo.zip") == read_meta(pretrained_path("policy"))
    assert ours["ppo.zip"]["card"]["config"] == "p"


def test_shipped_policy_beats_the_worst_constant_speed(tmp_path):
    report = evaluate_policies("pretrained", 16, 424242, tmp_path, progress=False, commands=(0.2, 1.0))
    policies = report["policies"]
    constants = [p for name, p in policies.items() if name.startswith("constant")]
    worst = min(p["return"]["mean"] for p in constants)
    assert policies["PPO"]["return"]["mean"] > worst
    assert report["policy_sha256"] == sha256_file(pretrained_path("policy"))
    assert report["detector_sha256"] == report["recorded_detector_sha256"] == sha256_file(pretrained_path("classifier"))
    assert report["provenance"]["env_id"] == read_meta(pretrained_path("policy"))["env_id"]
