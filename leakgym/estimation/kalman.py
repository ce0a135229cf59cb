r"""Batched linear Gaussian state estimation: exact discretisation, Kalman filter and RTS smoother.

The models here are linear time-invariant with data-independent noise, so the covariance
recursion (Riccati equation) and with it every Kalman and smoother gain depends only on the
model and the number of samples, never on the measurements. The gains are therefore
computed once per model (``smoother_gains``) and the data recursion (``run_smoother``) is a
handful of small matrix products per sample, vectorised over a batch of N independent
windows.

Model (continuous time, sampled every ``dt``):

.. math::

    \dot z = A_c z + G w,\quad E[w(t) w(s)^T] = Q_c \delta(t - s), \qquad
    y_k = H z_k + v_k,\quad v_k \sim N(0, R)

with the exact discretisation ``z_{k+1} = F z_k + w_k``, ``F = exp(A_c dt)``,
``w_k ~ N(0, Q)``, ``Q = int_0^dt exp(A_c s) G Q_c G^T exp(A_c^T s) ds`` (Van Loan 1978).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg


def _sym(m: np.ndarray) -> np.ndarray:
    return 0.5 * (m + np.swapaxes(m, -1, -2))


def van_loan(a: np.ndarray, noise_density: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Exact discretisation ``(F, Q)`` of ``zdot = A z + w`` with white ``w`` of density ``W``.

    .. math::

        \exp\left(\begin{bmatrix} -A & W \ 0 & A^T \end{bmatrix} dt\right)
        = \begin{bmatrix} \cdot & M_{12} \ 0 & M_{22} \end{bmatrix},
        \qquad F = M_{22}^T,\quad Q = F M_{12}

    Parameters
    ----------
    a : (..., n, n)
        Continuous-time system matrices ``A_c`` (batched).
    noise_density : (..., n, n)
        ``W = G Q_c G^T``, the spectral densities of the state noise.
    dt : float
        Sample period, s.
    """
    a = np.asarray(a, dtype=np.float64)
    n = a.shape[-1]
    block = np.zeros(a.shape[:-2] + (2 * n, 2 * n))
    block[..., :n, :n] = -a
    block[..., :n, n:] = noise_density
    block[..., n:, n:] = np.swapaxes(a, -1, -2)
    m = scipy.linalg.expm(block * dt)
    f = np.swapaxes(m[..., n:, n:], -1, -2)
    return f, _sym(f @ m[..., :n, n:])  # symmetrise away round-off


@dataclass(frozen=True)
class SmootherGains:
    """Data-independent gains of a fixed-interval Kalman filter and RTS smoother, for B models.

    Attributes (row-vector convention: states are rows, ``z @ M.T``)
    ----------
    predict_from_prediction : (B, W, n, n)
        ``F (I - K_k H)``: maps the prediction ``z_{k|k-1}`` to ``z_{k+1|k}``.
    predict_from_data : (B, W, n, m)
        ``F K_k``: the measurement's share of ``z_{k+1|k}``.
    update_from_prediction : (B, W, n, n)
        ``I - K_k H``: maps ``z_{k|k-1}`` to ``z_{k|k}``.
    gains : (B, W, n, m)
        Kalman gains ``K_k``.
    smoother : (B, W - 1, n, n)
        RTS gains ``C_k = P_{k|k} F^T P_{k+1|k}^{-1}``.
    smoothed_cov, filtered_cov : (B, W, n, n)
        ``P_{k|W}`` and ``P_{k|k}``, the posterior covariances under the model.
    """

    predict_from_prediction: np.ndarray
    predict_from_data: np.ndarray
    update_from_prediction: np.ndarray
    gains: np.ndarray
    smoother: np.ndarray
    smoothed_cov: np.ndarray
    filtered_cov: np.ndarray

    def take(self, index: int) -> "SmootherGains":
        """The gains of model ``index`` (a batch of one)."""
        return SmootherGains(*(getattr(self, f.name)[index : index + 1] for f in dataclasses.fields(self)))


def smoother_gains(
    f: np.ndarray, q: np.ndarray, h: np.ndarray, r: np.ndarray, p0: np.ndarray, samples: int
) -> SmootherGains:
    r"""Run the Riccati recursion once and return every gain of the filter and the smoother.

    Filter (Joseph form, for symmetric positive covariances in floating point):

    .. math::

        S_k = H P_{k|k-1} H^T + R,\quad K_k = P_{k|k-1} H^T S_k^{-1},\quad
        P_{k|k} = (I - K_k H) P_{k|k-1} (I - K_k H)^T + K_k R K_k^T,\quad
        P_{k+1|k} = F P_{k|k} F^T + Q

    RTS smoother: ``C_k = P_{k|k} F^T P_{k+1|k}^{-1}``,
    ``P_{k|W} = P_{k|k} + C_k (P_{k+1|W} - P_{k+1|k}) C_k^T``.

    Parameters
    ----------
    f, q : (B, n, n)
        Discrete transitions and state-noise covariances of B models.
    h : (B, m, n)
        Observation matrices.
    r : (B, m, m)
        Measurement-noise covariances.
    p0 : (B, n, n)
        Prior covariances of the first state (prior mean zero).
    samples : int
        Window length W.
    """
    f, q, h, r, p0 = (np.asarray(a, dtype=np.float64) for a in (f, q, h, r, p0))
    b, n = f.shape[0], f.shape[1]
    eye = np.eye(n)
    ft, ht = np.swapaxes(f, 1, 2), np.swapaxes(h, 1, 2)
    pred = np.empty((samples + 1, b, n, n))
    filt = np.empty((samples, b, n, n))
    gains = np.empty((samples, b, n, h.shape[1]))
    pred[0] = p0
    for k in range(samples):
        p = pred[k]
        s = h @ p @ ht + r
        gain = np.swapaxes(np.linalg.solve(s, h @ p), 1, 2)  # P H^T S^-1, S symmetric
        j = eye - gain @ h
        filt[k] = j @ p @ np.swapaxes(j, 1, 2) + gain @ r @ np.swapaxes(gain, 1, 2)
        gains[k] = gain
        pred[k + 1] = _sym(f @ filt[k] @ ft + q)
    smoother = np.empty((max(samples - 1, 0), b, n, n))
    smoothed = np.empty((samples, b, n, n))
    smoothed[-1] = filt[-1]
    for k in range(samples - 2, -1, -1):
        c = np.swapaxes(np.linalg.solve(pred[k + 1], f @ filt[k]), 1, 2)  # P_k|k F^T P_k+1|k^-1
        smoother[k] = c
        smoothed[k] = _sym(filt[k] + c @ (smoothed[k + 1] - pred[k + 1]) @ np.swapaxes(c, 1, 2))
    update = eye - gains @ h[None]

    def batch_first(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.swapaxes(a, 0, 1))

    return SmootherGains(
        predict_from_prediction=batch_first(f[None] @ update),
        predict_from_data=batch_first(f[None] @ gains),
        update_from_prediction=batch_first(update),
        gains=batch_first(gains),
        smoother=batch_first(smoother),
        smoothed_cov=batch_first(smoothed),
        filtered_cov=batch_first(filt),
    )


def run_smoother(
    gains: SmootherGains, y: np.ndarray, keep: slice = slice(None), smooth: bool = True, model: int = 0
) -> np.ndarray:
    r"""Smoothed (or filtered) state estimates of N windows, with precomputed gains.

    Prior mean zero. Per sample (row vectors, batched over N):

    .. math::

        z_{k|k} = z_{k|k-1} (I - K_k H)^T + y_k K_k^T,\qquad
        z_{k+1|k} = z_{k|k-1} [F (I - K_k H)]^T + y_k (F K_k)^T,

        z_{k|W} = z_{k|k} + (z_{k+1|W} - z_{k+1|k}) C_k^T

    Parameters
    ----------
    gains : SmootherGains
    y : (N, W, m) float64
        Measurements, oldest first.
    keep : slice
        The state components to return.
    smooth : bool
        RTS smoother (True) or causal filter (False).
    model : int
        Which of the B models in ``gains`` to use.

    Returns
    -------
    (W, N, k) float64, time-major
        ``z_{k|W}`` (smoother) or ``z_{k|k}`` (filter), components ``keep``.
    """
    n_windows, samples, _ = y.shape
    pp = np.swapaxes(gains.predict_from_prediction[model], 1, 2)
    up = np.swapaxes(gains.update_from_prediction[model], 1, 2)
    cs = np.swapaxes(gains.smoother[model], 1, 2)
    ys = np.ascontiguousarray(np.swapaxes(y, 0, 1))  # (W, N, m): each sample contiguous
    # The measurements' shares of prediction and update, for all samples in one product.
    from_data = ys @ np.swapaxes(gains.predict_from_data[model], 1, 2)
    pred = np.empty((samples + 1, n_windows, pp.shape[1]))
    pred[0] = 0.0
    for k in range(samples):
        np.matmul(pred[k], pp[k], out=pred[k + 1])
        pred[k + 1] += from_data[k]
    filtered = pred[:samples] @ up
    filtered += ys @ np.swapaxes(gains.gains[model], 1, 2)
    if not smooth:
        return np.ascontiguousarray(filtered[..., keep])
    width = len(range(pp.shape[1])[keep])
    out = np.empty((samples, n_windows, width))
    state, scratch = filtered[samples - 1].copy(), np.empty_like(filtered[0])
    out[samples - 1] = state[:, keep]
    for k in range(samples - 2, -1, -1):
        state -= pred[k + 1]
        np.matmul(state, cs[k], out=scratch)
        np.add(scratch, filtered[k], out=state)
        out[k] = state[:, keep]
    return out
