"""The genie-aided detection bound: the clairvoyant likelihood-ratio test against whitened pipe noise.

The genie knows everything about a pass but the noise: the speed profile, the drum, the
joints and deposits, and the leak itself. It sees a trace ``x`` (``L`` samples of both
sensors) and decides between

.. math:: H_0:\\; x = m_0 + n, \\qquad H_1:\\; x = m_0 + s + n,

with ``m_0`` the noise-free pass without the leak and ``s`` the exact noise-free leak
response (both from the simulator, :mod:`leakgym.datasets.replay`). For Gaussian noise of
covariance :math:`\\Sigma` the Neyman-Pearson test thresholds

.. math:: z = \\frac{s^T \\Sigma^{-1} (x - m_0)}{d}, \\qquad d^2 = s^T \\Sigma^{-1} s,

which is :math:`N(0, 1)` under :math:`H_0` and :math:`N(d, 1)` under :math:`H_1`. No detector
that does not know ``s`` and ``m_0`` can beat it on the same traces under that noise model:
its ROC is the upper reference for detection. For one deflection ``d`` the ROC is
``recall = Q(Q^{-1}(alpha) - d)`` and the area under it :math:`\\Phi(d / \\sqrt 2)`; over a
population of leaks both are the means over the leaks (:func:`gaussian_auc`,
:func:`gaussian_recall`).

:math:`\\Sigma^{-1}` is applied as a whitening filter: a two-channel autoregression
(:func:`fit_whitener`, least squares on noise-only traces) turns the noise into unit white
innovations, and ``s^T Sigma^-1 x`` becomes the sum of products of the whitened ``s`` and
``x`` (:func:`lrt`). That is the exact Gaussian log-likelihood ratio of the autoregressive
noise model conditioned on the first ``order`` samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.special

from ..config.checks import ConfigError


@dataclass(frozen=True)
class Whitener:
    """A two-channel autoregressive noise model ``n_t = sum_k A_k n_{t-k} + e_t``, ``e ~ N(0, Q)``.

    Attributes
    ----------
    coefficients : (p, 2, 2) ndarray
        ``A_1 .. A_p`` (``coefficients[k - 1] = A_k``), acting on column vectors.
    innovation_cov : (2, 2) ndarray
        ``Q``, N^2.
    mean : (2,) ndarray
        Mean of the noise (N), removed before filtering.
    traces : int
        Noise-only traces the model was fitted on.
    """

    coefficients: np.ndarray
    innovation_cov: np.ndarray
    mean: np.ndarray
    traces: int

    @property
    def order(self) -> int:
        return int(self.coefficients.shape[0])


def _lagged(x: np.ndarray, order: int) -> np.ndarray:
    """``(n, L - p, 2p)``: ``[x_{t-1}, .., x_{t-p}]`` for ``t = p .. L-1``."""
    length = x.shape[1]
    return np.concatenate([x[:, order - k : length - k] for k in range(1, order + 1)], axis=2)


def fit_whitener(noise: np.ndarray, order: int, ridge: float = 1e-9) -> Whitener:
    """Least-squares fit of a two-channel autoregression of order ``order`` to noise traces.

    Parameters
    ----------
    noise : (n, L, 2) array_like
        Noise-only traces (N), e.g. :func:`leakgym.datasets.replay.noise_traces`.
    order : int
        ``p >= 0`` (0: white noise of the traces' covariance).
    ridge : float
        Tikhonov term relative to the regressors' mean power, for a well-posed fit when the
        noise is nearly deterministic (a quantised or sinusoidal component).

    Returns
    -------
    Whitener

    Raises
    ------
    ConfigError
        Naming ``noise`` or ``order`` when the shape or the order does not fit.
    """
    x = np.asarray(noise, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 2:
        raise ConfigError(f"noise must have shape (n, L, 2), got {x.shape}")
    if not isinstance(order, (int, np.integer)) or order < 0 or order >= x.shape[1] - 1:
        raise ConfigError(f"order={order!r} must be an integer in [0, {x.shape[1] - 2}] (traces of {x.shape[1]})")
    if not np.all(np.isfinite(x)):
        raise ConfigError("noise holds non-finite values")
    mean = x.mean(axis=(0, 1))
    x = x - mean
    target = x[:, order:].reshape(-1, 2)
    if order == 0:
        coefficients = np.zeros((0, 2, 2))
        residual = target
    else:
        design = _lagged(x, order).reshape(-1, 2 * order)
        gram = design.T @ design
        gram[np.diag_indices_from(gram)] += ridge * np.trace(gram) / gram.shape[0]
        solution = np.linalg.solve(gram, design.T @ target)  # (2p, 2): target ~ design @ solution
        coefficients = solution.reshape(order, 2, 2).transpose(0, 2, 1)  # A_k acting on column vectors
        residual = target - design @ solution
    cov = residual.T @ residual / residual.shape[0]
    return Whitener(coefficients, cov, mean, int(x.shape[0]))


def whiten(x: np.ndarray, whitener: Whitener, centre: bool = True) -> np.ndarray:
    """Unit-variance innovations ``Q^{-1/2} (x_t - sum_k A_k x_{t-k})`` for ``t = p .. L-1``.

    Parameters
    ----------
    x : (n, L, 2) array_like
    whitener : Whitener
    centre : bool
        Remove the noise mean first (True for traces of noise, False for a noise-free
        response ``s``, which the filter is linear in).

    Returns
    -------
    (n, L - p, 2) ndarray
    """
    x = np.asarray(x, dtype=np.float64)
    if centre:
        x = x - whitener.mean
    p = whitener.order
    out = x[:, p:].copy()
    for k in range(1, p + 1):
        out -= x[:, p - k : x.shape[1] - k] @ whitener.coefficients[k - 1].T
    chol = np.linalg.cholesky(whitener.innovation_cov)
    return np.linalg.solve(chol, out.reshape(-1, 2).T).T.reshape(out.shape)


def lrt(response: np.ndarray, residual: np.ndarray, whitener: Whitener) -> tuple[np.ndarray, np.ndarray]:
    """The clairvoyant test: ``z = s^T Sigma^-1 (x - m0) / d`` and ``d = sqrt(s^T Sigma^-1 s)``.

    Parameters
    ----------
    response : (n, L, 2) array_like
        The exact noise-free leak responses ``s`` (N).
    residual : (n, L, 2) array_like
        The traces minus their noise-free pass without the leak, ``x - m0`` (N).
    whitener : Whitener
        The noise model :math:`\\Sigma` is applied through.

    Returns
    -------
    z, d : (n,) ndarray
        The normalised statistic (``N(0, 1)`` without the leak, ``N(d, 1)`` with it, for
        noise that follows the model) and the deflection. ``z = 0`` where ``d = 0``.
    """
    ws = whiten(response, whitener, centre=False)
    wx = whiten(residual, whitener, centre=True)
    d = np.sqrt(np.einsum("nti,nti->n", ws, ws))
    t = np.einsum("nti,nti->n", ws, wx)
    z = np.divide(t, d, out=np.zeros_like(t), where=d > 0)
    return z, d


def colour_blind_lrt(response: np.ndarray, residual: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The clairvoyant test that ignores the noise's colour: the matched filter ``s^T (x - m0)``,
    normalised by its own noise, ``z = s^T (x - m0) / sqrt(s^T Sigma s)``, and its deflection
    ``d = s^T s / sqrt(s^T Sigma s)`` (at most the whitened test's, by Cauchy-Schwarz).

    ``s^T Sigma s`` is the mean of ``(s^T n_j)^2`` over the centred noise-only traces ``noise``
    (``(m, L, 2)``), so no covariance model enters.
    """
    noise = np.asarray(noise, dtype=np.float64)
    mean = noise.mean(axis=(0, 1))
    s = np.asarray(response, dtype=np.float64).reshape(len(response), -1)
    n = (noise - mean).reshape(len(noise), -1)
    if n.shape[1] != s.shape[1]:
        raise ConfigError(
            f"noise traces of shape {noise.shape[1:]} do not match the responses' {np.shape(response)[1:]}"
        )
    spread = np.sqrt(np.mean((s @ n.T) ** 2, axis=1))
    x = (np.asarray(residual, dtype=np.float64) - mean).reshape(len(s), -1)
    t, energy = np.einsum("ni,ni->n", s, x), np.einsum("ni,ni->n", s, s)
    ok = spread > 0
    z = np.divide(t, spread, out=np.zeros_like(t), where=ok)
    d = np.divide(energy, spread, out=np.zeros_like(t), where=ok)
    return z, d


def lrt_binned(
    response: np.ndarray, residual: np.ndarray, models: list, bins: np.ndarray, test=lrt
) -> tuple[np.ndarray, np.ndarray]:
    """``test(response, residual, models[bins[i]])`` for trace ``i``: :func:`lrt` with one
    :class:`Whitener` per bin, or :func:`colour_blind_lrt` with one set of noise traces."""
    bins = np.asarray(bins, dtype=np.int64)
    if bins.shape != (np.shape(response)[0],) or (bins.size and (bins.min() < 0 or bins.max() >= len(models))):
        raise ConfigError(f"bins must hold one index in [0, {len(models)}) per trace")
    z, d = np.zeros(bins.size), np.zeros(bins.size)
    for b, model in enumerate(models):
        sel = np.flatnonzero(bins == b)
        if sel.size:
            z[sel], d[sel] = test(np.asarray(response)[sel], np.asarray(residual)[sel], model)
    return z, d


def gaussian_auc(deflection: np.ndarray) -> float:
    """ROC-AUC of the clairvoyant test over leaks of deflections ``d`` against ``N(0, 1)``
    negatives, under the Gaussian model: the mean of :math:`\\Phi(d / \\sqrt 2)`."""
    d = np.asarray(deflection, dtype=np.float64)
    return float(np.mean(scipy.special.ndtr(d / np.sqrt(2.0)))) if d.size else float("nan")


def gaussian_recall(deflection: np.ndarray, false_positive_rate: float) -> float:
    """Recall of the clairvoyant test at ``false_positive_rate`` under the Gaussian model:
    the mean of ``Q(Q^{-1}(alpha) - d)`` over the leaks."""
    if not 0.0 < false_positive_rate < 1.0:
        raise ConfigError(f"false_positive_rate={false_positive_rate!r} must lie in (0, 1)")
    d = np.asarray(deflection, dtype=np.float64)
    if not d.size:
        return float("nan")
    threshold = -scipy.special.ndtri(false_positive_rate)  # Q^{-1}(alpha)
    return float(np.mean(scipy.special.ndtr(d - threshold)))
