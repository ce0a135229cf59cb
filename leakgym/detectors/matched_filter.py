"""The model-based leak detector: a generalised-likelihood-ratio matched filter on the drum model.

A leak's pulse, passed through the linear drum model (Eq. 19-23), gives two sensor templates
per event lag; the detector fits them to each window by generalised least squares against
calibrated pipe noise, with the channel offsets and the drum's free response as nuisance,
and maps the GLRT statistic to a score whose threshold sets a false-alarm rate per km. The
derivation (signal model, statistic, estimates of strong windows, lag bands, calibration
and threshold) is in ``docs/matched_filter.md``.

The parts live beside this module: the bank and its statistic (:mod:`.filter_bank`), the
censored fit of clipped windows (:mod:`.censored`), template design (:mod:`.templates`),
the bank's calibration (:mod:`.bank_calibration`) and the offline trace scan
(:mod:`.scan`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..scenario import ScenarioParams
from ..simulator import SimulatorParams
from ..threads import single_threaded_blas
from ..config.checks import ConfigError, require_int, require_positive
from .bank_calibration import calibrate_bank
from .filter_bank import FilterBank
from .inputs import check_and_scan_windows
from .protocol import DetectorOutput
from .scan import TraceScan, scan_trace
from .ml_refine import MLRefiner

_NO_ROWS = np.empty(0, dtype=np.int64)

__all__ = ["FilterBank", "MatchedFilterDetector", "TraceScan", "calibrate_bank", "scan_trace"]


class MatchedFilterDetector:
    """Model-based leak detector: GLRT matched filter over a speed-binned template bank.

    See ``docs/matched_filter.md`` for the model, the statistic, the lag bands and the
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
    refine_ml : bool
        Refit ``phi``, ``size`` and ``lag`` of strong windows without clipped readings by the
        local maximum-likelihood fit of :class:`.ml_refine.MLRefiner` (the window's own speed,
        a continuous event time, a bank of hole diameters, white noise), started from the
        filter's lag. Off by default: the estimates are then the bank's. The score
        is never changed.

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

    def __init__(
        self,
        params: SimulatorParams | None = None,
        window_samples: int = 128,
        false_alarms_per_km: float = 1.0,
        *,
        speed_bins: int = 24,
        min_speed: float = 0.05,
        lag_margin: int = 2,
        nominal_diameter_mm: float = 2.0,
        noise_floor: float = 1e-3,
        calibration_samples: int = 60_000,
        calibration_seed: int = 0,
        tail_fraction: float = 0.05,
        refine_ml: bool = False,
        batch_invariant: bool = False,
    ) -> None:
        name = type(self).__name__
        if params is None:
            params = SimulatorParams()
        if not isinstance(params, SimulatorParams):
            raise ConfigError(f"{name}.params must be a SimulatorParams, got {type(params).__name__}")
        steps = params.timing.samples_per_control_step
        lag_margin = require_int(f"{name}.lag_margin", lag_margin, minimum=0)
        window_samples = require_int(f"{name}.window_samples", window_samples, minimum=steps + 2 * lag_margin + 8)
        speed_bins = require_int(f"{name}.speed_bins", speed_bins, minimum=1)
        min_speed = require_positive(f"{name}.min_speed", min_speed)
        if min_speed >= params.robot.max_speed:
            raise ConfigError(
                f"{name}.min_speed={min_speed!r} must be below robot.max_speed={params.robot.max_speed!r}"
            )
        nominal_diameter_mm = require_positive(f"{name}.nominal_diameter_mm", nominal_diameter_mm)
        noise_floor = require_positive(f"{name}.noise_floor", noise_floor)
        calibration_samples = require_int(
            f"{name}.calibration_samples", calibration_samples, minimum=20 * window_samples
        )
        calibration_seed = require_int(f"{name}.calibration_seed", calibration_seed, minimum=0)
        tail_fraction = require_positive(f"{name}.tail_fraction", tail_fraction)
        if tail_fraction >= 0.5:
            raise ConfigError(f"{name}.tail_fraction must be in (0, 0.5), got {tail_fraction!r}")
        false_alarms_per_km = require_positive(f"{name}.false_alarms_per_km", false_alarms_per_km)
        ref_step = params.robot.max_speed * steps * params.timing.sample_period_s
        if false_alarms_per_km * ref_step >= 1000.0:
            raise ConfigError(
                f"{name}.false_alarms_per_km={false_alarms_per_km!r} must be below "
                f"{1000.0 / ref_step:.6g} (one alarm per call at full speed)"
            )
        self.params = params
        self.window_samples = window_samples
        # Only what shapes the leak-free noise enters the calibration (and its cache key).
        quiet = dataclasses.replace(
            ScenarioParams(),
            leak_count_range=(0, 0),
            joints=False,
            deposits=False,
            drum_variation=params.scenario.drum_variation,
        )
        calibration_params = SimulatorParams(
            drum=params.drum,
            contact=params.contact,
            noise=params.noise,
            sensor=params.sensor,
            robot=params.robot,
            timing=params.timing,
            scenario=quiet,
        )
        self.false_alarms_per_km = false_alarms_per_km
        self.bank = calibrate_bank(
            calibration_params,
            window_samples,
            speed_bins,
            min_speed,
            lag_margin,
            nominal_diameter_mm * 1e-3,
            noise_floor,
            calibration_samples,
            4,
            tail_fraction,
            calibration_seed,
        )
        if not isinstance(batch_invariant, bool):
            raise ConfigError(f"{name}.batch_invariant must be true or false, got {batch_invariant!r}")
        if batch_invariant:
            self.bank = dataclasses.replace(self.bank, batch_invariant=True)
        self.threshold = float(math.log(1000.0 / (false_alarms_per_km * ref_step)))
        self.standstill_speed = 2.0 * params.contact.smoothing_speed
        self.refiner = None
        if refine_ml:
            self.refiner = MLRefiner(params, window_samples)

    @property
    def batch_invariant(self) -> bool:
        """Whether windows are scored batch-invariantly (the bank's setting)."""
        return self.bank.batch_invariant

    def __repr__(self) -> str:
        invariant = ", batch_invariant=True" if self.batch_invariant else ""
        return (
            f"{type(self).__name__}(window_samples={self.window_samples}, "
            f"false_alarms_per_km={self.false_alarms_per_km!r}, threshold={self.threshold:.3f}{invariant})"
        )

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
        stat, c, bins, strong, score, phi, size, lag = self._estimates(forces, speed, pressure)
        refined = np.zeros(len(score), dtype=bool)
        refined[strong] = True
        return dict(
            statistic=stat,
            c1=c[:, 0],
            c2=c[:, 1],
            bin=bins,
            refined=refined,
            score=score,
            phi=phi,
            size=size,
            lag=lag,
        )

    def _estimates(self, forces: np.ndarray, speed: np.ndarray, pressure: np.ndarray):
        """:meth:`analyse`'s work: ``(statistic, c, bin, strong rows, score, phi, size, lag)``,
        with ``c`` (N, 2) signed for the direction of travel."""
        # The input check's reductions are the force range and each window's |v| range: reused.
        forces, speed, _, force_range, abs_max, abs_min = check_and_scan_windows(
            self.window_samples, forces, speed, pressure
        )
        bank = self.bank
        n = forces.shape[0]
        y = forces.reshape(n, 2 * self.window_samples)
        bins, sign, uniform, logs = bank.speed_bins(speed, abs_max)
        # Windows in which the robot (nearly) stands at some sample score 0 (see the class notes).
        stat, c, lag, score, clipped, strong, strong_count = bank.band_scores(
            y, bins, uniform, logs, abs_min, self.standstill_speed, force_range, self.threshold
        )
        # Strong windows (and any with clipped readings): estimates from a wider lag search.
        strong = np.flatnonzero(strong) if strong_count else _NO_ROWS
        if strong.size:
            y_strong = y[strong]
            cut = np.zeros(y_strong.shape, dtype=bool) if clipped is None else bank.clip_mask(y_strong)
            c[strong], lag[strong] = bank.refine(y_strong, bins[strong], cut)
        c = c * sign[:, None]  # the bank's templates are for travel in +z
        phi = np.arctan2(-c[:, 0], c[:, 1]) % (2.0 * np.pi)
        size = np.hypot(c[:, 0], c[:, 1]) / bank.lever_arm
        if self.refiner is not None and strong.size:
            # The ML refit of strong windows; clipped ones keep the censored fit.
            fit = strong if clipped is None else strong[~clipped[strong]]
            if fit.size:
                ml = self.refiner(forces[fit], speed[fit], lag[fit].astype(np.float64))
                phi[fit], size[fit] = ml["phi"], ml["size"]
                lag[fit] = np.clip(np.rint(ml["lag"]), 0, self.window_samples - 1).astype(lag.dtype)
        return stat, c, bins, strong, score, phi, size, lag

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
        # The batch-invariant products need one BLAS thread at any batch size (``products``).
        with single_threaded_blas(len(forces), always=self.batch_invariant):
            _, _, _, _, score, phi, size, lag = self._estimates(forces, speed, pressure)
        phi = np.where(phi >= 2.0 * np.pi, 0.0, phi)
        # The lags are int64 and this call's own: no copy.
        return DetectorOutput(score=score, phi=phi, size=size, lag=np.asarray(lag, dtype=np.int64))
