r"""Calibrated angle uncertainty: temperature scaling of the von Mises concentration, and intervals.

The angle head gives ``phi_hat`` and a concentration ``kappa``: the network's claim that
``phi ~ vonMises(phi_hat, kappa)``. Trained by the negative log-likelihood it is roughly
calibrated on the training windows, but not necessarily on held-out ones. Temperature
scaling fits one factor ``tau`` on the validation leak windows,

.. math:: \hat\tau = \arg\min_\tau \frac1n \sum_i \big[\tau\kappa_i (1 - \cos(\hat\phi_i - \phi_i))
          + \log I_0^e(\tau\kappa_i)\big],

(the von Mises NLL of the scaled concentration, up to a constant), and the detector reports
``tau kappa``. One factor is dominated by the many faint leaks, so a power law
``kappa' = tau kappa^beta`` (:func:`fit_power_calibration`, the same NLL over
``(log tau, beta)``) can calibrate the faint and the clear windows at once: with
``beta != 1`` they take different factors. The central ``q`` interval of a von Mises is ``phi_hat +- w_q(kappa)`` with
``P(|Delta| <= w_q) = q`` for ``Delta ~ vonMises(0, kappa)``; :func:`interval_half_width`
reads ``w_q`` from a table over ``log kappa`` (exact von Mises quantiles from SciPy).
"""

from __future__ import annotations

import functools
import math

import numpy as np


def _nll(scale: np.ndarray, kappa: np.ndarray, cos_error: np.ndarray) -> np.ndarray:
    from scipy.special import i0e

    k = scale[:, None] * kappa[None, :]
    return np.mean(k * (1.0 - cos_error[None, :]) + np.log(i0e(k)), axis=1)


def fit_temperature(kappa, phi_hat, phi, bounds=(1e-3, 1e3)) -> float:
    """The factor ``tau`` minimising the von Mises NLL of ``phi`` under ``(phi_hat, tau kappa)``.

    A grid over ``log tau`` and two refinements of it (the NLL is smooth and unimodal in
    ``log tau``). Returns 1.0 without windows.
    """
    kappa = np.asarray(kappa, dtype=np.float64).ravel()
    if kappa.size == 0:
        return 1.0
    cos_error = np.cos(np.asarray(phi_hat, dtype=np.float64).ravel() - np.asarray(phi, dtype=np.float64).ravel())
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    for _ in range(3):
        grid = np.linspace(lo, hi, 41)
        best = int(np.argmin(_nll(np.exp(grid), kappa, cos_error)))
        lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    return float(np.exp(grid[best]))


def fit_power_calibration(kappa, phi_hat, phi, beta_bounds=(0.25, 1.5)) -> tuple[float, float]:
    """``(tau, beta)`` minimising the von Mises NLL of ``phi`` under ``(phi_hat, tau kappa^beta)``.

    Starts from the temperature of :func:`fit_temperature` at ``beta = 1`` and refines both
    by bounded quasi-Newton steps (the NLL is smooth in ``log tau`` and ``beta``). Returns
    ``(1.0, 1.0)`` without windows.
    """
    from scipy.optimize import minimize

    kappa = np.asarray(kappa, dtype=np.float64).ravel()
    if kappa.size == 0:
        return 1.0, 1.0
    cos_error = np.cos(np.asarray(phi_hat, dtype=np.float64).ravel() - np.asarray(phi, dtype=np.float64).ravel())
    log_kappa = np.log(np.clip(kappa, 1e-12, None))

    def nll(x: np.ndarray) -> float:
        return float(_nll(np.ones(1), np.exp(x[0] + x[1] * log_kappa), cos_error)[0])

    start = np.array([math.log(fit_temperature(kappa, phi_hat, phi)), 1.0])
    result = minimize(nll, start, method="L-BFGS-B", bounds=[(math.log(1e-3), math.log(1e3)), beta_bounds])
    best = result.x if result.fun <= nll(start) else start
    return float(np.exp(best[0])), float(best[1])


@functools.lru_cache(maxsize=8)
def _table(level: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.stats import norm, vonmises

    log_kappa = np.linspace(math.log(1e-3), math.log(1e6), 400)
    kappa = np.exp(log_kappa)
    # vonmises.ppf is exact but loses precision for very large kappa; there the normal limit
    # (sigma = 1 / sqrt(kappa)) is exact to ~1/kappa.
    width = np.where(kappa < 1e3, vonmises.ppf(0.5 + level / 2.0, kappa), norm.ppf(0.5 + level / 2.0) / np.sqrt(kappa))
    return log_kappa, np.minimum(width, math.pi)


def interval_half_width(kappa, level: float = 0.9) -> np.ndarray:
    """Half-width ``w_level(kappa)`` (rad) of the central ``level`` interval of a von Mises of
    concentration ``kappa`` (at most ``pi``: a flat distribution's interval is the circle)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    log_kappa, width = _table(float(level))
    x = np.log(np.clip(np.asarray(kappa, dtype=np.float64), 1e-3, 1e6))
    return np.interp(x, log_kappa, width)
