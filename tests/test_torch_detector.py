"""TorchDetector: the detector protocol, and a checkpoint plugged into PipeInspection-v0 and its
native vector env with one argument."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import leakgym  # noqa: F401  (registers the environments)
from leakgym.config.build import to_dict
from leakgym.config.checks import ConfigError
from leakgym.detectors.protocol import DetectorOutput, LeakDetector
from leakgym.envs.vector import PipeInspectionVectorEnv
from leakgym.io.errors import CheckpointError
from leakgym.learned.checkpoint import save_checkpoint
from leakgym.learned.detector import TorchDetector
from leakgym.learned.model import LeakNet, ModelParams
from leakgym.physics.model_params import TimingParams
from leakgym.simulator import SimulatorParams

WINDOW = 64
ENV_ID = "leakgym/PaperInspection-v0"
STATS = {
    "force_scale": [0.05, 0.05],
    "speed_scale": [0.05],
    "cond_mean": [0.6, 0.0, 3.5e5],
    "cond_std": [0.3, 0.01, 1.4e5],
    "size_mean": [-1.0, -6.0],
    "size_std": [1.0, 0.5],
}


def write_checkpoint(path, threshold: float = 0.7, **detector) -> None:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        model = LeakNet(
            WINDOW,
            ModelParams(channels=(8, 8), kernel_sizes=(9, 5), strides=(4, 2), hidden=16, templates=2, template_taps=9),
        )
    model.set_normalisation(STATS)
    save_checkpoint(
        path,
        {
            "config": {},
            "model": to_dict(model.params),
            "normalisation": model.normalisation(),
            "detector": {
                "window_samples": WINDOW,
                "sample_rate_hz": 1000.0,
                "stride": 20,
                "threshold": threshold,
                **detector,
            },
            "state_dict": model.state_dict(),
        },
    )


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "best.pt"
    write_checkpoint(path)
    return path


def random_windows(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (
        0.05 * rng.standard_normal((n, WINDOW, 2)),
        np.full((n, WINDOW), 0.5) * rng.choice([-1, 1], (n, 1)),
        rng.uniform(1e5, 6e5, n),
    )


def test_meets_the_detector_protocol_batched(checkpoint):
    detector = TorchDetector.from_checkpoint(checkpoint, batch_size=7)
    assert isinstance(detector, LeakDetector) and detector.window_samples == WINDOW and detector.threshold == 0.7
    forces, speed, pressure = random_windows(20)
    out = detector.score_windows(forces, speed, pressure)
    assert isinstance(out, DetectorOutput)
    for field in (out.score, out.phi, out.size, out.lag):
        assert field.shape == (20,)
    assert out.lag.dtype == np.int64 and np.all((out.lag >= 0) & (out.lag < WINDOW))
    assert np.all((out.phi >= 0) & (out.phi < 2 * math.pi)) and np.all(out.size > 0) and np.all(out.score > 0)
    # Chunking the batch changes nothing; each window is scored on its own.
    whole = TorchDetector.from_checkpoint(checkpoint, batch_size=4096).score_windows(forces, speed, pressure)
    np.testing.assert_allclose(whole.score, out.score, rtol=1e-6)
    single = detector.score_windows(forces[3:4], speed[3:4], pressure[3:4])
    np.testing.assert_allclose(single.score, out.score[3:4], rtol=1e-6)
    with pytest.raises(ValueError, match=r"forces must have shape \(N, 64, 2\)"):
        detector.score_windows(forces[:, :10], speed, pressure)
    with pytest.raises(ValueError, match="pressure must have shape"):
        detector.score_windows(forces, speed, pressure[:3])


def test_checkpoint_plugs_into_the_single_env(checkpoint):
    env = gym.make(ENV_ID, detector=str(checkpoint))
    detector = env.unwrapped.detector
    assert isinstance(detector, TorchDetector)
    obs, _ = env.reset(seed=3)
    core = env.unwrapped.core
    for _ in range(40):
        obs, _reward, terminated, truncated, info = env.step(np.array([0.6], dtype=np.float32))
        assert env.observation_space.contains(obs)
        # The env's score is the detector's on the newest window it holds.
        again = detector.score_windows(core.forces[:, -WINDOW:], core.speeds[:, -WINDOW:], core.sim.pressure)
        assert info["detector_score"] == pytest.approx(float(again.score[0]), rel=1e-6)
        assert not (terminated or truncated)
    env.close()
    # A config mapping works too, with its options (here a threshold).
    env = gym.make(ENV_ID, detector={"checkpoint": str(checkpoint), "threshold": 0.25})
    assert env.unwrapped.detector.threshold == 0.25
    env.close()


def test_vector_env_scores_all_robots_in_one_call_and_matches_single_envs(checkpoint):
    envs = gym.make_vec(ENV_ID, num_envs=3, detector=str(checkpoint))
    base = envs.unwrapped if hasattr(envs, "unwrapped") else envs
    assert isinstance(base, PipeInspectionVectorEnv)
    calls = []
    original = base.detector.score_windows

    def spy(forces, speed, pressure):
        calls.append(forces.shape)
        return original(forces, speed, pressure)

    base.detector.score_windows = spy
    envs.reset(seed=11)
    singles = [gym.make(ENV_ID, detector=str(checkpoint)) for _ in range(3)]
    for i, env in enumerate(singles):
        env.reset(seed=11 + i)
    rng = np.random.default_rng(0)
    for _ in range(25):
        actions = rng.uniform(0.2, 1.0, (3, 1)).astype(np.float32)
        _, _, _, _, infos = envs.step(actions)
        expected = [env.step(actions[i])[4]["detector_score"] for i, env in enumerate(singles)]
        np.testing.assert_allclose(infos["detector_score"], expected, rtol=1e-5)
    assert len(calls) == 25 and all(shape == (3, WINDOW, 2) for shape in calls)
    envs.close()


def test_mismatches_are_refused(checkpoint, tmp_path):
    params = SimulatorParams(timing=TimingParams(sample_rate_hz=500.0, substep_s=1e-3))
    with pytest.raises(ConfigError, match=r"trained at 1000.0 Hz.*sample_rate_hz=500"):
        TorchDetector.from_checkpoint(checkpoint, params=params)
    last = tmp_path / "last.pt"
    write_checkpoint(last, threshold=math.inf)
    with pytest.raises(CheckpointError, match="no alarm threshold"):
        TorchDetector.from_checkpoint(last)
    assert TorchDetector.from_checkpoint(last, threshold=2.0).threshold == 2.0
    with pytest.raises(ConfigError, match="neither a detector name"):
        gym.make(ENV_ID, detector=str(tmp_path / "weights.bin"))


def test_temperature_scaling_recovers_the_concentration_and_intervals_cover():
    """Angles drawn from von Mises laws of known concentrations: the fitted temperature undoes
    a deliberate 3x overconfidence, and the 90 % intervals of the true laws cover 90 %."""
    from leakgym.learned.calibration import fit_temperature, interval_half_width

    rng = np.random.default_rng(0)
    kappa = np.exp(rng.uniform(-1.0, 8.0, 40000))
    phi = rng.uniform(0.0, 2 * np.pi, kappa.size)
    error = rng.vonmises(0.0, kappa)
    assert abs(fit_temperature(3.0 * kappa, phi + error, phi) - 1 / 3) < 0.01
    width = interval_half_width(kappa, 0.9)
    assert abs(np.mean(np.abs(error) <= width) - 0.9) < 0.006
    # Large concentrations: the normal limit 1.645 / sqrt(kappa); none: 90 % of the circle.
    np.testing.assert_allclose(interval_half_width([1e4, 1e5]), 1.6448536 / np.sqrt([1e4, 1e5]), rtol=1e-3)
    assert abs(interval_half_width(1e-6) - 0.9 * np.pi) < 1e-2


def test_power_calibration_recovers_a_concentration_dependent_miscalibration():
    """A network that claims kappa_true^(1/1.3) / 0.5 (faint windows overconfident, clear ones
    underconfident): the power law recovers tau = 0.5^1.3 and beta = 1.3, where one
    temperature cannot, and the calibrated intervals cover 90 % at both ends."""
    from leakgym.learned.calibration import fit_power_calibration, fit_temperature, interval_half_width

    rng = np.random.default_rng(1)
    kappa = np.exp(rng.uniform(-1.0, 8.0, 40000))
    phi = rng.uniform(0.0, 2 * np.pi, kappa.size)
    error = rng.vonmises(0.0, kappa)
    claimed = kappa ** (1 / 1.3) / 0.5
    tau, beta = fit_power_calibration(claimed, phi + error, phi)
    assert abs(beta - 1.3) < 0.03 and abs(tau / 0.5**1.3 - 1.0) < 0.05
    covered = np.abs(error) <= interval_half_width(tau * claimed**beta, 0.9)
    single = np.abs(error) <= interval_half_width(fit_temperature(claimed, phi + error, phi) * claimed, 0.9)
    faint, clear = kappa < np.exp(1.0), kappa > np.exp(6.0)
    for part in (faint, clear):
        assert abs(covered[part].mean() - 0.9) < 0.02
    assert max(abs(single[faint].mean() - 0.9), abs(single[clear].mean() - 0.9)) > 0.04
    assert fit_power_calibration([], [], []) == (1.0, 1.0)


def test_the_checkpoints_temperature_scales_the_concentration(checkpoint, tmp_path):
    plain = TorchDetector.from_checkpoint(checkpoint)
    path = tmp_path / "scaled.pt"
    write_checkpoint(path, phi_concentration_scale=0.25)
    scaled = TorchDetector.from_checkpoint(path)
    windows = random_windows(16)
    a, b = plain.predict(*windows), scaled.predict(*windows)
    np.testing.assert_allclose(b["phi_concentration"], 0.25 * a["phi_concentration"], rtol=1e-12)
    assert np.all(b["phi_half_width_90"] >= a["phi_half_width_90"])
    np.testing.assert_array_equal(a["phi"], b["phi"])
    write_checkpoint(tmp_path / "power.pt", phi_concentration_scale=0.25, phi_concentration_power=1.5)
    c = TorchDetector.from_checkpoint(tmp_path / "power.pt").predict(*windows)
    np.testing.assert_allclose(c["phi_concentration"], 0.25 * a["phi_concentration"] ** 1.5, rtol=1e-12)
    write_checkpoint(tmp_path / "bad.pt", phi_concentration_power=-1.0)
    with pytest.raises(CheckpointError, match="phi_concentration_power=-1.0"):
        TorchDetector.from_checkpoint(tmp_path / "bad.pt")
    write_checkpoint(path, phi_concentration_scale=-1.0)
    with pytest.raises(CheckpointError, match="phi_concentration_scale"):
        TorchDetector.from_checkpoint(path)


def test_windows_touching_a_standstill_score_zero(checkpoint, tmp_path):
    path = tmp_path / "guarded.pt"
    write_checkpoint(path, threshold=-1.0, standstill_speed=0.02)
    plain, guarded = TorchDetector.from_checkpoint(checkpoint), TorchDetector.from_checkpoint(path)
    assert plain.standstill_speed == 0.0 and guarded.standstill_speed == 0.02
    forces, speed, pressure = random_windows(6)
    speed[:3, 10] = 0.01 * np.sign(speed[:3, 0])  # three windows pass (nearly) through a stop
    a, b = plain.predict(forces, speed, pressure), guarded.predict(forces, speed, pressure)
    assert np.all(b["score"][:3] == 0.0) and np.all(a["score"][:3] > 0.0)
    np.testing.assert_array_equal(a["score"][3:], b["score"][3:])
    np.testing.assert_array_equal(a["phi"], b["phi"])


def test_batch_invariant_scoring_gives_each_window_its_bits_in_any_batch(checkpoint):
    """A small checkpoint (no matched-filter inputs): batch-invariant scoring equals itself on
    every sub-batch, bit for bit, equals plain scoring up to float32 rounding, and leaves the
    detector's own model untouched (the scoring twin is a copy)."""
    from torch import nn

    from leakgym.learned.invariance import AlignedLinear

    plain = TorchDetector.from_checkpoint(checkpoint)
    invariant = TorchDetector.from_checkpoint(checkpoint, batch_invariant=True, batch_size=100)
    assert invariant.batch_size == 96  # a whole number of 16-row blocks
    assert not any(isinstance(m, AlignedLinear) for m in invariant.model.modules())
    assert any(isinstance(m, AlignedLinear) for m in invariant._scoring_model.modules())
    assert all(m.in_features % 16 == 0 for m in invariant._scoring_model.modules() if isinstance(m, nn.Linear))
    forces, speed, pressure = random_windows(230, seed=4)
    whole = invariant.predict(forces, speed, pressure)
    for start, n in [(0, 1), (5, 1), (3, 2), (7, 15), (9, 17), (100, 130)]:
        part = invariant.predict(forces[start : start + n], speed[start : start + n], pressure[start : start + n])
        for key, value in part.items():
            assert np.array_equal(value, whole[key][start : start + n]), (start, n, key)
    reference = plain.predict(forces, speed, pressure)
    for key in ("score", "phi_concentration", "fz", "diameter", "lag"):
        np.testing.assert_allclose(whole[key], reference[key], rtol=1e-4, atol=1e-6, err_msg=key)
    assert invariant.predict(forces[:0], speed[:0], pressure[:0])["score"].shape == (0,)
    with pytest.raises(ConfigError, match="batch_invariant"):
        TorchDetector.from_checkpoint(checkpoint, batch_invariant="yes")


@pytest.mark.parametrize("traced", [True, False])
def test_the_shipped_leaknet_gives_the_same_bits_on_one_thread_as_on_several(traced):
    """Small batches score on one torch thread (``threads.single_threaded_torch``), larger
    ones on the caller's: the network's outputs of a batch have the same bits either way, so
    the batch size that picks the thread count picks no rounding; the limit restores the
    caller's count."""
    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config
    from leakgym.learned.invariance import pad_rows
    from leakgym.learned.model import run_model
    from leakgym.threads import TORCH_ONE_THREAD_MAX_ROWS, single_threaded_torch

    detector = make_detector(
        {"kind": "pretrained", "traced": traced}, build_config(version="v4").simulator, batch_invariant=True
    )
    rng = np.random.default_rng(5)
    w = detector.window_samples
    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        for rows in (1, 16, TORCH_ONE_THREAD_MAX_ROWS, 3 * TORCH_ONE_THREAD_MAX_ROWS):
            forces = rng.normal(0.0, 0.3, (rows, w, 2)) + rng.normal(2.0, 0.5, (rows, 1, 2))
            speed = rng.uniform(0.2, 1.3, (rows, 1)) * rng.choice([-1.0, 1.0], (rows, 1))
            speed = speed + 0.01 * rng.normal(size=(rows, w))
            pressure = rng.uniform(1e5, 6e5, rows)
            mf = detector.mf_inputs(forces, speed)
            inputs = [pad_rows(x) for x in (forces, speed, pressure, mf)]

            def scores(inputs=inputs):
                return run_model(detector._scoring_model, *inputs[:3], mf=inputs[3], graph=detector.inference_graph())

            several = scores()
            with single_threaded_torch(rows):
                one = scores() if rows <= TORCH_ONE_THREAD_MAX_ROWS else None
                assert torch.get_num_threads() == (1 if rows <= TORCH_ONE_THREAD_MAX_ROWS else 2)
            assert torch.get_num_threads() == 2
            if one is None:
                torch.set_num_threads(1)
                one = scores()
                torch.set_num_threads(2)
            for key, value in several.items():
                assert np.array_equal(value, one[key], equal_nan=True), (rows, key)
    finally:
        torch.set_num_threads(saved)
