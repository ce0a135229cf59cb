"""Drum identification from impulse (free) responses: Sec. IV-A's second-order fits, then a full-model least squares.

What a tap on a drum at rest identifies, and what it cannot:

- the natural frequency and damping ratio of each axis (``wn1, zeta1`` about x, ``wn2, zeta2``
  about y; Table I), and so, given the springs (stiffness and radius from the drawing), the
  inertias ``I_xx = K_ss / wn1^2``, ``I_yy = K_cc / wn2^2`` and the damping
  (as :meth:`leakgym.physics.drum_params.DrumParams.paper` splits it: a common dashpot and a
  bearing on the other axis);
- the angle of sensor B relative to sensor A (the ratio of each mode's amplitude on the two
  sensors fixes it; sensor A's angle is the datum the axes are named from);
- optionally (``fit_hysteresis``), the FSR's hysteresis fraction ``h``: a tap's swing turns
  the loop's state over, so the ringing shrinks and lags by more than a fixed gain.

The size of the tap is unknown, so the sensor stiffness and radius (the scale ``k r`` of
Eq. 13), the spring stiffness and the lever arm ``R`` are not identifiable from free
responses: they stay at the base drum's values. The fit assumes the paper's symmetric layout
(``K_sc = B_sc = 0``: the axes are the modes).

Procedure: (1) each recording's traces are mapped to the two axes through Eq. 13's output
matrix at the nominal sensor angles and each axis gets the paper's second-order fit
(:func:`leakgym.paper.identification.second_order_fit`); (2) from there,
``scipy.optimize.least_squares`` fits the drum (:func:`free_response`), Eq. 13's nonlinear
output and the sensor chain (:mod:`.sensor`: preload, hysteresis, FSR curve) to every
sample of every recording, with per-recording tap rates, onset time and sensor offsets as nuisance
parameters. Intervals come from the Jacobian at the optimum: the wider of ``s^2 (J^T J)^-1``
and its Newey-West form, which counts the residuals' correlation over 10 ms.

An axis the taps ring only weakly (its second-order fits fail in the noise) starts the least
squares from its signals' spectral peak; a value whose interval is still too wide
(:data:`MAX_DRUM_HALF_WIDTH`) is reported as not identified and kept at the base drum's.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import OptimizeWarning

from ..config.checks import ConfigError
from ..paper.identification import second_order_fit
from ..physics import linear
from ..physics.drum import sensor_forces
from ..physics.drum_params import DrumParams
from ..physics.model_params import SensorParams
from ..recordings import Recording
from .sensor import sensor_readings

DRUM_FIELDS = ("wn1", "zeta1", "wn2", "zeta2", "sensor_b_angle_deg")
Z95 = 1.959963984540054
HAC_LAG_S = 0.01  # residual correlation counted in the drum's intervals, s
# Widest 95 % half-widths of an identified drum value (log scale for the modes, rad for the angle).
MAX_DRUM_HALF_WIDTH = {
    "wn1": math.log(1.2),
    "zeta1": math.log(2.0),
    "wn2": math.log(1.2),
    "zeta2": math.log(2.0),
    "sensor_b_angle_deg": math.radians(20.0),
}
MAX_HYSTERESIS_HALF_WIDTH = 0.05  # of the FSR hysteresis fraction h
RINGING_NOISE_MULTIPLE = 5.0  # a tap's ringing, for the first fits: until it sinks below this many noise std


@dataclass(frozen=True)
class Estimate:
    """One identified parameter: value, standard error and 95 % interval (in its own unit)."""

    value: float
    std: float
    low: float
    high: float
    identified: bool = True

    def covers(self, truth: float) -> bool:
        """True if ``truth`` lies in the 95 % interval."""
        return bool(self.low <= truth <= self.high)

    def to_dict(self) -> dict:
        return {
            "value": self.value,
            "std": self.std,
            "interval_95": [self.low, self.high],
            "identified": self.identified,
        }


def _log_estimate(log_value: float, log_std: float) -> Estimate:
    value = math.exp(log_value)
    return Estimate(value, value * log_std, math.exp(log_value - Z95 * log_std), math.exp(log_value + Z95 * log_std))


def _check_layout(base: DrumParams) -> None:
    scale = abs(base.k_ss) + abs(base.k_cc)
    if abs(base.k_sc) > 1e-9 * scale or abs(base.b_sc) > 1e-9 * (abs(base.b_ss) + abs(base.b_cc) + 1e-30):
        raise ConfigError(
            "drum identification needs a symmetric spring layout (K_sc = B_sc = 0, as the paper's); "
            f"the base drum has K_sc={base.k_sc!r}, B_sc={base.b_sc!r}"
        )


def drum_from_modes(base: DrumParams, wn1: float, zeta1: float, wn2: float, zeta2: float, sensor_b_rad=None):
    """A drum with ``base``'s springs and sensors and the given modes (and sensor B angle).

    The inertias follow from the frequencies; the damping is split as in
    :meth:`DrumParams.paper`: a common dashpot on every spring sized for the axis that needs
    less, a gimbal bearing on the other axis for the rest.
    """
    _check_layout(base)
    for name, value in (("wn1", wn1), ("wn2", wn2), ("zeta1", zeta1), ("zeta2", zeta2)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a positive number, got {value!r}")
    angles = np.asarray(base.spring_angles_rad)
    k = np.asarray(base.spring_stiffness)
    r = np.asarray(base.spring_radii)
    s_ss = float(np.sum(k * r**2 * np.sin(angles) ** 2))
    s_cc = float(np.sum(k * r**2 * np.cos(angles) ** 2))
    # Dashpots b_i = b * k_i / k_mean keep B_sc = 0 for any layout whose K_sc = 0.
    shape = k / float(np.mean(k))
    d_ss = float(np.sum(shape * r**2 * np.sin(angles) ** 2))
    d_cc = float(np.sum(shape * r**2 * np.cos(angles) ** 2))
    ixx, iyy = s_ss / wn1**2, s_cc / wn2**2
    c_theta, c_psi = 2.0 * zeta1 * wn1 * ixx, 2.0 * zeta2 * wn2 * iyy
    b = min(c_theta / d_ss, c_psi / d_cc)
    sensors = base.sensor_angles_rad if sensor_b_rad is None else (base.sensor_angles_rad[0], float(sensor_b_rad))
    return base.replace(
        inertia_xx=ixx,
        inertia_yy=iyy,
        spring_damping=tuple(float(v) for v in b * shape),
        bearing_damping_theta=max(c_theta - b * d_ss, 0.0),
        bearing_damping_psi=max(c_psi - b * d_cc, 0.0),
        sensor_angles_rad=sensors,
    )


@dataclass(frozen=True)
class Tap:
    """One impulse recording cut for the fit: times from the cut, readings minus the rest level."""

    t: np.ndarray
    y: np.ndarray
    onset: float
    noise_std: float
    source: str


def cut_tap(rec: Recording, threshold: float = 8.0, pre_s: float = 0.005) -> Tap:
    """Find the tap in an impulse recording and cut from ``pre_s`` before its onset.

    The rest level and the noise come from the samples before the onset (at least 10, else
    the last 10 % of the record); the onset is the first sample more than ``threshold``
    noise standard deviations from rest.
    """
    y = rec.forces
    n = y.shape[0]
    head = max(10, n // 20)
    noise = np.median(np.abs(np.diff(y[:head], axis=0)), axis=0) / (0.6745 * math.sqrt(2.0))
    noise = np.maximum(noise, 1e-6)
    rest = np.median(y[:head], axis=0)
    above = np.nonzero(np.any(np.abs(y - rest) > threshold * noise, axis=1))[0]
    if above.size == 0:
        raise ConfigError(f"{rec.source}: no tap found (no sample {threshold:g} noise std from rest)")
    onset = int(above[0])
    if onset < 10:
        rest = np.median(y[-max(10, n // 10) :], axis=0)
    start = max(onset - round(pre_s * rec.sample_rate_hz), 0)
    t = rec.time[start:] - rec.time[start]
    return Tap(
        t=t,
        y=y[start:] - rest,
        onset=float(rec.time[onset] - rec.time[start]),
        noise_std=float(np.mean(noise)),
        source=rec.source,
    )


@dataclass(frozen=True)
class DrumFit:
    """The identified drum.

    Attributes
    ----------
    estimates : dict of str to Estimate
        ``wn1, zeta1, wn2, zeta2`` (rad/s, -), ``sensor_b_angle_deg`` and (with hysteresis
        fitted) ``hysteresis_fraction``.
    drum : DrumParams
        The base drum with these modes and sensor angle (:func:`drum_from_modes`).
    second_order : dict
        The paper's procedure's first estimates (before the least squares).
    residual_std : float
        RMS of the least-squares residual, N.
    taps : tuple of Tap
    simulated : tuple of numpy.ndarray
        The fitted model's readings for each tap, (T, 2), N.
    sensor : SensorParams
        The FSR model with the identified hysteresis fraction (when identified).
    """

    estimates: dict
    drum: DrumParams
    second_order: dict
    residual_std: float
    taps: tuple
    simulated: tuple
    sensor: SensorParams | None = None

    def to_dict(self) -> dict:
        return {
            "estimates": {k: v.to_dict() for k, v in self.estimates.items()},
            "second_order_fits": self.second_order,
            "residual_std_N": self.residual_std,
            "recordings": [tap.source for tap in self.taps],
        }


def _axis_signals(tap: Tap, base: DrumParams) -> np.ndarray:
    """Tilts ``[theta, psi]`` (rad) read through the inverse of Eq. 13's output rows."""
    c = linear.output_rows(base.sensor_stiffness * base.sensor_radius, base.sensor_angles_rad)[:, [0, 2]]
    return tap.y @ np.linalg.inv(c).T


def second_order_estimates(taps, base: DrumParams) -> dict:
    """Sec. IV-A on each tap: a second-order fit of each axis' signal; the median over the
    taps whose axis rings clearly (fit residual below 50 %).

    An axis no tap rings clearly enough for that fit (a weak or short ringing in the noise)
    starts the least squares from the peak of its signals' spectrum and the base drum's
    damping ratio instead; it is listed under ``"weak_axes"``.
    """
    out: dict[str, list] = {"wn1": [], "zeta1": [], "wn2": [], "zeta2": []}
    per_tap, peak_axes = [], []
    spectra = {0: [], 1: []}
    for tap in taps:
        axes = _axis_signals(tap, base)
        rates, peaks = {}, set()
        for axis, (wn_key, zeta_key) in enumerate((("wn1", "zeta1"), ("wn2", "zeta2"))):
            keep = np.nonzero(tap.t >= tap.onset)[0]
            y = axes[keep, axis]
            # Only the ringing: past its decay into the noise the zero crossings are the
            # noise's, and they would set the fit's starting frequency.
            tail = y[-max(10, y.size // 3) :]
            floor = 1.4826 * float(np.median(np.abs(tail - np.median(tail))))
            loud = np.nonzero(np.abs(y) > RINGING_NOISE_MULTIPLE * floor)[0]
            end = max(int(loud[-1]) + 1, 16) if loud.size else y.size
            if loud.size:
                spectra[axis].append((tap.t[keep][:end], y[:end]))
            rates[axis] = 0.0
            try:
                with warnings.catch_warnings():  # an axis a tap hardly excites has no covariance
                    warnings.simplefilter("ignore", OptimizeWarning)
                    fit = second_order_fit(tap.t[keep][:end], y[:end])
            except (ValueError, RuntimeError):
                fit = None
            if fit is not None and 0 < fit.zeta < 1:  # else no ringing on this axis (a tap about the other one)
                if fit.rms_residual < 0.5:
                    out[wn_key].append(fit.wn)
                    out[zeta_key].append(fit.zeta)
                rates[axis] = fit.amplitude * fit.wd * math.cos(fit.phase)  # initial rate of a pure sine
            elif loud.size:
                rates[axis] = float(y[int(np.argmax(np.abs(y[:end])))])  # times wn below: a rate
                peaks.add(axis)
        per_tap.append(rates)
        peak_axes.append(peaks)
    weak = []
    result = {}
    wn_base, zeta_base = base.natural_frequencies, base.damping_ratios
    for axis, (wn_key, zeta_key) in enumerate((("wn1", "zeta1"), ("wn2", "zeta2"))):
        if out[wn_key]:
            result[wn_key], result[zeta_key] = float(np.median(out[wn_key])), float(np.median(out[zeta_key]))
        else:
            if not spectra[axis]:
                raise ConfigError(
                    f"no tap moves the {'xy'[axis]} axis above its noise; the drum cannot be identified "
                    "(tap the drum about both axes)"
                )
            weak.append("xy"[axis])
            grid = np.linspace(0.3 * wn_base[axis], 3.0 * wn_base[axis], 2000)
            power = sum(np.abs(np.exp(-1j * np.outer(grid, t)) @ y) ** 2 for t, y in spectra[axis])
            result[wn_key], result[zeta_key] = float(grid[int(np.argmax(power))]), float(zeta_base[axis])
        for rates, peaks in zip(per_tap, peak_axes):
            if axis in peaks:
                rates[axis] *= result[wn_key]
    result["initial_rates"] = [[r.get(0, 0.0), r.get(1, 0.0)] for r in per_tap]
    result["weak_axes"] = weak
    return result


def free_response(drum: DrumParams, t: np.ndarray, onset: float, rates) -> np.ndarray:
    """Drum states after a tap at ``onset`` giving the rates ``[theta_dot, psi_dot]``, (T, 4).

    The small-tilt dynamics of Eq. 19-21 solved exactly through the eigenvectors of ``A``
    (zero before the onset). At the taps' 1 degree the terms Eq. 12 adds are below 1e-4 of the
    response (``leakgym.paper.experiments`` compares both), far under the sensors' noise.
    """
    a, _, _ = linear.linear_model(drum)
    lam, vec = np.linalg.eig(a)
    coef = np.linalg.solve(vec, np.array([0.0, rates[0], 0.0, rates[1]], dtype=np.complex128))
    tau = np.asarray(t, dtype=np.float64) - onset
    after = tau >= 0.0
    states = np.zeros((tau.size, 4))
    states[after] = np.real((np.exp(np.outer(tau[after], lam)) * coef) @ vec.T)
    return states


def _simulate_tap(drum: DrumParams, sensor: SensorParams, t, onset, rates) -> np.ndarray:
    """The sensors' readings (forward model, no noise) of a tap: Eq. 13 then the FSR chain."""
    return sensor_readings(sensor_forces(free_response(drum, t, onset, rates), drum), sensor, quantise=False)


def _hac_covariance(jac: np.ndarray, residual: np.ndarray, sizes, lags: int, h_inv: np.ndarray) -> np.ndarray:
    """Newey-West covariance of least-squares estimates whose residuals are correlated in time.

    ``H^-1 S H^-1`` with ``S`` the Bartlett-weighted sum of the per-sample score products
    ``g_t g_{t-l}^T`` (``g_t = sum_channels J_t^T r_t``) up to ``lags`` samples, within each
    recording. Drift and the sensor's hysteresis colour the residuals; ``s^2 (J^T J)^-1``
    assumes them white and would be too narrow.
    """
    s = np.zeros((jac.shape[1], jac.shape[1]))
    row = 0
    for size in sizes:
        j, r = jac[row : row + size], residual[row : row + size]
        row += size
        g = (j * r[:, None]).reshape(size // 2, 2, -1).sum(axis=1)
        s += g.T @ g
        for lag in range(1, min(lags, g.shape[0] - 1) + 1):
            cross = g[lag:].T @ g[:-lag]
            s += (1.0 - lag / (lags + 1)) * (cross + cross.T)
    return h_inv @ s @ h_inv


def fit_drum(
    recordings, base: DrumParams | None = None, sensor: SensorParams | None = None, fit_hysteresis: bool = False
) -> DrumFit:
    """Identify the drum from impulse recordings (the robot at rest, the drum tapped).

    Parameters
    ----------
    recordings : sequence of Recording
        Taps; together they must excite both axes (e.g. one about x, one about y, one between).
    base : DrumParams, optional
        The drum whose springs, sensors and lever arm are known (default ``DrumParams.paper()``).
    sensor : SensorParams, optional
        The FSR model the readings pass through (default: the v1 sensor, hysteresis and the
        nonlinear curve on).
    fit_hysteresis : bool
        Fit the FSR hysteresis fraction too (where ``sensor`` has hysteresis on); the taps'
        swings turn the loop over, which shows its width. Off by default: on simulated taps
        its 95 % interval held the truth too rarely (two of six draws more than 3 standard
        errors off), and a wrong fraction rescales every identified noise level.

    Returns
    -------
    DrumFit
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    base = DrumParams.paper() if base is None else base
    sensor = SensorParams(hysteresis=True, nonlinear=True) if sensor is None else sensor
    _check_layout(base)
    taps = tuple(cut_tap(rec) for rec in recordings)
    if not taps:
        raise ConfigError("fit_drum needs at least one impulse recording")
    first = second_order_estimates(taps, base)
    alpha, beta0 = base.sensor_angles_rad
    # The hysteresis loop's width h: a tap's swing turns the loop's state over, so the
    # ringing's amplitude-dependent shrinking and phase lag show h beyond a mere gain.
    fit_h = bool(fit_hysteresis and sensor.fsr_effects and sensor.hysteresis)
    n_global = 6 if fit_h else 5
    x0 = [math.log(first["wn1"]), math.log(first["zeta1"]), math.log(first["wn2"]), math.log(first["zeta2"]), beta0]
    x0 += [sensor.hysteresis_fraction] if fit_h else []
    for tap, rates in zip(taps, first["initial_rates"]):
        x0 += [rates[0], rates[1], tap.onset, 0.0, 0.0]
    x0 = np.asarray(x0, dtype=np.float64)
    scale = np.array([0.01, 0.05, 0.01, 0.05, 0.01] + [0.01] * fit_h + [1.0, 1.0, 1e-4, 1e-3, 1e-3] * len(taps))
    scale[n_global:][0::5] = np.maximum(np.abs(x0[n_global::5]), 1e-3)
    scale[n_global:][1::5] = np.maximum(np.abs(x0[n_global + 1 :: 5]), 1e-3)
    sizes = [tap.t.size * 2 for tap in taps]

    def model(x):
        drum = drum_from_modes(base, math.exp(x[0]), math.exp(x[1]), math.exp(x[2]), math.exp(x[3]), x[4])
        chain = dataclasses.replace(sensor, hysteresis_fraction=float(x[5])) if fit_h else sensor
        outs = []
        for i, tap in enumerate(taps):
            p = x[n_global + 5 * i : n_global + 5 * (i + 1)]
            outs.append(_simulate_tap(drum, chain, tap.t, p[2], p[:2]) + p[3:5])
        return outs

    def residuals(x):
        try:
            outs = model(x)
        except (ConfigError, RuntimeError):
            return np.full(sum(sizes), 1e3)
        return np.concatenate([(o - tap.y).ravel() for o, tap in zip(outs, taps)])

    sparsity = lil_matrix((sum(sizes), x0.size), dtype=int)
    row = 0
    for i, size in enumerate(sizes):
        sparsity[row : row + size, :n_global] = 1
        sparsity[row : row + size, n_global + 5 * i : n_global + 5 * (i + 1)] = 1
        row += size
    lower = np.full(x0.size, -np.inf)
    upper = np.full(x0.size, np.inf)
    lower[1] = lower[3] = math.log(1e-4)
    upper[1] = upper[3] = math.log(0.99)
    lower[4], upper[4] = alpha + 1e-3, alpha + math.pi - 1e-3  # B on the half-turn after A: Observability Rule
    x0[4] = min(max(x0[4], lower[4] + 1e-6), upper[4] - 1e-6)
    if fit_h:  # below the loop's turning scale rho the reading stays monotone in the force
        lower[5], upper[5] = 0.0, min(1.0, sensor.hysteresis_log_scale)
        x0[5] = min(max(x0[5], 1e-6), upper[5] - 1e-6)
    sol = least_squares(
        residuals,
        x0,
        jac_sparsity=sparsity,
        x_scale=scale,
        bounds=(lower, upper),
        method="trf",
        xtol=1e-8,
        ftol=1e-8,
        max_nfev=200,
    )
    jac = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    dof = max(sol.fun.size - x0.size, 1)
    s2 = float(sol.fun @ sol.fun) / dof
    h_inv = np.linalg.pinv(jac.T @ jac)
    lags = max(1, round(HAC_LAG_S * taps[0].t.size / max(taps[0].t[-1], 1e-12)))
    variance = np.maximum(s2 * np.diag(h_inv), np.diag(_hac_covariance(jac, sol.fun, sizes, lags, h_inv)))
    std = np.sqrt(np.maximum(variance * sol.fun.size / dof, 0.0))
    x = sol.x
    estimates = {
        "wn1": _log_estimate(x[0], std[0]),
        "zeta1": _log_estimate(x[1], std[1]),
        "wn2": _log_estimate(x[2], std[2]),
        "zeta2": _log_estimate(x[3], std[3]),
    }
    beta_deg, beta_std = math.degrees(x[4]), math.degrees(std[4])
    estimates["sensor_b_angle_deg"] = Estimate(beta_deg, beta_std, beta_deg - Z95 * beta_std, beta_deg + Z95 * beta_std)
    # What the taps leave too loose (an axis they hardly ring) is reported as not identified
    # and kept at the base drum's value.
    wn_base, zeta_base = base.natural_frequencies, base.damping_ratios
    kept = {
        "wn1": wn_base[0],
        "zeta1": zeta_base[0],
        "wn2": wn_base[1],
        "zeta2": zeta_base[1],
        "sensor_b_angle_deg": math.degrees(beta0),
    }
    values = []
    for k, name in enumerate(DRUM_FIELDS):
        if not Z95 * std[k] <= MAX_DRUM_HALF_WIDTH[name]:
            estimates[name] = Estimate(kept[name], math.nan, math.nan, math.nan, identified=False)
        values.append(estimates[name].value)
    drum = drum_from_modes(base, *values[:4], math.radians(values[4]))
    if fit_h:
        h = Estimate(float(x[5]), float(std[5]), max(float(x[5] - Z95 * std[5]), 0.0), float(x[5] + Z95 * std[5]))
        if not Z95 * std[5] <= MAX_HYSTERESIS_HALF_WIDTH:
            h = Estimate(sensor.hysteresis_fraction, math.nan, math.nan, math.nan, identified=False)
        estimates["hysteresis_fraction"] = h
        sensor = dataclasses.replace(sensor, hysteresis_fraction=h.value)
    first = {k: v for k, v in first.items() if k != "initial_rates"}
    return DrumFit(
        estimates=estimates,
        drum=drum,
        second_order=first,
        residual_std=math.sqrt(s2),
        taps=taps,
        simulated=tuple(model(x)),
        sensor=sensor,
    )


def drum_truth(drum: DrumParams) -> dict:
    """The identifiable values of a drum, as :class:`DrumFit.estimates` names them."""
    wn, zeta = drum.natural_frequencies, drum.damping_ratios
    return {
        "wn1": wn[0],
        "zeta1": zeta[0],
        "wn2": wn[1],
        "zeta2": zeta[1],
        "sensor_b_angle_deg": math.degrees(drum.sensor_angles_rad[1]),
    }
