"""Template design of the GLRT filter bank: lag-shifted pulse templates, the nuisance
complement, and the whitening, lag band and gains of one speed bin.

The derivation (signal model, statistic, lag bands, noise-scale law) is in
``docs/matched_filter.md``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..physics.drum_params import DrumParams
from ..physics.linear import linear_model
from .calibration import block_toeplitz_inner

# A band of lags may keep this fraction less whitened energy than the best band.
_BAND_ENERGY_TOLERANCE = 0.15


def nuisance_complement(window: int, drum: DrumParams | None = None, sample_period: float = 0.0) -> np.ndarray:
    """Orthonormal basis U (2W, 2W - k) of the vectors orthogonal to the nuisance signals:
    both channel offsets and, with ``drum``, the drum's free responses ``C A_d^i x_0`` to an
    unknown state ``x_0`` at the window start (Eq. 19-23, the ringing of earlier events)."""
    columns = np.zeros((2 * window, 2))
    columns[0::2, 0] = columns[1::2, 1] = 1.0
    if drum is not None:
        a, b, c = linear_model(drum)
        ad = scipy.linalg.expm(a * sample_period)
        free = np.empty((window, c.shape[0], a.shape[0]))
        state = np.eye(a.shape[0])
        for i in range(window):
            free[i] = c @ state
            state = ad @ state
        free = free.reshape(2 * window, a.shape[0])
        columns = np.hstack([columns, free / np.linalg.norm(free, axis=0)])
    return scipy.linalg.null_space(columns.T)


def template_matrix(responses: np.ndarray, window: int, lags: np.ndarray | None = None) -> np.ndarray:
    """Templates of ``lags`` (default: all W): (2W, L, 2) with ``[2 i + ch, l, axis] =
    r[i - lags[l], ch, axis]``.

    ``responses`` is one bin and diameter of :func:`.response.event_responses` with half
    length W - 1.
    """
    lags = np.arange(window) if lags is None else lags
    idx = np.arange(window)[:, None] - lags[None, :] + (window - 1)  # (i, l)
    g = responses[idx]  # (i, l, ch, axis)
    return g.transpose(0, 2, 1, 3).reshape(2 * window, lags.size, 2)


def design_bin(sigma: np.ndarray, templates: np.ndarray, basis: np.ndarray, band: int) -> dict:
    """Whitening, lag band, gains ``Q`` and Fisher roots ``R`` of every lag of one speed bin
    (noise covariance ``sigma`` of a flattened window, templates (2W, W, 2))."""
    reduced = basis.T @ sigma @ basis
    reduced += np.eye(reduced.shape[0]) * 1e-9 * np.trace(reduced) / reduced.shape[0]
    chol = scipy.linalg.cholesky(reduced, lower=True)
    whiten = scipy.linalg.solve_triangular(chol, basis.T, lower=True)  # W_h, (2W - 2, 2W)
    window = templates.shape[1]
    gt = (whiten @ templates.reshape(2 * window, 2 * window)).reshape(-1, window, 2)
    fisher = np.einsum("kla,klb->lab", gt, gt)  # (W, 2, 2)
    energy = np.trace(fisher, axis1=1, axis2=2)
    sums = np.convolve(energy, np.ones(band), mode="valid")  # band starting at each lag
    # The whitened energy is nearly flat in the lag while the pulse fits in the window, so
    # take the band nearest the window centre among those close to the best (bands then
    # stay put across speed bins); slow pulses that overfill the window push it to an edge.
    good = np.flatnonzero(sums >= (1.0 - _BAND_ENERGY_TOLERANCE) * sums.max())
    start = int(good[np.argmin(np.abs(good + 0.5 * band - 0.5 * window))])
    # F = R^T R per lag; Q = R K = R^-T G~^T W_h, so |Q y|^2 = T and R^-1 Q y = c_hat.
    tiny = 1e-12 * energy.max()
    r00 = np.sqrt(np.maximum(fisher[:, 0, 0], tiny))
    r01 = fisher[:, 0, 1] / r00
    r11 = np.sqrt(np.maximum(fisher[:, 1, 1] - r01 * r01, tiny))
    inv_rt = np.zeros((window, 2, 2))
    inv_rt[:, 0, 0], inv_rt[:, 1, 1] = 1.0 / r00, 1.0 / r11
    inv_rt[:, 1, 0] = -r01 / (r00 * r11)
    q = inv_rt @ np.einsum("kla,kn->lan", gt, whiten)  # (W, 2, 2W)
    return dict(start=start, gain=q.reshape(2 * window, 2 * window).T, root=np.stack([r00, r01, r11], axis=1))


def noise_slope(gain: np.ndarray, covs: np.ndarray, log_speed: np.ndarray) -> np.ndarray:
    """Fit ``ln rho = alpha + beta ln(v / v_b)`` to the noise scale of robots near a bin.

    ``rho_j = mean_l E[T_l] / 2 = tr(Q^T Q Sigma_j) / (2 band)`` is the mean statistic on
    noise of covariance ``Sigma_j`` (cross-covariances ``covs[j]``) relative to the design
    covariance, where it is 1.
    """
    band = gain.shape[1] // 2
    rho = block_toeplitz_inner(gain @ gain.T / (2.0 * band), covs)
    design = np.stack([np.ones_like(log_speed), log_speed], axis=1)
    return np.linalg.lstsq(design, np.log(rho), rcond=None)[0]
