"""The trained models shipped in the package load, fit the environment's spaces, and the
shipped policy beats the worst constant speed (a cheap guard, not the policy's target)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np

import leakgym  # noqa: F401  (registers the environments)
from leakgym.learned.detector import TorchDetector
from leakgym.shipped import pretrained_path
from leakgym_agents.speed.checkpoint import load_model, read_meta
from leakgym_agents.speed.evaluation import evaluate_policies
from leakgym_agents.speed.residual import augmented_space


def test_shipped_classifier_is_the_pretrained_detector_of_v1():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = gym.make("leakgym/PipeInspection-v1", detector="pretrained")
    detector = env.unwrapped.detector
    assert isinstance(detector, TorchDetector)
    assert detector.window_samples > 0 and np.isfinite(detector.threshold) and detector.threshold > 0
    obs, _ = env.reset(seed=3)
    for _ in range(50):
        obs, *_ = env.step(np.array([0.5], dtype=np.float32))
    assert env.observation_space.contains(obs)


def test_shipped_policy_loads_with_the_environments_spaces():
    path = pretrained_path("policy")
    meta = read_meta(path)
    assert meta["env_id"] == "leakgym/PipeInspection-v1" and meta.get("detector") == "pretrained"
    env = gym.make("leakgym/PipeInspection-v1", detector="pretrained")
    space = augmented_space(env.observation_space) if meta.get("residual") else env.observation_space
    model, _ = load_model(path, space)
    assert model.action_space.shape == env.action_space.shape == (1,)
    assert model.observation_space.shape == space.shape


def test_shipped_policy_beats_the_worst_constant_speed(tmp_path):
    report = evaluate_policies("pretrained", 16, 424242, tmp_path, progress=False, commands=(0.2, 1.0))
    policies = report["policies"]
    constants = [p for name, p in policies.items() if name.startswith("constant")]
    worst = min(p["return"]["mean"] for p in constants)
    assert policies["PPO"]["return"]["mean"] > worst
