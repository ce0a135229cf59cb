"""The compiled episode logic (``leakgym.envs.episode``) against NumPy references."""

from __future__ import annotations

import numpy as np
import pytest

from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.envs.core import _SIX_BAR
from leakgym.envs.layout import PASSES_SCALE
from leakgym.envs.episode import _clip, _maximum
from leakgym.physics.kernel_columns import R_POSITION

SPECIAL = np.array([-0.0, 0.0, np.nan, np.inf, -np.inf, 5.0, -3.0, 1.0, -1.0, 4.0, 1e-300, -1e-300])


@pytest.mark.parametrize("lo, hi", [(0.0, 4.0), (-1.0, 1.0), (0.0, 1.0), (-20.0, 20.0)])
def test_clip_is_numpys_clip_bit_for_bit(lo, hi):
    want = np.clip(SPECIAL, lo, hi)
    got = np.array([_clip(x, lo, hi) for x in SPECIAL])
    assert got.tobytes() == want.tobytes()  # signed zeros and NaN included


def test_maximum_is_numpys_maximum_bit_for_bit():
    a, b = np.meshgrid(SPECIAL, SPECIAL)
    want = np.maximum(a.ravel(), b.ravel())
    got = np.array([_maximum(x, y) for x, y in zip(a.ravel(), b.ravel())])
    assert np.array_equal(np.isnan(got), np.isnan(want))
    keep = ~np.isnan(want)
    assert got[keep].tobytes() == want[keep].tobytes()


def reference_observe(core) -> np.ndarray:
    """The NumPy observation of ``InspectionCore`` before it was compiled (float64 parts, cast)."""
    cfg, st = core.config, core.state
    obs_cfg = cfg.observation
    parts = []
    w = core.obs_window
    if obs_cfg.mode != "features":
        for channel in range(2):
            parts.append(
                np.clip(st.forces[:, -w:, channel] / obs_cfg.force_scale, -obs_cfg.force_clip, obs_cfg.force_clip)
            )
    if obs_cfg.mode != "traces":
        position = core.sim.position
        threshold = float(core.detector.threshold)
        relative = np.clip(st.score / threshold, 0.0, 4.0)
        weight = np.minimum(relative, 1.0)
        spacing = cfg.scenario.joint_spacing
        ahead = np.where(st.joints > position[:, None], st.joints - position[:, None], np.inf)
        behind = np.where(st.joints <= position[:, None], position[:, None] - st.joints, np.inf)
        next_joint = np.clip(np.nan_to_num(ahead.min(axis=1, initial=np.inf), posinf=spacing) / spacing, 0, 1)
        last_joint = np.clip(np.nan_to_num(behind.min(axis=1, initial=np.inf), posinf=spacing) / spacing, 0, 1)
        parts.append(
            np.stack(
                [
                    np.clip(core.sim.speed / cfg.robot.max_speed, -1.0, 1.0),
                    st.last_command,
                    relative,
                    weight * np.cos(st.phi_hat),
                    weight * np.sin(st.phi_hat),
                    np.clip(st.recent_peak_score / threshold, 0.0, 4.0),
                    np.clip(position - st.recent_peak_position, -1.0, 1.0),
                    next_joint,
                    last_joint,
                    np.clip(position / core.sim.section_length.clip(min=1e-9), 0.0, 1.0),
                    np.clip(core.sim.time / cfg.episode.max_time_s, 0.0, 1.0),
                    np.clip(st.alarm_count / 5.0, 0.0, 1.0),
                    np.clip(core.sim.pressure / _SIX_BAR, 0.0, 2.0),
                ],
                axis=1,
            )
        )
        rows = np.arange(core.n)[:, None]
        if core.history_bins:
            idx = st.current_bin[:, None] + np.arange(-core.history_bins, core.history_bins + 1)
            inside = (idx >= 0) & (idx < core.n_bins)
            parts.append(np.where(inside, st.score_grid[rows, np.clip(idx, 0, core.n_bins - 1)], 0.0))
        if obs_cfg.pass_features:
            spots = position[:, None] + np.array([-1.0, 1.0]) * obs_cfg.pass_lookahead_m
            idx = np.floor(spots / core.bin_m).astype(np.int64)
            inside = (idx >= 0) & (idx < core.n_bins)
            count = np.where(inside, st.pass_grid[rows, np.clip(idx, 0, core.n_bins - 1)], 0)
            parts.append(np.clip(count / PASSES_SCALE, 0.0, 1.0))
    return np.concatenate(parts, axis=1).astype(np.float32)


@pytest.mark.parametrize("version", ["v0", "v1"])
def test_observe_matches_the_numpy_reference_bit_for_bit(version):
    env = PipeInspectionVectorEnv(6, version=version, scenario={"section_length": 3.0, "joint_spacing": 1.0})
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    core = env.core
    for step in range(60):
        obs, *_ = env.step(rng.uniform(-0.5, 1.0, (6, 1)))
        if step % 20 == 19:  # edge values: scores at and past the clips, a robot behind the start
            core.state.score[:3] = [0.0, 4.0 * core.detector.threshold, 1e9]
            core.state.recent_peak_score[0] = -0.0
            core.sim.robot_state[1, R_POSITION] = -0.35
            obs = core.observe()
        assert obs.tobytes() == reference_observe(core).tobytes()


def test_fixed_call_reuses_the_first_overload_and_follows_its_anchor():
    """``FixedCall`` gives the dispatcher's results, calls the compiled entry point directly
    while the anchor holds, and types the call again when the anchor changes."""
    import pickle
    from typing import NamedTuple

    import numba

    from leakgym.envs.fixed_call import FixedCall

    class Record(NamedTuple):
        a: np.ndarray
        b: np.ndarray

    @numba.njit
    def weighted(record, x):
        return record.a[0] * x + record.b[-1]

    call = FixedCall(weighted)
    anchor = object()
    record = Record(np.array([2.0, 3.0]), np.array([5, 7], dtype=np.int64))
    assert call(anchor, record, 1.5) == weighted(record, 1.5) == 10.0
    assert call._entry is not weighted  # the overload's entry point, not the dispatcher
    record.a[0] = -1.0  # the same arrays, new values: read at each call
    assert call(anchor, record, 4.0) == 3.0
    other = Record(np.array([0.5], dtype=np.float32), np.array([1.0]))  # new types: a new anchor
    fresh = object()
    assert call(fresh, other, 2.0) == weighted(other, 2.0) == 2.0
    assert call(fresh, other, 4.0) == 3.0
    clone = pickle.loads(pickle.dumps(call))  # the overload is picked again by the copy
    assert clone(anchor, other, 2.0) == 2.0 and clone._entry is not weighted
    plain = FixedCall(lambda x: x + 1)  # any callable: called as it is
    assert plain(anchor, 1) == 2 and plain(anchor, 2) == 3
