r"""Cramér-Rao bounds of the leak's angle and size under the pipe noise, through the genie's whitening filter.

The genie (:mod:`leakgym.detectors.genie`) models the pipe noise as a two-channel
autoregression: its innovation filter ``W`` turns the noise into unit white innovations, so
:math:`\Sigma^{-1} = W^T W` (conditioned on the first ``p`` samples). For a trace whose
noise-free leak response is ``s(theta)``, the Fisher information of the parameters is then

.. math:: J_{ij} = \frac{\partial s}{\partial \theta_i}^T \Sigma^{-1}
          \frac{\partial s}{\partial \theta_j}
          = \sum_t (W \partial_i s)_t \cdot (W \partial_j s)_t ,

with the derivatives by central differences of the noise-free replay
(:func:`leakgym.datasets.replay.leak_gradients`, ``theta`` = angle [rad], ``ln`` diameter,
axial position [m]). The bound on a parameter with the others unknown too is the diagonal of
:math:`J^{-1}` (:func:`leakgym.estimation.crb.bound_std`); the position is a nuisance a
detector does not know, as the passing time is in the white-noise bound of
:mod:`leakgym.estimation.crb`. The bound on ``ln F_z`` follows from that on ``ln`` diameter
through ``d ln F_z / d ln D`` at the trace's pressure and speed (a scalar reparametrisation).

Everything but the noise is known to this bound (speed profile, pressure, drum, section
physics, joints and deposits), so it is a lower bound for any estimator that must also infer
those; and for an unbiased one only (near ``phi`` bounds of tens of degrees the angle's wrap
makes it meaningless).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.checks import ConfigError
from ..detectors.genie import Whitener, whiten
from .crb import bound_std


def whitened_fisher(jacobian: np.ndarray, whitener: Whitener) -> np.ndarray:
    """Fisher information ``(n, K, K)`` of responses with derivatives ``jacobian`` under the noise model.

    Parameters
    ----------
    jacobian : (n, K, L, 2) array_like
        ``ds / dtheta_k`` per trace and parameter (N per unit of ``theta_k``).
    whitener : Whitener
        The noise model :math:`\\Sigma` is applied through.

    Returns
    -------
    (n, K, K) ndarray
    """
    g = np.asarray(jacobian, dtype=np.float64)
    if g.ndim != 4 or g.shape[3] != 2:
        raise ConfigError(f"jacobian must have shape (n, K, L, 2), got {g.shape}")
    n, k, length, _ = g.shape
    wg = whiten(g.reshape(n * k, length, 2), whitener, centre=False).reshape(n, k, -1)
    return np.einsum("nim,njm->nij", wg, wg)


@dataclass(frozen=True)
class PipeLeakBound:
    """Cramér-Rao standard deviations of leak parameters, one row per trace.

    Attributes
    ----------
    phi_std_rad : (n,)
        The angle, diameter and position unknown.
    phi_std_known_position_rad : (n,)
        The angle and diameter unknown, the position known.
    log_diameter_std : (n,)
        ``ln`` diameter (about the relative standard deviation), all three unknown.
    log_fz_std : (n,)
        ``ln F_z``: ``|d ln F_z / d ln D|`` times ``log_diameter_std``.
    position_std_m : (n,)
        The position.
    """

    phi_std_rad: np.ndarray
    phi_std_known_position_rad: np.ndarray
    log_diameter_std: np.ndarray
    log_fz_std: np.ndarray
    position_std_m: np.ndarray


def leak_bounds(fisher: np.ndarray, log_fz_slope: np.ndarray) -> PipeLeakBound:
    """Bounds from Fisher matrices in (phi [rad], ln diameter, position [m]).

    Parameters
    ----------
    fisher : (n, 3, 3) array_like
        :func:`whitened_fisher` of :func:`leakgym.datasets.replay.leak_gradients`' Jacobian.
    log_fz_slope : (n,) array_like
        ``d ln F_z / d ln D`` per trace.

    Returns
    -------
    PipeLeakBound
        NaN for a trace whose matrix is singular or not finite (no response to a parameter).
    """
    fisher = np.asarray(fisher, dtype=np.float64)
    slope = np.asarray(log_fz_slope, dtype=np.float64)
    if fisher.ndim != 3 or fisher.shape[1:] != (3, 3) or slope.shape != fisher.shape[:1]:
        raise ConfigError(f"fisher must be (n, 3, 3) and log_fz_slope (n,), got {fisher.shape} and {slope.shape}")
    n = fisher.shape[0]
    full, known = np.full((n, 3), np.nan), np.full((n, 2), np.nan)
    finite = np.all(np.isfinite(fisher), axis=(1, 2))
    # Positive definite (every parameter moves the response), to the precision of the inverse.
    ok = finite.copy()
    eig = np.linalg.eigvalsh(fisher[finite])
    ok[finite] = eig[:, 0] > 1e-12 * np.maximum(eig[:, -1], 1e-300)
    if ok.any():
        full[ok] = bound_std(fisher[ok])
        known[ok] = bound_std(fisher[ok], keep=[0, 1])
    return PipeLeakBound(
        phi_std_rad=full[:, 0],
        phi_std_known_position_rad=known[:, 0],
        log_diameter_std=full[:, 1],
        log_fz_std=np.abs(slope) * full[:, 1],
        position_std_m=full[:, 2],
    )
