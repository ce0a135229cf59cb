r"""Cramér-Rao lower bounds for the leak angle and force, and for a sinusoid's phase and amplitude.

For a signal ``mu(theta)`` observed in white Gaussian noise of standard deviation ``sigma``
per sample, the Fisher information is

.. math:: J_{ij}(\theta) = \frac{1}{\sigma^2} \sum_k
          \frac{\partial \mu_k}{\partial \theta_i} \frac{\partial \mu_k}{\partial \theta_j},

and any unbiased estimator has ``cov(theta_hat) >= J^{-1}``. ``numerical_fisher`` evaluates
``J`` with central finite differences of any batched signal model. With nuisance parameters
``eta`` (unknown too) the bound on ``theta`` is the ``theta`` block of the inverse of the full
matrix, i.e. the inverse of the Schur complement
``J_tt - J_te J_ee^{-1} J_et``; it is never below the bound with ``eta`` known.

Leak bound (``phi_fz_crb``): the signal is the noise-free two-sensor window of the actual
nonlinear simulator (``BatchSimulator`` with ``NoiseParams.off()`` and the FSR model off, so
the sensors read the Eq. 13 spring forces), for one leak passed at constant speed. The
parameters are the angle ``phi``, the peak tangential force ``F_z`` (scaled through the line
pressure, Eq. 1) and, as a nuisance, the time at which the band centre passes the hole.

SNR: ``snr = sum_k |mu_k|^2 / sigma^2``, the window's noise-free signal energy (both
channels) over the per-sample noise variance. For a sinusoid of amplitude ``A`` over ``N``
samples this is ``N A^2 / (2 sigma^2)`` and the phase bound is ``1 / sqrt(snr)`` rad.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..physics.model_params import NoiseParams
from ..simulator import SimulatorParams
from ..config.checks import ConfigError, require_int, require_positive
from .passes import pressure_for_peak_force, simulate_passes


def numerical_fisher(model: Callable[[np.ndarray], np.ndarray], theta, noise_std, steps) -> np.ndarray:
    r"""Fisher information of a batched signal model in white Gaussian noise, by central differences.

    .. math:: \frac{\partial \mu}{\partial \theta_i} \approx
              \frac{\mu(\theta + h_i e_i) - \mu(\theta - h_i e_i)}{2 h_i}

    Parameters
    ----------
    model : callable
        ``model(thetas)`` maps an (M, K) array of parameter vectors to the (M, ...) noise-free
        signals; it is called once, with all ``2 K P`` perturbed vectors.
    theta : (P, K) array_like
        Points at which to evaluate the information.
    noise_std : float or (P,) array_like
        Noise standard deviation per sample.
    steps : (K,) or (P, K) array_like
        Finite-difference steps ``h``.

    Returns
    -------
    (P, K, K) float64
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    p, k = theta.shape
    steps = np.broadcast_to(np.asarray(steps, dtype=np.float64), (p, k))
    if np.any(steps <= 0.0) or not np.all(np.isfinite(steps)):
        raise ConfigError(f"steps must be positive and finite, got {steps!r}")
    sigma = np.broadcast_to(np.asarray(noise_std, dtype=np.float64), (p,))
    if np.any(sigma <= 0.0) or not np.all(np.isfinite(sigma)):
        raise ConfigError(f"noise_std must be positive and finite, got {noise_std!r}")
    # Rows ordered (point, parameter, sign): theta + h e_i, then theta - h e_i.
    shift = np.eye(k)[None, :, None, :] * steps[:, :, None, None] * np.array([1.0, -1.0])[None, None, :, None]
    batch = (theta[:, None, None, :] + shift).reshape(p * k * 2, k)
    signal = np.asarray(model(batch), dtype=np.float64).reshape(p, k, 2, -1)
    grad = (signal[:, :, 0] - signal[:, :, 1]) / (2.0 * steps[:, :, None])
    return np.einsum("pim,pjm->pij", grad, grad) / sigma[:, None, None] ** 2


def bound_std(fisher: np.ndarray, keep=None) -> np.ndarray:
    """Cramér-Rao standard deviations from Fisher matrices (P, K, K).

    Parameters
    ----------
    keep : sequence of int, optional
        Parameters of interest; the others are known (their rows and columns are dropped
        before inverting). Default: all K parameters unknown (full inverse, nuisance
        parameters accounted for through the Schur complement).

    Returns
    -------
    (P, len(keep)) or (P, K) float64
    """
    fisher = np.asarray(fisher, dtype=np.float64)
    if keep is not None:
        keep = np.asarray(keep)
        fisher = fisher[:, keep[:, None], keep[None, :]]
    return np.sqrt(np.diagonal(np.linalg.inv(fisher), axis1=1, axis2=2))


@dataclass(frozen=True)
class SinusoidBound:
    """Phase and amplitude bounds of a sinusoid in white noise, numerical and closed form (rad, units
    of the amplitude)."""

    phase_std: np.ndarray
    amplitude_std: np.ndarray
    phase_std_closed_form: np.ndarray
    amplitude_std_closed_form: np.ndarray
    snr: np.ndarray


def sinusoid_signal(n: int, frequency: float, thetas: np.ndarray) -> np.ndarray:
    """``mu_k = A cos(2 pi f k + phase)``, ``k = 0..n-1``, for rows ``[phase, A]`` of ``thetas``."""
    k = np.arange(n)
    return thetas[:, 1:2] * np.cos(2.0 * math.pi * frequency * k[None, :] + thetas[:, 0:1])


def sinusoid_crb(
    n: int, amplitude, noise_std, frequency: float | None = None, phase=0.0, step: float = 1e-4
) -> SinusoidBound:
    r"""Cramér-Rao bound for the phase and amplitude of a sinusoid of known frequency.

    ``y_k = A cos(2 pi f k + phase) + w_k``, ``w_k ~ N(0, sigma^2)``, ``k = 0..n-1``. On the DFT
    grid (``f = m / n``, ``0 < m < n / 2``) the Fisher matrix is exactly diagonal and
    (Rife & Boorstyn 1974, known frequency)

    .. math:: \operatorname{var}(\hat\phi) \ge \frac{2 \sigma^2}{N A^2},\qquad
              \operatorname{var}(\hat A) \ge \frac{2 \sigma^2}{N};

    off the grid the closed form holds asymptotically. The same bound is also computed by
    :func:`numerical_fisher` on the signal model, so the two can be compared.

    Parameters
    ----------
    n : int
        Samples N.
    amplitude, noise_std, phase : float or array_like (broadcast together)
        ``A``, ``sigma``, phase (rad).
    frequency : float, optional
        Cycles per sample; default ``round(0.1 n) / n`` (a DFT bin).
    step : float
        Finite-difference step (rad, and relative to ``A``).
    """
    n = require_int("n", n, minimum=4)
    f = round(0.1 * n) / n if frequency is None else require_positive("frequency", frequency)
    if f >= 0.5:
        raise ConfigError(f"frequency must be below 0.5 cycles per sample, got {f!r}")
    amplitude, noise_std, phase = (
        np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in np.broadcast_arrays(amplitude, noise_std, phase)
    )
    for name, value in (("amplitude", amplitude), ("noise_std", noise_std)):
        if np.any(value <= 0.0) or not np.all(np.isfinite(value)):
            raise ConfigError(f"{name} must be positive and finite, got {value!r}")
    theta = np.stack([phase, amplitude], axis=1)
    fisher = numerical_fisher(
        lambda t: sinusoid_signal(n, f, t),
        theta,
        noise_std,
        np.stack([np.full_like(amplitude, step), step * amplitude], axis=1),
    )
    std = bound_std(fisher)
    return SinusoidBound(
        phase_std=std[:, 0],
        amplitude_std=std[:, 1],
        phase_std_closed_form=np.sqrt(2.0 * noise_std**2 / (n * amplitude**2)),
        amplitude_std_closed_form=np.sqrt(2.0 * noise_std**2 / n),
        snr=n * amplitude**2 / (2.0 * noise_std**2),
    )


@dataclass(frozen=True)
class LeakBound:
    """Cramér-Rao bounds for one leak pass per row (white sensor noise).

    Attributes
    ----------
    phi_std_rad, fz_std_N : (P,)
        Bounds with the passing time known.
    phi_std_unknown_time_rad, fz_std_unknown_time_N : (P,)
        Bounds with the passing time a nuisance parameter (Schur complement).
    time_std_s : (P,)
        Bound on the passing time itself, s.
    snr : (P,)
        ``sum_k |mu_k|^2 / sigma^2`` of the noise-free window.
    fisher : (P, 3, 3)
        Fisher matrix in ``(phi [rad], F_z [N], t_0 [s])``.
    pressure : (P,)
        Line pressure that gives the requested peak ``F_z``, Pa.
    clean : (P, W, 2)
        The noise-free window, N.
    """

    phi_std_rad: np.ndarray
    fz_std_N: np.ndarray
    phi_std_unknown_time_rad: np.ndarray
    fz_std_unknown_time_N: np.ndarray
    time_std_s: np.ndarray
    snr: np.ndarray
    fisher: np.ndarray
    pressure: np.ndarray
    clean: np.ndarray


def clean_params(params: SimulatorParams) -> SimulatorParams:
    """``params`` with every noise source and the FSR model off: the Eq. 13 spring forces."""
    return dataclasses.replace(
        params, noise=NoiseParams.off(), sensor=dataclasses.replace(params.sensor, fsr_effects=False)
    )


def leak_fisher(
    params: SimulatorParams,
    phi,
    fz_peak,
    speed,
    diameter,
    noise_std=None,
    window_samples: int = 128,
    event_sample=None,
    phi_step: float = 1e-3,
    force_step: float = 1e-3,
    time_step_samples: float = 0.05,
) -> LeakBound:
    """Fisher information and bounds for ``(phi, F_z)`` of leak passes, batched.

    Parameters
    ----------
    params : SimulatorParams
        Drum, contact law, sensor rate (its noise and FSR settings are replaced by "off").
    phi : array_like
        Leak angle, rad.
    fz_peak : array_like
        Peak ``|F_z|`` of the pass, N (the line pressure is solved for, Eq. 1-2).
    speed : array_like
        Constant speed, m/s (either sign).
    diameter : array_like
        Hole diameter, m.
    noise_std : float or array_like, optional
        White sensor noise per sample, N (default ``params.noise.sensor_noise_std``).
    window_samples : int
        W.
    event_sample : int or array_like, optional
        Sample of the window at which the band centre passes the hole (default W // 2).
    phi_step, force_step, time_step_samples : float
        Central-difference steps: rad, relative to ``F_z``, sensor samples.
    """
    phi, fz_peak, speed, diameter = (
        np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in np.broadcast_arrays(phi, fz_peak, speed, diameter)
    )
    p = phi.size
    for name, value in (("fz_peak", fz_peak), ("diameter", diameter)):
        if np.any(value <= 0.0) or not np.all(np.isfinite(value)):
            raise ConfigError(f"{name} must be positive and finite, got {value!r}")
    if noise_std is None:
        noise_std = params.noise.sensor_noise_std
    noise_std = np.broadcast_to(np.asarray(noise_std, dtype=np.float64), (p,))
    if np.any(noise_std <= 0.0) or not np.all(np.isfinite(noise_std)):
        raise ConfigError(f"noise_std must be positive and finite, got {noise_std!r}")
    window_samples = require_int("window_samples", window_samples, minimum=8)
    event = np.broadcast_to(np.asarray(window_samples // 2 if event_sample is None else event_sample), (p,))
    pressure = pressure_for_peak_force(params, fz_peak, diameter, speed)
    # d ln(dp) / d ln(F_z) above and below F_z: 1 with the speed seal law; with the dwell law
    # the seal tightens with dp, so the pressure of the perturbed forces is solved for too.
    slopes = np.ones((2, p))
    if params.contact.seal_model == "dwell" and params.contact.seal_loss:
        for k, factor in enumerate((1.0 + force_step, 1.0 - force_step)):
            slopes[k] = np.log(
                pressure_for_peak_force(params, fz_peak * factor, diameter, speed) / pressure
            ) / math.log(factor)
    quiet = clean_params(params)
    dt = params.timing.sample_period_s

    def simulate(rows: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        # Parameters per row: [phi, F_z (N), passing-time delay (s)].
        ratio = thetas[:, 1] / fz_peak[rows]
        slope = np.where(ratio >= 1.0, slopes[0, rows], slopes[1, rows])
        windows = simulate_passes(
            quiet,
            speed[rows],
            window_samples,
            phi=thetas[:, 0],
            diameter=diameter[rows],
            pressure=pressure[rows] * ratio**slope,
            event_sample=event[rows],
            event_shift_s=thetas[:, 2],
            settle_samples=0,
        )
        return windows.forces.reshape(len(rows), -1)

    theta = np.stack([phi, fz_peak, np.zeros(p)], axis=1)
    steps = np.stack([np.full(p, phi_step), force_step * fz_peak, np.full(p, time_step_samples * dt)], axis=1)
    # numerical_fisher orders its calls (point, parameter, sign): 6 rows per point.
    fisher = numerical_fisher(lambda t: simulate(np.repeat(np.arange(p), 6), t), theta, noise_std, steps)
    clean = simulate(np.arange(p), theta).reshape(p, window_samples, 2)
    known = bound_std(fisher, keep=[0, 1])
    unknown = bound_std(fisher)
    return LeakBound(
        phi_std_rad=known[:, 0],
        fz_std_N=known[:, 1],
        phi_std_unknown_time_rad=unknown[:, 0],
        fz_std_unknown_time_N=unknown[:, 1],
        time_std_s=unknown[:, 2],
        snr=(clean**2).sum(axis=(1, 2)) / noise_std**2,
        fisher=fisher,
        pressure=pressure,
        clean=clean,
    )


def phi_fz_crb(
    params: SimulatorParams,
    phi,
    fz_peak,
    speed,
    diameter,
    noise_std=None,
    window_samples: int = 128,
    unknown_time: bool = False,
    **options,
) -> tuple[np.ndarray, np.ndarray]:
    """Cramér-Rao standard deviations ``(phi_std_rad, fz_std_N)`` of leak passes.

    See :func:`leak_fisher` for the parameters (batched, broadcast together) and the model.
    ``unknown_time=True`` gives the bound with the passing time unknown too.
    """
    bound = leak_fisher(params, phi, fz_peak, speed, diameter, noise_std, window_samples, **options)
    if unknown_time:
        return bound.phi_std_unknown_time_rad, bound.fz_std_unknown_time_N
    return bound.phi_std_rad, bound.fz_std_N


def efficiency(bound_std, estimator_rmse) -> np.ndarray:
    """Statistical efficiency ``bound / rmse`` (1 for an efficient unbiased estimator, < 1 otherwise)."""
    bound_std = np.asarray(bound_std, dtype=np.float64)
    estimator_rmse = np.asarray(estimator_rmse, dtype=np.float64)
    if np.any(estimator_rmse < 0.0) or np.any(bound_std < 0.0):
        raise ConfigError("bound_std and estimator_rmse must be >= 0")
    with np.errstate(divide="ignore", invalid="ignore"):
        return bound_std / estimator_rmse


@dataclass(frozen=True)
class SNRBins:
    """Bound, error and efficiency per SNR bin.

    Attributes
    ----------
    edges_db : (B + 1,)
        Bin edges of ``10 log10(snr)``.
    count : (B,) int
        Trials per bin.
    bound_rms : (B,)
        ``sqrt(mean(bound^2))`` of the trials' bounds.
    rmse : (B,)
        ``sqrt(mean(error^2))`` of the trials' errors.
    efficiency : (B,)
        ``bound_rms / rmse`` (NaN for empty bins).
    """

    edges_db: np.ndarray
    count: np.ndarray
    bound_rms: np.ndarray
    rmse: np.ndarray
    efficiency: np.ndarray


def efficiency_by_snr(snr, bound, error, edges_db) -> SNRBins:
    """Group trials by SNR (``snr`` as defined in this module, binned in dB) and compare.

    Parameters
    ----------
    snr : (T,) array_like
        Per-trial SNR (linear, energy over noise variance).
    bound : (T,) array_like
        Per-trial Cramér-Rao standard deviation.
    error : (T,) array_like
        Per-trial estimation error (wrap angles first, e.g. with :func:`angle_error`).
    edges_db : (B + 1,) array_like
        Increasing bin edges, dB.
    """
    snr, bound, error = (np.asarray(v, dtype=np.float64) for v in (snr, bound, error))
    if not snr.shape == bound.shape == error.shape or snr.ndim != 1:
        raise ConfigError(
            f"snr, bound and error must be 1-D of one length, got {snr.shape}, {bound.shape}, {error.shape}"
        )
    if np.any(snr <= 0.0):
        raise ConfigError("snr must be > 0")
    edges = np.asarray(edges_db, dtype=np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0.0):
        raise ConfigError(f"edges_db must be increasing with at least 2 entries, got {edges_db!r}")
    which = np.digitize(10.0 * np.log10(snr), edges) - 1
    b = edges.size - 1
    count = np.bincount(which[(which >= 0) & (which < b)], minlength=b)
    bound_rms, rmse = np.full(b, np.nan), np.full(b, np.nan)
    for i in range(b):
        sel = which == i
        if sel.any():
            bound_rms[i] = math.sqrt(float(np.mean(bound[sel] ** 2)))
            rmse[i] = math.sqrt(float(np.mean(error[sel] ** 2)))
    return SNRBins(edges, count, bound_rms, rmse, efficiency(bound_rms, rmse))
