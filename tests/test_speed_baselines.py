"""Speed baselines: observation layout, constant speeds, the heuristic's rules, and that the
environment rewards the heuristic's adaptivity over the worst constant speed."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import QuietDetector
from leakgym_agents.speed.baselines import (
    ConstantSpeedPolicy,
    HeuristicParams,
    HeuristicPolicy,
    baseline_policies,
    constant_speed_grid,
    feature_index,
)
from leakgym_agents.speed.rollout import run_episodes

from leakgym.benchmark.rollout import seed_rngs
from leakgym.config.checks import ConfigError
from leakgym.detectors.factory import make_detector
from leakgym.envs.config import build_config
from leakgym.envs.core import InspectionCore
from leakgym.envs.layout import SCALAR_FEATURES


def _blank(config, n=1, **features):
    """Observations of ``n`` robots with the named scalar features set."""
    index = feature_index(config.observation.window_samples)
    obs = np.zeros((n, 2 * config.observation.window_samples + len(SCALAR_FEATURES)), dtype=np.float32)
    for name, value in features.items():
        obs[:, index[name]] = value
    return obs


def test_feature_index_matches_core_observation():
    config = build_config(None, observation={"window_samples": 40})
    core = InspectionCore(2, config, QuietDetector())
    core.reset_rows(np.arange(2), seed_rngs([3, 4]))
    for _ in range(60):
        core.step(np.array([0.5, 0.8]))
    obs = core.observe()
    index = feature_index(40)
    np.testing.assert_allclose(obs[:, index["progress"]], core.sim.position / core.sim.section_length, rtol=1e-6)
    np.testing.assert_allclose(obs[:, index["speed"]], core.sim.speed / config.robot.max_speed, rtol=1e-6)
    np.testing.assert_allclose(obs[:, index["last_command"]], [0.5, 0.8], rtol=1e-6)
    assert max(index.values()) == obs.shape[1] - 1


def test_constant_speed_policy_and_validation():
    policy = ConstantSpeedPolicy(0.5, 1.3)
    actions, state = policy.predict(np.zeros((3, 10)))
    assert state is None and actions.shape == (3, 1) and actions.dtype == np.float32
    assert np.all(actions == 0.5) and policy.speed == pytest.approx(0.65)
    assert policy.name == "constant 0.65 m/s"
    for bad in (0.0, 1.5, -0.2, float("nan")):
        with pytest.raises(ConfigError, match="command"):
            ConstantSpeedPolicy(bad, 1.3)
    config = build_config(None)
    grid = constant_speed_grid(config, (0.2, 0.4))
    assert [p.speed for p in grid] == pytest.approx([0.26, 0.52])
    assert [p.name for p in baseline_policies(config, (0.2,))] == ["constant 0.26 m/s", "heuristic"]


def test_heuristic_params_validation_names_field():
    with pytest.raises(ConfigError, match="HeuristicParams.reverse_command"):
        HeuristicParams(reverse_command=0.3)
    with pytest.raises(ConfigError, match="HeuristicParams.joint_command"):
        HeuristicParams(joint_command=0.0)
    with pytest.raises(ConfigError, match="HeuristicParams.backup_m"):
        HeuristicParams(backup_m=-1.0)


def test_heuristic_slows_within_the_joint_zone():
    config = build_config(None)
    params = HeuristicParams()
    policy = HeuristicPolicy(config, params)
    spacing = config.scenario.joint_spacing
    # Robot 0: 0.5 m before a joint; robot 1: 0.5 m past one; robot 2: 3 m from both.
    obs = _blank(config, 3, progress=0.5)
    obs[:, feature_index(config.observation.window_samples)["next_joint_distance"]] = [0.5 / spacing, 1, 3 / spacing]
    obs[:, feature_index(config.observation.window_samples)["last_joint_distance"]] = [1, 0.5 / spacing, 3 / spacing]
    actions, _ = policy.predict(obs, episode_start=np.ones(3, dtype=bool))
    np.testing.assert_allclose(actions[:, 0], [params.joint_command, params.joint_command, params.cruise_command])


def _driver(config, policy, p):
    """Feed the policy observations of one robot on open pipe at the given position."""
    length = config.scenario.section_length

    def act(position, score=0.0, speed=p.cruise_command, start=False):
        obs = _blank(
            config,
            1,
            progress=position / length,
            detector_score=score,
            speed=speed,
            next_joint_distance=1.0,
            last_joint_distance=1.0,
        )
        return round(float(policy.predict(obs, episode_start=np.array([start]))[0][0, 0]), 5)

    return act


def _settle(act, x, steps=12, dx=0.02):
    for _ in range(steps):
        x += dx
        act(x)
    return x


def test_heuristic_rechecks_a_sub_threshold_response_once():
    config = build_config(None)
    p = HeuristicParams(recheck_min_score=0.6)
    act = _driver(config, HeuristicPolicy(config, p), p)
    assert act(10.0, start=True) == p.cruise_command
    spot = _settle(act, 10.0)
    assert act(spot, score=0.8) == p.cruise_command  # a sub-threshold response: keep going ...
    assert act(spot + p.decision_m / 2) == p.cruise_command  # ... until decision_m past it,
    assert act(spot + p.decision_m + 0.01) == p.reverse_command  # then back up,
    assert act(spot - p.backup_m + 0.01, speed=-0.5) == p.reverse_command
    assert act(spot - p.backup_m - 0.01, speed=-0.1) == p.recheck_command  # pass it again slowly,
    x = spot + p.pass_m + 0.01
    assert act(x, speed=p.recheck_command) == p.cruise_command  # and cruise on.
    # A second response within exclusion_m of the spot is not re-checked again.
    x = _settle(act, x, dx=0.01)
    assert x - spot < p.exclusion_m
    act(x, score=0.8)
    assert act(x + p.decision_m + 0.01) == p.cruise_command
    # Farther on, a new sub-threshold response is.
    y = _settle(act, x + 1.0)
    act(y, score=0.7)
    assert act(y + p.decision_m + 0.01) == p.reverse_command


def test_heuristic_does_not_recheck_alarms_or_weak_responses():
    config = build_config(None)
    p = HeuristicParams()
    for score in (1.2, 0.5 * p.recheck_min_score):
        act = _driver(config, HeuristicPolicy(config, p), p)
        act(10.0, start=True)
        x = _settle(act, 10.0)
        act(x, score=score)
        assert act(x + p.decision_m + 0.01) == p.cruise_command


def test_heuristic_ignores_responses_during_speed_changes():
    config = build_config(None)
    p = HeuristicParams()
    policy = HeuristicPolicy(config, p)
    length = config.scenario.section_length
    obs = _blank(
        config,
        1,
        progress=5.0 / length,
        next_joint_distance=1.0,
        last_joint_distance=1.0,
        speed=0.3,
        detector_score=0.9,
    )  # accelerating: 0.3 of v_max, cruise is 1.0
    policy.predict(obs, episode_start=np.array([True]))
    obs[0, feature_index(config.observation.window_samples)["progress"]] = 6.0 / length
    obs[0, feature_index(config.observation.window_samples)["detector_score"]] = 0.0
    assert policy.predict(obs)[0][0, 0] == p.cruise_command


def test_heuristic_beats_worst_constant_speed_on_fixed_seeds():
    """The environment must reward adaptivity: on 16 fixed sections the heuristic's return
    beats the worst constant speed of the grid, and at the top speed's effective speed or
    better it finds more leaks than the top speed."""
    config = build_config(None)
    detector = make_detector("matched_filter", config.simulator)
    seeds = range(500, 516)
    heuristic, _ = run_episodes(config, detector, HeuristicPolicy(config), seeds)
    returns, recalls = {}, {}
    for policy in constant_speed_grid(config, (0.2, 0.45, 1.0)):
        res, _ = run_episodes(config, detector, policy, seeds)
        returns[policy.command] = res.episode_return.mean()
        recalls[policy.command] = res.leaks_found.sum() / res.leaks_total.sum()
    assert heuristic.leaks_total.sum() >= 10
    assert heuristic.episode_return.mean() > min(returns.values())
    assert heuristic.leaks_found.sum() / heuristic.leaks_total.sum() > recalls[1.0]
    assert np.all(heuristic.terminated)  # never stuck re-checking until the time limit
