"""The episode state dataclass: every field is reset, copies and pickles are faithful."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.envs.core import InspectionCore
from leakgym.envs.state import InspectionState

from conftest import SMALL, EnergyDetector

SIZES = dict(buffer=7, leaks=3, joints=4, bins=5)


def garbage_state(n: int, seed: int) -> InspectionState:
    """A state whose every entry differs from its fresh value."""
    rng = np.random.default_rng(seed)
    state = InspectionState.fresh(n, **SIZES)
    for f in dataclasses.fields(state):
        array = getattr(state, f.name)
        if array.dtype == bool:
            array[...] = ~array
        elif array.dtype.kind == "i":
            array[...] = rng.integers(1, 100, array.shape)
        else:
            array[...] = rng.uniform(1.0, 2.0, array.shape)
    return state


def assert_states_equal(a: InspectionState, b: InspectionState, rows=slice(None)) -> None:
    for f in dataclasses.fields(InspectionState):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.dtype == y.dtype and x.shape == y.shape, f.name
        np.testing.assert_array_equal(x[rows], y[rows], err_msg=f.name)  # NaN equals NaN here


def test_fresh_state_has_declared_shapes_and_no_shared_memory():
    state = InspectionState.fresh(3, **SIZES)
    assert state.n == 3
    assert state.forces.shape == (3, 7, 2) and state.leak_found.shape == (3, 3)
    assert state.joints.shape == (3, 4) and state.score_grid.shape == (3, 5)
    arrays = [getattr(state, f.name) for f in dataclasses.fields(state)]
    assert all(a.shape[0] == 3 for a in arrays)
    assert not any(np.shares_memory(a, b) for i, a in enumerate(arrays) for b in arrays[i + 1 :])


def test_clearing_rows_resets_every_field_and_only_those_rows():
    state = garbage_state(4, seed=0)
    before = state.copy()
    state.clear_rows([1, 3])
    assert_states_equal(state, InspectionState.fresh(4, **SIZES), rows=[1, 3])
    assert_states_equal(state, before, rows=[0, 2])
    # Every field really changed in the cleared rows (so the check above could fail).
    for f in dataclasses.fields(state):
        assert not np.array_equal(getattr(before, f.name)[[1, 3]], getattr(state, f.name)[[1, 3]]), f.name


def test_copy_deepcopy_and_pickle_are_faithful_and_independent():
    state = garbage_state(2, seed=1)
    for clone in (state.copy(), copy.deepcopy(state), pickle.loads(pickle.dumps(state))):
        assert_states_equal(clone, state)
        clone.leak_found[0, 0] = not clone.leak_found[0, 0]
        clone.score[1] += 1.0
        assert state.leak_found[0, 0] != clone.leak_found[0, 0] and state.score[1] != clone.score[1]


def test_core_reset_of_a_used_row_equals_a_new_core_reset():
    """After an episode has filled the state, resetting a row gives the same state as a new
    core reset with the same Generator: nothing of the old episode survives."""
    venv = PipeInspectionVectorEnv(2, **SMALL, detector=EnergyDetector())
    venv.reset(seed=3)
    for _ in range(60):
        venv.step(np.full((2, 1), 0.8, dtype=np.float32))
    core = venv.core
    fresh = InspectionCore(2, core.config, core.detector)
    core.reset_rows([0], [np.random.default_rng(11)])
    fresh.reset_rows([0], [np.random.default_rng(11)])
    assert_states_equal(core.state, fresh.state, rows=[0])
    assert core.started[0] and core.pass_grid[0, 0] == 1 and core.leak_count[0] >= 1
    # The core's attributes are the state's arrays.
    assert core.leak_found is core.state.leak_found


@pytest.mark.parametrize("contiguous", [True, False])
def test_push_samples_shifts_the_windows_of_the_given_rows(contiguous):
    """The compiled shift gives NumPy's slice assignment, on the rows asked for only."""
    rng = np.random.default_rng(5)
    state = InspectionState.fresh(4, buffer=7, leaks=1, joints=1, bins=1)
    if not contiguous:  # a state restored from strided arrays takes the NumPy path
        state.forces = np.asfortranarray(state.forces)
    for name in ("forces", "positions", "speeds"):
        getattr(state, name)[...] = rng.standard_normal(getattr(state, name).shape)
    want = state.copy()
    rows = np.array([0, 2, 3])
    forces, kinematics = rng.standard_normal((4, 3, 2)), rng.standard_normal((4, 3, 2))
    for buffer, new in ((want.forces, forces), (want.positions, kinematics[..., 0]), (want.speeds, kinematics[..., 1])):
        buffer[rows] = np.concatenate([buffer[rows, 3:], new[rows]], axis=1)
    state.push_samples(rows, forces, kinematics[..., 0], kinematics[..., 1])
    for name in ("forces", "positions", "speeds"):
        np.testing.assert_array_equal(getattr(state, name), getattr(want, name))


def test_arrays_record_names_every_field_and_follows_a_replaced_field():
    state = InspectionState.fresh(3, **SIZES)
    record = state.arrays()
    assert record._fields == tuple(f.name for f in dataclasses.fields(state))
    assert all(getattr(record, f.name) is getattr(state, f.name) for f in dataclasses.fields(state))
    assert state.arrays() is record  # built once
    state.score = np.arange(3.0)
    assert state.arrays().score is state.score
    restored = pickle.loads(pickle.dumps(state))
    assert all(getattr(restored.arrays(), f.name) is getattr(restored, f.name) for f in dataclasses.fields(state))


@pytest.mark.parametrize("samples", [2, 5])
def test_push_decision_is_k_pushes_and_keeps_each_steps_windows(samples):
    """A decision of K steps pushed at once equals K NumPy slice-assignment pushes of its
    steps (the reference), rows not active untouched; each step's last W forces and speeds
    and its position window are the buffers' after that step (buffer 7, so with 5 samples a
    step the decision's 15 samples outrun the buffer)."""
    rng = np.random.default_rng(8)
    n, k_steps, w = 4, 3, 4
    state = InspectionState.fresh(n, buffer=7, leaks=1, joints=1, bins=1)
    for name in ("forces", "positions", "speeds"):
        getattr(state, name)[...] = rng.standard_normal(getattr(state, name).shape)
    want = state.copy()
    active = np.array([True, False, True, True])
    rows = np.flatnonzero(active)
    forces, kinematics = rng.standard_normal((n, k_steps * samples, 2)), rng.standard_normal((n, k_steps * samples, 2))
    det_forces, det_speeds = np.full((k_steps, n, w, 2), np.nan), np.full((k_steps, n, w), np.nan)
    positions = np.full((k_steps, n, 7), np.nan)
    state.push_decision(active, forces, kinematics, samples, det_forces, det_speeds, positions)
    for k in range(k_steps):
        step = slice(k * samples, (k + 1) * samples)
        news = (forces[:, step], kinematics[:, step, 0], kinematics[:, step, 1])
        for buffer, new in zip((want.forces, want.positions, want.speeds), news):
            buffer[rows] = np.concatenate([buffer[rows], new[rows]], axis=1)[:, -buffer.shape[1] :]
        np.testing.assert_array_equal(det_forces[k], want.forces[:, -w:])
        np.testing.assert_array_equal(det_speeds[k], want.speeds[:, -w:])
        np.testing.assert_array_equal(positions[k], want.positions)
    for name in ("forces", "positions", "speeds"):
        np.testing.assert_array_equal(getattr(state, name), getattr(want, name))
