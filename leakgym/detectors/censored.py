"""Censored least-squares fit of windows whose readings a force sensor clipped.

A large leak pushes a sensor below its preload (compression-only reading) or into
saturation; the linear GLRT of :class:`.filter_bank.FilterBank` then points ``phi`` the
wrong way. This module refits such windows over the bank's pulse shapes and wider lag
search, treating each clipped reading as a bound (``docs/matched_filter.md``, "Estimates of
strong windows").
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .templates import template_matrix


class BankLike(Protocol):
    """What the refit reads of a bank: :class:`.filter_bank.FilterBank` has it (and calls
    this module, so this module cannot import it)."""

    wide_start: np.ndarray
    wide: int
    responses: np.ndarray
    diameters: np.ndarray
    clip: tuple[float, float] | None

    @property
    def window_samples(self) -> int: ...

    def matmul(self, a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray: ...


# Speed bins whose shifted templates stay cached: robots spread over the speed range refit
# clipped windows in a dozen bins or more, and a cache of four rebuilt them every few
# calls (about 1 ms each).
_SHIFTED_CACHE_BINS = 8


def _ridged(normal: np.ndarray) -> np.ndarray:
    ridge = 1e-12 * np.trace(normal, axis1=-2, axis2=-1) + 1e-300
    return normal + np.eye(normal.shape[-1]) * ridge[..., None, None]


def ridge_solve(normal: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve stacked 4x4 normal equations with a tiny ridge; stacks that stay singular (a
    channel with every reading clipped has a zero row) get the pseudo-inverse solution."""
    normal = _ridged(normal)
    try:
        return np.linalg.solve(normal, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return (np.linalg.pinv(normal) @ rhs[..., None])[..., 0]


def censored_fit(
    bank: BankLike, y: np.ndarray, bins: np.ndarray, clipped: np.ndarray, candidates: int = 4, iterations: int = 4
):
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
    n_diam = bank.diameters.size
    low_all = clipped & (y <= bank.clip[0])
    c_out = np.empty((n, 2))
    lag_out = np.empty(n, dtype=np.int64)
    channel = np.tile([0, 1], w)
    picks, templates, lags = [], [], []  # each row's candidates, refitted together below
    for b in np.unique(bins):
        rows = np.flatnonzero(bins == b)
        g, gg = shifted_templates(bank, int(b))
        g_flat = g.reshape(d, -1)
        free = ~clipped[rows]
        a = free.astype(np.float64)
        ya = a * y[rows]
        m = n_diam * bank.wide
        normal = np.zeros((rows.size, m, 4, 4))
        rhs = np.empty((rows.size, m, 4))
        prod = bank.matmul(a, gg).reshape(rows.size, m, 3)
        normal[..., 0, 0], normal[..., 1, 1] = prod[..., 0], prod[..., 2]
        normal[..., 0, 1] = normal[..., 1, 0] = prod[..., 1]
        rhs[..., :2] = bank.matmul(ya, g_flat).reshape(rows.size, m, 2)
        for ch in range(2):
            on = a * (channel == ch)
            cross = bank.matmul(on, g_flat).reshape(rows.size, m, 2)
            normal[..., :2, 2 + ch] = normal[..., 2 + ch, :2] = cross
            normal[..., 2 + ch, 2 + ch] = on.sum(axis=1)[:, None]
            rhs[..., 2 + ch] = ya[:, channel == ch].sum(axis=1)[:, None]
        beta = ridge_solve(normal, rhs)  # (R, M, 4)
        cost = np.einsum("ri,ri->r", ya, ya)[:, None] - np.einsum("rmi,rmi->rm", beta, rhs)
        for j, row in enumerate(rows):
            cut = np.flatnonzero(clipped[row])
            # Fit at the clipped readings, every (diameter, lag): (k, M).
            fit = np.einsum("kmi,mi->km", g[cut].reshape(cut.size, m, 2), beta[j, :, :2])
            fit += beta[j][:, 2 + channel[cut]].T
            over = np.where(
                low_all[row, cut][:, None],
                np.maximum(fit - y[row, cut][:, None], 0.0),
                np.maximum(y[row, cut][:, None] - fit, 0.0),
            )
            total = cost[j] + np.einsum("km,km->m", over, over)
            best = np.argsort(total)[:candidates]
            picks.append(row)
            templates.append(g.reshape(d, m, 2)[:, best])
            lags.append(bank.wide_start[b] + best % bank.wide)
    if not picks:
        return c_out, lag_out
    picks = np.asarray(picks, dtype=np.int64)
    c_out[picks], lag_out[picks] = active_sets(
        y[picks], clipped[picks], low_all[picks], np.stack(templates), np.stack(lags), iterations
    )
    return c_out, lag_out


def shifted_templates(bank: BankLike, b: int):
    """Templates of every (diameter, lag) of bin ``b``'s wider search as (2W, D, wide, 2),
    and the products ``g_0 g_0, g_0 g_1, g_1 g_1`` as (2W, D wide 3); the
    ``_SHIFTED_CACHE_BINS`` bins used last are kept (about 2 MB each at W = 128)."""
    cache = bank.__dict__.setdefault("_shifted_cache", {})
    if b in cache:
        cache[b] = cache.pop(b)  # now the most recently used
        return cache[b]
    lags = bank.wide_start[b] + np.arange(bank.wide)
    g = np.stack([template_matrix(r, bank.window_samples, lags) for r in bank.responses[b]], axis=1)
    gg = (g[..., [0, 0, 1]] * g[..., [0, 1, 1]]).reshape(g.shape[0], -1)
    if len(cache) >= _SHIFTED_CACHE_BINS:
        cache.pop(next(iter(cache)))
    cache[b] = (g, gg)
    return cache[b]


def active_set(y, clipped, low, templates, lags, iterations):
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
        beta = ridge_solve(normal, np.swapaxes(weighted, 1, 2) @ y)
        fit = np.einsum("kri,ki->kr", design, beta)
        # A clipped reading binds where the fit says the sensor should have read it.
        binding = ~clipped | (low & (fit > y)) | (high & (fit < y))
        if np.array_equal(binding, active):
            break  # a fixed point: every further pass would refit the same set, bit for bit
        active = binding
    r = y - fit
    r = np.where(low, np.minimum(r, 0.0), np.where(high, np.maximum(r, 0.0), r))
    best = int(np.argmin(np.einsum("kr,kr->k", r, r)))
    return beta[best, :2], lags[best]


def active_sets(y, clipped, low, templates, lags, iterations):
    """:func:`active_set` of R windows at once (templates (R, 2W, K, 2), lags (R, K)): the
    same NumPy routines on stacks of the same inner layout, so each window gets the bits of
    its own call (matmul and ``solve`` work slice by slice). A window leaves the passes at
    its fixed point, as there. A singular system anywhere sends every window through
    :func:`active_set`, whose pseudo-inverse fallback is per window."""
    count, d, k, _ = templates.shape
    design = np.zeros((count, k, d, 4))
    design[..., :2] = templates.transpose(0, 2, 1, 3)
    design[:, :, 0::2, 2] = design[:, :, 1::2, 3] = 1.0
    high = clipped & ~low
    active = np.repeat(~clipped[:, None, :], k, axis=1)
    beta, fit = np.empty((count, k, 4)), np.empty((count, k, d))
    live = np.arange(count)
    for _ in range(iterations):
        design_l = design[live]
        weighted_t = np.swapaxes(design_l * active[live][..., None], -1, -2)
        try:
            beta_l = np.linalg.solve(_ridged(weighted_t @ design_l), weighted_t @ y[live][:, None, :, None])[..., 0]
        except np.linalg.LinAlgError:
            return _one_by_one(y, clipped, low, templates, lags, iterations)
        fit_l = np.einsum("jkri,jki->jkr", design_l, beta_l)
        y_l = y[live][:, None, :]
        binding = (
            ~clipped[live][:, None, :]
            | (low[live][:, None, :] & (fit_l > y_l))
            | (high[live][:, None, :] & (fit_l < y_l))
        )
        beta[live], fit[live] = beta_l, fit_l
        moved = (binding != active[live]).any(axis=(1, 2))
        active[live] = binding
        live = live[moved]
        if not live.size:
            break
    r = y[:, None, :] - fit
    r = np.where(low[:, None, :], np.minimum(r, 0.0), np.where(high[:, None, :], np.maximum(r, 0.0), r))
    best = np.argmin(np.einsum("jkr,jkr->jk", r, r), axis=1)
    rows = np.arange(count)
    return beta[rows, best, :2], lags[rows, best]


def _one_by_one(y, clipped, low, templates, lags, iterations):
    c, lag = np.empty((y.shape[0], 2)), np.empty(y.shape[0], dtype=np.int64)
    for i in range(y.shape[0]):
        c[i], lag[i] = active_set(y[i], clipped[i], low[i], templates[i], lags[i], iterations)
    return c, lag
