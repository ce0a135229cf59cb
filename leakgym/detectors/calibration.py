"""Leak-free calibration of the matched filter: simulated pipe noise, its covariance, score tails.

The matched filter needs two things it cannot derive from the drum model alone: the
covariance of the pipe noise at each speed (roughness, vibration, sensor noise,
quantisation and drift are coloured, and their strength grows with speed), and the upper
tail of its statistic on leak-free pipe (to set a threshold for a false-alarm rate). Both
are estimated here from the simulator itself, run on leak-free sections with the noise and
sensor settings of the given ``SimulatorParams`` (joints and deposits off: they are
confounders, not noise).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..simulator import BatchSimulator, SimulatorParams


def simulate_leak_free(
    params: SimulatorParams, speeds: np.ndarray, samples: int, rng: np.random.Generator, warmup: int = 300
) -> np.ndarray:
    """Sensor traces of robots driving leak-free pipe at constant ``speeds``.

    Each robot gets its own scenario (drawn from ``params.scenario`` with no leaks, joints or
    deposits, so drum spread, pressure and noise keys vary as they do in the environments),
    starts at ``speed`` and is commanded to hold it.

    Parameters
    ----------
    params : SimulatorParams
    speeds : (R,) float
        Constant speed of each robot, m/s, ``|speed| <= params.robot.max_speed``.
    samples : int
        Samples kept per robot, after ``warmup`` discarded ones (the drum and the noise
        filters start at rest).
    rng : numpy.random.Generator

    Returns
    -------
    (R, samples, 2) float64
        Sensor readings y1, y2, N.
    """
    speeds = np.asarray(speeds, dtype=np.float64)
    quiet = dataclasses.replace(
        params, scenario=dataclasses.replace(params.scenario, leak_count_range=(0, 0), joints=False, deposits=False)
    )
    n = speeds.size
    total = samples + warmup
    sim = BatchSimulator(quiet, n, samples_per_step=total)
    start = quiet.scenario.start_margin
    for i in range(n):
        sim.load(i, quiet.sample_scenario(rng), position=start, speed=float(speeds[i]))
    out = sim.step(speeds / params.robot.max_speed)
    return out.forces[:, warmup:]


def cross_covariance(traces: np.ndarray, max_lag: int, segment: int) -> np.ndarray:
    """Biased estimate of the two-channel noise cross-covariance up to ``max_lag`` - 1 samples.

    .. math:: \\hat R_{cd}(\\tau) = \\frac{1}{n} \\sum_t \\tilde y_c(t + \\tau)\\, \\tilde y_d(t)

    over segments of ``segment`` samples with their channel means removed (so the slow
    sensor drift, an offset within a window, does not inflate the estimate). The biased
    estimator keeps the block-Toeplitz matrix built from it positive semi-definite.

    Parameters
    ----------
    traces : (R, T, 2) float64
    max_lag : int
    segment : int
        Segment length, >= max_lag.

    Returns
    -------
    (max_lag, 2, 2) float64
        ``R[tau, c, d]``.
    """
    r, t, ch = traces.shape
    count = t // segment
    seg = traces[:, : count * segment].reshape(r * count, segment, ch)
    seg = seg - seg.mean(axis=1, keepdims=True)
    n_fft = 1 << int(np.ceil(np.log2(segment + max_lag)))
    spec = np.fft.rfft(seg, n=n_fft, axis=1)
    # cross[tau, c, d] = sum_t y_c(t + tau) y_d(t)
    cross = np.fft.irfft(np.einsum("skc,skd->kcd", spec, spec.conj()), n=n_fft, axis=0)[:max_lag]
    return cross / (r * count * segment)


def block_toeplitz(cov: np.ndarray) -> np.ndarray:
    """Covariance ``Sigma`` of a window of W samples from the cross-covariance ``cov`` (W, 2, 2).

    Samples are ordered time-major, channel-minor (a (W, 2) window flattened), so
    ``Sigma[2 i + c, 2 j + d] = R_cd(i - j)`` with ``R_cd(-tau) = R_dc(tau)``.
    """
    w, ch, _ = cov.shape
    lag = np.arange(w)[:, None] - np.arange(w)[None, :]
    blocks = np.where((lag >= 0)[:, :, None, None], cov[np.abs(lag)], np.swapaxes(cov[np.abs(lag)], -1, -2))
    return blocks.transpose(0, 2, 1, 3).reshape(w * ch, w * ch)


def block_toeplitz_inner(m: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``sum(M * block_toeplitz(R_j))`` for a symmetric ``m`` (2W, 2W) and a stack ``cov``
    (J, W, 2, 2) of cross-covariances, without building the J matrices.

    By symmetry of ``M``, the sum is ``sum_tau w_tau sum_cd D[tau, c, d] R_cd(tau)`` with
    ``D[tau, c, d] = sum_i M[2 (i + tau) + c, 2 i + d]``, ``w_0 = 1`` and ``w_tau = 2``.
    """
    w = cov.shape[1]
    m4 = m.reshape(w, 2, w, 2)
    d = np.empty((w, 2, 2))
    for c in range(2):
        for e in range(2):
            block = m4[:, c, :, e]
            d[:, c, e] = [np.trace(block, offset=-tau) for tau in range(w)]
    d[1:] *= 2.0
    return np.einsum("tcd,jtcd->j", d, cov)


@dataclasses.dataclass(frozen=True)
class ExponentialTail:
    """Survival function of a statistic: empirical in the body, exponential in the tail.

    ``-ln S(t)`` is tabulated at the empirical quantiles ``t_k`` for survival levels down to
    ``exp(-z_u)``; above the last one (``t_u``) the peaks-over-threshold model

    .. math:: S(t) = e^{-z_u} \\exp(-(t - t_u) / \\sigma), \\quad
              \\hat\\sigma = \\overline{t - t_u \\mid t > t_u}

    extrapolates it, linearly in ``-ln S``.

    Attributes
    ----------
    knots : (K,) float64
        Increasing statistic values; the last is ``t_u``.
    log_survival : (K,) float64
        ``-ln S`` at ``knots``, increasing from 0 to ``z_u``.
    scale : float
        ``sigma``.
    exceedances : int
        Number of calibration values above ``t_u``.
    """

    knots: np.ndarray
    log_survival: np.ndarray
    scale: float
    exceedances: int

    def neg_log_survival(self, t: np.ndarray) -> np.ndarray:
        """``-ln S(t)`` (0 below the smallest calibration value)."""
        t = np.asarray(t, dtype=np.float64)
        t_u, z_u = self.knots[-1], self.log_survival[-1]
        return np.where(t > t_u, z_u + (t - t_u) / self.scale, np.interp(t, self.knots, self.log_survival))

    def quantile(self, neg_log_survival: float) -> float:
        """The statistic ``t`` with ``-ln S(t) = neg_log_survival``."""
        t_u, z_u = self.knots[-1], self.log_survival[-1]
        if neg_log_survival > z_u:
            return float(t_u + self.scale * (neg_log_survival - z_u))
        return float(np.interp(neg_log_survival, self.log_survival, self.knots))


def tail_excesses(values: np.ndarray, tail_fraction: float) -> tuple[float, np.ndarray]:
    """The peaks-over-threshold level ``t_u`` (the ``1 - tail_fraction`` quantile) and the
    excesses ``t - t_u`` of the values above it."""
    values = np.asarray(values, dtype=np.float64).ravel()
    t_u = float(np.quantile(values, 1.0 - tail_fraction))
    return t_u, values[values > t_u] - t_u


def pooled_scales(excesses: list[np.ndarray], radius: int, min_scale: float = 1e-3) -> np.ndarray:
    """Exponential tail scale per bin: the mean excess over the bin and ``radius`` bins on
    each side (the scale varies slowly with speed; pooling cuts its sampling error)."""
    out = np.empty(len(excesses))
    for b in range(len(excesses)):
        near = np.concatenate(excesses[max(0, b - radius) : b + radius + 1])
        out[b] = max(float(near.mean()) if near.size else 0.0, min_scale)
    return out


def fit_exponential_tail(
    values: np.ndarray,
    tail_fraction: float = 0.05,
    scale: float | None = None,
    levels: int = 24,
    min_scale: float = 1e-3,
) -> ExponentialTail:
    """Fit :class:`ExponentialTail` to calibration values (the top ``tail_fraction`` is the
    tail); ``scale`` overrides the mean excess (e.g. from :func:`pooled_scales`)."""
    values = np.sort(np.asarray(values, dtype=np.float64).ravel())
    n = values.size
    if n < 20:
        raise ValueError(f"need at least 20 calibration values to fit a tail, got {n}")
    z_u = -np.log(tail_fraction)
    z = np.linspace(0.0, z_u, levels)
    # Empirical quantile with S(t) = exp(-z): the (1 - exp(-z)) quantile.
    t = np.quantile(values, 1.0 - np.exp(-z))
    t_u, excess = tail_excesses(values, tail_fraction)
    if scale is None:
        scale = float(excess.mean()) if excess.size else 0.0
    scale = max(scale, min_scale)
    t[-1] = t_u
    # Strictly increasing knots for interpolation (ties from a discrete sample).
    knots = np.maximum.accumulate(t + np.arange(t.size) * 1e-12 * max(1.0, abs(t_u)))
    return ExponentialTail(knots, z, scale, int(excess.size))
