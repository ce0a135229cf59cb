"""The calibrated GLRT filter bank: per-window statistic, estimates and leak-free tail.

A :class:`FilterBank` holds the read-only gains of one detector configuration (built by
:func:`.bank_calibration.calibrate_bank`) and scores flattened windows with them; see
``docs/matched_filter.md`` for the statistic it computes.
"""

from __future__ import annotations

import dataclasses
import functools

import numba
import numpy as np

from .calibration import ExponentialTail
from .censored import censored_fit
from .products import rows_matmul


@numba.njit(cache=True, error_model="numpy")
def _best_lag_rows(q, roots, bins, order):
    """:meth:`FilterBank._best_lag` in one pass (the same operations, row by row): ``T``,
    ``c_hat`` and index of the best lag of each row, written back in the callers' order
    (``order`` maps a sorted row to its caller's row; empty for rows already in order)."""
    n, lags = q.shape[0], q.shape[1]
    stat, c_best, best = np.empty(n), np.empty((n, 2)), np.empty(n, dtype=np.int64)
    for i in range(n):
        k, top = 0, -np.inf
        for j in range(lags):  # np.argmax: the first maximum, or the first NaN
            t = q[i, j, 0] * q[i, j, 0] + q[i, j, 1] * q[i, j, 1]
            if t != t:
                k, top = j, t
                break
            if t > top or j == 0:
                k, top = j, t
        r = roots[bins[i], k]
        c1 = q[i, k, 1] / r[2]
        out = order[i] if order.size else i
        stat[out] = top
        c_best[out, 0] = (q[i, k, 0] - r[1] * c1) / r[0]
        c_best[out, 1] = c1
        best[out] = k
    return stat, c_best, best


@numba.njit(cache=True, error_model="numpy")
def _neg_log_survival_rows(stat, bins, knots, levels, scale):
    """:meth:`FilterBank.neg_log_survival` row by row (the same operations)."""
    n, size = stat.size, levels.size
    out = np.empty(n)
    for i in range(n):
        b, x = bins[i], stat[i]
        count = 0
        for j in range(knots.shape[1]):
            if x >= knots[b, j]:
                count += 1
        m = min(max(count - 1, 0), size - 2)
        lo, hi = knots[b, m], knots[b, m + 1]
        u = (x - lo) / (hi - lo)
        u = 0.0 if u < 0.0 else u  # np.clip(u, 0, 1): NaN passes
        u = 1.0 if u > 1.0 else u
        body = levels[m] + (levels[m + 1] - levels[m]) * u
        top = knots[b, knots.shape[1] - 1]
        out[i] = levels[size - 1] + (x - top) / scale[b] if x > top else body
    return out


@numba.njit(cache=True)
def _clipped_rows(y, low, high):
    """``((y <= low) | (y >= high)).any(axis=1)`` in one pass, without the (N, 2W) mask."""
    n, d = y.shape
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        hit = False
        for j in range(d):  # no early exit: the pass vectorises
            hit |= (y[i, j] <= low) | (y[i, j] >= high)
        out[i] = hit
    return out


_NO_ORDER = np.empty(0, dtype=np.int64)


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
    batch_invariant : bool
        Every window's products have the bits they have in any batch (:meth:`matmul`); the
        default keeps the bits of v0/v1, in which a row's bits can depend on its batch.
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
    batch_invariant: bool = False

    def matmul(self, a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``a @ b`` of a batch of rows ``a`` (n, K): :func:`.products.rows_matmul` with
        ``batch_invariant``, else NumPy's ``matmul``."""
        return rows_matmul(a, b, out) if self.batch_invariant else np.matmul(a, b, out=out)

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
        gains, roots = (self.wide_gain, self.wide_root) if wide else (self.gain, self.root)
        q, order, sorted_bins = self._projections(y, bins, gains)
        return self._best_lag(q, roots, sorted_bins, order)

    def band_and_wide_statistics(self, y: np.ndarray, bins: np.ndarray):
        """``(statistics(y, bins), statistics(y, bins, wide=True))`` from one matrix product:
        the band's lags are a contiguous run of the wider search's (the same columns of ``Q``),
        so the band's projections are a slice of the wide ones."""
        q, order, sorted_bins = self._projections(y, bins, self.wide_gain)
        offset = (self.lag_start - self.wide_start)[sorted_bins]
        lags = offset[:, None] + np.arange(self.band)[None, :]
        band_q = np.take_along_axis(q, lags[:, :, None], axis=1)
        return (
            self._best_lag(band_q, self.root, sorted_bins, order),
            self._best_lag(q, self.wide_root, sorted_bins, order),
        )

    def _projections(self, y: np.ndarray, bins: np.ndarray, gains: np.ndarray):
        """``q = y Q_b`` as (N, lags, 2), on the rows sorted by bin when several bins are present
        (then also the order and the sorted bins; else ``None`` and ``bins``)."""
        n = y.shape[0]
        lags = gains.shape[2] // 2
        if n == 0 or bins.min() == bins.max():
            c = self.matmul(y, gains[bins[0]]) if n else np.empty((0, 2 * lags))
            return c.reshape(n, lags, 2), None, bins
        # One contiguous matrix product per speed bin present, on the rows sorted by bin.
        order = np.argsort(bins, kind="stable")
        sorted_bins = bins[order]
        ys = np.take(y, order, axis=0)  # the same rows as y[order], a little faster
        bounds = np.searchsorted(sorted_bins, np.arange(self.speeds.size + 1))
        c = np.empty((n, 2 * lags))
        for b in np.flatnonzero(np.diff(bounds)):
            self.matmul(ys[bounds[b] : bounds[b + 1]], gains[b], out=c[bounds[b] : bounds[b + 1]])
        return c.reshape(n, lags, 2), order, sorted_bins

    @staticmethod
    def _best_lag(q: np.ndarray, roots: np.ndarray, bins: np.ndarray, order: np.ndarray | None):
        """Statistic, ``c_hat`` and index of the best lag of projections ``q`` (N, lags, 2) of
        rows in speed bins ``bins``, with the roots (B, lags, 3), back in the callers' row order.

        ``T = c^T F c = |R c|^2 = |q|^2`` and ``c_hat = R^-1 q`` at the best lag (compiled:
        at small N the dozen NumPy calls cost more than the arithmetic)."""
        if q.shape[0] == 0 or q.shape[1] == 0:
            return np.empty(0), np.empty((0, 2)), np.empty(0, dtype=np.int64)
        return _best_lag_rows(
            np.ascontiguousarray(q),
            roots,
            np.ascontiguousarray(bins, dtype=np.int64),
            _NO_ORDER if order is None else order,
        )

    def clipped(self, y: np.ndarray, value_range: tuple[float, float] | None = None) -> np.ndarray | None:
        """(N, 2W) bool: the readings a force sensor clipped; None if there are none.
        ``value_range``: ``(y.min(), y.max())`` if the caller already has it."""
        if self.clip is None or y.size == 0:
            return None
        lo, hi = (y.min(), y.max()) if value_range is None else value_range
        if lo > self.clip[0] and hi < self.clip[1]:
            return None
        return (y <= self.clip[0]) | (y >= self.clip[1])

    def clipped_rows(self, y: np.ndarray, value_range: tuple[float, float] | None = None) -> np.ndarray | None:
        """(N,) bool: the windows with a reading the sensor clipped (``clipped(y).any(axis=1)``);
        None if there are none. The readings of those rows: :meth:`clip_mask`."""
        if self.clip is None or y.size == 0:
            return None
        lo, hi = (y.min(), y.max()) if value_range is None else value_range
        if lo > self.clip[0] and hi < self.clip[1]:
            return None
        return _clipped_rows(np.ascontiguousarray(y, dtype=np.float64), float(self.clip[0]), float(self.clip[1]))

    def clip_mask(self, y: np.ndarray) -> np.ndarray:
        """(N, 2W) bool: the readings at or beyond the sensor's bounds (all False without them)."""
        if self.clip is None:
            return np.zeros(y.shape, dtype=bool)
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

    def censored_fit(
        self, y: np.ndarray, bins: np.ndarray, clipped: np.ndarray, candidates: int = 4, iterations: int = 4
    ):
        """Censored least-squares ``c_hat`` and lag of windows with clipped readings (see
        :func:`.censored.censored_fit`).

        Returns
        -------
        c : (N, 2) float64, lag : (N,) int64
        """
        return censored_fit(self, y, bins, clipped, candidates, iterations)

    def normalise(self, stat: np.ndarray, abs_speed: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """``T / rho_b(|v|)``: the statistic at the bin's design noise level (|v| held to the bin)."""
        v = np.clip(abs_speed, self.edges[bins], self.edges[bins + 1])
        alpha, beta = self.noise_slope[bins, 0], self.noise_slope[bins, 1]
        return stat * np.exp(-alpha - beta * np.log(v / self.speeds[bins]))

    @functools.cached_property
    def _tail_tables(self):
        knots = np.ascontiguousarray(np.stack([t.knots for t in self.tails]), dtype=np.float64)
        levels = np.ascontiguousarray(self.tails[0].log_survival, dtype=np.float64)
        scale = np.asarray([t.scale for t in self.tails], dtype=np.float64)
        return knots, levels, scale

    def neg_log_survival(self, stat: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """``-ln S_b(T)`` per window (vectorised :meth:`ExponentialTail.neg_log_survival`)."""
        knots, levels, scale = self._tail_tables
        # Per window: linear in the knots' log-survival levels, exponential past the last knot.
        return _neg_log_survival_rows(
            np.ascontiguousarray(stat, dtype=np.float64),
            np.ascontiguousarray(bins, dtype=np.int64),
            knots,
            levels,
            scale,
        )
