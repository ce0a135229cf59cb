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


@numba.njit(cache=True, error_model="numpy", inline="always")
def _neg_log_survival_one(x, b, knots, levels, scale):
    """:meth:`ExponentialTail.neg_log_survival` of one statistic ``x`` in bin ``b``."""
    size = levels.size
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
    return levels[size - 1] + (x - top) / scale[b] if x > top else body


@numba.njit(cache=True, error_model="numpy")
def _neg_log_survival_rows(stat, bins, knots, levels, scale):
    """:meth:`FilterBank.neg_log_survival` row by row (the same operations)."""
    out = np.empty(stat.size)
    for i in range(stat.size):
        out[i] = _neg_log_survival_one(stat[i], bins[i], knots, levels, scale)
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


# NumPy sums a contiguous run pairwise: eight partial sums in blocks of up to this many
# values, halves of longer runs recursively (``pairwise_sum`` in its umath loops).
PAIRWISE_BLOCK = 128


@numba.njit(cache=True)
def _block_sum(a, n):
    """``a[:n].sum()`` of a 1-D float64 array with NumPy's bits, for ``n <= PAIRWISE_BLOCK``
    (one block of its pairwise summation; not recursive, which numba's cache cannot load)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@numba.njit(cache=True, error_model="numpy")
def _speed_bins(speed, mean, abs_max, edges, centres):
    """Per window: the speed bin and direction of its mean speed, and the two ratios whose
    logarithms the score needs (the same operations as ``bin_of``, ``normalise`` and the
    travel term in NumPy).

    ``mean`` holds the row means, or is empty to take them here (``speed.mean(axis=1)``'s
    bits for rows of unit stride and at most ``PAIRWISE_BLOCK`` samples). Returns ``bins``,
    ``sign``, whether every window is in one bin, and ``ratios`` (2, N):
    ``clip(|v|_max, bin edges) / v_b`` and ``clip(|mean|, grid) / v_max``."""
    n, w = speed.shape
    last = edges.size - 1
    bins = np.empty(n, dtype=np.int64)
    sign = np.empty(n)
    ratios = np.empty((2, n))
    uniform = True
    for i in range(n):
        m = _block_sum(speed[i], w) / w if mean.size == 0 else mean[i]
        sign[i] = -1.0 if m < 0.0 else 1.0
        a = abs(m)
        count = 0
        for j in range(edges.size):  # np.searchsorted(edges, a, side="right")
            if edges[j] <= a:
                count += 1
        b = min(max(count - 1, 0), centres.size - 1)
        bins[i] = b
        uniform &= b == bins[0]
        v = abs_max[i]
        v = edges[b] if v < edges[b] else v  # np.clip: the lower bound, then the upper
        v = edges[b + 1] if v > edges[b + 1] else v
        ratios[0, i] = v / centres[b]
        t = edges[0] if a < edges[0] else a
        t = edges[last] if t > edges[last] else t
        ratios[1, i] = t / edges[last]
    return bins, sign, uniform, ratios


@numba.njit(cache=True, error_model="numpy")
def _band_rows(q, roots, sorted_bins, order, bins, lag_start, slope, log_speed):
    """:func:`_best_lag_rows`, then each window's lag and the exponent of its noise-scale
    normalisation, ``-alpha_b - beta_b ln(v / v_b)`` (``log_speed``: the logarithms)."""
    stat, c, best = _best_lag_rows(q, roots, sorted_bins, order)
    n = stat.size
    lag = np.empty(n, dtype=np.int64)
    exponent = np.empty(n)
    for i in range(n):
        b = bins[i]
        lag[i] = lag_start[b] + best[i]
        exponent[i] = -slope[b, 0] - slope[b, 1] * log_speed[i]
    return stat, c, lag, exponent


@numba.njit(cache=True, error_model="numpy")
def _noise_exponents(bins, slope, log_speed):
    """``-alpha_b - beta_b ln(v / v_b)`` per window (the exponent of :meth:`FilterBank.normalise`)."""
    out = np.empty(bins.size)
    for i in range(bins.size):
        out[i] = -slope[bins[i], 0] - slope[bins[i], 1] * log_speed[i]
    return out


@numba.njit(cache=True, error_model="numpy")
def _score_rows(raw, scale_factor, bins, log_travel, abs_min, standstill, knots, levels, scale, y, clip, threshold):
    """Each window's normalised statistic, score, clipped flag and strong flag (the score at
    or above ``threshold``, or clipped) from the band statistic ``raw`` and the noise-scale
    factor: the operations of ``normalise``, ``neg_log_survival``, the travel term, the
    standstill rule and ``clipped_rows`` in NumPy. ``clip``: the sensor's bounds, or empty
    where no reading can be clipped. Returns ``stat, score, clipped, strong, strong count``."""
    n = raw.size
    stat, score = np.empty(n), np.empty(n)
    strong = np.empty(n, dtype=np.bool_)
    clipped = np.zeros(n, dtype=np.bool_)
    if clip.size:
        clipped[:] = _clipped_rows(y, clip[0], clip[1])
    count = 0
    for i in range(n):
        x = raw[i] * scale_factor[i]
        stat[i] = x
        s = _neg_log_survival_one(x, bins[i], knots, levels, scale) + log_travel[i]
        s = 0.0 if s < 0.0 else s  # np.maximum(s, 0.0): NaN passes
        if abs_min[i] < standstill:
            s = 0.0
        score[i] = s
        strong[i] = s >= threshold or clipped[i]
        count += strong[i]
    return stat, score, clipped, strong, count


_NO_ORDER = np.empty(0, dtype=np.int64)
_EMPTY = np.empty(0)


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

    def speed_bins(self, speed: np.ndarray, abs_max: np.ndarray):
        """Speed bin and direction of each window's mean speed, and the logarithms the score needs.

        Parameters
        ----------
        speed : (N, W) float64
        abs_max : (N,) float64
            Each window's largest ``|v|``.

        Returns
        -------
        bins : (N,) int64
            As :meth:`bin_of` of ``|speed.mean(axis=1)|``.
        sign : (N,) float64
            -1 where the mean speed is negative, else 1.
        uniform : bool
            Every window is in one bin.
        logs : (2, N) float64
            ``ln(clip(abs_max, bin edges) / v_b)`` (the noise-scale law of :meth:`normalise`)
            and ``ln(clip(|mean|, grid) / v_max)`` (the travel term of the score).
        """
        # The compiled pass sums a row in NumPy's order where NumPy sums it as one block.
        own = speed.shape[1] <= PAIRWISE_BLOCK and speed.strides[1] == speed.itemsize
        mean = _EMPTY if own else speed.mean(axis=1)
        bins, sign, uniform, ratios = _speed_bins(speed, mean, abs_max, self.edges, self.speeds)
        return bins, sign, uniform, np.log(ratios, out=ratios)

    def band_scores(self, y, bins, uniform, logs, abs_min, standstill, force_range, threshold):
        """Band statistic, estimates and score of each flattened window, in three compiled passes
        around the matrix product and NumPy's ``exp`` (the same bits as :meth:`statistics`,
        :meth:`normalise`, :meth:`neg_log_survival` and :meth:`clipped_rows` in turn).

        Parameters
        ----------
        y : (N, 2W) float64
        bins, uniform, logs
            From :meth:`speed_bins`.
        abs_min : (N,) float64
            Each window's smallest ``|v|``; below ``standstill`` a window scores 0.
        force_range : (float, float) or None
            ``(y.min(), y.max())``.
        threshold : float
            Score of a strong window.

        Returns
        -------
        stat : (N,) float64
            Normalised statistic of the best band lag.
        c : (N, 2) float64
            ``c_hat`` at that lag (for ``|v|`` templates).
        lag : (N,) int64
        score : (N,) float64
        clipped : (N,) bool or None
            Windows with a clipped reading; None where the force range rules them out.
        strong : (N,) bool
            Score at or above ``threshold``, or clipped.
        strong_count : int
        """
        q, order, sorted_bins = self._projections(y, bins, self.gain, uniform)
        raw, c, lag, factor = _band_rows(
            np.ascontiguousarray(q),
            self.root,
            sorted_bins,
            _NO_ORDER if order is None else order,
            bins,
            self.lag_start,
            self.noise_slope,
            logs[0],
        )
        np.exp(factor, out=factor)
        test_clip = self.clip is not None and force_range is not None
        if test_clip:
            lo, hi = force_range
            test_clip = not (lo > self.clip[0] and hi < self.clip[1])
        knots, levels, scale = self._tail_tables
        stat, score, clipped, strong, count = _score_rows(
            raw,
            factor,
            bins,
            logs[1],
            abs_min,
            float(standstill),
            knots,
            levels,
            scale,
            y,
            self._clip_bounds if test_clip else _EMPTY,
            float(threshold),
        )
        return stat, c, lag, score, clipped if test_clip else None, strong, int(count)

    def noise_factors(self, bins: np.ndarray, logs: np.ndarray) -> np.ndarray:
        """``1 / rho_b(|v|)`` per window from :meth:`speed_bins`'s ``bins`` and ``logs``: the
        factor :meth:`normalise` multiplies a statistic by, with its bits."""
        factor = _noise_exponents(bins, self.noise_slope, logs[0])
        return np.exp(factor, out=factor)

    def band_score(self, raw, factor, bins, logs, abs_min, standstill):
        """Normalised statistic and score of band statistics ``raw`` (as in :meth:`band_scores`,
        which also flags strong and clipped windows), with ``factor`` from :meth:`noise_factors`."""
        knots, levels, scale = self._tail_tables
        stat, score, _, _, _ = _score_rows(
            np.ascontiguousarray(raw, dtype=np.float64),
            factor,
            bins,
            logs[1],
            abs_min,
            float(standstill),
            knots,
            levels,
            scale,
            np.empty((raw.size, 0)),
            _EMPTY,
            np.inf,
        )
        return stat, score

    @functools.cached_property
    def _clip_bounds(self) -> np.ndarray:
        return np.asarray(self.clip, dtype=np.float64)

    def _projections(self, y: np.ndarray, bins: np.ndarray, gains: np.ndarray, uniform: bool | None = None):
        """``q = y Q_b`` as (N, lags, 2), on the rows sorted by bin when several bins are present
        (then also the order and the sorted bins; else ``None`` and ``bins``). ``uniform``:
        whether every row is in one bin, if the caller knows."""
        n = y.shape[0]
        lags = gains.shape[2] // 2
        if uniform is None:
            uniform = n == 0 or bins.min() == bins.max()
        if n == 0 or uniform:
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
