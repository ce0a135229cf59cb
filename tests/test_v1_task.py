"""PipeInspection-v1's task settings against hand-computed cases: decision period (action
repeat), observation modes and their features, and the timed miss credit."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SMALL, EnergyDetector

from leakgym.benchmark.rollout import seed_rngs
from leakgym.config.checks import ConfigError
from leakgym.detectors.protocol import DetectorOutput
from leakgym.envs.config import build_config
from leakgym.envs.core import InspectionCore
from leakgym.envs.layout import SCALAR_FEATURES, feature_bounds, feature_names, observation_columns


class ScriptedDetector:
    """Scores set by the test before each control step (``next_score``, per robot); the event
    is at the newest sample, so an alarm lands at the robot's position when it was scored."""

    window_samples = 20
    threshold = 1.0

    def __init__(self, n: int, phi: float = 0.0) -> None:
        self.next_score = np.zeros(n)
        self.phi = phi

    def score_windows(self, forces, speed, pressure):
        n = forces.shape[0]
        return DetectorOutput(
            score=self.next_score.copy(),
            phi=np.full(n, self.phi),
            size=np.zeros(n),
            lag=np.full(n, self.window_samples - 1),
        )


def core_for(detector, n=4, seeds=range(4), **sections):
    cfg = build_config(**{**SMALL, **sections})
    core = InspectionCore(n, cfg, detector)
    core.reset_rows(np.arange(n), seed_rngs(seeds))
    return core


# -- decision period ----------------------------------------------------------------------
def test_decision_period_is_the_repeated_control_step():
    """One decision of 0.1 s = five 20 ms control steps with the same command, bit for bit,
    including robots that finish mid-repeat."""
    n, seeds = 6, range(10, 16)
    slow = core_for(EnergyDetector(), n, seeds)
    fast = core_for(EnergyDetector(), n, seeds, episode={**SMALL["episode"], "decision_period_s": 0.1})
    assert fast.decision_steps == 5
    rng = np.random.default_rng(3)
    live = np.ones(n, dtype=bool)
    while live.any():
        action = np.clip(rng.normal(0.6, 0.5, n), -1, 1)
        reward, term, trunc, info = fast.step(action, live)
        expected = np.zeros(n)
        alarm = np.zeros(n, dtype=bool)
        sub = live.copy()
        for _ in range(5):
            r, te, tr, inf = slow.step(action, sub)
            expected += r
            alarm |= inf["alarm"]
            sub &= ~(te | tr)
            if not sub.any():
                break
        np.testing.assert_array_equal(reward, expected)
        np.testing.assert_array_equal(term | trunc, live & ~sub)
        np.testing.assert_array_equal(info["alarm"], alarm)
        for name in ("position", "speed", "time", "pressure"):
            np.testing.assert_array_equal(getattr(fast.sim, name), getattr(slow.sim, name))
        np.testing.assert_array_equal(fast.forces, slow.forces)
        np.testing.assert_array_equal(fast.episode_return, slow.episode_return)
        np.testing.assert_array_equal(info["position"], fast.sim.position)
        live = sub
    for name in ("alarm_count", "false_alarms", "leak_found", "reversals"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))


def test_decision_period_must_be_a_multiple_of_the_control_period():
    with pytest.raises(ConfigError, match="decision_period_s=0.03"):
        build_config(episode={"decision_period_s": 0.03})
    with pytest.raises(ConfigError, match="decision_period_s"):
        build_config(episode={"decision_period_s": -0.1})
    assert build_config(version="v1").decision_steps == 3
    assert build_config().decision_steps == 1


# -- observation modes ---------------------------------------------------------------------
def drive(core, steps, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(steps):
        action = np.clip(rng.normal(0.5, 0.6, core.n), -1, 1)
        core.step(action)
        out.append(core.observe())
    return np.stack(out)


@pytest.mark.parametrize("extras", [{}, {"history_bins": 2, "pass_features": True}])
def test_modes_are_slices_of_one_layout(extras):
    w = 100
    both = drive(core_for(EnergyDetector(), observation={"mode": "both", **extras}), 120)
    feats = drive(core_for(EnergyDetector(), observation={"mode": "features", **extras}), 120)
    np.testing.assert_array_equal(feats, both[..., 2 * w :])
    if not extras:
        traces = drive(core_for(EnergyDetector(), observation={"mode": "traces"}), 120)
        np.testing.assert_array_equal(traces, both[..., : 2 * w])
    cfg = build_config(**SMALL, observation={"mode": "features", **extras})
    names = feature_names(cfg)
    assert names[: len(SCALAR_FEATURES)] == SCALAR_FEATURES
    assert len(names) == len(SCALAR_FEATURES) + (7 if extras else 0)
    assert observation_columns(cfg)["progress"] == SCALAR_FEATURES.index("progress")


def test_v1_observation_space_and_bounds_hold():
    cfg = build_config(version="v1", **SMALL)
    core = InspectionCore(4, cfg, EnergyDetector())
    core.reset_rows(np.arange(4), seed_rngs(range(4)))
    low, high = core.observation_bounds()
    names = feature_names(cfg)
    assert low.shape == (len(names),) == (13 + 7 + 2,)
    for i, name in enumerate(names):
        assert (low[i], high[i]) == feature_bounds(name)
    obs = drive(core, 15, seed=5)
    assert np.all(obs >= low) and np.all(obs <= high)
    for k in range(64):  # forward ~1 s, back ~1 s: the spots ahead were entered before
        core.step(np.full(4, 0.6 if k % 32 < 16 else -0.6))
        obs = np.concatenate([obs, core.observe()[None]])
    assert np.all(obs >= low) and np.all(obs <= high)
    assert obs[..., names.index("passes_ahead")].max() > 0  # reversals happened and were counted


def test_traces_mode_refuses_features():
    with pytest.raises(ConfigError, match="traces"):
        build_config(observation={"mode": "traces", "history_bins": 2})
    with pytest.raises(ConfigError, match="mode"):
        build_config(observation={"mode": "pixels"})


def test_score_history_and_pass_counts_hand_case():
    """Drive forward, put a response at a known spot, back up over it and come forward: the
    history shows the response in its bin, and the pass counts are the entries into each bin
    counted from the position record."""
    det = ScriptedDetector(1)
    core = core_for(
        det,
        1,
        [7],
        observation={
            "mode": "features",
            "history_bins": 2,
            "history_bin_m": 0.1,
            "pass_features": True,
            "pass_lookahead_m": 0.3,
        },
        episode={"max_time_s": 20.0},
    )
    col = observation_columns(core.config)
    positions = [0.0]
    marked = None
    plan = [0.4] * 120 + [-0.3] * 100 + [0.3] * 120
    for k, command in enumerate(plan):
        det.next_score[:] = 0.0
        if k == 90:
            det.next_score[:] = 2.5
        _, term, trunc, _ = core.step(np.array([command]))
        assert not (term | trunc).any()
        positions.append(float(core.sim.position[0]))
        if k == 90:
            marked = int(np.floor(positions[-1] / 0.1))
        obs = core.observe()[0]
        here = int(np.floor(positions[-1] / 0.1))
        bins = np.floor(np.maximum(np.array(positions), 0.0) / 0.1).astype(int)
        entries = np.bincount(bins[np.r_[True, bins[1:] != bins[:-1]]], minlength=200)
        for offset in range(-2, 3):
            expected = 2.5 if (marked is not None and here + offset == marked) else 0.0
            assert obs[col[f"score_history_{offset:+d}"]] == pytest.approx(expected)
        for name, sign in (("passes_behind", -1), ("passes_ahead", 1)):
            spot = int(np.floor((positions[-1] + sign * 0.3) / 0.1))
            expected = entries[spot] / 4.0 if spot >= 0 else 0.0
            assert obs[col[name]] == pytest.approx(min(expected, 1.0)), (k, name)
    # The backup went over the response: that spot was entered three times.
    assert entries[marked] == 3


# -- timed miss credit -------------------------------------------------------------------
def test_miss_is_charged_when_the_leak_is_passed():
    """No alarms: each leak costs -10 at the first step the robot is 0.15 + 0.5 m past it (or
    at the episode's end); the total is the v0 definition's."""
    det = ScriptedDetector(1)
    core = core_for(det, 1, [11], reward={"miss_timing": "passed", "miss_margin_m": 0.5})
    leaks = core.leak_position[0][np.isfinite(core.leak_position[0])]
    assert leaks.size >= 1
    charged_at, total, position = [], 0.0, 0.0
    while True:
        reward, term, trunc, info = core.step(np.array([0.5]))
        total += reward[0]
        before, position = position, float(core.sim.position[0])
        if info["reward_missed"][0]:
            charged_at.append((info["reward_missed"][0], before, position, bool(term[0] | trunc[0])))
        if term[0] or trunc[0]:
            break
    expected = sorted(leaks + 0.65)
    passed = [x for x in expected if x < position]
    for (r, before, after, end), x in zip(charged_at, passed):
        assert r == -10.0 and before <= x < after and not end
    if len(passed) < leaks.size:  # the rest at the end
        assert charged_at[-1][0] == -10.0 * (leaks.size - len(passed)) and charged_at[-1][3]
    assert sum(c[0] for c in charged_at) == -10.0 * leaks.size
    time_cost = -0.25 * float(core.sim.time[0])
    assert total == pytest.approx(time_cost - 10.0 * leaks.size)


def test_refund_when_a_later_pass_finds_the_leak():
    """Pass a leak (charged -10), back up, find it on the second pass: +10 refunded, and the
    episode total equals v0's (found: +15, nothing missed)."""
    totals = {}
    for timing in ("episode_end", "passed"):
        det = ScriptedDetector(1)
        core = core_for(
            det, 1, [11], reward={"miss_timing": timing, "miss_margin_m": 0.5}, episode={"max_time_s": 20.0}
        )
        k0 = int(np.nanargmin(core.leak_position[0]))
        det.phi = float(core.leak_phi[0, k0])
        leak = float(core.leak_position[0, k0])
        phase, missed_log, total = "out", [], 0.0
        for _ in range(3000):
            p = float(core.sim.position[0])
            if phase == "out" and p > leak + 0.9:
                phase = "back"
            if phase == "back" and p < leak - 0.3:
                phase = "again"
            det.next_score[:] = 0.0
            if phase == "again" and abs(p - leak) < 0.02 and not core.leak_found[0, k0]:
                det.next_score[:] = 3.0
            command = {"out": 0.5, "back": -0.4, "again": 0.3}[phase]
            reward, term, trunc, info = core.step(np.array([command]))
            total += reward[0]
            missed_log.append(info["reward_missed"][0])
            if term[0] or trunc[0]:
                break
        assert core.leak_found[0, k0]
        totals[timing] = (total, core.episode_return[0], missed_log)
    assert totals["passed"][0] == pytest.approx(totals["episode_end"][0], abs=1e-9)
    log = np.array(totals["passed"][2])
    first, refund = np.flatnonzero(log == -10.0)[0], np.flatnonzero(log == 10.0)
    assert refund.size == 1 and refund[0] > first  # charged on the way out, refunded on the find


@pytest.mark.parametrize("seed", [0, 1])
def test_timed_and_end_of_episode_totals_agree_on_random_drives(seed):
    returns = {}
    for timing in ("episode_end", "passed"):
        core = core_for(
            EnergyDetector(),
            8,
            range(100 * seed, 100 * seed + 8),
            reward={"miss_timing": timing},
            episode={**SMALL["episode"], "decision_period_s": 0.06},
        )
        rng = np.random.default_rng(seed)
        live = np.ones(8, dtype=bool)
        while live.any():
            _, term, trunc, _ = core.step(np.clip(rng.normal(0.5, 0.6, 8), -1, 1), live)
            live &= ~(term | trunc)
        returns[timing] = core.episode_return.copy()
    np.testing.assert_allclose(returns["passed"], returns["episode_end"], atol=1e-9)


def test_v1_env_passes_the_checkers_and_vector_matches_single():
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from leakgym.sb3 import PipeInspectionSB3VecEnv

    env = gym.make("leakgym/PipeInspection-v1", **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    assert env.observation_space.shape == (22,)
    venv = gym.make_vec("leakgym/PipeInspection-v1", num_envs=2, **SMALL)
    adapter = PipeInspectionSB3VecEnv(2, version="v1", seed=3, **SMALL)
    assert venv.unwrapped.config == env.unwrapped.config == adapter.config
    obs_v, _ = venv.reset(seed=3)
    np.testing.assert_array_equal(adapter.reset(), obs_v)
    obs_s, _ = env.reset(seed=4)
    np.testing.assert_array_equal(obs_s, obs_v[1])
    for k in range(40):
        action = np.full((2, 1), 0.5 if k % 10 < 7 else -0.5, dtype=np.float32)
        obs_v, r_v, *_ = venv.step(action)
        obs_a, r_a, _, _ = adapter.step(action)
        obs_s, r_s, *_ = env.step(action[1])
        np.testing.assert_array_equal(obs_a, obs_v)
        np.testing.assert_array_equal(obs_s, obs_v[1])
        assert r_s == r_v[1]
