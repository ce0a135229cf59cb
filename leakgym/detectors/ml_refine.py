r"""Local maximum-likelihood refinement of a leak's angle, force and passing time in one window.

The matched filter's bank (:mod:`.filter_bank`) fits templates on a grid: 24 speed bins, whole
sample lags and one hole diameter, whitened against calibrated pipe noise with the channel
offsets and the drum's free response projected out. Each of these costs accuracy where the
noise is white and the leak is faint (a speed 7 % off the bin centre stretches a slow pulse by
several samples). :class:`MLRefiner` refits one window starting from a detector's lag, with
the linear model (Eq. 19-23, :mod:`.response`) at the window's own speed:

.. math:: y = c_1 g_1(\tau; v, d) + c_2 g_2(\tau; v, d) + n, \qquad
          c_1 = -F_z R \sin\phi, \quad c_2 = F_z R \cos\phi,

with ``n`` white, the event time ``tau`` continuous and the hole diameter ``d`` (which sets the
pulse shape) from a small bank. ``(c_1, c_2)`` enter linearly, so the likelihood is maximised
by variable projection: for every candidate ``(tau, d)`` the least-squares ``c_hat`` and the
explained energy ``b^T A^{-1} b`` (``A = G^T G``, ``b = G^T y``) are computed, the best
candidate is taken from a grid of ``1 / oversample`` samples within ``search`` samples of the
starting lag, and ``tau`` is refined by a parabola through the energies of the best point and
its two neighbours. Then ``phi = atan2(-c_1, c_2)``, ``F_z = |c| / R``. The sign of ``c``
carries the direction of travel (the responses are for ``|v|``; reversing flips the pulse).

Under white Gaussian noise this is the maximum-likelihood estimate of ``(phi, F_z, tau)`` (and
``d`` on its grid), which reaches the Cramér-Rao bound at high SNR wherever the linear model
holds; in coloured pipe noise it stays consistent but is no longer efficient. ``offsets=True``
also fits a constant per channel (sensor drift or tare; the bound then rises a little).
"""

from __future__ import annotations

import collections
import math

import numpy as np

from ..simulator import SimulatorParams
from ..config.checks import ConfigError, require_int, require_positive
from .response import event_responses

DEFAULT_DIAMETERS_MM = (0.5, 0.71, 1.0, 1.41, 2.0, 2.83, 4.0, 5.66, 8.0)


class MLRefiner:
    """Refits ``(phi, F_z, tau, d)`` of windows by least squares on the linear drum model.

    Parameters
    ----------
    params : SimulatorParams
        Drum, contact law and sensor rate of the simulation.
    window_samples : int
        W.
    diameters_mm : sequence of float
        Hole diameters of the pulse shapes tried, mm.
    oversample : int
        Candidate event times per sensor sample.
    search : float
        Half-width of the searched event times around the starting lag, samples.
    offsets : bool
        Also fit a constant offset per channel.
    speed_step : float
        Relative step of the speed grid the responses are cached on (a window's mean ``|v|``
        is rounded to it).
    cache_size : int
        Speed-grid points whose responses are kept.
    scan_window : bool
        Also start from the best whole-sample event time anywhere in the window (and a
        control step beyond it), found with the middle diameter's pulse; the fit keeps
        whichever start explains more energy. For starting lags that may be far off (a fit
        started a pulse-width away can lock onto the opposite-sign lobe).
    """

    def __init__(
        self,
        params: SimulatorParams,
        window_samples: int,
        diameters_mm=DEFAULT_DIAMETERS_MM,
        oversample: int = 8,
        search: float = 4.0,
        offsets: bool = False,
        speed_step: float = 0.002,
        cache_size: int = 64,
        scan_window: bool = False,
    ) -> None:
        name = type(self).__name__
        if not isinstance(params, SimulatorParams):
            raise ConfigError(f"{name}.params must be a SimulatorParams, got {type(params).__name__}")
        self.params = params
        self.window_samples = require_int(f"{name}.window_samples", window_samples, minimum=8)
        diameters = np.asarray(diameters_mm, dtype=np.float64).ravel()
        if diameters.size == 0 or np.any(~np.isfinite(diameters)) or np.any(diameters <= 0.0):
            raise ConfigError(f"{name}.diameters_mm must be positive, got {diameters_mm!r}")
        self.diameters = diameters * 1e-3
        self.oversample = require_int(f"{name}.oversample", oversample, minimum=1)
        self.search = require_positive(f"{name}.search", search)
        self.offsets = bool(offsets)
        self.speed_step = require_positive(f"{name}.speed_step", speed_step)
        self.cache_size = require_int(f"{name}.cache_size", cache_size, minimum=1)
        self.scan_window = bool(scan_window)
        self.lever_arm = float(params.drum.membrane_radius)
        self._reach = int(math.ceil(self.search)) + 1  # samples beyond the window a lag may sit
        self._half = self.oversample * (self.window_samples + self._reach)  # fine samples each side
        self._cache: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()

    def _speed_key(self, abs_speed: np.ndarray) -> np.ndarray:
        return np.rint(np.log(abs_speed) / math.log1p(self.speed_step)).astype(np.int64)

    def responses(self, keys: np.ndarray) -> dict[int, np.ndarray]:
        """Fine-grid responses ``(D, 2 H + 1, 2, 2)`` (fine step ``T_s / oversample``) per speed key."""
        out, missing = {}, []
        for key in np.unique(keys):
            key = int(key)
            if key in self._cache:
                self._cache.move_to_end(key)
                out[key] = self._cache[key]
            else:
                missing.append(key)
        if missing:
            speeds = np.exp(np.asarray(missing) * math.log1p(self.speed_step))
            ts = self.params.timing.sample_period_s / self.oversample
            table = np.stack(
                [
                    event_responses(
                        self.params.drum, self.params.contact, ts, speeds, self._half, diameter=float(d), substeps=2
                    )
                    for d in self.diameters
                ],
                axis=1,
            )  # (S, D, 2H + 1, 2, 2)
            for key, value in zip(missing, table):
                out[key] = value
                self._cache[key] = value
                if len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
        return out

    def _fit(self, r: np.ndarray, y: np.ndarray, m: np.ndarray, w_idx: np.ndarray):
        """Explained energy ``(D, M)`` and ``c_hat`` ``(D, M, 2)`` of the event times ``m``
        (fine samples) for every diameter; the flat argmax's time index comes second."""
        d = r.shape[0]
        g = r[:, w_idx[None, :] - m[:, None]]  # (D, M, W, ch, axis)
        if self.offsets:
            g = g - g.mean(axis=2, keepdims=True)
        g = g.reshape(d * m.size, -1, 2)
        a = np.matmul(g.transpose(0, 2, 1), g)  # (DM, 2, 2)
        b = np.matmul(y.reshape(1, 1, -1), g)[:, 0]  # (DM, 2)
        det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] ** 2
        det = np.where(det > 0.0, det, np.inf)
        c = np.stack(
            [(a[:, 1, 1] * b[:, 0] - a[:, 0, 1] * b[:, 1]) / det, (a[:, 0, 0] * b[:, 1] - a[:, 0, 1] * b[:, 0]) / det],
            axis=1,
        )
        energy = np.einsum("na,na->n", c, b).reshape(d, m.size)
        return energy, int(np.argmax(energy)) % m.size, c.reshape(d, m.size, 2)

    def __call__(self, forces: np.ndarray, speed: np.ndarray, lag: np.ndarray) -> dict[str, np.ndarray]:
        """Refine windows.

        Parameters
        ----------
        forces : (N, W, 2) float
            Sensor readings, N.
        speed : (N, W) float
            Robot speed per sample, m/s (the mean's sign is the direction, its magnitude picks
            the responses).
        lag : (N,) float
            Starting event sample of each window.

        Returns
        -------
        dict of (N,) float64 arrays
            ``phi`` (rad, ``[0, 2 pi)``), ``size`` (peak ``|F_z|``, N), ``lag`` (event sample,
            fractional), ``diameter`` (m, the best pulse shape), ``energy`` (explained
            ``|y|^2`` of the fit, N^2).
        """
        forces = np.asarray(forces, dtype=np.float64)
        speed = np.asarray(speed, dtype=np.float64)
        lag = np.asarray(lag, dtype=np.float64)
        n, w = forces.shape[0], self.window_samples
        if forces.shape[1:] != (w, 2) or speed.shape != (n, w) or lag.shape != (n,):
            raise ValueError(
                f"forces must be (N, {w}, 2), speed (N, {w}) and lag (N,), got {forces.shape}, "
                f"{speed.shape}, {lag.shape}"
            )
        out = {k: np.full(n, np.nan) for k in ("phi", "size", "lag", "diameter", "energy")}
        if n == 0:
            return out
        mean = speed.mean(axis=1)
        sign = np.where(mean < 0.0, -1.0, 1.0)
        keys = self._speed_key(np.maximum(np.abs(mean), 1e-3))
        k = self.oversample
        whole = np.arange(-int(math.ceil(self.search)), int(math.ceil(self.search)) + 1) * k
        fine = np.arange(-k, k + 1)
        w_idx = np.arange(w) * k + self._half
        unique = np.unique(keys)
        for first in range(0, unique.size, self.cache_size):  # at most cache_size speeds' responses at once
            block = unique[first : first + self.cache_size]
            table = self.responses(block)
            for j in np.flatnonzero(np.isin(keys, block)):
                self._refine_one(out, j, table[int(keys[j])], forces[j], lag[j], sign[j], whole, fine, w_idx)
        return out

    def _refine_one(self, out, j, r, forces, lag, sign, whole, fine, w_idx) -> None:
        """Fit window ``j`` (``forces`` (W, 2)) with the responses ``r`` (D, 2H + 1, ch, axis)
        of its speed; write row ``j`` of ``out``."""
        w, k = self.window_samples, self.oversample
        y = forces - forces.mean(axis=0) if self.offsets else forces
        start = int(round(np.clip(lag, 1 - self._reach + self.search, w + self._reach - 1 - self.search) * k))
        # Whole samples first, then every 1 / oversample within a sample of the best.
        energy, m0, _ = self._fit(r, y, start + whole, w_idx)
        best = start + whole[m0]
        if self.scan_window:
            mid = r.shape[0] // 2
            span = (
                np.arange(1 - self._reach + int(math.ceil(self.search)), w + self._reach - int(math.ceil(self.search)))
                * k
            )
            _, s0, _ = self._fit(r[mid : mid + 1], y, span, w_idx)
            other, o0, _ = self._fit(r, y, span[s0] + whole, w_idx)
            if other.max() > energy.max():
                best = span[s0] + whole[o0]
        m = best + fine
        energy, _, c = self._fit(r, y, m, w_idx)
        d_best, m_best = np.unravel_index(int(np.argmax(energy)), energy.shape)
        frac = 0.0
        if 0 < m_best < fine.size - 1:
            e0, e1, e2 = energy[d_best, m_best - 1 : m_best + 2]
            curve = e0 - 2.0 * e1 + e2
            if curve < 0.0:
                frac = float(np.clip(0.5 * (e0 - e2) / curve, -0.5, 0.5))
        # c at the fractional time: c_hat of the two grid points around it, interpolated.
        other = min(max(m_best + (1 if frac > 0.0 else -1), 0), fine.size - 1)
        cc = (1.0 - abs(frac)) * c[d_best, m_best] + abs(frac) * c[d_best, other]
        cc = cc * sign  # the responses are for travel in +z
        out["phi"][j] = math.atan2(-cc[0], cc[1]) % (2.0 * math.pi)
        out["size"][j] = math.hypot(cc[0], cc[1]) / self.lever_arm
        out["lag"][j] = (m[m_best] + frac) / k
        out["diameter"][j] = self.diameters[d_best]
        out["energy"][j] = float(energy[d_best, m_best])
