"""The Cramér-Rao bound under the pipe noise: the whitened Fisher information against the dense
covariance, closed forms (white and AR(1) noise), a Monte-Carlo maximum-likelihood estimate,
and, on a dataset's replay, the white-noise bound of ``leakgym.estimation.crb``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from leakgym.config.checks import ConfigError
from leakgym.config.files import load_yaml
from leakgym.datasets.config import dataset_config
from leakgym.datasets.generate import LeakShift, generate_dataset, simulate_task, split_tasks
from leakgym.datasets.replay import crossings, leak_gradients, noise_free
from leakgym.datasets.storage import load_dataset
from leakgym.detectors.genie import Whitener, fit_whitener, whiten
from leakgym.estimation.crb import bound_std, leak_fisher, sinusoid_crb, sinusoid_signal
from leakgym.estimation.pipe_crb import leak_bounds, whitened_fisher

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "dataset" / "tiny.yaml"


def _ar1(n: int, length: int, a: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``(n, length, 2)`` stationary AR(1) noise, both channels independent."""
    e = rng.normal(size=(n, length, 2)) * sigma
    x = np.empty_like(e)
    x[:, 0] = e[:, 0] / math.sqrt(1.0 - a**2)
    for t in range(1, length):
        x[:, t] = a * x[:, t - 1] + e[:, t]
    return x


def _ar1_whitener(a: float, sigma: float) -> Whitener:
    return Whitener(np.array([[[a, 0.0], [0.0, a]]]), sigma**2 * np.eye(2), np.zeros(2), 0)


def _white(sigma: float) -> Whitener:
    return Whitener(np.zeros((0, 2, 2)), sigma**2 * np.eye(2), np.zeros(2), 0)


def _sinusoid_jacobian(length: int, frequency: float, phase: float, amplitude: float, h: float = 1e-6) -> np.ndarray:
    """``(1, 2, L, 2)``: d/dphase and d/dA of the sinusoid in channel 0 (channel 1 silent)."""
    theta = np.array([[phase + h, amplitude], [phase - h, amplitude], [phase, amplitude + h], [phase, amplitude - h]])
    s = sinusoid_signal(length, frequency, theta)
    grad = np.stack([(s[0] - s[1]) / (2 * h), (s[2] - s[3]) / (2 * h)])
    return np.stack([grad, np.zeros_like(grad)], axis=-1)[None]


def test_whitened_fisher_equals_the_dense_covariance_inverse():
    length, a, sigma = 50, 0.7, 0.3
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(3, 4, length, 2))
    jac[:, :, :1] = 0.0  # zero over the first (order) samples: the conditioning does not matter
    lags = np.abs(np.arange(length)[:, None] - np.arange(length)[None, :])
    cov = sigma**2 / (1.0 - a**2) * a**lags
    expected = np.einsum("nimc,mk,njkc->nij", jac, np.linalg.inv(cov), jac)
    assert whitened_fisher(jac, _ar1_whitener(a, sigma)) == pytest.approx(expected, rel=1e-9)


def test_white_noise_sinusoid_phase_bound_is_the_closed_form():
    n, f, sigma, amplitude = 200, 20 / 200, 0.5, 0.8
    fisher = whitened_fisher(_sinusoid_jacobian(n, f, 0.4, amplitude), _white(sigma))
    phase_std, amplitude_std = bound_std(fisher)[0]
    closed = sinusoid_crb(n, amplitude, sigma, frequency=f, phase=0.4)
    assert phase_std == pytest.approx(closed.phase_std_closed_form[0], rel=1e-6)
    assert amplitude_std == pytest.approx(closed.amplitude_std_closed_form[0], rel=1e-6)


def test_coloured_noise_sinusoid_phase_bound_follows_the_noise_spectrum():
    # Asymptotically var(phase) = 2 S(f) / (N A^2), with the AR(1) spectrum
    # S(f) = sigma^2 / |1 - a exp(-2 pi i f)|^2 (white noise: S = sigma^2).
    n, sigma, amplitude, a = 4000, 0.2, 0.5, 0.8
    for f in (0.02, 0.1, 0.3):
        fisher = whitened_fisher(_sinusoid_jacobian(n, f, 1.0, amplitude), _ar1_whitener(a, sigma))
        spectrum = sigma**2 / abs(1.0 - a * np.exp(-2j * math.pi * f)) ** 2
        assert bound_std(fisher)[0, 0] == pytest.approx(math.sqrt(2.0 * spectrum / (n * amplitude**2)), rel=0.01)


def test_monte_carlo_maximum_likelihood_reaches_the_bound_of_a_fitted_whitener():
    """The chain as the genie runs it: a whitener fitted on noise-only traces, the bound from it,
    and the ML phase estimate (whitened least squares on the in-phase and quadrature parts, a
    linear model) whose spread over noise draws is the bound."""
    rng = np.random.default_rng(7)
    length, f, a, sigma, amplitude, phase = 128, 0.05, 0.85, 0.05, 0.2, 0.7
    whitener = fit_whitener(_ar1(400, length, a, sigma, rng), order=2)
    bound = bound_std(whitened_fisher(_sinusoid_jacobian(length, f, phase, amplitude), whitener))[0, 0]
    assert 0.02 < bound < 0.2  # a regime where the estimate is near Gaussian (1-10 deg)
    t = np.arange(length)
    basis = np.stack([np.cos(2 * math.pi * f * t), np.sin(2 * math.pi * f * t)])  # (2, L)
    trials = 3000
    x = amplitude * np.cos(2 * math.pi * f * t + phase) + _ar1(trials, length, a, sigma, rng)[..., 0]

    # Whitened regression (channel 0 only; channel 1 holds no signal).
    def w(v: np.ndarray) -> np.ndarray:
        return whiten(np.stack([v, np.zeros_like(v)], axis=-1), whitener, centre=False)[..., 0]

    design = w(basis).T  # (L - p, 2)
    coef = np.linalg.lstsq(design, w(x).T, rcond=None)[0]  # (2, trials): A cos(phase), -A sin(phase)
    estimate = np.arctan2(-coef[1], coef[0])
    err = np.angle(np.exp(1j * (estimate - phase)))
    # Standard error of a standard deviation over 3000 draws is about 1.3 %.
    assert np.std(err) == pytest.approx(bound, rel=0.06)


def test_leak_bounds_are_the_inverse_and_its_blocks():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(5, 3, 3))
    fisher = m @ m.transpose(0, 2, 1) + 0.1 * np.eye(3)
    slope = np.array([2.0, -2.5, 1.0, 0.0, 3.0])
    b = leak_bounds(fisher, slope)
    inv = np.linalg.inv(fisher)
    assert b.phi_std_rad == pytest.approx(np.sqrt(inv[:, 0, 0]), rel=1e-9)
    assert b.log_diameter_std == pytest.approx(np.sqrt(inv[:, 1, 1]), rel=1e-9)
    assert b.position_std_m == pytest.approx(np.sqrt(inv[:, 2, 2]), rel=1e-9)
    assert b.log_fz_std == pytest.approx(np.abs(slope) * np.sqrt(inv[:, 1, 1]), rel=1e-9)
    known = np.linalg.inv(fisher[:, :2, :2])
    assert b.phi_std_known_position_rad == pytest.approx(np.sqrt(known[:, 0, 0]), rel=1e-9)
    assert np.all(b.phi_std_known_position_rad <= b.phi_std_rad * (1 + 1e-12))  # a nuisance never helps
    singular = np.zeros((2, 3, 3))
    singular[1] = np.diag([1.0, 1.0, 0.0])  # the position does not move the response
    singular[0, 0, 0] = np.nan
    assert np.all(np.isnan(leak_bounds(singular, np.ones(2)).phi_std_rad))
    with pytest.raises(ConfigError, match="fisher"):
        leak_bounds(np.ones((2, 2, 2)), np.ones(2))
    with pytest.raises(ConfigError, match="jacobian"):
        whitened_fisher(np.ones((2, 3, 4)), _white(1.0))


def test_crossings_count_the_passes_over_the_target():
    position = np.array([[0.0, 1.0, 2.0, 3.0], [0.0, 2.0, 1.0, 0.5], [0.0, 2.0, 1.0, 3.0], [5.0, 6.0, 7.0, 8.0]])
    assert crossings(position, np.array([1.5, 1.5, 1.5, 1.5])).tolist() == [1, 2, 3, 0]


@pytest.fixture(scope="module")
def ideal_dataset(tmp_path_factory):
    """The tiny config's idealised split (white sensor noise only, FSR off, constant speeds)
    and a short test split."""
    data = load_yaml(TINY)
    data["splits"] = {"ideal": data["splits"]["ideal"], "test": 128}
    out = tmp_path_factory.mktemp("pipe_crb") / "data"
    generate_dataset(dataset_config(data), out, seed=4, progress=False)
    return load_dataset(out)


def test_a_zero_leak_shift_changes_nothing(ideal_dataset):
    task = split_tasks(ideal_dataset.config, ideal_dataset.manifest["seed"], "test")[0]
    params = noise_free(task[0])
    plain = simulate_task(params, *task[1:], leaks="every")
    shifted = simulate_task(params, *task[1:], leaks="every", leak_shift=LeakShift(), exact_forces=True)
    assert np.array_equal(plain["forces"], shifted["forces"].astype(np.float32))
    moved = simulate_task(params, *task[1:], leaks="every", leak_shift=LeakShift(phi_rad=0.5))
    assert not np.array_equal(plain["forces"], moved["forces"])
    with pytest.raises(ConfigError, match="LeakShift.position_m"):
        simulate_task(params, *task[1:], leak_shift=LeakShift(position_m=np.zeros(3)))


def test_the_replay_bound_in_white_noise_is_the_window_bound_of_the_estimation_package(ideal_dataset):
    """The Jacobian of six replays of the stored passes, whitened with the idealised split's
    white noise, against ``crb.leak_fisher`` (its own simulation of a constant-speed pass,
    parametrised by F_z through the pressure and by the passing time) over the same samples."""
    ds = ideal_dataset
    split = ds.split("ideal")
    params = ds.config.simulator_params("ideal")
    sigma = params.noise.sensor_noise_std
    block = next(leak_gradients(ds.config, ds.manifest["seed"], "ideal"))
    n = len(split)
    bound = leak_bounds(whitened_fisher(block["jacobian"], _white(sigma)), block["log_fz_slope"])
    rows = np.arange(n)
    fz = np.asarray(split["fz_peak"][rows], dtype=np.float64)
    reference = leak_fisher(
        params,
        np.asarray(split["phi"][rows], dtype=np.float64),
        fz,
        np.asarray(split["speed"][rows][:, 0], dtype=np.float64),
        np.asarray(split["diameter"][rows], dtype=np.float64),
        window_samples=ds.config.trace_samples("ideal"),
        event_sample=np.asarray(split["event_sample"][rows]),
    )
    ratio = bound.phi_std_rad / reference.phi_std_unknown_time_rad
    assert np.median(ratio) == pytest.approx(1.0, abs=0.005) and np.all(np.abs(ratio - 1.0) < 0.05)
    known = bound.phi_std_known_position_rad / reference.phi_std_rad
    assert np.median(known) == pytest.approx(1.0, abs=0.005)
    size = bound.log_fz_std / (reference.fz_std_unknown_time_N / fz)
    assert np.median(size) == pytest.approx(1.0, abs=0.02)
    assert block["fz_peak"] == pytest.approx(fz, rel=1e-5)


def test_replay_derivatives_converge_with_the_step(ideal_dataset):
    ds = ideal_dataset
    seed = ds.manifest["seed"]
    coarse = next(leak_gradients(ds.config, seed, "test", stop=1))
    fine = next(
        leak_gradients(ds.config, seed, "test", stop=1, phi_step_rad=2e-4, log_diameter_step=2e-4, position_step_m=5e-6)
    )
    leak = np.asarray(ds.split("test")["leak"][coarse["rows"]])
    for k in range(3):
        a, b = coarse["jacobian"][leak, k], fine["jacobian"][leak, k]
        err = np.sqrt(np.sum((a - b) ** 2, axis=(1, 2)) / np.sum(b**2, axis=(1, 2)))
        assert np.median(err) < 0.01
    with pytest.raises(ConfigError, match="phi_step_rad"):
        next(leak_gradients(ds.config, seed, "test", phi_step_rad=0.0))
