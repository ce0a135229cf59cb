"""The model-based leak detector: a generalised-likelihood-ratio matched filter on the drum model.

Signal model
------------
By the linear model (Eq. 19-23) a leak at angle ``phi`` whose tangential force is
``F_z(t) = a p(t - t_0)`` (pulse ``p`` of unit peak, see :mod:`.response`) makes the two
sensors read, over a window of W samples flattened to a vector ``y`` of length 2W,

.. math::

    y = c_1 g_1(\\ell) + c_2 g_2(\\ell) + o_1 e_1 + o_2 e_2 + \\Phi x_0 + n, \\qquad
    c_1 = -a R \\sin\\phi, \\quad c_2 = a R \\cos\\phi,

where ``g_1(l), g_2(l)`` are the responses to a unit-peak pulse of torque about x and y
(Eq. 7) for an event at lag ``l`` in the window, and ``n`` is pipe noise with covariance
``Sigma``. Two nuisance terms carry what the window cannot know: per-channel offsets
``e_1, e_2`` (sensor drift and tare) and the drum's free response ``Phi x_0`` (rows ``C A_d^i``)
to its unknown state ``x_0`` at the window start, which is how earlier events (a strong
leak that has just passed, a joint) still ring in the window.
The pulse shape depends on the speed, which the robot knows, so the templates come from a
bank over a geometric grid of speed bins (the window's mean ``|v|`` picks the bin; the sign
of ``v`` flips ``p``: friction opposes travel).

Statistic
---------
For each candidate lag the generalised likelihood-ratio test (GLRT) fits ``(c_1, c_2)`` and
the nuisance by generalised least squares. With ``U`` an orthonormal basis of the complement
of the nuisance signals (the statistic is invariant to them), ``L L^T = U^T Sigma U`` and
``W_h = L^{-1} U^T``, the whitened templates are ``G~ = W_h [g_1, g_2]`` and

.. math::

    F = \\tilde G^T \\tilde G, \\quad \\hat c = F^{-1} \\tilde G^T W_h y, \\quad
    T(\\ell) = \\hat c^T F \\hat c,

the energy of the whitened data explained by the leak (chi-squared with 2 degrees of
freedom under no leak if the noise is Gaussian with covariance ``Sigma``). With ``F = R^T
R`` (``R`` upper triangular) the bank stores ``Q = R^{-T} \\tilde G^T W_h`` per bin and lag,
so that ``q = Q y`` gives ``T = |q|^2`` and ``c_hat = R^{-1} q``: a call costs one matrix
product per speed bin present. The window's statistic is the maximum over its candidate
lags; its argmax gives ``lag``, ``phi = atan2(-c_1, c_2)`` and ``size = |c| / R`` (the peak
``|F_z|``, N).

Roughness and vibration grow with speed, so the noise level changes across a speed bin
(by about +-15 % in the statistic at the bin edges, enough to move a tail probability
several-fold). Each bin therefore also stores a local noise-scale law ``rho_b(v) =
exp(alpha_b + beta_b ln(v / v_b))``, fitted to ``E[T] / 2 = tr(Q^T Q Sigma_j) / (2 band)``
over the calibration robots of the bin and its two neighbours (``beta`` is 1 to 2.7), and
the statistic used below is ``T / rho_b(|v|)``.

Estimates of strong windows
---------------------------
The score only tests the call's band of lags, but a strong event just outside it still
scores high through a mismatched template, with a wrong angle. For windows at or above the
threshold, ``phi``, ``size`` and ``lag`` therefore come from the best lag of the band
widened by one control step on each side. Large leaks push a sensor below its preload,
where the force-sensing resistor reads nothing more (compression only), so windows with
clipped readings are refitted by a censored least-squares fit over a small bank of pulse
shapes (hole diameters 2, 4 and 8 mm) in which a clipped reading only counts where the
fit crosses its bound (``FilterBank.censored_fit``). The score is never changed.

Lags
----
The environment calls the detector once per control step (S new samples) with the newest
W. Each call tests a band of ``S + 2 * lag_margin`` consecutive lags, so successive calls
test every event time (the margin covers small band moves when the speed bin changes). The
whitened template energy ``tr F`` (the mean SNR^2 over phi, up to ``a^2 R^2 / 2``) is nearly
flat in the lag while the pulse fits in the window, so the band sits nearest the window
centre among the bands within 15 % of the best one; pulses longer than the window (slow
speeds) push it to an edge, where the pulse's rise or fall is in view.

Calibration and threshold
-------------------------
``Sigma`` is estimated per speed bin from simulated leak-free pipe (``BatchSimulator`` with
no leaks, joints or deposits, the noise and sensor model of the given params, robots spread
log-uniformly across each bin, fixed seed) as the block-Toeplitz matrix of the biased
cross-covariance estimate; the calibration traces get white noise of std ``noise_floor``
added first, so that a noise-free simulation still has a well-posed test. Calls are then emulated on the same traces (a
window every S samples) and the upper tail of the per-call statistic is fitted per bin:
empirical below the top ``tail_fraction``, exponential (peaks over threshold) above, which
extrapolates to the small per-call probabilities a false-alarm rate per km needs. The
exponential scale (about 2, as for a chi-squared with 2 degrees of freedom) is the mean
excess pooled over the bin and two neighbours on each side, which cuts its sampling error.

The score maps the statistic to a distance scale common to all speeds:

.. math::

    \\text{score} = \\max\\left(0,\\; \\ln \\frac{\\ell(v)}{S_b(T)\\, \\ell_{ref}}\\right), \\quad
    \\ell(v) = |v| S T_s, \\quad \\ell_{ref} = v_{max} S T_s,

where ``S_b(T)`` is the calibrated chance that a leak-free call in the window's speed bin
reaches ``T``, so ``ell(v) / S_b(T)`` is the mean distance of leak-free pipe between calls
that strong, measured in calls at full speed. The threshold for ``false_alarms_per_km``
alarms per km is ``ln(1000 m / (false_alarms_per_km * ell_ref))`` (about 10.6 for one per km
with the defaults), at every speed. In the exponential tail the score grows like ``T /
sigma`` (``sigma`` about 2), i.e. like a log-likelihood ratio. The calibration counts every
call above the threshold; the environment merges consecutive ones into one alarm, so its
false-alarm rate is at most the target (up to the tail-fit error).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import scipy.linalg

from ..physics.drum_params import DrumParams
from ..physics.linear import linear_model
from ..scenario import ScenarioParams
from ..simulator import SimulatorParams
from ..threads import single_threaded_blas
from ..validation import ConfigError, require_int, require_positive
from .calibration import (ExponentialTail, block_toeplitz, block_toeplitz_inner, cross_covariance,
                          fit_exponential_tail, pooled_scales, simulate_leak_free, tail_excesses)
from .inputs import check_window_batch
from .protocol import DetectorOutput
from .response import event_responses


# A band of lags may keep this fraction less whitened energy than the best band.
_BAND_ENERGY_TOLERANCE = 0.15
# The exponential tail's scale pools the excesses of this many speed bins on each side.
_TAIL_POOL_RADIUS = 2
# Project out the drum's free response to its state at the window start (see the docstring).
_FREE_RESPONSE_NUISANCE = True
# Hole diameters (m) of the extra pulse shapes the censored fit of clipped windows tries.
_REFIT_DIAMETERS = (4e-3, 8e-3)


def _ridge_solve(normal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve stacked 4x4 normal equations with a tiny ridge; stacks that stay singular (a
    channel with every reading clipped has a zero row) get the pseudo-inverse solution."""
    ridge = 1e-12 * np.trace(normal, axis1=-2, axis2=-1) + 1e-300
    normal = normal + np.eye(normal.shape[-1]) * ridge[..., None, None]
    try:
        return np.linalg.solve(normal, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return (np.linalg.pinv(normal) @ rhs[..., None])[..., 0]


@dataclasses.dataclass(frozen=True, eq=False)
class FilterBank:
    """The calibrated GLRT bank of one detector configuration (read-only arrays).

    Attributes
    ----------
    edges : (B + 1,) float64
        Speed-bin edges, m/s (geometric).
    speeds : (B,) float64
        Bin centres (geometric means), the speeds of the templates, m/s.
    lag_start : (B,) int64
        First candidate lag of each bin's band.
    band : int
        Candidate lags per call.
    wide_start : (B,) int64
        First lag of the wider search of :meth:`refine`: ``wide`` lags covering the band and
        up to one control step ``S`` on each side.
    wide : int
        Lags of that search, ``min(W, band + 2 S)``.
    gain : (B, 2W, 2 * band) float64
        ``Q = R K`` of every band lag, with ``F = R^T R`` (``R`` upper triangular):
        ``q = (y @ gain[b]).reshape(band, 2)`` gives ``T = |q|^2`` and ``c_hat = R^-1 q``.
    root : (B, band, 3) float64
        ``R_00, R_01, R_11`` per lag.
    wide_gain, wide_root : (B, 2W, 2 * wide), (B, wide, 3) float64
        ``Q`` and ``R`` of the lags of the wider search (for :meth:`refine`).
    responses : (B, D, 2W - 1, 2, 2) float64
        Sensor responses to unit-peak pulses (:func:`.response.event_responses`) of the
        hole diameters ``diameters`` (the first is the nominal one), for
        :meth:`censored_fit`.
    diameters : (D,) float64
        m.
    clip : (float, float) or None
        Readings at or beyond these bounds are clipped by the force sensor (compression-only
        reading, saturation); None without FSR effects.
    noise_slope : (B, 2) float64
        ``(alpha, beta)`` of the noise scale ``rho_b(v) = exp(alpha + beta ln(v / v_b))``.
    tails : tuple of ExponentialTail
        Leak-free survival of the per-call statistic, per bin.
    lever_arm : float
        ``R``, m.
    ref_step : float
        ``ell_ref = v_max S T_s``, m.
    """

    edges: np.ndarray
    speeds: np.ndarray
    lag_start: np.ndarray
    band: int
    wide_start: np.ndarray
    wide: int
    gain: np.ndarray
    root: np.ndarray
    wide_gain: np.ndarray
    wide_root: np.ndarray
    responses: np.ndarray
    diameters: np.ndarray
    clip: tuple[float, float] | None
    noise_slope: np.ndarray
    tails: tuple[ExponentialTail, ...]
    lever_arm: float
    ref_step: float

    @property
    def window_samples(self) -> int:
        return self.gain.shape[1] // 2

    def bin_of(self, abs_speed: np.ndarray) -> np.ndarray:
        """Speed bin of each ``|v|`` (clipped to the grid)."""
        return np.clip(np.searchsorted(self.edges, abs_speed, side="right") - 1, 0, self.speeds.size - 1)

    def statistics(self, y: np.ndarray, bins: np.ndarray, wide: bool = False):
        """GLRT statistic, ``c_hat`` and lag index of the best band lag for each flattened window.

        Parameters
        ----------
        y : (N, 2W) float64
        bins : (N,) int
        wide : bool
            Search the wider lag range of :meth:`refine` instead of the band.

        Returns
        -------
        stat : (N,) float64, c : (N, 2) float64 (for ``|v|`` templates), best : (N,) int64
            (index in the band, or in the wider range).
        """
        n = y.shape[0]
        gains, roots = (self.wide_gain, self.wide_root) if wide else (self.gain, self.root)
        band = roots.shape[1]
        uniform = n == 0 or bins.min() == bins.max()
        if uniform:
            order, sorted_bins = None, bins
            c = (y @ gains[bins[0]]) if n else np.empty((0, 2 * band))
        else:
            # One contiguous matrix product per speed bin present, on the rows sorted by bin.
            order = np.argsort(bins, kind="stable")
            sorted_bins = bins[order]
            ys = y[order]
            bounds = np.searchsorted(sorted_bins, np.arange(self.speeds.size + 1))
            c = np.empty((n, 2 * band))
            for b in np.flatnonzero(np.diff(bounds)):
                np.matmul(ys[bounds[b]:bounds[b + 1]], gains[b], out=c[bounds[b]:bounds[b + 1]])
        q = c.reshape(n, band, 2)
        t = q[..., 0] * q[..., 0] + q[..., 1] * q[..., 1]  # T = c^T F c = |R c|^2
        k = np.argmax(t, axis=1)
        pick = np.arange(n)
        stat, q_best = t[pick, k], q[pick, k]
        r = roots[sorted_bins, k]  # c_hat = R^-1 q at the best lag
        c1 = q_best[:, 1] / r[:, 2]
        c_best = np.stack([(q_best[:, 0] - r[:, 1] * c1) / r[:, 0], c1], axis=1)
        if order is not None:
            inverse = np.empty_like(order)
            inverse[order] = pick
            stat, c_best, k = stat[inverse], c_best[inverse], k[inverse]
        return stat, c_best, k

    def clipped(self, y: np.ndarray) -> np.ndarray | None:
        """(N, 2W) bool: the readings a force sensor clipped; None if there are none."""
        if self.clip is None or y.size == 0 or (y.min() > self.clip[0] and y.max() < self.clip[1]):
            return None
        return (y <= self.clip[0]) | (y >= self.clip[1])

    def refine(self, y: np.ndarray, bins: np.ndarray, clipped: np.ndarray):
        """``c_hat`` and lag of strong windows, searched over a control step beyond the band.

        The score of a call only tests its band of lags (so that calls do not compete for
        one event and the false-alarm calibration holds), but a strong event just outside
        the band still scores high through a mismatched template, with a wrong angle. For
        windows at or above the threshold the estimates therefore come from the best lag of
        the band widened by up to a control step on each side (``wide_start``), by the same GLRT,
        and for windows with clipped readings from :meth:`censored_fit`. (Wider is worse: a
        slow pulse longer than the window then also fits, with the opposite sign, as an
        event near the other end.) The score is left as it is.

        Returns
        -------
        c : (N, 2) float64, lag : (N,) int64
        """
        _, c, k = self.statistics(y, bins, wide=True)
        lag = self.wide_start[bins] + k
        cut = np.flatnonzero(clipped.any(axis=1))
        if cut.size:
            c[cut], lag[cut] = self.censored_fit(y[cut], bins[cut], clipped[cut])
        return c, lag

    def censored_fit(self, y: np.ndarray, bins: np.ndarray, clipped: np.ndarray, candidates: int = 4,
                     iterations: int = 4):
        """Censored least-squares ``c_hat`` and lag of windows with clipped readings.

        A large leak pushes a sensor below its preload (or into saturation), where the FSR
        reads the bound and nothing more (``leakgym.physics.noise.fsr_reading``), and the
        linear fit can then point ``phi`` the wrong way. Such windows (their SNR is huge, so
        whitening does not matter, but the pulse shape does) are refitted by ordinary least
        squares on ``[g_1, g_2, e_1, e_2]`` for every pulse diameter of the bank and every
        lag of the wider search, treating a clipped reading as a bound. The fit's censored residual is

        .. math:: J = \\sum_{free} r^2 + \\sum_{clipped} \\max(0, \\pm r)^2

        (a clipped reading only counts where the fit crosses its bound). Every (diameter,
        lag) is first fitted on the free readings alone, by a few matrix products over the
        lag-shifted templates; the ``candidates`` best by ``J`` are then refitted by
        active-set passes in which a clipped reading enters the fit (at the bound, which is
        what it reads) while the fit crosses it, and the best of those wins.

        Returns
        -------
        c : (N, 2) float64, lag : (N,) int64
        """
        n, d = y.shape
        w = d // 2
        n_diam = self.diameters.size
        low_all = clipped & (y <= self.clip[0])
        c_out = np.empty((n, 2))
        lag_out = np.empty(n, dtype=np.int64)
        channel = np.tile([0, 1], w)
        for b in np.unique(bins):
            rows = np.flatnonzero(bins == b)
            g, gg = self._shifted_templates(int(b))
            g_flat = g.reshape(d, -1)
            free = ~clipped[rows]
            a = free.astype(np.float64)
            ya = a * y[rows]
            m = n_diam * self.wide
            normal = np.zeros((rows.size, m, 4, 4))
            rhs = np.empty((rows.size, m, 4))
            prod = (a @ gg).reshape(rows.size, m, 3)
            normal[..., 0, 0], normal[..., 1, 1] = prod[..., 0], prod[..., 2]
            normal[..., 0, 1] = normal[..., 1, 0] = prod[..., 1]
            rhs[..., :2] = (ya @ g_flat).reshape(rows.size, m, 2)
            for ch in range(2):
                on = a * (channel == ch)
                cross = (on @ g_flat).reshape(rows.size, m, 2)
                normal[..., :2, 2 + ch] = normal[..., 2 + ch, :2] = cross
                normal[..., 2 + ch, 2 + ch] = on.sum(axis=1)[:, None]
                rhs[..., 2 + ch] = ya[:, channel == ch].sum(axis=1)[:, None]
            beta = _ridge_solve(normal, rhs)  # (R, M, 4)
            cost = np.einsum("ri,ri->r", ya, ya)[:, None] - np.einsum("rmi,rmi->rm", beta, rhs)
            for j, row in enumerate(rows):
                cut = np.flatnonzero(clipped[row])
                # Fit at the clipped readings, every (diameter, lag): (k, M).
                fit = np.einsum("kmi,mi->km", g[cut].reshape(cut.size, m, 2), beta[j, :, :2])
                fit += beta[j][:, 2 + channel[cut]].T
                over = np.where(low_all[row, cut][:, None], np.maximum(fit - y[row, cut][:, None], 0.0),
                                np.maximum(y[row, cut][:, None] - fit, 0.0))
                total = cost[j] + np.einsum("km,km->m", over, over)
                best = np.argsort(total)[:candidates]
                c_out[row], lag_out[row] = self._active_set(y[row], clipped[row], low_all[row],
                                                            g.reshape(d, m, 2)[:, best],
                                                            self.wide_start[b] + best % self.wide, iterations)
        return c_out, lag_out

    def _shifted_templates(self, b: int):
        """Templates of every (diameter, lag) of bin ``b``'s wider search as (2W, D, wide, 2),
        and the products ``g_0 g_0, g_0 g_1, g_1 g_1`` as (2W, D wide 3); the last few bins
        used are kept."""
        cache = self.__dict__.setdefault("_shifted_cache", {})
        if b not in cache:
            lags = self.wide_start[b] + np.arange(self.wide)
            g = np.stack([_template_matrix(r, self.window_samples, lags) for r in self.responses[b]], axis=1)
            gg = (g[..., [0, 0, 1]] * g[..., [0, 1, 1]]).reshape(g.shape[0], -1)
            if len(cache) >= 4:
                cache.pop(next(iter(cache)))
            cache[b] = (g, gg)
        return cache[b]

    @staticmethod
    def _active_set(y, clipped, low, templates, lags, iterations):
        """Active-set censored fits of a few candidate templates (2W, K, 2); the best one's
        ``(c, lag)``."""
        d, k, _ = templates.shape
        design = np.zeros((k, d, 4))
        design[..., :2] = templates.transpose(1, 0, 2)
        design[:, 0::2, 2] = design[:, 1::2, 3] = 1.0
        high = clipped & ~low
        active = np.broadcast_to(~clipped, (k, d))
        for _ in range(iterations):
            weighted = design * active[..., None]
            normal = np.swapaxes(weighted, 1, 2) @ design
            beta = _ridge_solve(normal, np.swapaxes(weighted, 1, 2) @ y)
            fit = np.einsum("kri,ki->kr", design, beta)
            # A clipped reading binds where the fit says the sensor should have read it.
            active = ~clipped | (low & (fit > y)) | (high & (fit < y))
        r = y - fit
        r = np.where(low, np.minimum(r, 0.0), np.where(high, np.maximum(r, 0.0), r))
        best = int(np.argmin(np.einsum("kr,kr->k", r, r)))
        return beta[best, :2], lags[best]

    def normalise(self, stat: np.ndarray, abs_speed: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """``T / rho_b(|v|)``: the statistic at the bin's design noise level (|v| held to the bin)."""
        v = np.clip(abs_speed, self.edges[bins], self.edges[bins + 1])
        alpha, beta = self.noise_slope[bins, 0], self.noise_slope[bins, 1]
        return stat * np.exp(-alpha - beta * np.log(v / self.speeds[bins]))

    @functools.cached_property
    def _tail_tables(self):
        knots = np.stack([t.knots for t in self.tails])
        levels = self.tails[0].log_survival
        scale = np.asarray([t.scale for t in self.tails])
        return knots, levels, scale

    def neg_log_survival(self, stat: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """``-ln S_b(T)`` per window (vectorised :meth:`ExponentialTail.neg_log_survival`)."""
        knots, levels, scale = self._tail_tables
        row = knots[bins]  # (N, K)
        size = levels.size
        i = np.clip(np.sum(stat[:, None] >= row, axis=1) - 1, 0, size - 2)
        pick = np.arange(stat.size)
        lo, hi = row[pick, i], row[pick, i + 1]
        body = levels[i] + (levels[i + 1] - levels[i]) * np.clip((stat - lo) / (hi - lo), 0.0, 1.0)
        top = row[:, -1]
        return np.where(stat > top, levels[-1] + (stat - top) / scale[bins], body)


def _nuisance_complement(window: int, drum: DrumParams | None = None, sample_period: float = 0.0) -> np.ndarray:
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


def _template_matrix(responses: np.ndarray, window: int, lags: np.ndarray | None = None) -> np.ndarray:
    """Templates of ``lags`` (default: all W): (2W, L, 2) with ``[2 i + ch, l, axis] =
    r[i - lags[l], ch, axis]``.

    ``responses`` is one bin and diameter of :func:`.response.event_responses` with half
    length W - 1.
    """
    lags = np.arange(window) if lags is None else lags
    idx = np.arange(window)[:, None] - lags[None, :] + (window - 1)  # (i, l)
    g = responses[idx]  # (i, l, ch, axis)
    return g.transpose(0, 2, 1, 3).reshape(2 * window, lags.size, 2)


def _design_bin(sigma: np.ndarray, templates: np.ndarray, basis: np.ndarray, band: int) -> dict:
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
    return dict(start=start, gain=q.reshape(2 * window, 2 * window).T,
                root=np.stack([r00, r01, r11], axis=1))


def _noise_slope(gain: np.ndarray, covs: np.ndarray, log_speed: np.ndarray) -> np.ndarray:
    """Fit ``ln rho = alpha + beta ln(v / v_b)`` to the noise scale of robots near a bin.

    ``rho_j = mean_l E[T_l] / 2 = tr(Q^T Q Sigma_j) / (2 band)`` is the mean statistic on
    noise of covariance ``Sigma_j`` (cross-covariances ``covs[j]``) relative to the design
    covariance, where it is 1.
    """
    band = gain.shape[1] // 2
    rho = block_toeplitz_inner(gain @ gain.T / (2.0 * band), covs)
    design = np.stack([np.ones_like(log_speed), log_speed], axis=1)
    return np.linalg.lstsq(design, np.log(rho), rcond=None)[0]


def _call_windows(traces: np.ndarray, window: int, stride: int) -> np.ndarray:
    """Flattened windows ending every ``stride`` samples, as the environment passes them."""
    r, t, _ = traces.shape
    ends = np.arange(window - 1, t, stride)
    view = np.lib.stride_tricks.sliding_window_view(traces, window, axis=1)  # (R, T-W+1, 2, W)
    picked = view[:, ends - window + 1]  # (R, calls, 2, W)
    return np.ascontiguousarray(picked.transpose(0, 1, 3, 2)).reshape(-1, 2 * window)


def _clip_bounds(sensor) -> tuple[float, float] | None:
    """Readings at which the FSR model (``noise.fsr_reading``) clips, with half an LSB to spare."""
    if not sensor.fsr_effects:
        return None
    lsb = sensor.adc_lsb
    top = round(sensor.saturation / lsb) * lsb if lsb > 0.0 else sensor.saturation
    spare = 0.5 * lsb + 1e-9
    return (-sensor.preload + spare, top - sensor.preload - spare)


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


@functools.lru_cache(maxsize=8)
def calibrate_bank(params: SimulatorParams, window_samples: int, speed_bins: int, min_speed: float,
                   lag_margin: int, nominal_diameter: float, noise_floor: float,
                   calibration_samples: int, robots_per_bin: int, tail_fraction: float,
                   seed: int) -> FilterBank:
    """Build and calibrate the GLRT bank (cached: the arguments are hashable, params frozen).

    See the module docstring for the procedure. ``calibration_samples`` leak-free samples
    are simulated per speed bin, split over ``robots_per_bin`` robots.
    """
    w = window_samples
    steps = params.timing.samples_per_control_step
    ts = params.timing.sample_period_s
    band = steps + 2 * lag_margin
    edges = np.geomspace(min_speed, params.robot.max_speed, speed_bins + 1)
    centres = np.sqrt(edges[:-1] * edges[1:])
    diameters = np.asarray((nominal_diameter,) + tuple(d for d in _REFIT_DIAMETERS if d != nominal_diameter))
    responses = np.stack([event_responses(params.drum, params.contact, ts, centres, w - 1, d) for d in diameters],
                         axis=1)  # (B, D, 2W - 1, 2, 2)
    rng = np.random.default_rng(seed)
    # Robots stratified log-uniformly across each bin, so the noise model covers the bin.
    frac = (np.arange(robots_per_bin) + 0.5) / robots_per_bin
    speeds = np.exp(np.log(edges[:-1, None]) + frac[None, :] * np.diff(np.log(edges))[:, None])
    per_robot = -(-calibration_samples // robots_per_bin)
    traces = simulate_leak_free(params, speeds.ravel(), per_robot, rng)
    traces = traces + noise_floor * rng.standard_normal(traces.shape)
    traces = traces.reshape(speed_bins, robots_per_bin, per_robot, 2)
    basis = _nuisance_complement(w, params.drum if _FREE_RESPONSE_NUISANCE else None, ts)
    segment = max(4 * w, 512)
    # Per-robot noise cross-covariances; a bin's is their mean (the pooled estimate).
    robot_cov = np.stack([[cross_covariance(traces[b, j:j + 1], w, segment) for j in range(robots_per_bin)]
                          for b in range(speed_bins)])
    designs = [_design_bin(block_toeplitz(robot_cov[b].mean(axis=0)), _template_matrix(responses[b, 0], w),
                           basis, band) for b in range(speed_bins)]
    starts = np.asarray([d["start"] for d in designs], dtype=np.int64)
    full_gain = np.stack([d["gain"] for d in designs])
    full_root = np.stack([d["root"] for d in designs])

    def lag_columns(first, count):  # Q and R of lags first .. first + count - 1, per bin
        lags = first[:, None] + np.arange(count)[None, :]
        cols = (2 * lags[:, :, None] + np.arange(2)).reshape(speed_bins, -1)
        return (np.take_along_axis(full_gain, cols[:, None, :], axis=2),
                np.take_along_axis(full_root, lags[:, :, None], axis=1))

    gain, root = lag_columns(starts, band)
    wide = min(w, band + 2 * steps)
    wide_start = np.clip(starts - steps, 0, w - wide)
    wide_gain, wide_root = lag_columns(wide_start, wide)
    slopes = []
    for b in range(speed_bins):
        near = slice(max(0, b - 1), b + 2)
        slopes.append(_noise_slope(gain[b], robot_cov[near].reshape(-1, w, 2, 2),
                                   np.log(speeds[near].ravel() / centres[b])))
    bank = FilterBank(
        edges=_frozen(edges), speeds=_frozen(centres), lag_start=_frozen(starts),
        band=band, wide_start=_frozen(wide_start), wide=wide, gain=_frozen(gain), root=_frozen(root),
        wide_gain=_frozen(wide_gain), wide_root=_frozen(wide_root), responses=_frozen(responses), diameters=_frozen(diameters),
        clip=_clip_bounds(params.sensor),
        noise_slope=_frozen(np.asarray(slopes)), tails=(),
        lever_arm=float(params.drum.membrane_radius), ref_step=float(params.robot.max_speed * steps * ts),
    )
    # Emulated calls on the same leak-free traces: the per-call statistic's tail per bin.
    stats = []
    for b in range(speed_bins):
        y = _call_windows(traces[b], w, steps)
        calls = y.shape[0] // robots_per_bin
        bins = np.full(y.shape[0], b)
        stat = bank.statistics(y, bins)[0]
        stats.append(bank.normalise(stat, np.repeat(speeds[b], calls), bins))
    scales = pooled_scales([tail_excesses(t, tail_fraction)[1] for t in stats], _TAIL_POOL_RADIUS)
    tails = tuple(fit_exponential_tail(t, tail_fraction, scale) for t, scale in zip(stats, scales))
    return dataclasses.replace(bank, tails=tails)


class MatchedFilterDetector:
    """Model-based leak detector: GLRT matched filter over a speed-binned template bank.

    See the module docstring for the model, the statistic, the lag bands and the
    calibration. Meets :class:`leakgym.detectors.LeakDetector`.

    Parameters
    ----------
    params : SimulatorParams, optional
        The simulation the detector runs in (drum, contact law, noise, sensor, timing).
        Defaults to ``SimulatorParams()``.
    window_samples : int
        Samples per window W (at the sensor rate); at least ``samples_per_control_step +
        2 * lag_margin + 8``.
    false_alarms_per_km : float
        Target rate of leak-free calls above the threshold, per km travelled, at any speed.
    speed_bins : int
        Number of geometric speed bins between ``min_speed`` and ``robot.max_speed``.
    min_speed : float
        Slowest template speed, m/s; slower windows use the slowest bin.
    lag_margin : int
        Extra candidate lags on each side of the S per call.
    nominal_diameter_mm : float
        Hole diameter of the template pulse shape, mm.
    noise_floor : float
        Standard deviation of the white noise the detector assumes at least, N.
    calibration_samples : int
        Leak-free samples simulated per speed bin.
    calibration_seed : int
        Seed of the calibration run.
    tail_fraction : float
        Fraction of calibration calls treated as the exponential tail.

    Attributes
    ----------
    window_samples : int
    threshold : float
        ``ln(1000 / (false_alarms_per_km * v_max S T_s))``.
    standstill_speed : float
        ``2 v_eps`` (``contact.smoothing_speed``), m/s: a window in which ``|v|`` falls below
        it at any sample scores 0. Below it friction has not saturated and the pulse model
        does not hold (a stop, a reversal, the start of an episode, where the environment's
        window is also still zero-filled).
    bank : FilterBank

    Notes
    -----
    The noise-scale law ``rho_b`` is evaluated at the largest ``|v|`` in the window (noise
    follows the current speed; under acceleration this is the conservative choice), the
    speed bin and the direction at the window's mean velocity.
    """

    def __init__(self, params: SimulatorParams | None = None, window_samples: int = 128,
                 false_alarms_per_km: float = 1.0, *, speed_bins: int = 24, min_speed: float = 0.05,
                 lag_margin: int = 2, nominal_diameter_mm: float = 2.0, noise_floor: float = 1e-3,
                 calibration_samples: int = 60_000, calibration_seed: int = 0,
                 tail_fraction: float = 0.05) -> None:
        name = type(self).__name__
        if params is None:
            params = SimulatorParams()
        if not isinstance(params, SimulatorParams):
            raise ConfigError(f"{name}.params must be a SimulatorParams, got {type(params).__name__}")
        steps = params.timing.samples_per_control_step
        lag_margin = require_int(f"{name}.lag_margin", lag_margin, minimum=0)
        window_samples = require_int(f"{name}.window_samples", window_samples,
                                     minimum=steps + 2 * lag_margin + 8)
        speed_bins = require_int(f"{name}.speed_bins", speed_bins, minimum=1)
        min_speed = require_positive(f"{name}.min_speed", min_speed)
        if min_speed >= params.robot.max_speed:
            raise ConfigError(f"{name}.min_speed={min_speed!r} must be below robot.max_speed="
                              f"{params.robot.max_speed!r}")
        nominal_diameter_mm = require_positive(f"{name}.nominal_diameter_mm", nominal_diameter_mm)
        noise_floor = require_positive(f"{name}.noise_floor", noise_floor)
        calibration_samples = require_int(f"{name}.calibration_samples", calibration_samples,
                                          minimum=20 * window_samples)
        calibration_seed = require_int(f"{name}.calibration_seed", calibration_seed, minimum=0)
        tail_fraction = require_positive(f"{name}.tail_fraction", tail_fraction)
        if tail_fraction >= 0.5:
            raise ConfigError(f"{name}.tail_fraction must be in (0, 0.5), got {tail_fraction!r}")
        false_alarms_per_km = require_positive(f"{name}.false_alarms_per_km", false_alarms_per_km)
        ref_step = params.robot.max_speed * steps * params.timing.sample_period_s
        if false_alarms_per_km * ref_step >= 1000.0:
            raise ConfigError(f"{name}.false_alarms_per_km={false_alarms_per_km!r} must be below "
                              f"{1000.0 / ref_step:.6g} (one alarm per call at full speed)")
        self.params = params
        self.window_samples = window_samples
        # Only what shapes the leak-free noise enters the calibration (and its cache key).
        quiet = dataclasses.replace(ScenarioParams(), leak_count_range=(0, 0), joints=False, deposits=False,
                                    drum_variation=params.scenario.drum_variation)
        calibration_params = SimulatorParams(drum=params.drum, contact=params.contact, noise=params.noise,
                                             sensor=params.sensor, robot=params.robot, timing=params.timing,
                                             scenario=quiet)
        self.false_alarms_per_km = false_alarms_per_km
        self.bank = calibrate_bank(calibration_params, window_samples, speed_bins, min_speed, lag_margin,
                                   nominal_diameter_mm * 1e-3, noise_floor, calibration_samples,
                                   4, tail_fraction, calibration_seed)
        self.threshold = float(math.log(1000.0 / (false_alarms_per_km * ref_step)))
        self.standstill_speed = 2.0 * params.contact.smoothing_speed

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(window_samples={self.window_samples}, "
                f"false_alarms_per_km={self.false_alarms_per_km!r}, threshold={self.threshold:.3f})")

    def analyse(self, forces: np.ndarray, speed: np.ndarray, pressure: np.ndarray) -> dict[str, np.ndarray]:
        """Score windows and return the intermediate quantities as well.

        Returns
        -------
        dict of (N,) arrays
            ``statistic`` (the normalised GLRT ``T`` of the best band lag), ``c1``, ``c2``
            (signed for the direction of travel), ``bin`` (speed bin), ``refined`` (estimates
            from the wider lag search of :meth:`FilterBank.refine`), and the
            :class:`DetectorOutput` fields ``score``, ``phi``, ``size``, ``lag``.
        """
        forces, speed, _ = check_window_batch(self.window_samples, forces, speed, pressure)
        bank = self.bank
        n = forces.shape[0]
        mean_speed = speed.mean(axis=1)
        sign = np.where(mean_speed < 0.0, -1.0, 1.0)
        abs_speed = np.abs(mean_speed)
        speed_abs = np.abs(speed)
        bins = bank.bin_of(abs_speed)
        y = forces.reshape(n, 2 * self.window_samples)
        raw, c, best = bank.statistics(y, bins)
        lag = bank.lag_start[bins] + best
        stat = bank.normalise(raw, speed_abs.max(axis=1), bins)
        # ln(ell(v) / ell_ref) = ln(|v| / v_max), with |v| held to the bank's speed range.
        travel = np.log(np.clip(abs_speed, bank.edges[0], bank.edges[-1]) / bank.edges[-1])
        score = np.maximum(bank.neg_log_survival(stat, bins) + travel, 0.0)
        # Windows in which the robot (nearly) stands at some sample score 0 (see the class notes).
        score[speed_abs.min(axis=1) < self.standstill_speed] = 0.0
        # Strong windows (and any with clipped readings): estimates from a wider lag search.
        clipped = bank.clipped(y)
        strong = score >= self.threshold
        if clipped is not None:
            strong |= clipped.any(axis=1)
        strong = np.flatnonzero(strong)
        if strong.size:
            cut = np.zeros((strong.size, y.shape[1]), dtype=bool) if clipped is None else clipped[strong]
            c[strong], lag[strong] = bank.refine(y[strong], bins[strong], cut)
        c = c * sign[:, None]  # the bank's templates are for travel in +z
        return dict(
            statistic=stat, c1=c[:, 0], c2=c[:, 1], bin=bins, refined=np.isin(np.arange(n), strong),
            score=score,
            phi=np.arctan2(-c[:, 0], c[:, 1]) % (2.0 * np.pi),
            size=np.hypot(c[:, 0], c[:, 1]) / bank.lever_arm,
            lag=lag,
        )

    def score_windows(self, forces: np.ndarray, speed: np.ndarray, pressure: np.ndarray) -> DetectorOutput:
        """Score a batch of windows (see :class:`leakgym.detectors.LeakDetector`).

        Parameters
        ----------
        forces : (N, window_samples, 2) float64
            Sensor readings, N, oldest sample first.
        speed : (N, window_samples) float64
            Robot speed per sample, m/s; the window's mean picks the template bin and its
            sign the direction.
        pressure : (N,) float64
            Line pressure, Pa (not needed: the size is reported as a force).

        Returns
        -------
        DetectorOutput
        """
        with single_threaded_blas(len(forces)):
            out = self.analyse(forces, speed, pressure)
        phi = out["phi"]
        phi = np.where(phi >= 2.0 * np.pi, 0.0, phi)
        return DetectorOutput(score=out["score"], phi=phi, size=out["size"], lag=out["lag"].astype(np.int64))


@dataclasses.dataclass(frozen=True)
class TraceScan:
    """Detector outputs along one long trace, one entry per emulated call.

    Attributes
    ----------
    end : (K,) int64
        Index of the newest sample of each window.
    event : (K,) int64
        Sample index of the estimated event, ``end - W + 1 + lag``.
    score, phi, size : (K,) float64
        As in :class:`~leakgym.detectors.DetectorOutput`.
    """

    end: np.ndarray
    event: np.ndarray
    score: np.ndarray
    phi: np.ndarray
    size: np.ndarray

    def alarms(self, threshold: float) -> np.ndarray:
        """Calls that would raise alarms: the strongest call of each run of consecutive calls
        at or above ``threshold`` (the environment's alarm logic without its hold limit)."""
        above = np.append(self.score >= threshold, False)
        starts = np.flatnonzero(above[:-1] & ~np.concatenate([[False], above[:-2]]))
        stops = np.flatnonzero(above[:-1] & ~above[1:]) + 1
        return np.asarray([a + int(np.argmax(self.score[a:b])) for a, b in zip(starts, stops)], dtype=np.int64)


def scan_trace(detector: MatchedFilterDetector, forces: np.ndarray, speed: np.ndarray, pressure: float,
               stride: int | None = None, chunk: int = 4096) -> TraceScan:
    """Score a whole trace offline as the environment would, one window every ``stride`` samples.

    Parameters
    ----------
    detector : MatchedFilterDetector
    forces : (T, 2) float64
        Sensor readings, N.
    speed : (T,) float64
        Robot speed per sample, m/s.
    pressure : float
        Line pressure, Pa.
    stride : int, optional
        Samples between windows; defaults to the control step ``samples_per_control_step``
        (each event time is then tested once, as in the environment).
    chunk : int
        Windows scored per batch.

    Returns
    -------
    TraceScan
    """
    forces = np.asarray(forces, dtype=np.float64)
    speed = np.asarray(speed, dtype=np.float64)
    w = detector.window_samples
    if forces.ndim != 2 or forces.shape[1] != 2 or forces.shape[0] < w:
        raise ValueError(f"forces must have shape (T, 2) with T >= {w}, got {forces.shape}")
    if speed.shape != forces.shape[:1]:
        raise ValueError(f"speed must have shape ({forces.shape[0]},), got {speed.shape}")
    stride = detector.params.timing.samples_per_control_step if stride is None else \
        require_int("stride", stride, minimum=1)
    ends = np.arange(w - 1, forces.shape[0], stride)
    f_view = np.lib.stride_tricks.sliding_window_view(forces, w, axis=0)  # (T - W + 1, 2, W)
    v_view = np.lib.stride_tricks.sliding_window_view(speed, w)
    parts = []
    for first in range(0, ends.size, chunk):
        rows = ends[first:first + chunk] - w + 1
        out = detector.score_windows(f_view[rows].transpose(0, 2, 1), v_view[rows],
                                     np.full(rows.size, float(pressure)))
        parts.append(out)
    cat = {name: np.concatenate([getattr(p, name) for p in parts]) for name in ("score", "phi", "size", "lag")}
    return TraceScan(end=ends, event=ends - w + 1 + cat["lag"], score=cat["score"], phi=cat["phi"],
                     size=cat["size"])
