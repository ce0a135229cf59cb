"""PipeInspection-v2's batch invariance: a window, and a robot, get the same bits in any batch.

References are the same computation on other batches: each row alone, against the whole
batch; a SyncVectorEnv of single envs, against the native vector env (both with the real
matched filter, which v0/v1 do not make batch-invariant: docs/reproducibility.md)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

from leakgym.detectors.products import rows_matmul
from leakgym.envs.build import env_detector
from leakgym.envs.config import build_config
from leakgym.envs.pipe_inspection import PipeInspectionEnv
from leakgym.envs.vector import PipeInspectionVectorEnv

# Leak-rich short sections, large holes among them (clipped windows, the censored refit).
SCENARIO = {
    "section_length": 3.0,
    "joint_spacing": 1.5,
    "start_margin": 0.4,
    "min_feature_gap": 0.3,
    "leak_count_range": [1, 3],
    "leak_diameter_mm_range": [1.0, 8.0],
}


@pytest.mark.parametrize("shape", [(256, 48), (256, 128), (256, 768), (256, 512)])
@pytest.mark.parametrize("blas_threads", [1, 2])
def test_rows_matmul_gives_a_row_the_bits_of_every_batch(shape, blas_threads):
    """The detector's product shapes (band and wide gains, the censored fit's templates), at
    every remainder modulo the row tile and with BLAS threads on (the suite runs with one;
    rows_matmul must take one itself). Fails on a Haswell-family CPU without the padding."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(300, shape[0])), rng.normal(size=shape)
    with threadpool_limits(limits=blas_threads, user_api="blas"):
        whole = rows_matmul(a, b)
        for start, n in [
            (0, 1),
            (7, 1),
            (3, 2),
            (5, 3),
            (1, 5),
            (2, 6),
            (4, 7),
            (0, 9),
            (11, 29),
            (13, 55),
            (3, 61),
            (1, 130),
            (6, 257),
        ]:
            np.testing.assert_array_equal(rows_matmul(a[start : start + n], b), whole[start : start + n])
        out = np.empty((1, shape[1]))
        assert rows_matmul(a[4:5], b, out=out) is out
        np.testing.assert_array_equal(out, whole[4:5])
    np.testing.assert_allclose(whole, a @ b, rtol=1e-12, atol=1e-12)
    assert rows_matmul(a[:0], b).shape == (0, shape[1])


def test_the_blas_limit_nests_and_restores_the_callers_threads():
    from threadpoolctl import threadpool_limits

    from leakgym.threads import blas_threads, single_threaded_blas

    with threadpool_limits(limits=2, user_api="blas"):
        assert set(blas_threads()) == {2}
        with single_threaded_blas(always=True):
            with single_threaded_blas(1000):
                assert set(blas_threads()) == {1}
            assert set(blas_threads()) == {1}  # the inner exit leaves the outer limit on
        assert set(blas_threads()) == {2}
        with single_threaded_blas(3):  # small batches too: OpenBLAS threads them as well
            assert set(blas_threads()) == {1}
        assert set(blas_threads()) == {2}
        with single_threaded_blas(0):  # an empty batch skips the switch
            assert set(blas_threads()) == {2}
        with pytest.raises(RuntimeError), single_threaded_blas(1000):
            raise RuntimeError
        assert set(blas_threads()) == {2}


def _window_batches(env, steps: int, every: int, seed: int):
    """Step ``env`` under random forward commands; every ``every`` steps yield the step and
    the detector's current batch ``(forces, speed, pressure)``."""
    core, rng, n = env.core, np.random.default_rng(seed), env.num_envs
    window = core.det_window
    for step in range(steps):
        env.step(rng.uniform(0.1, 1.0, (n, 1)).astype(np.float32))
        if step % every == every - 1:
            yield step, (core.state.forces[:, -window:], core.state.speeds[:, -window:], core.sim.pressure)


def test_v2_matched_filter_scores_each_window_as_in_its_batch():
    """Every window of v2 env batches, scored alone, gets the bits of the whole batch (all
    outputs), with strong and clipped windows among them."""
    n = 96
    env = PipeInspectionVectorEnv(n, version="v2", scenario=SCENARIO)
    detector = env.core.detector
    assert detector.batch_invariant
    env.reset(seed=5)
    strong = clipped = 0
    for step, (forces, speed, pressure) in _window_batches(env, 90, 10, seed=6):
        whole = detector.analyse(forces, speed, pressure)
        for i in range(n):
            alone = detector.analyse(forces[i : i + 1], speed[i : i + 1], pressure[i : i + 1])
            for name, value in alone.items():
                assert np.array_equal(value[0], whole[name][i], equal_nan=True), (step, i, name)
        strong += int(np.count_nonzero(whole["score"] >= detector.threshold))
        rows = detector.bank.clipped_rows(forces.reshape(n, -1))
        clipped += 0 if rows is None else int(rows.sum())
    assert strong > 0 and clipped > 0  # the wide refit and the censored fit were exercised


def test_env_detector_passes_the_versions_batch_invariance():
    assert env_detector(None, build_config(version="v2")).batch_invariant
    assert env_detector(None, build_config(version="v3")).batch_invariant
    assert not env_detector(None, build_config(version="v1")).batch_invariant
    assert not env_detector(
        {"kind": "matched_filter", "batch_invariant": False}, build_config(version="v2")
    ).batch_invariant


def test_leaknet_scores_each_window_as_in_its_batch_in_a_batch_invariant_env():
    """The shipped LeakNet in a v3 env (built batch-invariant from the version): every output
    of windows scored alone or in small batches equals the whole batch's, bit for bit; and
    its values are the plain model's up to float32 rounding."""
    n = 64
    env = PipeInspectionVectorEnv(n, version="v3", detector="pretrained")
    detector = env.core.detector
    assert detector.batch_invariant and detector.mf_inputs.detector.batch_invariant
    env.reset(seed=0)
    plain = env_detector("pretrained", build_config(version="v1"))
    assert not plain.batch_invariant
    for step, (forces, speed, pressure) in _window_batches(env, 24, 8, seed=1):
        whole = detector.predict(forces, speed, pressure)
        for start, count in [(i, 1) for i in range(0, n, 5)] + [(3, 5), (17, 33)]:
            part = detector.predict(
                forces[start : start + count], speed[start : start + count], pressure[start : start + count]
            )
            for name, value in part.items():
                assert np.array_equal(value, whole[name][start : start + count], equal_nan=True), (step, start, name)
        reference = plain.predict(forces, speed, pressure)
        for name in ("score", "phi_concentration", "fz", "diameter"):
            np.testing.assert_allclose(whole[name], reference[name], rtol=1e-4, atol=1e-5, err_msg=name)


@pytest.mark.parametrize("version,detector", [("v2", None), ("v3", None), ("v3", "pretrained"), ("v4", None)])
def test_vector_env_matches_single_envs_bit_for_bit(version, detector):
    """A native v2 (and v3) vector env against a SyncVectorEnv of single envs of the version, one
    shared detector (the matched filter, and on v3 the shipped LeakNet too), random commands:
    every output equal, bit for bit. Episodes end within a decision
    (v2 decides every 3 control steps) while other robots run on, with a nonzero score in
    the final observation: the case v1 zeroes."""
    n, steps = 6, 500 if detector is None else 300
    kwargs = {"version": version, "scenario": SCENARIO, "episode": {"max_time_s": 8.0}}
    native = PipeInspectionVectorEnv(n, **kwargs, detector=detector)
    detector = native.core.detector
    reference = SyncVectorEnv([lambda: PipeInspectionEnv(**kwargs, detector=detector) for _ in range(n)])
    obs_n, _ = native.reset(seed=11)
    obs_r, _ = reference.reset(seed=11)
    np.testing.assert_array_equal(obs_n, obs_r)
    rng = np.random.default_rng(12)
    actions = np.clip(rng.normal(0.6, 0.5, size=(steps, n, 1)), -1.0, 1.0).astype(np.float32)
    score_column = native.core.feature_names.index("detector_score")
    ended_scored = 0
    for a in actions:
        out_n, out_r = native.step(a), reference.step(a)
        for x, y in zip(out_n[:4], out_r[:4]):
            np.testing.assert_array_equal(x, y)
        for key in ("detector_score", "detector_phi", "episode_return", "alarm_phi", "alarm_size"):
            if key not in out_r[4]:  # no single env raised an alarm this step
                assert np.isnan(out_n[4][key]).all(), key
                continue
            mask = out_r[4].get(f"_{key}", np.ones(n, dtype=bool))
            np.testing.assert_array_equal(out_n[4][key][mask], out_r[4][key][mask])
        done = out_n[2] | out_n[3]
        if done.any() and not done.all():
            ended_scored += int(np.count_nonzero(out_n[0][done, score_column] > 0.0))
    assert ended_scored > 0


def test_input_reconstructor_scores_each_window_as_in_its_batch_in_a_batch_invariant_env():
    """The Kalman input reconstructor in a v3 env: each window alone, or in a small batch,
    gets the bits of the whole batch; its calibration (threshold) is the plain one's."""
    n = 40
    env = PipeInspectionVectorEnv(n, version="v3", detector="input_reconstruction")
    detector = env.core.detector
    assert detector.batch_invariant
    plain = env_detector({"kind": "input_reconstruction", "batch_invariant": False}, build_config(version="v3"))
    assert not plain.batch_invariant and plain.threshold == detector.threshold
    env.reset(seed=2)
    for step, (forces, speed, pressure) in _window_batches(env, 30, 10, seed=3):
        whole = detector.score_windows(forces, speed, pressure)
        for start, count in [(i, 1) for i in range(0, n, 3)] + [(1, 3), (5, 6), (2, 31)]:
            part = detector.score_windows(
                forces[start : start + count], speed[start : start + count], pressure[start : start + count]
            )
            for name in ("score", "phi", "size", "lag"):
                assert np.array_equal(getattr(part, name), getattr(whole, name)[start : start + count]), (step, name)
        reference = plain.score_windows(forces, speed, pressure)
        np.testing.assert_allclose(whole.score, reference.score, rtol=1e-9, atol=1e-12)


TORCH_THREADS = r"""
import torch
torch.set_num_threads(1)
torch.nn.functional.conv1d(torch.ones(64, 8, 512), torch.ones(8, 8, 9)).sum()  # torch's threads started
from leakgym.detectors.matched_filter import MatchedFilterDetector
from leakgym.envs.config import build_config
MatchedFilterDetector(build_config(version="v1").simulator)
print(torch.get_num_threads())
"""


@pytest.mark.slow
def test_calibrating_a_filter_bank_leaves_torchs_thread_count_as_the_user_set_it():
    """In a fresh interpreter where torch has run an op on its one thread, then a bank is
    calibrated (the kernel's threads inside the BLAS limit): before the guard
    (``leakgym.threads.torch_threads_kept``) this printed the core count."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", TORCH_THREADS], check=False, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "1"


@pytest.mark.parametrize("version,detector", [("v4", None), pytest.param("v3", "pretrained", marks=pytest.mark.slow)])
def test_one_detector_call_per_decision_plays_the_per_step_episodes_bit_for_bit(version, detector, monkeypatch):
    """A small batch-invariant core runs a decision in one simulator call and scores its
    windows in one detector call; the same env with one of each per control step (the
    large-N path) is the reference: every output equal, bit for bit, over alarms matched
    mid-decision (leak-rich sections) and episodes that end within a decision while other
    robots run on (the decision is then replayed step by step)."""
    from leakgym.envs import episode

    paused = []
    logic = episode.decision_logic

    def counted(*args):
        k = logic(*args)
        paused.append(k < args[4].time.shape[0])
        return k

    monkeypatch.setattr(episode, "decision_logic", counted)
    n, steps = 6, 400 if detector is None else 200
    kwargs = {"version": version, "scenario": SCENARIO, "episode": {"max_time_s": 4.01}, "detector": detector}
    batched = PipeInspectionVectorEnv(n, **kwargs)
    assert batched.core.batched_decisions
    per_step = PipeInspectionVectorEnv(n, **{**kwargs, "detector": batched.core.detector})
    per_step.core.batched_decisions = False
    obs_b, _ = batched.reset(seed=3)
    obs_p, _ = per_step.reset(seed=3)
    np.testing.assert_array_equal(obs_b, obs_p)
    rng = np.random.default_rng(4)
    actions = np.clip(rng.normal(0.5, 0.5, size=(steps, n, 1)), -1.0, 1.0).astype(np.float32)
    ended_mid_decision = 0
    for a in actions:
        out_b, out_p = batched.step(a), per_step.step(a)
        for x, y in zip(out_b[:4], out_p[:4]):
            np.testing.assert_array_equal(x, y)
        assert out_b[4].keys() == out_p[4].keys()
        for key, value in out_p[4].items():
            np.testing.assert_array_equal(out_b[4][key], value, err_msg=key)
        done = out_b[2] | out_b[3]
        ended_mid_decision += int(done.any() and not done.all())
    np.testing.assert_array_equal(batched.core.sim.drum_state, per_step.core.sim.drum_state)
    assert ended_mid_decision > 0 and any(paused) and len(paused) > 0.9 * steps


def test_a_single_env_decision_is_one_kernel_call_and_one_detector_call():
    """The recommended id's single env scores a decision's three windows in one detector
    call and runs its 60 samples in one kernel call (while no episode ends)."""
    import gymnasium as gym

    import leakgym  # noqa: F401  (registers the environments)

    env = gym.make("leakgym/PipeInspection-v4")
    core = env.unwrapped.core
    assert core.batched_decisions and core.decision_steps == 3
    env.reset(seed=2)
    calls = {"score": [], "advance": []}
    score, advance = core.detector.score_windows, core.sim.advance

    def counted_score(forces, speed, pressure):
        calls["score"].append(forces.shape[0])
        return score(forces, speed, pressure)

    def counted_advance(commands, active, forces, kinematics, truth):
        calls["advance"].append(forces.shape[1])
        return advance(commands, active, forces, kinematics, truth)

    core.detector.score_windows, core.sim.advance = counted_score, counted_advance
    for _ in range(20):
        env.step(np.array([0.8], dtype=np.float32))
    assert calls["score"] == [3] * 20
    assert calls["advance"] == [3 * core.sim.samples_per_step] * 20
