"""Input reconstruction: the batched Kalman smoother against the batch Gaussian posterior, and the
reconstructed leak torque, angle, force and timing against the simulator's own truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from leakgym.detectors.protocol import DetectorOutput, check_detector
from leakgym.estimation.input_reconstruction import InputReconstructor
from leakgym.angles import signed_angle_error as angle_error
from leakgym.estimation.passes import simulate_passes
from leakgym.estimation.kalman import run_smoother, smoother_gains, van_loan
from leakgym.physics.model_params import NoiseParams
from leakgym.simulator import SimulatorParams
from leakgym.config.checks import ConfigError

PARAMS = SimulatorParams()
CLEAN = dataclasses.replace(
    PARAMS, noise=NoiseParams.off(), sensor=dataclasses.replace(PARAMS.sensor, fsr_effects=False)
)
W = 128
EVENT = W // 2
ANGLES = np.arange(8) * math.pi / 4 + 0.3
SPEEDS = np.array([0.3, 0.6, 1.0, -0.3, -0.6, -1.0])


@pytest.fixture(scope="module")
def reconstructor():
    return InputReconstructor(PARAMS)


def _grid(angles, speeds):
    a, s = np.meshgrid(angles, speeds)
    return a.ravel(), s.ravel()


def _drift_offsets(rng, n, params=PARAMS, age_s=120.0):
    """Sensor offsets of the drift random walk at a random time since taring (as in operation)."""
    drift = params.noise.drift_std_per_sqrt_s
    return drift * np.sqrt(rng.uniform(0.0, age_s, n))[:, None] * rng.standard_normal((n, 2))


# -- the estimation machinery -------------------------------------------------------------


def test_van_loan_matches_the_ornstein_uhlenbeck_closed_form():
    # dz = -a z dt + dW with density q: F = e^{-a dt}, Q = q (1 - e^{-2 a dt}) / (2 a).
    a, q, dt = 37.0, 2.5, 1e-2
    f, cov = van_loan(np.array([[[-a]]]), np.array([[[q]]]), dt)
    assert f[0, 0, 0] == pytest.approx(math.exp(-a * dt), rel=1e-12)
    assert cov[0, 0, 0] == pytest.approx(q * (1.0 - math.exp(-2.0 * a * dt)) / (2.0 * a), rel=1e-10)


def test_smoother_and_filter_equal_the_batch_gaussian_posterior():
    rng = np.random.default_rng(0)
    n, m, w = 4, 2, 20
    f = scipy.linalg.expm(0.2 * rng.standard_normal((n, n)))
    g = rng.standard_normal((n, n))
    q = 0.1 * g @ g.T + 0.01 * np.eye(n)
    h = rng.standard_normal((m, n))
    r = 0.3 * np.eye(m)
    g0 = rng.standard_normal((n, n))
    p0 = g0 @ g0.T + np.eye(n)
    # Joint covariance of (z_0..z_{W-1}) and of y from z_k = F^k z_0 + sum_j F^{k-1-j} w_j.
    lift = np.zeros((w * n, w * n))
    for k in range(w):
        lift[k * n : (k + 1) * n, :n] = np.linalg.matrix_power(f, k)
        for j in range(k):
            lift[k * n : (k + 1) * n, (j + 1) * n : (j + 2) * n] = np.linalg.matrix_power(f, k - 1 - j)
    szz = lift @ scipy.linalg.block_diag(p0, *([q] * (w - 1))) @ lift.T
    big_h = np.kron(np.eye(w), h)
    syy = big_h @ szz @ big_h.T + np.kron(np.eye(w), r)
    szy = szz @ big_h.T
    y = rng.standard_normal((3, w, m))
    posterior = (szy @ np.linalg.solve(syy, y.reshape(3, -1).T)).T.reshape(3, w, n)
    gains = smoother_gains(f[None], q[None], h[None], r[None], p0[None], w)
    smoothed = np.swapaxes(run_smoother(gains, y), 0, 1)
    np.testing.assert_allclose(smoothed, posterior, atol=1e-9)
    cov = szz - szy @ np.linalg.solve(syy, szy.T)
    np.testing.assert_allclose(
        np.diagonal(gains.smoothed_cov[0], axis1=1, axis2=2), np.diagonal(cov).reshape(w, n), atol=1e-9
    )
    k = 7  # filtered estimate: the posterior given y_0..y_k only
    seen = slice(0, (k + 1) * m)
    causal = (szy[k * n : (k + 1) * n, seen] @ np.linalg.solve(syy[seen, seen], y.reshape(3, -1)[:, seen].T)).T
    np.testing.assert_allclose(run_smoother(gains, y, smooth=False)[k], causal, atol=1e-9)


def test_passes_put_the_band_centre_over_the_hole_at_the_event_sample():
    speed = np.array([0.4, -0.9])
    w = simulate_passes(
        CLEAN,
        speed,
        W,
        phi=np.array([1.0, 2.0]),
        diameter=np.full(2, 2e-3),
        pressure=np.full(2, 2e5),
        event_sample=np.array([40, 90]),
    )
    np.testing.assert_allclose(w.position[[0, 1], [40, 90]], 50.0, atol=1e-9)
    np.testing.assert_allclose(w.speed, speed[:, None] * np.ones(W), rtol=1e-12)
    # Friction opposes travel: the leak force's sign follows the speed's.
    assert np.all(np.sign(w.leak_fz[[0, 1], [40, 90]]) == np.sign(speed))


# -- reconstruction against the simulator's truth ----------------------------------------


def test_noise_free_leaks_give_angle_force_and_time_in_both_directions(reconstructor):
    phi, speed = _grid(ANGLES, SPEEDS)
    w = simulate_passes(CLEAN, speed, W, phi=phi, diameter=np.full(phi.size, 2.5e-3), pressure=np.full(phi.size, 3e5))
    out = reconstructor.estimate(w.forces, w.speed, np.full(phi.size, 3e5))
    peak = np.abs(w.leak_fz).max(axis=1)  # the simulator's own tangential force, N
    assert np.degrees(np.abs(angle_error(out.phi, phi))).max() < 0.5
    np.testing.assert_allclose(out.fz, peak, rtol=0.05)
    assert np.abs(out.lag - EVENT).max() <= 3
    assert np.all((out.phi >= 0.0) & (out.phi < 2.0 * math.pi))
    # The torque itself: Eq. 7 applied to the simulator's force, as the kernel applies it.
    true = w.leak_fz[..., None] * PARAMS.drum.membrane_radius * np.stack([-np.sin(phi), np.cos(phi)], 1)[:, None]
    error = np.sqrt(((out.torque - true) ** 2).sum(axis=(1, 2)) / (true**2).sum(axis=(1, 2)))
    assert error.max() < 0.25 and error.mean() < 0.15


def test_the_causal_filter_also_recovers_the_angle():
    phi, speed = _grid(ANGLES[::2], SPEEDS[::2])
    w = simulate_passes(CLEAN, speed, W, phi=phi, diameter=np.full(phi.size, 2.5e-3), pressure=np.full(phi.size, 3e5))
    out = InputReconstructor(PARAMS, method="filter", threshold=1.0).estimate(w.forces, w.speed, np.full(phi.size, 3e5))
    assert np.degrees(np.abs(angle_error(out.phi, phi))).max() < 1.0
    np.testing.assert_allclose(out.fz, np.abs(w.leak_fz).max(axis=1), rtol=0.1)


def test_default_noise_still_gives_the_angle_of_a_3mm_3bar_leak(reconstructor):
    rng = np.random.default_rng(7)
    phi, speed = _grid(rng.uniform(0.0, 2.0 * math.pi, 8), np.array([0.3, 0.5, -0.3, -0.5]))
    w = simulate_passes(
        PARAMS,
        speed,
        W,
        phi=phi,
        diameter=np.full(phi.size, 3e-3),
        pressure=np.full(phi.size, 3e5),
        noise_keys=rng.integers(0, 2**62, phi.size),
    )
    forces = w.forces + _drift_offsets(rng, phi.size)[:, None, :]
    out = reconstructor.estimate(forces, w.speed, np.full(phi.size, 3e5))
    rms = math.degrees(math.sqrt(np.mean(angle_error(out.phi, phi) ** 2)))
    assert rms < 3.0
    peak = np.abs(w.leak_fz).max(axis=1)
    assert math.sqrt(np.mean((out.fz / peak - 1.0) ** 2)) < 0.1
    assert np.all(out.score >= reconstructor.threshold)


# -- detector protocol and false alarms ---------------------------------------------------


def test_meets_the_detector_protocol(reconstructor):
    check_detector(reconstructor)
    rng = np.random.default_rng(1)
    forces = 0.01 * rng.standard_normal((5, W, 2))
    out = reconstructor.score_windows(forces, np.full((5, W), 0.4), np.full(5, 2e5))
    assert isinstance(out, DetectorOutput)
    for field in (out.score, out.phi, out.size):
        assert field.shape == (5,) and field.dtype == np.float64 and np.all(np.isfinite(field))
    assert out.lag.dtype == np.int64 and np.all((out.lag >= 0) & (out.lag < W))
    assert isinstance(reconstructor.threshold, float) and reconstructor.threshold > 0.0
    # A robot at rest feels no friction force (Eq. 2 smoothed at v = 0): no evidence.
    still = reconstructor.score_windows(forces, np.zeros((5, W)), np.full(5, 2e5))
    assert np.all(still.score == 0.0) and np.all(np.isfinite(still.phi))
    # Deterministic: the same windows give the same outputs.
    again = reconstructor.score_windows(forces, np.full((5, W), 0.4), np.full(5, 2e5))
    np.testing.assert_array_equal(out.score, again.score)


def test_false_alarm_rate_on_fresh_leak_free_windows_matches_the_target():
    target = 0.05
    det = InputReconstructor(PARAMS, false_alarm_probability=target, calibration_windows=4096)
    rng = np.random.default_rng(11)  # not the calibration's seed
    speed = np.exp(rng.uniform(math.log(0.05), math.log(1.3), 600)) * rng.choice([-1.0, 1.0], 600)
    w = simulate_passes(
        PARAMS,
        speed,
        W,
        noise_keys=rng.integers(0, 2**62, 600),
        windows_per_pass=4,
        vibration_phase=rng.uniform(0.0, 2.0 * math.pi, 600),
    )
    forces = w.forces + np.repeat(_drift_offsets(rng, 600), 4, axis=0)[:, None, :]
    out = det.score_windows(forces, w.speed, np.full(forces.shape[0], 2e5))
    rate = float(np.mean(out.score >= det.threshold))
    assert 0.5 * target < rate < 1.6 * target
    slow = np.abs(w.speed[:, 0]) < 0.25
    assert 0.3 * target < float(np.mean(out.score[slow] >= det.threshold)) < 2.0 * target
    assert 0.3 * target < float(np.mean(out.score[~slow] >= det.threshold)) < 2.0 * target


def test_an_explicit_threshold_is_used_as_given():
    assert InputReconstructor(PARAMS, threshold=3.5).threshold == 3.5


# -- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "options, field",
    [
        ({"method": "wiener"}, "method"),
        ({"input_model": "white"}, "input_model"),
        ({"window_samples": 4}, "window_samples"),
        ({"false_alarm_probability": 0.9}, "false_alarm_probability"),
        ({"input_bandwidth": -1.0}, "input_bandwidth"),
        ({"thresold": 2.0}, "thresold"),
        ({"offset_time_s": "long"}, "offset_time_s"),
    ],
)
def test_bad_options_name_the_field(options, field):
    with pytest.raises(ConfigError, match=field):
        InputReconstructor(PARAMS, **options)


def test_bad_windows_name_the_argument_and_value():
    det = InputReconstructor(PARAMS, threshold=1.0)
    good = np.zeros((2, W, 2)), np.full((2, W), 0.5), np.full(2, 2e5)
    with pytest.raises(ValueError, match=r"forces must have shape \(N, 128, 2\)"):
        det.estimate(np.zeros((2, 100, 2)), good[1], good[2])
    with pytest.raises(ValueError, match=r"speed must have shape \(2, 128\)"):
        det.estimate(good[0], np.zeros((2, 127)), good[2])
    bad = good[0].copy()
    bad[1, 17, 0] = np.nan
    with pytest.raises(ValueError, match=r"forces\[1, 17, 0\] = .*nan"):
        det.estimate(bad, good[1], good[2])
    with pytest.raises(ValueError, match=r"pressure\[1\] = .*-1"):
        det.estimate(good[0], good[1], np.array([2e5, -1.0]))
    with pytest.raises(ConfigError, match="params"):
        InputReconstructor({"noise": {}})
