"""The robots-innermost kernel of v4 (``physics/lanes.py``): its two substep paths agree, its
flags catch the envelope, it follows v3's per-robot kernel to rounding, and a robot's bits do
not depend on its block, its lane, the batch, the active mask or the thread count."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from leakgym.envs.config import build_config
from leakgym.physics import _kernel_common, lane_normals, lanes
from leakgym.physics import model_params as mp
from leakgym.simulator import BatchSimulator

B = lanes.BLOCK_ROBOTS
# Dense features and large leaks (end stop, lifted springs and detachment in play), as
# benchmarks/trajectory_hash.py's large-leak run.
DENSE = {"section_length": 4.0, "joint_spacing": 0.25, "leak_count_range": [2, 4]}
LARGE = {**DENSE, "leak_diameter_mm_range": [4.0, 10.0], "pressure_bar_range": [5.0, 6.0], "leak_count_range": [4, 6]}


def _rows(work, first_row, count=8):
    return work[first_row * B : (first_row + count) * B].reshape(count, B)


def _random_block(rng, n, tilt=0.02, rate=0.5):
    """A work array and a one-substep drive array for ``n`` robots with v4's drum table."""
    params = build_config(version="v4").simulator
    model = params.packed_model()
    table = params.drum.lumped().packed()[0]
    work = np.zeros(lanes.WORK_ROWS * B)
    state = _rows(work, 0)
    state[lanes.W_TH, :n], state[lanes.W_PS, :n] = rng.normal(0.0, tilt, (2, n))
    state[lanes.W_THD, :n], state[lanes.W_PSD, :n] = rng.normal(0.0, rate, (2, n))
    state[lanes.W_ST], state[lanes.W_CT] = np.sin(state[lanes.W_TH]), np.cos(state[lanes.W_TH])
    state[lanes.W_SP], state[lanes.W_CP] = np.sin(state[lanes.W_PS]), np.cos(state[lanes.W_PS])
    from leakgym.physics import drum_params as dp

    for row, value in (
        (lanes.W_K_SS, table[dp.D_K_SS]),
        (lanes.W_K_SC, table[dp.D_K_SC]),
        (lanes.W_K_CC, table[dp.D_K_CC]),
        (lanes.W_B_SS, table[dp.D_B_SS]),
        (lanes.W_B_SC, table[dp.D_B_SC]),
        (lanes.W_B_CC, table[dp.D_B_CC]),
        (lanes.W_RXX, 1.0 / table[dp.D_INERTIA_XX]),
        (lanes.W_RYY, 1.0 / table[dp.D_INERTIA_YY]),
        (lanes.W_C_TH, table[dp.D_BEARING_DAMPING_THETA]),
        (lanes.W_C_PS, table[dp.D_BEARING_DAMPING_PSI]),
        (lanes.W_LEVER, table[dp.D_LEVER_ARM]),
    ):
        work[row * B : row * B + n] = value
    scale, reach = _kernel_common.slack_bounds(model, table)
    work[lanes.W_SLACK_SCALE * B : lanes.W_SLACK_SCALE * B + n] = scale
    work[lanes.W_SLACK_REACH * B : lanes.W_SLACK_REACH * B + n] = reach
    drive = rng.normal(0.0, 1e-3, lanes.DRIVE_ROWS * B)
    return work, drive, model


def _vector_substep(work, drive, model, n):
    lanes._drum_substeps(
        work,
        drive,
        0,
        n,
        model[mp.M_SUBSTEP],
        lanes._envelope_tilt2(model),
        model[mp.M_PRELOAD],
        model[mp.M_SLACK] > 0.0,
    )


def test_shift_is_sine_and_cosine_to_rounding():
    rng = np.random.default_rng(0)
    angle = rng.uniform(-1.0, 1.0, 2000)
    step = rng.uniform(-_kernel_common.SHIFT_MAX, _kernel_common.SHIFT_MAX, 2000)
    for a, d in zip(angle, step):
        s, c = lanes.shifted_fast(math.sin(a), math.cos(a), d)
        assert abs(s - math.sin(a + d)) < 4e-16 and abs(c - math.cos(a + d)) < 4e-16, (a, d)


def test_vectorised_substep_is_the_full_path_without_envelope():
    """Small tilts: no flag, and the full scalar path (envelope terms, libm fallback) gives
    every robot the vectorised loop's bits."""
    rng = np.random.default_rng(1)
    n = B - 5  # a short block: the loop's remainder lanes too
    work, drive, model = _random_block(rng, n, tilt=0.004)
    _vector_substep(work, drive, model, n)
    assert not work[lanes.W_FLAG * B : lanes.W_FLAG * B + n].any()
    vector = _rows(work, lanes.W_NEXT)[:, :n].copy()
    for b in range(n):
        lanes._full_substep(work, drive, 0, b, model[mp.M_SUBSTEP], model)
    np.testing.assert_array_equal(_rows(work, lanes.W_NEXT)[:, :n], vector)


def test_flags_mark_every_robot_the_envelope_could_touch():
    rng = np.random.default_rng(2)
    n = 64
    work, drive, model = _random_block(rng, n, tilt=0.0, rate=0.0)
    state = _rows(work, 0)
    stop = model[mp.M_STOP_TILT]
    assert model[mp.M_STOP] > 0.0 and model[mp.M_DETACH] > 0.0 and model[mp.M_SLACK] > 0.0
    tilts = np.linspace(0.0, 1.5 * stop, n)
    state[lanes.W_TH, :n] = tilts
    state[lanes.W_ST], state[lanes.W_CT] = np.sin(state[lanes.W_TH]), np.cos(state[lanes.W_TH])
    state[lanes.W_SP], state[lanes.W_CP] = np.sin(state[lanes.W_PS]), np.cos(state[lanes.W_PS])
    _vector_substep(work, drive, model, n)
    flagged = work[lanes.W_FLAG * B : lanes.W_FLAG * B + n] > 0.0
    reach = work[lanes.W_SLACK_REACH * B]
    lifts = reach * np.abs(np.sin(tilts)) * (1.0 + 1e-9) >= model[mp.M_PRELOAD]
    beyond = tilts > min(stop, model[mp.M_DETACH_START]) * (1.0 - 1e-6)
    assert flagged[beyond | lifts].all()
    assert not flagged[tilts < 0.5 * min(stop, model[mp.M_DETACH_START])].any() or lifts.any()
    assert flagged.any() and not flagged.all()


def _run(version, n, steps, seed=3, scenario=DENSE, active=None):
    params = build_config(version=version, scenario=scenario).simulator
    sim = BatchSimulator(params, n)
    rng = np.random.default_rng(seed)
    for i in range(n):
        sim.load(i, params.sample_scenario(rng), position=rng.uniform(0.0, 3.0), speed=rng.uniform(-0.5, 1.0))
    outputs = []
    for _ in range(steps):
        commands = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(-1.0, 1.0, n))
        out = sim.step(commands, active)
        outputs.append(np.stack([out.forces, out.kinematics, out.truth]))
    return np.stack(outputs), sim


@pytest.mark.parametrize("scenario", [DENSE, LARGE], ids=["dense", "large_leaks"])
def test_v4_follows_v3_to_rounding(scenario):
    """The same physics: the motion is v3's bit for bit (it does not depend on the drum), and
    the drum, the readings and the wall forces agree far below the sensor's resolution."""
    v3, sim3 = _run("v3", 40, 150, scenario=scenario)
    v4, sim4 = _run("v4", 40, 150, scenario=scenario)
    np.testing.assert_array_equal(v3[:, 1], v4[:, 1])
    np.testing.assert_allclose(sim4.drum_state, sim3.drum_state, rtol=0.0, atol=1e-9)
    lsb = sim3.params.sensor.adc_lsb
    assert np.abs(v4[:, 0] - v3[:, 0]).max() <= lsb * 1.0001
    assert np.mean(v4[:, 0] != v3[:, 0]) < 1e-3  # a reading differs only where rounding crosses an ADC step
    np.testing.assert_allclose(v4[:, 2], v3[:, 2], rtol=0.0, atol=1e-9)
    assert np.abs(v3[:, 2, :, :, 0]).max() > 0.1  # leaks were in contact


def test_large_leaks_take_the_full_path():
    """In the large-leak runs some substeps need the envelope: the end stop or detachment
    changes the drum, so v4 there is not the no-envelope loop alone."""
    params = build_config(version="v4", scenario=LARGE).simulator
    assert lanes._envelope_tilt2(params.packed_model()) < np.inf
    out, sim = _run("v4", 40, 150, scenario=LARGE)
    tilt = np.hypot(sim.drum_state[:, 0], sim.drum_state[:, 2])
    assert np.isfinite(out).all() and np.isfinite(tilt).all()


@pytest.mark.parametrize("threads", [1, 2])
def test_a_robot_has_the_same_bits_in_any_batch(threads):
    """Robot i of a 300-robot batch (three blocks, threaded) against the same robots in a
    batch of 7 (threaded, in other lanes and blocks), of 3 (the serial kernel) and beside
    robots that an active mask holds back."""
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        params = build_config(version="v4", scenario=DENSE).simulator
        rng = np.random.default_rng(5)
        scenarios = [params.sample_scenario(rng) for _ in range(300)]
        commands = np.where(rng.random((30, 300)) < 0.1, 0.0, rng.uniform(-1.0, 1.0, (30, 300)))

        def play(rows, active=None):
            sim = BatchSimulator(params, len(rows))
            for k, i in enumerate(rows):
                sim.load(k, scenarios[i], position=0.5 + 0.01 * i, speed=0.3)
            outs = []
            for step in range(30):
                out = sim.step(commands[step, rows], None if active is None else active[step])
                outs.append(np.stack([out.forces, out.kinematics, out.truth]))
            return np.stack(outs)

        every = play(np.arange(300))
        for rows in (np.array([0, 1, 2, 150, 298, 299, 7]), np.array([255, 256, 5])):
            np.testing.assert_array_equal(play(rows), every[:, :, rows])
        masked_rows = np.arange(10)
        mask = np.ones((30, 10), dtype=bool)
        mask[10:20, ::2] = False  # every other robot sits out ten steps
        masked = play(masked_rows, mask)
        # Robots 1, 3, ... ran every step: the same bits as in the full batch.
        np.testing.assert_array_equal(masked[:, :, 1::2], every[:, :, 1:10:2])
    finally:
        numba.set_num_threads(previous)


def test_block_normals_are_the_per_robot_draws():
    """The vectorised ziggurat of a block (first draws, then the full method for the rejected
    1.2 %) gives every used column the bits of _kernel_common.call_normals; rejections occur."""
    from leakgym.physics._kernel_common import call_normals

    model = build_config(version="v4").simulator.packed_model()
    assert model[mp.M_ZIGGURAT] > 0.0
    n, samples = B - 3, 40
    rng = np.random.default_rng(7)
    keys = rng.integers(0, 2**63, size=n + 5, dtype=np.uint64)
    counters = rng.integers(0, 10**6, size=n + 5)
    rows = np.arange(5, n + 5)  # not the first robots: the block gathers its own
    block = lane_normals.block_normals(rows, keys, counters, samples, model)
    values = block.reshape(samples, 8, B)[:, :, :n]
    for b, i in enumerate(rows):
        np.testing.assert_array_equal(values[:, :, b], call_normals(keys[i], counters[i], samples, model))
    # The comparison covered the rejection path: about 1.2 % of first draws miss.
    fast, rejected = np.empty(samples * 8 * B), np.zeros(samples * 8 * B)
    for j in range(samples):
        lane_normals._ziggurat_fast(fast, rejected, keys[rows], counters[rows], j, np.uint64(1), 0, n)
    missed = rejected.reshape(samples, 8, B)[:, :2, :n].mean()
    assert 0.005 < missed < 0.03, missed
