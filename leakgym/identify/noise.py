"""Noise-model identification from leak-free runs at several speeds: Welch spectra fitted by Whittle likelihood.

Each run's two force traces are mapped to the drum's axes (the inverse of Eq. 13's output
rows, as in :mod:`.drum`) and their Welch spectra (``scipy.signal.welch``) are fitted jointly,
over every run, by the Whittle likelihood of a spectral model of the simulator's noise
sources (``leakgym.physics.noise``, ``docs/physics.md``):

- wall roughness: an Ornstein-Uhlenbeck torque per axis of std ``s (|v| / v_ref)^p``,
  correlated over the length ``L`` travelled (``roughness_model: spatial``; the time
  ``tau`` for ``temporal``), through the drum's transfer function;
- stick-slip: a white torque of std ``s_ss (|v|/v_c) exp(1 - |v|/v_c)`` (``v_c`` kept);
- vibration: a line of amplitude ``a |v|`` at ``f |v|`` (its Welch window shape);
- the sensors' white noise (with the ADC step) and their random-walk drift.

The intervals are the wider of two: the Fisher information of the Whittle likelihood (with
the Hann window's 1.5-bin equivalent bandwidth counted against independent bins), and the
sandwich ``H^-1 J H^-1`` from the bins' own scores, which also widens them where the
model's spectra misfit the measured ones. A parameter whose
95 % interval spans more than a factor of 2 (or 0.4 in the exponent) is reported as not
identified by these runs and kept at its base value; so is anything no run excites (no
moving run: roughness, stick-slip, vibration), and the vibration's frequency when its level
is not identified. Not identified from leak-free runs at all,
and kept: the FSR hysteresis and curve (they need a known force ramp; at a fixed preload they
only rescale small signals), the stick-slip peak speed, the roughness reference speed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..config.checks import ConfigError
from ..physics import linear
from ..physics.drum_params import DrumParams
from ..physics.model_params import NoiseParams, SensorParams
from ..recordings import Recording
from .drum import Z95, Estimate
from .sensor import small_signal_power_gain

# (name, NoiseParams field, log scale?, width of "identified" on the fitted scale)
PARAMETERS = (
    ("sensor_noise_std", "sensor_noise_std", True),
    ("drift_std_per_sqrt_s", "drift_std_per_sqrt_s", True),
    ("roughness_std_at_ref", "roughness_std_at_ref", True),
    ("roughness_exponent", "roughness_exponent", False),
    ("roughness_correlation", None, True),  # length (spatial) or time (temporal)
    ("stick_slip_torque_std", "stick_slip_torque_std", True),
    ("vibration_torque_per_speed", "vibration_torque_per_speed", True),
    ("vibration_hz_per_speed", "vibration_hz_per_speed", False),
)
NAMES = tuple(p[0] for p in PARAMETERS)
HANN_ENBW_BINS = 1.5
SANDWICH_LAGS = 3  # neighbouring Welch bins whose scores the sandwich interval correlates
MAX_LOG_HALF_WIDTH = math.log(2.0)  # a 95 % interval within a factor of 2
MAX_LINEAR_HALF_WIDTH = {"roughness_exponent": 0.4, "vibration_hz_per_speed": 5.0}


@dataclass(frozen=True)
class RunSpectrum:
    """Welch spectra of one run's axis signals ``[theta, psi]`` (rad^2/Hz, one-sided)."""

    speed: float
    f: np.ndarray
    p: np.ndarray  # (F, 2)
    dof: float
    source: str
    chain_gain: float = 1.0  # power gain of the reading chain for the torque-driven part


@dataclass(frozen=True)
class NoiseFit:
    """The identified noise model.

    Attributes
    ----------
    estimates : dict of str to Estimate
        Each parameter of :data:`PARAMETERS` (``identified=False``: kept at the base value).
    noise : NoiseParams
        The base noise with the identified values.
    spectra : tuple of RunSpectrum
    model_spectra : tuple of numpy.ndarray
        The fitted model's spectrum for each run, (F, 2).
    correlation_field : str
        ``roughness_correlation_length`` or ``roughness_correlation_time_s``.
    """

    estimates: dict
    noise: NoiseParams
    spectra: tuple
    model_spectra: tuple
    correlation_field: str

    def to_dict(self) -> dict:
        out = {k: v.to_dict() for k, v in self.estimates.items()}
        out["roughness_correlation"]["field"] = self.correlation_field
        return {"estimates": out, "runs": [{"source": s.source, "speed_m_s": s.speed} for s in self.spectra]}


def _output_inverse(drum: DrumParams) -> np.ndarray:
    c = linear.output_rows(drum.sensor_stiffness * drum.sensor_radius, drum.sensor_angles_rad)[:, [0, 2]]
    return np.linalg.inv(c)


def run_spectra(runs, drum: DrumParams, nperseg: int = 4096, f_low: float = 1.0, f_high_fraction: float = 0.45):
    """Welch spectra (Hann, half overlap, linear detrend per segment) of each run's axis signals."""
    from scipy.signal import welch

    inverse = _output_inverse(drum)
    out = []
    for rec in runs:
        if not isinstance(rec, Recording):
            raise TypeError(f"runs must be Recording objects, got {type(rec).__name__}")
        rate = rec.sample_rate_hz
        n = rec.time.size
        seg = min(nperseg, n)
        if n < 256:
            raise ConfigError(f"{rec.source}: {n} samples; a noise run needs at least 256 (a few seconds is better)")
        axes = rec.forces @ inverse.T
        f, p = welch(axes, fs=rate, window="hann", nperseg=seg, noverlap=seg // 2, detrend="linear", axis=0)
        keep = (f >= f_low) & (f <= f_high_fraction * rate)
        segments = 1 + (n - seg) // (seg // 2)
        dof = 2.0 * segments / (1.0 + 2.0 * 0.167**2 * (1.0 - 1.0 / max(segments, 1)))
        out.append(RunSpectrum(float(np.median(np.abs(rec.speed))), f[keep], p[keep], dof, rec.source))
    return out


class SpectralModel:
    """Model spectra of the axis signals for a parameter vector (see the module docstring)."""

    def __init__(self, drum: DrumParams, noise: NoiseParams, sensor: SensorParams, rate_hz: float, nperseg: int):
        self.drum, self.noise, self.sensor = drum, noise, sensor
        self.dt = 1.0 / rate_hz
        self.nperseg = nperseg
        self.spatial = noise.roughness_model == "spatial"
        inverse = _output_inverse(drum)
        self.white_gain = np.sum(inverse**2, axis=1)  # per axis: sum of squared rows
        self.stiffness = np.array([drum.k_ss, drum.k_cc])
        self.inertia = np.array([drum.inertia_xx, drum.inertia_yy])
        self.damping = np.array([drum.b_ss + drum.bearing_damping_theta, drum.b_cc + drum.bearing_damping_psi])
        window = np.hanning(nperseg + 1)[:-1]  # scipy's periodic Hann
        self.window = window
        self.window_power = float(np.sum(window**2))
        self.lsb_var = (sensor.adc_lsb**2 / 12.0) if sensor.fsr_effects else 0.0

    def transfer2(self, f: np.ndarray) -> np.ndarray:
        """``|theta / torque|^2`` per axis, (F, 2)."""
        w = 2.0 * np.pi * f[:, None]
        h = 1.0 / (self.stiffness - self.inertia * w**2 + 1j * self.damping * w)
        return np.abs(h) ** 2, h

    def line_kernel(self, f: np.ndarray, f0: float) -> np.ndarray:
        """Welch density (one-sided) of a sinusoid of unit power at ``f0`` in the bins ``f`` (periodic Hann).

        The window's transform in closed form, ``W = D(w)/2 - D(w - 2 pi/N)/4 - D(w + 2 pi/N)/4``
        with the Dirichlet kernel ``D(w) = sum_n exp(-i w n)``.
        """
        n = self.nperseg
        w = 2.0 * np.pi * (f - f0) * self.dt

        def dirichlet(x):
            half = 0.5 * x
            small = np.abs(np.sin(half)) < 1e-12
            ratio = np.where(small, float(n), np.sin(n * half) / np.where(small, 1.0, np.sin(half)))
            return np.exp(-1j * half * (n - 1)) * ratio

        step = 2.0 * np.pi / n
        window = 0.5 * dirichlet(w) - 0.25 * dirichlet(w - step) - 0.25 * dirichlet(w + step)
        return np.abs(window) ** 2 / ((1.0 / self.dt) * self.window_power)

    def spectrum(self, x: np.ndarray, run: RunSpectrum) -> np.ndarray:
        v = run.speed
        f = run.f
        dt = self.dt
        white, drift, rough, exponent, corr, stick, vib, hz = x
        z = np.exp(-2j * np.pi * f * dt)
        floor = 2.0 * dt * (white**2 + self.lsb_var)
        walk = 2.0 * dt * drift**2 * dt / np.abs(1.0 - z) ** 2
        s = np.outer(floor + walk, self.white_gain)
        if v > 1e-3:
            gain2, _h = self.transfer2(f)
            sigma = rough * (v / self.noise.roughness_ref_speed) ** exponent
            a = math.exp(-v * dt / corr) if self.spatial else math.exp(-dt / corr)
            torque = 2.0 * dt * sigma**2 * (1.0 - a * a) / np.abs(1.0 - a * z) ** 2
            ratio = v / self.noise.stick_slip_speed
            torque = torque + 2.0 * dt * (stick * ratio * math.exp(1.0 - ratio)) ** 2
            s = s + run.chain_gain * gain2 * torque[:, None]
            f0 = hz * v
            if f0 > 0:
                _, h0 = self.transfer2(np.array([f0]))
                kernel = self.line_kernel(f, f0)
                s = s + run.chain_gain * 0.5 * (vib * v) ** 2 * np.abs(h0) ** 2 * kernel[:, None]
        return s


def _chain_gain(rec: Recording, sensor: SensorParams, white_var: float, band_hz=(5.0, 100.0)) -> float:
    """The reading chain's power gain at the level of a run's torque-driven force
    (:func:`.sensor.small_signal_power_gain`): the forces' variance in ``band_hz``, where
    that part lies, less the white floor's share of the band."""
    from scipy.signal import butter, sosfiltfilt

    rate = rec.sample_rate_hz
    high = min(band_hz[1], 0.45 * rate)
    sos = butter(4, [band_hz[0], high], btype="bandpass", fs=rate, output="sos")
    band = sosfiltfilt(sos, rec.forces, axis=0)
    var = float(np.mean(band.var(axis=0))) - white_var * (high - band_hz[0]) / (0.5 * rate)
    return small_signal_power_gain(sensor, math.sqrt(max(var, 0.0)), rate)


def _to_values(theta: np.ndarray) -> np.ndarray:
    return np.array([math.exp(t) if PARAMETERS[i][2] else t for i, t in enumerate(theta)])


def _vibration_start(spectra, model: SpectralModel, x0: np.ndarray) -> float:
    """``vibration_hz_per_speed`` where the moving runs' spectra, over the fitted background,
    put the most excess power (a scan of the line's frequency)."""
    from scipy.signal import medfilt

    best, best_score = x0[7], -np.inf
    candidates = []
    for run in spectra:
        if run.speed < 0.1:
            continue
        total = run.p.sum(axis=1)
        background = medfilt(total, 31)
        candidates.append((run, total / np.maximum(background, 1e-300)))
    if not candidates:
        return best
    # Only lines every run shows above its lowest bins (near f_low the excess is drift and roughness).
    low = max(2.0, max((run.f[0] + 4.0 * (run.f[1] - run.f[0])) / run.speed for run, _ in candidates))
    high = min(120.0, min(run.f[-1] / run.speed for run, _ in candidates))
    for hz in np.arange(low, high, 0.05):
        score = 0.0
        for run, excess in candidates:
            k = int(np.argmin(np.abs(run.f - hz * run.speed)))
            score += float(np.log(max(excess[max(k - 1, 0) : k + 2].max(), 1e-300)))
        if score > best_score:
            best, best_score = hz, score
    return float(best)


def _exp_or_inf(x: float) -> float:
    """``exp(x)``, infinite past float range: an interval a weak fit leaves unbounded."""
    return math.exp(x) if x < 709.0 else math.inf


def fit_noise(
    runs,
    drum: DrumParams,
    base: NoiseParams | None = None,
    sensor: SensorParams | None = None,
    nperseg: int = 4096,
) -> NoiseFit:
    """Identify the noise model from leak-free runs (constant speeds, and ideally one at rest).

    Parameters
    ----------
    runs : sequence of Recording
        Leak-free recordings at constant speeds on a clean stretch (no joints), each a few
        seconds or more, one at least below 0.1 m/s to see stick-slip, two or more moving
        ones at different speeds for the roughness's speed law.
    drum : DrumParams
        The identified drum (:func:`leakgym.identify.drum.fit_drum`).
    base : NoiseParams, optional
        Values kept for what the runs do not identify (default: the v1 noise).
    sensor : SensorParams, optional
        The FSR model (its ADC step adds to the white floor).
    nperseg : int
        Welch segment length, samples.

    Returns
    -------
    NoiseFit
    """
    from scipy.optimize import minimize

    base = NoiseParams(roughness_model="spatial", roughness_exponent=0.25, stick_slip=True) if base is None else base
    sensor = SensorParams() if sensor is None else sensor
    runs = list(runs)
    if not runs:
        raise ConfigError("fit_noise needs at least one leak-free run")
    rates = {round(r.sample_rate_hz, 3) for r in runs}
    if len(rates) > 1:
        raise ConfigError(f"noise runs have different sampling rates {sorted(rates)} Hz; resample them first")
    spectra = run_spectra(runs, drum, nperseg=nperseg)
    seg = min(nperseg, min(r.time.size for r in runs))
    model = SpectralModel(drum, base, sensor, runs[0].sample_rate_hz, seg)
    spatial = model.spatial
    corr_field = "roughness_correlation_length" if spatial else "roughness_correlation_time_s"
    defaults = np.array(
        [
            base.sensor_noise_std,
            base.drift_std_per_sqrt_s,
            base.roughness_std_at_ref,
            base.roughness_exponent,
            getattr(base, corr_field),
            base.stick_slip_torque_std,
            base.vibration_torque_per_speed,
            base.vibration_hz_per_speed,
        ]
    )
    moving = [s for s in spectra if s.speed > 1e-3]
    slow = [s for s in moving if s.speed < 0.15]
    speeds = {round(s.speed, 2) for s in moving}
    excited = np.array(
        [True, True, bool(moving), len(speeds) >= 2, bool(moving), bool(slow), bool(moving), bool(moving)]
    )
    # A floor for the white noise from the top of the band, where it dominates.
    top = np.concatenate([s.p[s.f > 0.3 * (1 / model.dt)] / model.white_gain for s in spectra])
    if top.size:
        defaults = defaults.copy()
        defaults[0] = math.sqrt(max(float(np.median(top)) / (2.0 * model.dt) - model.lsb_var, 1e-12))
    white_var = defaults[0] ** 2 + model.lsb_var
    spectra = [
        dataclasses.replace(s, chain_gain=_chain_gain(rec, sensor, white_var)) if s.speed > 1e-3 else s
        for s, rec in zip(spectra, runs)
    ]
    theta0 = np.array([math.log(max(v, 1e-12)) if PARAMETERS[i][2] else v for i, v in enumerate(defaults)])
    free = np.nonzero(excited)[0]

    def values(theta_free):
        theta = theta0.copy()
        theta[free] = theta_free
        return theta, _to_values(theta)

    def nll(theta_free):
        _, x = values(theta_free)
        total = 0.0
        for run in spectra:
            s = model.spectrum(x, run)
            total += 0.5 * run.dof * float(np.sum(np.log(s) + run.p / s))
        return total / HANN_ENBW_BINS

    bounds = []
    for i in free:
        name = NAMES[i]
        if name == "roughness_exponent":
            bounds.append((-1.0, 3.0))
        elif name == "vibration_hz_per_speed":
            bounds.append((0.5, 200.0))
        else:
            bounds.append((theta0[i] - 9.0, theta0[i] + 9.0))
    if excited[7]:
        theta0[7] = _vibration_start(spectra, model, defaults)
    start = theta0[free].copy()
    sol = minimize(nll, start, method="L-BFGS-B", bounds=bounds, options={"maxiter": 500})
    theta, x = values(sol.x)
    # Fisher information of the Whittle likelihood: (dof / 2) sum d log S d log S^T per bin;
    # and the sandwich H^-1 J H^-1 from the bins' own scores (J with Bartlett weights over
    # neighbouring bins, which the window correlates), which also counts a misfit of the
    # spectra's shape. The wider of the two gives the interval.
    info = np.zeros((free.size, free.size))
    hessian = np.zeros((free.size, free.size))
    scores = np.zeros((free.size, free.size))
    for run in spectra:
        grads = []
        model_s = model.spectrum(x, run)
        log_s = np.log(model_s)
        for k, i in enumerate(free):
            step = 1e-5 * max(1.0, abs(theta[i]))
            shifted = theta.copy()
            shifted[i] += step
            grads.append(((np.log(model.spectrum(_to_values(shifted), run)) - log_s) / step).ravel())
        g = np.array(grads)
        info += 0.5 * run.dof * (g @ g.T) / HANN_ENBW_BINS
        hessian += 0.5 * run.dof * (g @ g.T)
        u = (0.5 * run.dof * (1.0 - run.p / model_s).ravel() * g).reshape(free.size, -1, 2).sum(axis=2)
        scores += u @ u.T
        for lag in range(1, SANDWICH_LAGS + 1):
            cross = u[:, lag:] @ u[:, :-lag].T
            scores += (1.0 - lag / (SANDWICH_LAGS + 1)) * (cross + cross.T)
    h_inv = np.linalg.pinv(hessian)
    variance = np.maximum(np.diag(np.linalg.pinv(info)), np.diag(h_inv @ scores @ h_inv))
    std = np.full(theta.size, np.inf)
    std[free] = np.sqrt(np.maximum(variance, 0.0))
    estimates = {}
    changes = {}
    for i, (name, field_name, is_log) in enumerate(PARAMETERS):
        target = field_name or corr_field
        if is_log:
            est = Estimate(
                math.exp(theta[i]),
                _exp_or_inf(theta[i]) * std[i],
                math.exp(theta[i] - Z95 * std[i]) if np.isfinite(std[i]) else 0.0,
                _exp_or_inf(theta[i] + Z95 * std[i]),
            )
            ok = excited[i] and Z95 * std[i] <= MAX_LOG_HALF_WIDTH
        else:
            est = Estimate(theta[i], std[i], theta[i] - Z95 * std[i], theta[i] + Z95 * std[i])
            ok = excited[i] and Z95 * std[i] <= MAX_LINEAR_HALF_WIDTH[name]
        if name == "vibration_hz_per_speed" and not estimates["vibration_torque_per_speed"].identified:
            ok = False  # a line too weak to size is too weak to place: the scan's peak may be noise
        if ok:
            changes[target] = float(est.value)
        else:
            default = float(getattr(base, target))
            est = Estimate(default, math.nan, math.nan, math.nan, identified=False)
        estimates[name] = est
    noise = dataclasses.replace(base, **changes)
    final = _to_values(
        np.array(
            [
                math.log(max(estimates[n].value, 1e-300)) if PARAMETERS[i][2] else estimates[n].value
                for i, n in enumerate(NAMES)
            ]
        )
    )
    return NoiseFit(
        estimates=estimates,
        noise=noise,
        spectra=tuple(spectra),
        model_spectra=tuple(model.spectrum(final, run) for run in spectra),
        correlation_field=corr_field,
    )


def noise_truth(noise: NoiseParams) -> dict:
    """The values of a noise model under :data:`NAMES`."""
    corr = (
        noise.roughness_correlation_length if noise.roughness_model == "spatial" else noise.roughness_correlation_time_s
    )
    return {
        "sensor_noise_std": noise.sensor_noise_std,
        "drift_std_per_sqrt_s": noise.drift_std_per_sqrt_s,
        "roughness_std_at_ref": noise.roughness_std_at_ref,
        "roughness_exponent": noise.roughness_exponent,
        "roughness_correlation": corr,
        "stick_slip_torque_std": noise.stick_slip_torque_std,
        "vibration_torque_per_speed": noise.vibration_torque_per_speed,
        "vibration_hz_per_speed": noise.vibration_hz_per_speed,
    }
