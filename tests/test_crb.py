"""Cramér-Rao bounds: the numerical Fisher routine against closed forms, scaling laws, an
efficient estimator reaching the bound, and the leak bound from the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leakgym.angles import signed_angle_error as angle_error
from leakgym.estimation.crb import (
    bound_std,
    efficiency,
    efficiency_by_snr,
    leak_fisher,
    numerical_fisher,
    phi_fz_crb,
    sinusoid_crb,
)
from leakgym.estimation.crb import sinusoid_signal
from leakgym.simulator import SimulatorParams
from leakgym.config.checks import ConfigError

PARAMS = SimulatorParams()


@pytest.mark.parametrize("n, amplitude, noise_std", [(128, 1.0, 0.1), (64, 0.3, 0.02), (500, 2.0, 1.5)])
def test_numerical_fisher_equals_the_rife_boorstyn_closed_form(n, amplitude, noise_std):
    bound = sinusoid_crb(n, amplitude, noise_std, phase=0.7)
    # var(phase) >= 2 sigma^2 / (N A^2), var(A) >= 2 sigma^2 / N (exact on the DFT grid).
    np.testing.assert_allclose(bound.phase_std, math.sqrt(2.0 * noise_std**2 / (n * amplitude**2)), rtol=1e-3)
    np.testing.assert_allclose(bound.amplitude_std, math.sqrt(2.0 * noise_std**2 / n), rtol=1e-3)
    np.testing.assert_allclose(bound.phase_std, bound.phase_std_closed_form, rtol=1e-3)
    np.testing.assert_allclose(bound.phase_std, 1.0 / np.sqrt(bound.snr), rtol=1e-3)


def test_numerical_fisher_equals_the_exact_finite_sample_fisher_off_the_grid():
    n, f, a, phase, sigma = 50, 0.1234, 1.3, 0.4, 0.2
    arg = 2.0 * math.pi * f * np.arange(n) + phase
    # d mu / d phase = -A sin(arg), d mu / d A = cos(arg).
    grad = np.stack([-a * np.sin(arg), np.cos(arg)])
    exact = grad @ grad.T / sigma**2
    numeric = numerical_fisher(lambda t: sinusoid_signal(n, f, t), [[phase, a]], sigma, [1e-4, 1e-4])[0]
    np.testing.assert_allclose(numeric, exact, rtol=1e-6)
    # The bound with the amplitude unknown is the Schur complement's inverse, never below.
    assert bound_std(numeric[None])[0, 0] >= bound_std(numeric[None], keep=[0])[0, 0]
    np.testing.assert_allclose(
        bound_std(numeric[None])[0, 0], math.sqrt(1.0 / (exact[0, 0] - exact[0, 1] ** 2 / exact[1, 1])), rtol=1e-6
    )


def test_least_squares_phase_fit_reaches_the_bound_at_high_snr():
    n, f, a, sigma, phase = 100, 0.1, 1.0, 0.1, 1.1
    trials = 4000
    rng = np.random.default_rng(3)
    k = np.arange(n)
    basis = np.stack([np.cos(2 * math.pi * f * k), np.sin(2 * math.pi * f * k)], axis=1)
    y = a * np.cos(2 * math.pi * f * k + phase) + sigma * rng.standard_normal((trials, n))
    # A cos(wk + p) = A cos p cos wk - A sin p sin wk: linear least squares, then the angle.
    coef, *_ = np.linalg.lstsq(basis, y.T, rcond=None)
    estimate = np.arctan2(-coef[1], coef[0])
    rmse = math.sqrt(np.mean(angle_error(estimate, phase) ** 2))
    bound = float(sinusoid_crb(n, a, sigma, frequency=f).phase_std[0])
    assert 0.95 < efficiency(bound, rmse) < 1.05


@pytest.fixture(scope="module")
def leak_bound():
    # 2 mm hole passed at 0.5 m/s, default white sensor noise; 8 angles.
    angles = np.arange(8) * math.pi / 4 + 0.2
    return angles, leak_fisher(PARAMS, angles, 0.25, 0.5, 2e-3)


def test_leak_phi_bound_averages_to_one_over_root_snr(leak_bound):
    # For y linear in the torque, y = F R (-sin phi g_x + cos phi g_y): averaged over phi,
    # |dy/dphi|^2 and |y|^2 have the same mean, so mean(1 / var_phi) = mean(snr) (known F, t).
    _, bound = leak_bound
    phi_only = bound_std(bound.fisher, keep=[0])[:, 0]
    np.testing.assert_allclose(np.mean(1.0 / phi_only**2), np.mean(bound.snr), rtol=2e-3)
    # Known angle and time: y is proportional to F_z, so var(F_z) = F_z^2 / snr.
    fz_only = bound_std(bound.fisher, keep=[1])[:, 0]
    np.testing.assert_allclose(fz_only, 0.25 / np.sqrt(bound.snr), rtol=2e-3)
    # A nuisance parameter never lowers the bound.
    assert np.all(bound.phi_std_unknown_time_rad >= bound.phi_std_rad * (1.0 - 1e-12))
    assert np.all(bound.fz_std_unknown_time_N >= bound.fz_std_N * (1.0 - 1e-12))
    assert np.all(bound.time_std_s > 0.0)


def test_leak_bound_scales_with_amplitude_and_noise(leak_bound):
    angles, bound = leak_bound
    phi, fz = phi_fz_crb(PARAMS, angles[:2], 0.5, 0.5, 2e-3)
    # Twice the force: half the angle bound, the same force bound in newtons (y is about
    # proportional to F_z; the drum's weak nonlinearity is the residual).
    np.testing.assert_allclose(phi, bound.phi_std_rad[:2] / 2.0, rtol=5e-3)
    np.testing.assert_allclose(fz, bound.fz_std_N[:2], rtol=5e-3)
    phi3, fz3 = phi_fz_crb(PARAMS, angles[:2], 0.25, 0.5, 2e-3, noise_std=3.0 * PARAMS.noise.sensor_noise_std)
    np.testing.assert_allclose(phi3, 3.0 * bound.phi_std_rad[:2], rtol=1e-9)
    np.testing.assert_allclose(fz3, 3.0 * bound.fz_std_N[:2], rtol=1e-9)
    # Travel direction does not change what the sensors can tell.
    back = leak_fisher(PARAMS, angles[:2], 0.25, -0.5, 2e-3)
    np.testing.assert_allclose(back.phi_std_rad, bound.phi_std_rad[:2], rtol=1e-6)


def test_efficiency_by_snr_groups_trials():
    snr = np.array([10.0, 12.0, 100.0, 120.0, 1000.0])
    bound = np.array([0.1, 0.1, 0.03, 0.03, 0.01])
    error = np.array([0.2, -0.2, 0.03, -0.03, 0.5])
    bins = efficiency_by_snr(snr, bound, error, [5.0, 15.0, 25.0])
    np.testing.assert_array_equal(bins.count, [2, 2])
    np.testing.assert_allclose(bins.rmse, [0.2, 0.03])
    np.testing.assert_allclose(bins.efficiency, [0.5, 1.0])


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda: sinusoid_crb(64, 1.0, -0.1), "noise_std"),
        (lambda: sinusoid_crb(64, 0.0, 0.1), "amplitude"),
        (lambda: sinusoid_crb(64, 1.0, 0.1, frequency=0.7), "frequency"),
        (lambda: sinusoid_crb(2, 1.0, 0.1), "n"),
        (lambda: phi_fz_crb(PARAMS, 0.0, -0.3, 0.5, 2e-3), "fz_peak"),
        (lambda: phi_fz_crb(PARAMS, 0.0, 0.3, 0.5, 2e-3, noise_std=0.0), "noise_std"),
        (lambda: phi_fz_crb(PARAMS, 0.0, 0.3, 5.0, 2e-3), "speed"),
        (lambda: efficiency_by_snr([1.0], [0.1], [0.1], [3.0, 1.0]), "edges_db"),
    ],
)
def test_bad_input_names_the_field(call, field):
    with pytest.raises(ConfigError, match=field):
        call()
