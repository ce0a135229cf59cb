r"""Input reconstruction: the leak torque d(t) from the two force traces, by Kalman smoothing.

The paper leaves input reconstruction as future work (Sec. IV-B, V; Hou & Patton 1998). The
linear drum model (Eq. 19-23), ``xdot = A x + B d``, ``y = C x``, is input observable for the
paper's sensor layout, so the torque ``d = [M_x, M_y] = F_z R [-sin phi, cos phi]`` (Eq. 7)
can be recovered from ``y``. Here the unknown input is made a state of an augmented model
and estimated by a fixed-interval Kalman (Rauch-Tung-Striebel) smoother over each window.

Augmented model (leakgym's modelling choices, tuned from ``SimulatorParams``)
----------------------------------------------------------------------------
State ``z = [theta, theta_dot, psi, psi_dot, d_1, d_2, (ddot_1, ddot_2), b_1, b_2]``:

- drum, Eq. 19-20: ``xdot = A x + B d``; sensors ``y_k = C x_k + b_k + v_k`` with white
  ``v_k ~ N(0, sigma^2 I)``, ``sigma^2`` = white sensor noise plus ADC quantisation
  ``lsb^2 / 12`` (``params.noise``, ``params.sensor``);
- leak torque, per axis, ``"second_order"`` (default): a critically damped second-order
  Gauss-Markov process, ``dddot = -lambda^2 d - 2 lambda ddot + w``, ``E[w w] = 4 lambda^3 s^2``
  (an integrated random walk with mean reversion); ``"first_order"``:
  ``ddot = -lambda d + w``, ``E[w w] = 2 lambda s^2`` (a random walk with mean reversion).
  Both are stationary with variance ``s^2``. The reversion matters: a pure (integrated)
  random walk leaves the torque's slow part unconstrained, and white sensor noise then
  leaks into the reconstructed torque's window mean at 20-60 times the level it has in the
  sensor mean;
- sensor offsets ``b``: a random walk with the drift intensity, prior std the drift
  accumulated since the sensors were tared (``offset_time_s``).

Tuning from the physics. The reference leak (``reference_diameter_mm``,
``reference_pressure_bar``) has peak torque ``a(v) = mu eta(v) dp A_max R`` (Eq. 1-2, 7, core
force law) and contact time ``L / |v|`` (``L = int F_n ds / max F_n``, about the band
length), so ``s^2 = input_variance_scale a(v)^2`` and
``lambda = 2 pi input_bandwidth |v| / L``: faster travel gives a shorter, broader-band
pulse. The model is discretised exactly at the sensor rate (matrix exponential; Van Loan
for the noise). Gains depend on the speed only; they are computed once for speed bins of
``speed_resolution`` m/s and the data recursion runs batched over windows.

Estimates from the reconstructed torque ``d_hat``
-------------------------------------------------
Friction opposes travel, ``F_z = tanh(v / v_eps) mu F_n`` (Eq. 2), so reversing flips the
torque; ``u_k = tanh(v_k / v_eps) d_hat_k`` is the torque as if travelling forwards. Over
the reference pulse's support (``n_lead`` samples before the passing: half the band plus
half the hole plus ``approach_lengths`` suction decay lengths; ``n_trail`` after: half the band
plus half the hole) the spatial impulse is

.. math:: S(t) = \sum_{k = t - n_{lead}}^{t + n_{trail}} u_k\, |v_k|\, T
          \approx F_{z,peak} R\, L_S\, [-\sin\phi, \cos\phi],

less, when sensor offsets are expected (drift on), ``n_S`` times the mean of ``u |v| T``
outside the support (``n_S`` samples long), where the true torque is zero: with offsets free
to absorb a window-constant level, the Gaussian prior otherwise spreads part of a pulse over
the whole window as a negative baseline (measured: a bias of about the support's share of
the window, and a loss of sensitivity at low speed). ``L_S = int_support F_n ds / max F_n``
of the reference leak (``int A ds = A_hole l_c`` for any hole that fits the band, so ``L_S``
hardly depends on the diameter).

At the peak ``t* = argmax |S(t)|``: ``lag = t*``; ``phi = atan2(-S_1, S_2)`` in [0, 2 pi),
the leak's angle whatever the direction of travel; ``fz = |S(t*)| / (R L_S)``, the peak
``|F_z|`` in N; ``score = |S(t*)| / s_0(|v|)``, where ``s_0`` is the level that leak-free
windows at that speed exceed with the target false-alarm probability (calibrated on
simulated pipe), so one threshold, about 1, serves all speeds.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass

import numpy as np

from ..detectors.calibration import fit_exponential_tail
from ..detectors.inputs import check_window_batch
from ..detectors.products import pad_rows
from ..detectors.protocol import DetectorOutput
from ..physics import contact
from ..physics.drum_params import LumpedDrum
from ..physics.linear import linear_model
from ..simulator import SimulatorParams
from ..threads import single_threaded_blas
from ..config.checks import (
    NONNEGATIVE,
    OPTIONAL_POSITIVE,
    POSITIVE,
    Check,
    ConfigError,
    checked,
    in_range,
    integer,
    one_of,
    require_bool,
    validate,
)
from ..config.build import from_dict
from .kalman import SmootherGains, run_smoother, smoother_gains, van_loan
from .passes import leak_force_shape, simulate_passes

METHODS = ("kalman", "filter")
INPUT_MODELS = ("second_order", "first_order")
BAR = 1.0e5


@dataclass(frozen=True)
class ReconstructionConfig:
    """Settings of :class:`InputReconstructor` (SI units unless the name says otherwise).

    Parameters
    ----------
    window_samples : int
        Samples per window, W.
    method : str
        ``"kalman"``: fixed-interval RTS smoother (uses the whole window); ``"filter"``:
        the causal Kalman filter alone.
    input_model : str
        Prior of the leak torque: ``"second_order"`` or ``"first_order"`` (module docstring).
    input_bandwidth : float
        ``lambda = 2 pi input_bandwidth |v| / L``: reversion rate relative to the contact time.
    input_variance_scale : float
        Prior variance of the torque in units of the reference leak's peak torque squared.
    reference_diameter_mm : float
        Hole diameter of the reference leak, mm.
    reference_pressure_bar : float, optional
        Its line pressure, bar (default: the middle of ``params.scenario.pressure_bar_range``).
    offset_time_s : float
        Time since the sensors were tared, s: the offsets' prior std is the sensor drift
        accumulated over it, ``drift_std_per_sqrt_s sqrt(offset_time_s)`` (``params.noise``;
        at least 1 mN), and the calibration windows carry offsets drawn from the drift at
        a uniform random time in ``[0, offset_time_s]``.
    approach_lengths : float
        Suction decay lengths ahead of the band included in the pulse support.
    baseline : bool, optional
        Subtract from ``S`` the mean torque outside the support (see the module docstring).
        Default: when ``params.noise.drift`` is on, i.e. when sensor offsets are expected.
    min_baseline_samples : int
        Fewest samples outside the support for which its baseline is subtracted.
    speed_resolution : float
        Width of the speed bins that share gains, m/s.
    false_alarm_probability : float
        Target probability that a leak-free window scores at or above the threshold.
    threshold : float, optional
        Use this threshold instead of calibrating one.
    calibration_windows : int
        Leak-free windows simulated for the calibration.
    calibration_seed : int
        Seed of the calibration's ``numpy.random.Generator``.
    chunk_size : int
        Windows per batch inside ``estimate`` (bounds the memory).
    """

    window_samples: int = checked(128, integer(minimum=8))
    method: str = checked("kalman", one_of(METHODS))
    input_model: str = checked("second_order", one_of(INPUT_MODELS))
    input_bandwidth: float = checked(0.3, POSITIVE)
    input_variance_scale: float = checked(3.0, POSITIVE)
    reference_diameter_mm: float = checked(2.0, POSITIVE)
    reference_pressure_bar: float | None = checked(None, OPTIONAL_POSITIVE)
    offset_time_s: float = checked(120.0, POSITIVE)
    approach_lengths: float = checked(1.0, NONNEGATIVE)
    baseline: bool | None = checked(None, Check(require_bool, optional=True))
    min_baseline_samples: int = checked(16, integer(minimum=1))
    speed_resolution: float = checked(0.02, POSITIVE)
    false_alarm_probability: float = checked(1e-3, in_range(1e-12, 0.5))
    threshold: float | None = checked(None, OPTIONAL_POSITIVE)
    calibration_windows: int = checked(8192, integer(minimum=256))
    calibration_seed: int = checked(0, integer(minimum=0))
    chunk_size: int = checked(4096, integer(minimum=1))

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class ReconstructionOutput:
    """Per-window results of :meth:`InputReconstructor.estimate`.

    Attributes
    ----------
    torque : (N, W, 2) float64
        Reconstructed leak torque ``[M_x, M_y]``, N m, as the simulator applies it (its sign
        follows the direction of travel).
    phi : (N,) float64
        Leak angle, rad, in [0, 2 pi).
    fz : (N,) float64
        Peak ``|F_z|`` of the pulse, N.
    score : (N,) float64
        Detection statistic: the pulse's impulse over the level leak-free windows exceed
        at that speed with the target false-alarm probability.
    lag : (N,) int64
        Index in the window of the sample when the band centre was over the hole.
    """

    torque: np.ndarray
    phi: np.ndarray
    fz: np.ndarray
    score: np.ndarray
    lag: np.ndarray


class InputReconstructor:
    """Kalman-smoother reconstruction of the leak torque; also a :class:`LeakDetector`.

    Parameters
    ----------
    params : SimulatorParams, optional
        The simulation the windows come from (drum model, noise, contact law, sensor rate).
    window_samples : int
        Samples per window.
    method : str
        ``"kalman"`` (RTS smoother) or ``"filter"`` (causal Kalman filter).
    batch_invariant : bool
        Give each window the bits it has in any batch, as the environments of
        ``episode.batch_invariant`` (v2 and later) need: the smoother's products then run
        on batches padded to whole row tiles with BLAS on one thread
        (:mod:`leakgym.detectors.products`). The same values up to rounding; the leak-free
        calibration is the same either way.
    **options
        Further fields of :class:`ReconstructionConfig` (unknown keys raise ``ConfigError``).

    Notes
    -----
    The threshold and the score normalisation come from a leak-free calibration, simulated
    on first use (1-3 s of CPU) and cached per (params, config) in the process; the gains
    likewise (well under a second).
    """

    def __init__(
        self,
        params: SimulatorParams | None = None,
        window_samples: int = 128,
        method: str = "kalman",
        batch_invariant: bool = False,
        **options,
    ) -> None:
        if not isinstance(batch_invariant, bool):
            raise ConfigError(f"InputReconstructor.batch_invariant must be true or false, got {batch_invariant!r}")
        self.batch_invariant = batch_invariant
        self.params = SimulatorParams() if params is None else params
        if not isinstance(self.params, SimulatorParams):
            raise ConfigError(f"params must be a SimulatorParams, got {type(self.params).__name__}")
        self.config = from_dict(ReconstructionConfig, {"window_samples": window_samples, "method": method, **options})
        self.window_samples = self.config.window_samples
        self._gains: SmootherGains | None = None
        self._second_order = self.config.input_model == "second_order"
        self._torque = slice(4, 6)
        self._size = 10 if self._second_order else 8
        self._dt = self.params.timing.sample_period_s
        self._lever = self.params.drum.membrane_radius
        band = self.params.scenario.pressure_bar_range
        ref_bar = self.config.reference_pressure_bar
        self._ref_pressure = (0.5 * (band[0] + band[1]) if ref_bar is None else ref_bar) * BAR
        self._ref_diameter = self.config.reference_diameter_mm * 1e-3
        c = self.params.contact
        half = 0.5 * (c.band_length + self._ref_diameter)
        approach = self.config.approach_lengths * c.approach_length if c.approach_suction else 0.0
        self._support = (half + approach, half)  # m before and after the passing
        self._support_length = leak_force_shape(self.params, self._ref_diameter, 1.0, *self._support)[1]
        self._n_bins = int(math.ceil(self.params.robot.max_speed / self.config.speed_resolution)) + 1

    def __repr__(self) -> str:
        c = self.config
        return (
            f"InputReconstructor(window_samples={c.window_samples}, method={c.method!r}, input_model={c.input_model!r})"
        )

    # -- model ---------------------------------------------------------------------------
    def bin_speed(self, index: int) -> float:
        """Speed (m/s) the gains of bin ``index`` are designed for."""
        return max(index, 0.5) * self.config.speed_resolution

    def design(self, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous model ``(A_c, W, H, R, P0)`` of the augmented state at ``|v| = speed``:
        ``zdot = A_c z + w`` with noise density ``W``, ``y = H z + v``, ``cov(v) = R``, and
        the prior covariance ``P0``."""
        cfg, noise, n = self.config, self.params.noise, self._size
        a, b, c = linear_model(self.params.drum)
        peak_area, length = leak_force_shape(self.params, self._ref_diameter, speed)
        amp = self.params.contact.friction_coefficient * self._ref_pressure * peak_area * self._lever
        rate = 2.0 * math.pi * cfg.input_bandwidth * speed / length
        var = cfg.input_variance_scale * amp**2
        torque, offset = self._torque, slice(n - 2, n)
        ac = np.zeros((n, n))
        density = np.zeros((n, n))
        ac[:4, :4] = a
        ac[:4, torque] = b  # Eq. 19
        p0 = np.zeros((n, n))
        if self._second_order:
            rate_block = slice(6, 8)
            ac[torque, rate_block] = np.eye(2)
            ac[rate_block, torque] = -(rate**2) * np.eye(2)
            ac[rate_block, rate_block] = -2.0 * rate * np.eye(2)
            density[rate_block, rate_block] = 4.0 * rate**3 * var * np.eye(2)
            p0[rate_block, rate_block] = rate**2 * var * np.eye(2)  # stationary: var(ddot) = lambda^2 s^2
        else:
            ac[torque, torque] = -rate * np.eye(2)
            density[torque, torque] = 2.0 * rate * var * np.eye(2)
        drift = noise.drift_std_per_sqrt_s if noise.drift else 0.0
        # A floor lets the offsets move a little even with drift off.
        density[offset, offset] = max(drift, 1e-4) ** 2 * np.eye(2)
        # The window may start inside a pulse: the drum's prior is the static tilt of two
        # standard deviations of torque, with the matching rate at each axis's frequency.
        stiffness = -a[np.ix_([1, 3], [0, 2])]
        tilt = np.abs(np.linalg.solve(stiffness, b[[1, 3]] @ np.full(2, 2.0 * math.sqrt(var))))
        wn = np.sqrt(np.diag(stiffness))
        p0[:4, :4] = np.diag(np.array([tilt[0], wn[0] * tilt[0], tilt[1], wn[1] * tilt[1]]) ** 2)
        p0[torque, torque] = var * np.eye(2)
        p0[offset, offset] = max(drift**2 * cfg.offset_time_s, 1e-6) * np.eye(2)
        h = np.zeros((2, n))
        h[:, :4] = c
        h[:, offset] = np.eye(2)
        white = noise.sensor_noise_std if noise.sensor_white else 0.0
        lsb = self.params.sensor.adc_lsb if self.params.sensor.fsr_effects else 0.0
        # A floor of 0.1 mN keeps the gains finite for noise-free data.
        r = (white**2 + lsb**2 / 12.0 + 1e-8) * np.eye(2)
        return ac, density, h, r, p0

    @property
    def gains(self) -> SmootherGains:
        """Filter and smoother gains of every speed bin (computed on first use, cached per
        params and model settings in the process)."""
        if self._gains is None:
            c = self.config
            key = (
                self.params,
                c.window_samples,
                c.input_model,
                c.input_bandwidth,
                c.input_variance_scale,
                c.reference_diameter_mm,
                c.reference_pressure_bar,
                c.offset_time_s,
                c.speed_resolution,
            )
            with _CACHE_LOCK:
                if key not in _GAINS:
                    models = (self.design(self.bin_speed(i)) for i in range(self._n_bins))
                    ac, density, h, r, p0 = (np.stack(m) for m in zip(*models))
                    f, q = van_loan(ac, density, self._dt)  # exact discretisation at the sensor rate
                    _GAINS[key] = smoother_gains(f, q, h, r, p0, self.window_samples)
                self._gains = _GAINS[key]
        return self._gains

    # -- estimation ----------------------------------------------------------------------
    def bin_of(self, speed: np.ndarray) -> np.ndarray:
        """Speed bin of each window (from its mean ``|v|``), (N,) int."""
        mean = np.abs(speed).mean(axis=1)
        return np.clip(np.rint(mean / self.config.speed_resolution), 0, self._n_bins - 1).astype(np.int64)

    def support_samples(self, index: int) -> tuple[int, int]:
        """Samples of the pulse support before and after the passing, at bin ``index``'s speed."""
        step = self.bin_speed(index) * self._dt
        w = self.window_samples
        return min(math.ceil(self._support[0] / step), w), min(math.ceil(self._support[1] / step), w)

    def reconstruct(
        self, forces: np.ndarray, speed: np.ndarray, batch_invariant: bool | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reconstructed torque and its spatial impulse at the peak, for validated windows
        (``batch_invariant``: the constructor's unless given).

        Returns
        -------
        torque : (N, W, 2)
            ``d_hat``, N m.
        peak : (N, 2)
            ``S(t*)``, N m^2.
        lag : (N,) int64
            ``t*``.
        """
        invariant = self.batch_invariant if batch_invariant is None else batch_invariant
        with single_threaded_blas(always=invariant):
            return self._reconstruct(forces, speed, invariant)

    def _reconstruct(self, forces, speed, invariant: bool):
        n, w, _ = forces.shape
        torque = np.empty((n, w, 2))
        peak = np.empty((n, 2))
        lag = np.empty(n, dtype=np.int64)
        bins = self.bin_of(speed)
        gains = self.gains
        t = np.arange(w)
        baseline = self.config.baseline
        if baseline is None:
            baseline = self.params.noise.drift and self.params.noise.drift_std_per_sqrt_s > 0.0
        for index in np.unique(bins):
            rows = np.flatnonzero(bins == index)
            lead, trail = self.support_samples(int(index))
            hi, lo = np.minimum(t + trail + 1, w), np.maximum(t - lead, 0)
            use_baseline = baseline & (w - (hi - lo) >= self.config.min_baseline_samples)
            share = (hi - lo) / np.maximum(w - (hi - lo), 1)
            for start in range(0, rows.size, self.config.chunk_size):
                part = rows[start : start + self.config.chunk_size]
                y = pad_rows(forces[part]) if invariant else forces[part]  # whole row tiles in every product
                d_hat = run_smoother(gains, y, self._torque, self.config.method == "kalman", model=int(index))[
                    :, : part.size
                ]  # (W, n, 2)
                torque[part] = np.swapaxes(d_hat, 0, 1)
                v = speed[part].T
                # Torque as if travelling forwards, times the distance travelled per sample.
                sign = contact.friction_sign(v, self.params.contact.smoothing_speed)
                cum = np.zeros((w + 1, part.size, 2))
                np.cumsum(d_hat * (sign * np.abs(v) * self._dt)[..., None], axis=0, out=cum[1:])
                window_sum = cum[hi] - cum[lo]  # S(t), (W, n, 2)
                # Less the baseline: the mean of u outside the support, where the true torque
                # is zero, times the support's length.
                baseline_sum = (cum[w] - window_sum) * (share * use_baseline)[:, None, None]
                window_sum -= baseline_sum
                best = np.argmax(window_sum[..., 0] ** 2 + window_sum[..., 1] ** 2, axis=0)
                peak[part] = window_sum[best, np.arange(part.size)]
                lag[part] = best
        return torque, peak, lag

    def estimate(self, forces, speed, pressure) -> ReconstructionOutput:
        """Reconstruct the leak torque of N windows and estimate angle, peak force and timing.

        Parameters
        ----------
        forces : (N, W, 2) float
            Sensor readings y1, y2, N, oldest first.
        speed : (N, W) float
            Robot speed per sample, m/s (negative when reversing).
        pressure : (N,) float
            Line pressure, Pa (validated for the protocol; the prior is tuned to the
            reference leak, so the estimates do not use it).

        Returns
        -------
        ReconstructionOutput
        """
        forces, speed, _ = check_window_batch(self.window_samples, forces, speed, pressure)
        torque, peak, lag = self.reconstruct(forces, speed)
        magnitude = np.hypot(peak[:, 0], peak[:, 1])
        phi = np.mod(np.arctan2(-peak[:, 0], peak[:, 1]), 2.0 * math.pi)
        fz = magnitude / (self._lever * self._support_length)
        score = magnitude / self.calibration().spread(np.abs(speed).mean(axis=1))
        return ReconstructionOutput(torque, phi, fz, score, lag.astype(np.int64))

    # -- detector protocol ---------------------------------------------------------------
    def score_windows(self, forces, speed, pressure) -> DetectorOutput:
        """The :class:`~leakgym.detectors.LeakDetector` interface (``size`` = peak |F_z|, N)."""
        with single_threaded_blas(len(forces), always=self.batch_invariant):
            out = self.estimate(forces, speed, pressure)
        return DetectorOutput(out.score, out.phi, out.fz, out.lag)

    @property
    def threshold(self) -> float:
        """Score at or above which a window alarms (calibrated for ``false_alarm_probability``)."""
        if self.config.threshold is not None:
            return self.config.threshold
        return self.calibration().threshold

    def calibration(self) -> "Calibration":
        """The leak-free calibration (simulated on first use, cached per params and config)."""
        key = (self.params, dataclasses.replace(self.config, threshold=None, chunk_size=1))
        with _CACHE_LOCK:
            cached = _CALIBRATIONS.get(key)
        if cached is None:
            cached = calibrate(self)
            with _CACHE_LOCK:
                _CALIBRATIONS[key] = cached
        return cached


@dataclass(frozen=True)
class Calibration:
    """Leak-free statistics of the reconstructor.

    Attributes
    ----------
    group_speeds : (G,) float64
        Geometric-mean ``|v|`` of each calibration speed group, m/s.
    group_levels : (G,) float64
        Each group's leak-free ``|S(t*)|`` level exceeded with probability
        ``false_alarm_probability``, N m^2. ``s_0(|v|)`` interpolates them, so leak-free
        windows cross the threshold about equally often at every speed.
    threshold : float
        Score exceeded by leak-free windows with probability ``false_alarm_probability``.
    scores : (M,) float64
        The leak-free scores it was set from.
    speeds : (M,) float64
        Their windows' mean ``|v|``, m/s.
    """

    group_speeds: np.ndarray
    group_levels: np.ndarray
    threshold: float
    scores: np.ndarray
    speeds: np.ndarray

    def spread(self, abs_speed: np.ndarray) -> np.ndarray:
        """``s_0(|v|)``, N m^2: log-log interpolation of the group levels, held below the
        slowest group and extended linearly above the fastest (up to ``max_speed``)."""
        xs, ys = np.log(self.group_speeds), np.log(self.group_levels)
        x = np.log(np.maximum(abs_speed, self.group_speeds[0]))
        above = ys[-1] + (x - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2])
        return np.exp(np.where(x > xs[-1], above, np.interp(x, xs, ys)))


_CALIBRATIONS: dict = {}
_GAINS: dict = {}
_CACHE_LOCK = threading.Lock()


def tail_level(values: np.ndarray, probability: float) -> float:
    """Level of a non-negative statistic exceeded with ``probability``, extrapolated past the
    data by an exponential tail in its square.

    Under a linear Gaussian null ``|S|^2`` has an exponential upper tail (a chi-square tail,
    two degrees of freedom per sample, maximised over the window), so the peaks-over-threshold
    fit of ``leakgym.detectors.calibration.fit_exponential_tail`` is applied to
    ``(values / median)^2``.
    """
    values = np.asarray(values, dtype=np.float64)
    unit = float(np.median(values))
    tail = fit_exponential_tail((values / unit) ** 2)
    return unit * math.sqrt(tail.quantile(-math.log(probability)))


CALIBRATION_GROUPS = 16


def calibrate(reconstructor: InputReconstructor) -> Calibration:
    """Simulate leak-free windows and fit the score's normalisation and threshold.

    Leak-free pipe (no leaks, joints or deposits: those are signals or confounders, not
    noise) with the noise of ``params.noise`` (sensor offsets as after ``offset_time_s``, see
    :class:`ReconstructionConfig`), drums drawn with ``params.scenario``'s spread,
    speeds log-uniform from ``2 speed_resolution`` to ``max_speed`` in both directions, eight
    consecutive windows per pass. The passes are split into ``CALIBRATION_GROUPS``
    log-spaced speed groups; each group's tail level of ``|S(t*)|`` at
    ``false_alarm_probability`` normalises the score, and the threshold is the pooled tail
    quantile of the normalised scores (about 1; both by :func:`tail_level`).
    """
    cfg, params = reconstructor.config, reconstructor.params
    rng = np.random.default_rng(cfg.calibration_seed)
    per_pass = 8
    passes = -(-cfg.calibration_windows // per_pass)
    low, high = math.log(2.0 * cfg.speed_resolution), math.log(params.robot.max_speed)
    group = np.arange(passes) % CALIBRATION_GROUPS  # equal group sizes, speeds log-uniform in each
    log_speed = low + (group + rng.uniform(0.0, 1.0, passes)) * (high - low) / CALIBRATION_GROUPS
    speed = np.exp(log_speed) * rng.choice([-1.0, 1.0], passes)
    drum = LumpedDrum.randomized(params.drum, passes, rng, params.scenario.drum_variation)
    keys = rng.integers(0, 2**63, passes, dtype=np.int64)
    phase = rng.uniform(0.0, 2.0 * math.pi, passes)
    windows = simulate_passes(
        params,
        speed,
        reconstructor.window_samples,
        noise_keys=keys,
        vibration_phase=phase,
        drum=drum,
        windows_per_pass=per_pass,
    )
    # The drift accumulated before the window, at a random time since the sensors were tared
    # (a random walk is additive: this equals simulating that long).
    drift = params.noise.drift_std_per_sqrt_s if params.noise.drift else 0.0
    age = rng.uniform(0.0, cfg.offset_time_s, passes)
    offsets = drift * np.sqrt(age)[:, None] * rng.standard_normal((passes, 2))
    forces = windows.forces + np.repeat(offsets, per_pass, axis=0)[:, None, :]
    # The same bits for either flag: the calibration is cached for both.
    _, peak, _ = reconstructor.reconstruct(forces, windows.speed, batch_invariant=False)
    # A floor: with every noise source off the statistic would be exactly zero.
    raw = np.hypot(peak[:, 0], peak[:, 1]) + 1e-300
    abs_speed = np.abs(windows.speed).mean(axis=1)
    window_group = np.repeat(group, per_pass)
    centres = np.array([math.exp(np.log(abs_speed[window_group == g]).mean()) for g in range(CALIBRATION_GROUPS)])
    levels = np.array(
        [tail_level(raw[window_group == g], cfg.false_alarm_probability) for g in range(CALIBRATION_GROUPS)]
    )
    normalise = Calibration(centres, levels, math.nan, np.zeros(0), np.zeros(0)).spread
    scores = raw / normalise(abs_speed)
    return Calibration(centres, levels, tail_level(scores, cfg.false_alarm_probability), scores, abs_speed)
