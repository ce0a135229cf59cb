"""Local ML refinement of phi (MLRefiner), its opt-in use by both detectors, the bound's
pressure under the dwell seal law, and the idealised splits of the dataset configs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from leakgym.angles import angle_error
from leakgym.datasets.config import dataset_config
from leakgym.detectors.matched_filter import MatchedFilterDetector
from leakgym.detectors.ml_refine import MLRefiner
from leakgym.envs.config import build_config
from leakgym.estimation.crb import clean_params, leak_fisher
from leakgym.estimation.passes import pressure_for_peak_force, simulate_passes
from leakgym.learned.detector import TorchDetector
from leakgym.physics.model_params import NoiseParams, SensorParams
from leakgym.scenario import ScenarioParams
from leakgym.shipped import pretrained_path
from leakgym.simulator import SimulatorParams

ROOT = Path(__file__).resolve().parents[1]
W = 128
# Nominal v0 drum, white sensor noise only: the linear model's own setting.
WHITE = SimulatorParams(
    noise=dataclasses.replace(NoiseParams.off(), sensor_white=True, sensor_noise_std=0.01),
    sensor=SensorParams(fsr_effects=False),
    scenario=ScenarioParams(leak_count_range=(1, 1), joints=False, deposits=False, drum_variation=0.0),
)
V1 = build_config({}, version="v1").simulator


def passes(params, speed, phi, diameter, pressure, event):
    n = len(speed)
    return simulate_passes(
        clean_params(params),
        np.asarray(speed, float),
        W,
        phi=np.asarray(phi, float),
        diameter=np.full(n, diameter) if np.isscalar(diameter) else np.asarray(diameter),
        pressure=np.full(n, pressure),
        event_sample=np.asarray(event),
        settle_samples=0,
    )


@pytest.mark.parametrize("params", [WHITE, V1], ids=["v0", "v1"])
def test_noise_free_refit_recovers_angle_force_and_time(params):
    """On the simulator's noise-free windows (small leaks, both directions, off-grid speeds)
    the refit returns the true angle, peak force and event sample from a lag 3 samples off."""
    rng = np.random.default_rng(3)
    n = 8
    speed = rng.uniform(0.12, 1.1, n) * np.where(np.arange(n) % 2, -1.0, 1.0)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    event = rng.integers(30, 100, n)
    w = passes(params, speed, phi, 1.0e-3, 3e5, event)
    out = MLRefiner(params, W)(w.forces, w.speed, event + rng.choice([-3.0, 3.0], n))
    assert np.degrees(angle_error(out["phi"], phi)).max() < 0.05
    np.testing.assert_allclose(out["size"], np.abs(w.leak_fz).max(axis=1), rtol=0.01)
    np.testing.assert_allclose(out["lag"], event, atol=0.15)


def test_refit_reaches_the_cramer_rao_bound_in_white_noise():
    """Monte Carlo on one faint leak in white noise: the refit's phi RMSE is within 15 % of the
    bound with the passing time unknown (computed independently, by the Fisher information of
    the simulator's window), and not below it by more than the sampling error."""
    rng = np.random.default_rng(11)
    speed, phi, d, p, event = 0.45, 2.0, 1.0e-3, 2e5, 64
    trials = 300
    clean = passes(WHITE, [speed], [phi], d, p, [event])
    fz = float(np.abs(clean.leak_fz).max())
    bound = leak_fisher(WHITE, phi, fz, speed, d, window_samples=W, event_sample=event)
    std = float(bound.phi_std_unknown_time_rad[0])
    assert 0.01 < std < 0.1  # a bound of 0.5-5 deg: the target bins
    noise = WHITE.noise.sensor_noise_std * rng.standard_normal((trials, W, 2))
    forces = clean.forces + noise
    out = MLRefiner(WHITE, W)(forces, np.full((trials, W), speed), np.full(trials, event + 1.0))
    rmse = float(np.sqrt(np.mean(angle_error(out["phi"], phi) ** 2)))
    assert rmse < 1.15 * std
    assert rmse > 0.85 * std  # ~4 sigma of the RMSE's sampling error at 300 trials


def test_offsets_option_removes_a_channel_offset():
    w = passes(WHITE, [0.5], [1.0], 1.5e-3, 3e5, [60])
    shifted = w.forces + np.array([0.05, -0.03])
    plain = MLRefiner(WHITE, W)(shifted, w.speed, np.array([60.0]))
    fitted = MLRefiner(WHITE, W, offsets=True)(shifted, w.speed, np.array([60.0]))
    assert np.degrees(angle_error(fitted["phi"], 1.0))[0] < 0.05
    assert np.degrees(angle_error(plain["phi"], 1.0))[0] > 5 * np.degrees(angle_error(fitted["phi"], 1.0))[0]


def test_refiner_rejects_bad_input():
    with pytest.raises(Exception, match="diameters_mm"):
        MLRefiner(WHITE, W, diameters_mm=())
    with pytest.raises(ValueError, match="forces must be"):
        MLRefiner(WHITE, W)(np.zeros((2, W, 2)), np.zeros((2, W)), np.zeros(3))


def test_matched_filter_refinement_is_opt_in_and_leaves_the_score():
    """Default: the bank's estimates; refine_ml=True: the score is unchanged and
    only strong windows' estimates move, to within the noise of the truth."""
    params = dataclasses.replace(WHITE, noise=dataclasses.replace(WHITE.noise, sensor_noise_std=0.002))
    plain = MatchedFilterDetector(params, speed_bins=6, calibration_samples=5_000)
    refined = MatchedFilterDetector(params, speed_bins=6, calibration_samples=5_000, refine_ml=True)
    assert plain.refiner is None
    rng = np.random.default_rng(5)
    n = 12
    speed = rng.uniform(0.2, 1.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    w = passes(params, speed, phi, 1.0e-3, 3e5, np.full(n, 64))
    forces = w.forces + 0.002 * rng.standard_normal(w.forces.shape)
    forces[-3:] = 0.002 * rng.standard_normal((3, W, 2))  # leak-free windows
    a = plain.score_windows(forces, w.speed, np.full(n, 3e5))
    b = refined.score_windows(forces, w.speed, np.full(n, 3e5))
    np.testing.assert_array_equal(a.score, b.score)
    weak = a.score < plain.threshold
    assert weak[-3:].all() and not weak[:-3].any()
    np.testing.assert_array_equal(a.phi[weak], b.phi[weak])
    err_a = np.degrees(angle_error(a.phi[:-3], phi[:-3]))
    err_b = np.degrees(angle_error(b.phi[:-3], phi[:-3]))
    assert np.sqrt(np.mean(err_b**2)) < np.sqrt(np.mean(err_a**2))


def test_torch_detector_refinement_is_opt_in():
    path = pretrained_path("classifier")
    plain = TorchDetector.from_checkpoint(path, params=V1)
    refined = TorchDetector.from_checkpoint(path, params=V1, refine_ml=True, refine_threshold=0.0)
    assert plain.refiner is None and refined.refiner is not None
    rng = np.random.default_rng(2)
    n = 6
    speed = rng.uniform(0.3, 1.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    w = passes(V1, speed, phi, 2.0e-3, 4e5, np.full(n, 64))
    forces = w.forces + 0.01 * rng.standard_normal(w.forces.shape)
    a = plain.predict(forces, w.speed, np.full(n, 4e5))
    b = refined.predict(forces, w.speed, np.full(n, 4e5))
    np.testing.assert_array_equal(a["score"], b["score"])
    np.testing.assert_array_equal(a["diameter"], b["diameter"])
    assert np.degrees(angle_error(b["phi"], phi)).max() < 1.0


def test_bound_pressure_under_the_dwell_seal_law():
    """v1 (dwell seal): at the solved pressure the simulator's own truth channel peaks at the
    requested force; v0's speed law keeps the closed form."""
    speed, d = np.array([0.3, 0.9, -0.7]), np.array([0.6e-3, 0.8e-3, 2.5e-3])
    fz = np.array([0.02, 0.05, 0.8])
    p = pressure_for_peak_force(V1, fz, d, speed)
    w = simulate_passes(clean_params(V1), speed, W, phi=np.zeros(3), diameter=d, pressure=p, settle_samples=0)
    np.testing.assert_allclose(np.abs(w.leak_fz).max(axis=1), fz, rtol=2e-3)
    p0 = pressure_for_peak_force(WHITE, fz, d, speed)
    w0 = simulate_passes(clean_params(WHITE), speed, W, phi=np.zeros(3), diameter=d, pressure=p0, settle_samples=0)
    np.testing.assert_allclose(np.abs(w0.leak_fz).max(axis=1), fz, rtol=2e-3)


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "configs" / "dataset").glob("*.yaml")))
def test_ideal_splits_are_nominal_with_white_noise_only(name):
    config = dataset_config(ROOT / "configs" / "dataset" / name)
    if "ideal" not in config.splits:
        pytest.skip("no ideal split")
    params = config.split_params("ideal")[0]
    sc, noise = params.scenario, params.noise
    assert sc.drum_variation == 0.0
    assert sc.friction_coefficient_range is None
    assert sc.seal_time_variation == 0.0
    assert sc.sensor_gain_variation == 0.0
    assert not (noise.roughness or noise.vibration or noise.drift or noise.stick_slip)
    assert noise.sensor_white and noise.sensor_noise_std > 0.0
    assert not params.sensor.fsr_effects


def test_window_scan_recovers_from_a_far_starting_lag():
    rng = np.random.default_rng(7)
    n = 6
    speed = rng.uniform(0.3, 1.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    event = rng.integers(40, 90, n)
    w = passes(WHITE, speed, phi, 1.0e-3, 3e5, event)
    forces = w.forces + 0.002 * rng.standard_normal(w.forces.shape)
    start = event + np.where(np.arange(n) % 2, 30.0, -30.0)
    scanned = MLRefiner(WHITE, W, scan_window=True)(forces, w.speed, start)
    assert np.degrees(angle_error(scanned["phi"], phi)).max() < 1.0
    np.testing.assert_allclose(scanned["lag"], event, atol=0.5)
    local = MLRefiner(WHITE, W)(forces, w.speed, start)
    assert np.abs(local["lag"] - event).min() > 20.0  # a local fit stays near its start
