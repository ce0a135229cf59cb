"""Noise-model identification from leak-free runs at several speeds: Welch spectra fitted by Whittle likelihood.

Each run's two force traces are mapped to the drum's axes (the inverse of Eq. 13's output
rows, as in :mod:`.drum`) and their Welch spectra (``scipy.signal.welch``) are fitted jointly,
over every run, by the Whittle likelihood of a spectral model of the simulator's noise
sources (``leakgym.physics.noise``, ``docs/physics.md``):

- wall roughness: an Ornstein-Uhlenbeck torque per axis of std ``s (|v| / v_ref)^p``
  (``p >= 0``), correlated over the length ``L`` travelled (``roughness_model: spatial``;
  the time ``tau`` for ``temporal``), through the drum's transfer function;
- stick-slip: a white torque of std ``s_ss (|v|/v_c) exp(1 - |v|/v_c)`` (``v_c`` kept);
- vibration: a line of amplitude ``a |v|`` at ``f |v|`` (its Welch window shape), placed by
  a likelihood scan of its frequency over the fitted background;
- the sensors' white noise (with the ADC step) and their random-walk drift, whose model is
  the walk's expected Welch estimate (:func:`random_walk_welch`: the segments' linear detrend
  and window remove much of its low-frequency power), not its spectrum.

The FSR's hysteresis loop shrinks what passes through it (drift and the torques' response,
not the electronics' white noise) by a factor that depends on the signal; it is measured on
surrogates of each run under the fitted model (:func:`chain_gain_curve`) and the fit redone
with it. The drum's modes enter as nuisance parameters under the drum fit's intervals, so
the noise intervals carry the drum's uncertainty.

The intervals are the wider of two: the Fisher information of the Whittle likelihood (with
the Hann window's 1.5-bin equivalent bandwidth counted against independent bins), and the
sandwich ``H^-1 J H^-1`` from the bins' own scores, which also widens them where the
model's spectra misfit the measured ones. A parameter whose
95 % interval spans more than a factor of 2 (or 0.4 in the exponent) is reported as not
identified by these runs and kept at its base value; so is anything no run excites (no
moving run: roughness, stick-slip, vibration), and the vibration's frequency when its level
is not identified. Not identified from leak-free runs at all: the FSR hysteresis fraction
and curve (at a fixed preload they only rescale small signals, which the level of every
source absorbs; the taps can estimate the hysteresis fraction, :func:`.drum.fit_drum`), the
stick-slip peak speed, the roughness reference speed (kept).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from ..config.checks import ConfigError
from ..physics import linear
from ..physics.drum_params import DrumParams
from ..physics.model_params import NoiseParams, SensorParams
from ..recordings import Recording
from .drum import Z95, Estimate
from .sensor import sensor_readings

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
MODES = ("wn1", "zeta1", "wn2", "zeta2")  # the drum's, fitted along as nuisance parameters (log scale)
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
    bins: np.ndarray  # each frequency's index among the segment's FFT bins
    chain_gain: np.ndarray | float = 1.0  # the reading chain's power gain on the force-side parts, (F, 2) or 1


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


def _welch(axes: np.ndarray, rate: float, seg: int):
    from scipy.signal import welch

    return welch(axes, fs=rate, window="hann", nperseg=seg, noverlap=seg // 2, detrend="linear", axis=0)


def run_spectra(runs, drum: DrumParams, nperseg: int = 4096, f_low: float = 1.0, f_high_fraction: float = 0.45):
    """Welch spectra (Hann, half overlap, linear detrend per segment) of each run's axis signals."""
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
        f, p = _welch(rec.forces @ inverse.T, rate, seg)
        keep = (f >= f_low) & (f <= f_high_fraction * rate)
        segments = 1 + (n - seg) // (seg // 2)
        dof = 2.0 * segments / (1.0 + 2.0 * 0.167**2 * (1.0 - 1.0 / max(segments, 1)))
        speed = float(np.median(np.abs(rec.speed)))
        out.append(RunSpectrum(speed, f[keep], p[keep], dof, rec.source, np.nonzero(keep)[0]))
    return out


@functools.lru_cache(maxsize=4)
def random_walk_welch(nperseg: int, rate_hz: float) -> np.ndarray:
    """Expected Welch density of a random walk of unit step variance, at every FFT bin of a segment.

    A walk is not stationary, so its Welch estimate is not its spectrum ``2 T_s / |1 - z|^2``:
    each segment's linear detrend (projection ``D``) and Hann window ``w`` remove and smear
    the low frequencies. With ``x = L e`` (``L`` the running sum of the steps ``e``), a
    segment's transform at bin ``k`` is ``(L^T D (w phi_k))^T e``, so its expected density
    is ``2 ||L^T D (w phi_k)||^2 / (f_s sum w^2)`` (one-sided, as ``scipy.signal.welch``).
    """
    n = int(nperseg)
    window = np.hanning(n + 1)[:-1]  # scipy's periodic Hann
    t = np.arange(n, dtype=np.float64)
    basis = np.linalg.qr(np.stack([np.ones(n), t - t.mean()], axis=1))[0]  # what a linear detrend removes
    out = np.empty(n // 2 + 1)
    for start in range(0, n // 2 + 1, 128):
        k = np.arange(start, min(start + 128, n // 2 + 1))
        u = window[:, None] * np.exp(-2j * np.pi * np.outer(t, k) / n)
        u -= basis @ (basis.T @ u)
        out[k] = np.sum(np.abs(np.cumsum(u[::-1], axis=0)) ** 2, axis=0)
    return 2.0 * out / (rate_hz * float(np.sum(window**2)))


class SpectralModel:
    """Model spectra of the axis signals for a parameter vector (see the module docstring).

    The vector holds the values of :data:`NAMES` then the drum's modes :data:`MODES`
    (``wn1, zeta1, wn2, zeta2``: the torques reach the axes through them).
    """

    def __init__(self, drum: DrumParams, noise: NoiseParams, sensor: SensorParams, rate_hz: float, nperseg: int):
        self.drum, self.noise, self.sensor = drum, noise, sensor
        self.dt = 1.0 / rate_hz
        self.nperseg = nperseg
        self.spatial = noise.roughness_model == "spatial"
        self.inverse = _output_inverse(drum)
        self.white_gain = np.sum(self.inverse**2, axis=1)  # per axis: sum of squared rows
        self.stiffness = np.array([drum.k_ss, drum.k_cc])
        wn, zeta = drum.natural_frequencies, drum.damping_ratios
        self.modes = np.array([wn[0], zeta[0], wn[1], zeta[1]])
        window = np.hanning(nperseg + 1)[:-1]  # scipy's periodic Hann
        self.window = window
        self.window_power = float(np.sum(window**2))
        self.lsb_var = (sensor.adc_lsb**2 / 12.0) if sensor.fsr_effects else 0.0
        self.walk = random_walk_welch(nperseg, rate_hz)

    def axis_dynamics(self, modes) -> tuple[np.ndarray, np.ndarray]:
        """``(inertia, damping)`` per axis for the modes ``[wn1, zeta1, wn2, zeta2]`` (the springs kept)."""
        wn = np.array([modes[0], modes[2]])
        zeta = np.array([modes[1], modes[3]])
        inertia = self.stiffness / wn**2
        return inertia, 2.0 * zeta * wn * inertia

    def transfer(self, f: np.ndarray, modes=None) -> np.ndarray:
        """``theta / torque`` per axis, (F, 2), complex."""
        inertia, damping = self.axis_dynamics(self.modes if modes is None else modes)
        w = 2.0 * np.pi * np.asarray(f, dtype=np.float64)[:, None]
        return 1.0 / (self.stiffness - inertia * w**2 + 1j * damping * w)

    def line_kernel(self, f: np.ndarray, f0) -> np.ndarray:
        """Welch density (one-sided) of a sinusoid of unit power at ``f0`` in the bins ``f`` (periodic Hann).

        The window's transform in closed form, ``W = D(w)/2 - D(w - 2 pi/N)/4 - D(w + 2 pi/N)/4``
        with the Dirichlet kernel ``D(w) = sum_n exp(-i w n)``. ``f`` and ``f0`` broadcast.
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

    def torque_std(self, x, v: float) -> tuple[float, float, float]:
        """``(roughness std, roughness decay per sample, stick-slip std)`` at speed ``v``."""
        rough, exponent, corr, stick = x[2], x[3], x[4], x[5]
        sigma = rough * (v / self.noise.roughness_ref_speed) ** exponent
        a = math.exp(-v * self.dt / corr) if self.spatial else math.exp(-self.dt / corr)
        ratio = v / self.noise.stick_slip_speed
        return sigma, a, stick * ratio * math.exp(1.0 - ratio)

    def spectrum(self, x: np.ndarray, run: RunSpectrum, line: bool = True) -> np.ndarray:
        v = run.speed
        f = run.f
        dt = self.dt
        white, drift, vib, hz = x[0], x[1], x[6], x[7]
        modes = x[len(NAMES) :]
        z = np.exp(-2j * np.pi * f * dt)
        floor = np.outer(2.0 * dt * (white**2 + self.lsb_var) + 0.0 * f, self.white_gain)
        force_side = np.outer(drift**2 * dt * self.walk[run.bins], self.white_gain)
        if v > 1e-3:
            h = self.transfer(f, modes)
            sigma, a, stick_std = self.torque_std(x, v)
            torque = 2.0 * dt * sigma**2 * (1.0 - a * a) / np.abs(1.0 - a * z) ** 2 + 2.0 * dt * stick_std**2
            force_side = force_side + np.abs(h) ** 2 * torque[:, None]
            f0 = hz * v
            if line and f0 > 0:
                h0 = self.transfer(np.array([f0]), modes)
                force_side = force_side + 0.5 * (vib * v) ** 2 * np.abs(h0) ** 2 * self.line_kernel(f, f0)[:, None]
        return floor + run.chain_gain * force_side


def chain_gain_curve(
    model: SpectralModel, x: np.ndarray, run: RunSpectrum, rng: np.random.Generator, seconds: float = 64.0
) -> np.ndarray:
    """The reading chain's power gain, per bin and axis, on a run's force-side noise (drift and torques).

    The FSR's hysteresis loop shrinks small force changes (by about 13 % in amplitude for the
    v1 sensor), how much depending on the signal itself. A surrogate of the run's force-side
    noise under the fitted model (the roughness and stick-slip torques, the vibration line,
    each through the drum, and each sensor's drift walk), ``seconds`` long, is read through
    the chain (:func:`.sensor.sensor_readings`) and through a linear one; the ratio of their
    Welch spectra (smoothed over 9 bins) is the gain. The white noise and the ADC step come
    after the loop and are not scaled.
    """
    from scipy.ndimage import uniform_filter1d
    from scipy.signal import cont2discrete, lfilter

    dt = model.dt
    burn = round(1.0 / dt)
    total = max(round(seconds / dt), 4 * model.nperseg) + burn
    v = run.speed
    axes = np.zeros((total, 2))
    if v > 1e-3:
        sigma, a, stick_std = model.torque_std(x, v)
        torque = sigma * lfilter([math.sqrt(1.0 - a * a)], [1.0, -a], rng.standard_normal((total, 2)), axis=0)
        torque += stick_std * rng.standard_normal((total, 2))
        phase = rng.uniform(0.0, 2.0 * math.pi) + 2.0 * math.pi * x[7] * v * dt * np.arange(total)
        torque[:, 0] += x[6] * v * np.sin(phase)
        torque[:, 1] += x[6] * v * np.cos(phase)
        inertia, damping = model.axis_dynamics(x[len(NAMES) :])
        for j in range(2):
            num, den, _ = cont2discrete(([1.0], [inertia[j], damping[j], model.stiffness[j]]), dt, method="zoh")
            axes[:, j] = lfilter(np.ravel(num), den, torque[:, j])
    forces = np.ascontiguousarray(axes @ np.linalg.inv(model.inverse).T)
    walk = np.cumsum(rng.standard_normal((total, 2)), axis=0) * (x[1] * math.sqrt(dt))
    readings = sensor_readings(forces, model.sensor, drift=walk, quantise=False)
    rate = 1.0 / dt
    _, p_out = _welch(readings[burn:] @ model.inverse.T, rate, model.nperseg)
    _, p_in = _welch((forces + walk)[burn:] @ model.inverse.T, rate, model.nperseg)
    p_out = uniform_filter1d(p_out[run.bins], 9, axis=0, mode="nearest")
    p_in = uniform_filter1d(p_in[run.bins], 9, axis=0, mode="nearest")
    return p_out / np.maximum(p_in, 1e-300)


def _to_values(theta: np.ndarray) -> np.ndarray:
    return np.array([t if i < len(NAMES) and not PARAMETERS[i][2] else math.exp(t) for i, t in enumerate(theta)])


def _scan_line(spectra, model: SpectralModel, x: np.ndarray, base_level: float) -> tuple[float, float]:
    """``(vibration_hz_per_speed, vibration_torque_per_speed)`` maximising the Whittle likelihood
    of a line over the fitted background, scanned over the line's frequency per speed (2-120 Hz
    s/m) and its level (profiled on a grid)."""
    runs = [run for run in spectra if run.speed >= 0.1]
    if not runs:
        return float(x[7]), float(x[6])
    df = runs[0].f[1] - runs[0].f[0]
    low = max(2.0, max((run.f[0] + 4.0 * df) / run.speed for run in runs))
    high = min(120.0, min((run.f[-1] - 4.0 * df) / run.speed for run in runs))
    if not high > low:
        return float(x[7]), float(x[6])
    hz = np.arange(low, high, 0.05)
    levels = base_level * np.exp(np.arange(-7.0, 5.0, 0.1))
    total = np.zeros((hz.size, levels.size))
    offsets = np.arange(-4, 5)
    for run in runs:
        background = model.spectrum(x, run, line=False)
        f0 = hz * run.speed
        centre = np.clip(np.round((f0 - run.f[0]) / df).astype(int), 4, run.f.size - 5)
        idx = centre[:, None] + offsets[None, :]  # (H, 9)
        kernel = model.line_kernel(run.f[idx], f0[:, None])  # (H, 9)
        h0 = np.abs(model.transfer(f0, x[len(NAMES) :])) ** 2  # (H, 2)
        gain = run.chain_gain[idx] if np.ndim(run.chain_gain) else np.full(idx.shape + (2,), run.chain_gain)
        unit = 0.5 * run.speed**2 * kernel[:, :, None] * h0[:, None, :] * gain  # (H, 9, 2) per level^2
        s = background[idx]  # (H, 9, 2)
        p = run.p[idx]
        add = unit[None] * (levels**2)[:, None, None, None]  # (L, H, 9, 2)
        change = np.log1p(add / s[None]) + p[None] / (s[None] + add) - p[None] / s[None]
        total += 0.5 * run.dof / HANN_ENBW_BINS * change.sum(axis=(2, 3)).T
    best = np.unravel_index(int(np.argmin(total)), total.shape)
    return float(hz[best[0]]), float(levels[best[1]])


def _exp_or_inf(x: float) -> float:
    """``exp(x)``, infinite past float range: an interval a weak fit leaves unbounded."""
    return math.exp(x) if x < 709.0 else math.inf


def fit_noise(
    runs,
    drum: DrumParams,
    base: NoiseParams | None = None,
    sensor: SensorParams | None = None,
    nperseg: int = 4096,
    drum_estimates: dict | None = None,
    rng: np.random.Generator | None = None,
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
        The FSR model (its ADC step adds to the white floor, its hysteresis loop scales the rest).
    nperseg : int
        Welch segment length, samples.
    drum_estimates : dict of str to Estimate, optional
        The drum fit's ``wn1, zeta1, wn2, zeta2``: the modes are then fitted too, as nuisance
        parameters under the drum fit's intervals as a Gaussian prior, so the noise intervals
        count the drum's uncertainty (default: the modes of ``drum`` held fixed).
    rng : numpy.random.Generator, optional
        Draws the surrogates of :func:`chain_gain_curve` (default ``default_rng(0)``).

    Returns
    -------
    NoiseFit
    """
    from scipy.optimize import minimize

    base = NoiseParams(roughness_model="spatial", roughness_exponent=0.25, stick_slip=True) if base is None else base
    sensor = SensorParams() if sensor is None else sensor
    rng = np.random.default_rng(0) if rng is None else rng
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    runs = list(runs)
    if not runs:
        raise ConfigError("fit_noise needs at least one leak-free run")
    rates = {round(r.sample_rate_hz, 3) for r in runs}
    if len(rates) > 1:
        raise ConfigError(f"noise runs have different sampling rates {sorted(rates)} Hz; resample them first")
    seg = min(nperseg, min(r.time.size for r in runs))
    spectra = run_spectra(runs, drum, nperseg=seg)
    model = SpectralModel(drum, base, sensor, runs[0].sample_rate_hz, seg)
    corr_field = "roughness_correlation_length" if model.spatial else "roughness_correlation_time_s"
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
            *model.modes,
        ]
    )
    moving = [s for s in spectra if s.speed > 1e-3]
    slow = [s for s in moving if s.speed < 0.15]
    speeds = {round(s.speed, 2) for s in moving}
    excited = np.array(
        [True, True, bool(moving), len(speeds) >= 2, bool(moving), bool(slow), bool(moving), bool(moving)]
    )
    # The drum's modes as nuisance parameters, under the drum fit's intervals (log scale).
    prior_mean = np.log(model.modes)
    prior_std = np.full(len(MODES), np.inf)
    if drum_estimates is not None and moving:
        for k, name in enumerate(MODES):
            est = drum_estimates[name]
            if est.identified and np.isfinite(est.std) and est.std > 0:
                prior_mean[k] = math.log(est.value)
                prior_std[k] = est.std / est.value
    modes_free = np.isfinite(prior_std)
    excited = np.concatenate([excited, modes_free])
    # A floor for the white noise from the top of the band, where it dominates.
    top = np.concatenate([s.p[s.f > 0.3 * (1 / model.dt)] / model.white_gain for s in spectra])
    if top.size:
        defaults[0] = math.sqrt(max(float(np.median(top)) / (2.0 * model.dt) - model.lsb_var, 1e-12))
    theta0 = np.array(
        [v if i < len(NAMES) and not PARAMETERS[i][2] else math.log(max(v, 1e-12)) for i, v in enumerate(defaults)]
    )
    theta0[len(NAMES) :] = prior_mean
    n_names = len(NAMES)

    def bounds_for(free):
        out = []
        for i in free:
            if i >= n_names:
                out.append((prior_mean[i - n_names] - 0.5, prior_mean[i - n_names] + 0.5))
            elif NAMES[i] == "roughness_exponent":
                out.append((0.0, 3.0))  # a rougher wall never gives less torque at speed
            elif NAMES[i] == "vibration_hz_per_speed":
                out.append((0.5, 200.0))
            else:
                out.append((theta0[i] - 9.0, theta0[i] + 9.0))
        return out

    def solve(theta, free, line=True):
        def nll(theta_free):
            t = theta.copy()
            t[free] = theta_free
            x = _to_values(t)
            total = 0.0
            for run in spectra:
                s = model.spectrum(x, run, line=line)
                total += 0.5 * run.dof * float(np.sum(np.log(s) + run.p / s))
            prior = 0.5 * float(np.sum(((t[n_names:] - prior_mean)[modes_free] / prior_std[modes_free]) ** 2))
            return total / HANN_ENBW_BINS + prior

        start = np.clip(theta[free], [b[0] for b in bounds_for(free)], [b[1] for b in bounds_for(free)])
        sol = minimize(nll, start, method="L-BFGS-B", bounds=bounds_for(free), options={"maxiter": 500})
        out = theta.copy()
        out[free] = sol.x
        return out

    # 1. The background (everything but the vibration line); 2. the line, by a scan of its
    # frequency; 3. everything; 4. the chain's gain from surrogates of that fit, and again.
    free = np.nonzero(excited)[0]
    theta = solve(theta0, free[free < 6].tolist() + free[free >= n_names].tolist(), line=False)
    if excited[7]:
        theta[7], level = _scan_line(spectra, model, _to_values(theta), defaults[6])
        theta[6] = math.log(level)
    theta = solve(theta, free)
    for _ in range(2):
        x = _to_values(theta)
        spectra = [dataclasses.replace(s, chain_gain=chain_gain_curve(model, x, s, rng)) for s in spectra]
        theta = solve(theta, free)
    x = _to_values(theta)
    # Fisher information of the Whittle likelihood: (dof / 2) sum d log S d log S^T per bin;
    # and the sandwich H^-1 J H^-1 from the bins' own scores (J with Bartlett weights over
    # neighbouring bins, which the window correlates), which also counts a misfit of the
    # spectra's shape. The wider of the two gives the interval. The modes' prior adds to both.
    info = np.zeros((free.size, free.size))
    hessian = np.zeros((free.size, free.size))
    scores = np.zeros((free.size, free.size))
    for run in spectra:
        grads = []
        model_s = model.spectrum(x, run)
        log_s = np.log(model_s)
        for i in free:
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
    prior_info = np.array([1.0 / prior_std[i - n_names] ** 2 if i >= n_names else 0.0 for i in free])
    info += np.diag(prior_info)
    hessian += np.diag(prior_info)
    scores += np.diag(prior_info)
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
            low = theta[i] - Z95 * std[i]
            if name == "roughness_exponent":
                low = max(low, 0.0)
            est = Estimate(theta[i], std[i], low, theta[i] + Z95 * std[i])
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
    final = theta.copy()
    for i, name in enumerate(NAMES):
        final[i] = math.log(max(estimates[name].value, 1e-300)) if PARAMETERS[i][2] else estimates[name].value
    final = _to_values(final)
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
