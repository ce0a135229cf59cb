"""System identification of the simulated drum (Sec. IV-A, Table I): second-order fits of
impulse responses and the recovered natural frequencies, damping ratios and gains."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics import linear
from ..physics.drum_params import PAPER_WN_PSI, PAPER_WN_THETA, PAPER_ZETA_PSI, PAPER_ZETA_THETA, DrumParams
from .experiments import impulse_states, nonlinear_outputs, simulate_nonlinear

# Table I's gains, in the prototype's FSR sensor units (not newtons; see docs/physics.md).
PAPER_K1 = 4.24
PAPER_K2 = 4.15


# -- second-order fit (Sec. IV-A) ---------------------------------------------------------


@dataclass(frozen=True)
class SecondOrderFit:
    """Damped sinusoid ``y = A exp(-zeta wn t) sin(wn sqrt(1 - zeta^2) t + phase)``.

    This is the impulse response of ``wn^2 / (s^2 + 2 zeta wn s + wn^2)`` (Eq. 28), scaled.
    ``phase`` is folded into ``(-pi/2, pi/2]`` (a negative response gives a negative ``A``).
    ``rms_residual`` is the RMS of the fit residual relative to the RMS of ``y``.
    """

    amplitude: float
    wn: float
    zeta: float
    phase: float
    rms_residual: float

    @property
    def wd(self) -> float:
        """Damped natural frequency, rad/s."""
        return self.wn * math.sqrt(1.0 - self.zeta**2)

    def __call__(self, t) -> np.ndarray:
        return _damped_sine(np.asarray(t, dtype=np.float64), self.amplitude, self.wn, self.zeta, self.phase)


def _damped_sine(t, amplitude, wn, zeta, phase):
    zeta = np.clip(zeta, 0.0, 0.999999)
    return amplitude * np.exp(-zeta * wn * t) * np.sin(wn * np.sqrt(1.0 - zeta * zeta) * t + phase)


def second_order_fit(t, y) -> SecondOrderFit:
    """Fit a second-order impulse response to a decaying oscillation (Sec. IV-A, Table I).

    The starting point comes from the data alone: the damped frequency from the mean
    spacing of the zero crossings, the decay rate from a straight-line fit of the log of the
    half-cycle extrema against time. ``scipy.optimize.curve_fit`` then refines
    ``(A, wn, zeta, phase)`` by least squares over the whole record.

    Parameters
    ----------
    t : array_like, shape (T,)
        Times, s, starting at the impulse.
    y : array_like, shape (T,)
        Response, any unit; it must cross zero at least four times.

    Returns
    -------
    SecondOrderFit
    """
    from scipy.optimize import curve_fit

    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    t = t - t[0]
    sign_change = np.nonzero(np.signbit(y[1:]) != np.signbit(y[:-1]))[0]
    sign_change = sign_change[y[sign_change] != 0.0]
    if sign_change.size < 4:
        raise ValueError("second_order_fit needs an oscillation with at least four zero crossings")
    # Linear interpolation of each crossing time.
    t0, t1, y0, y1 = t[sign_change], t[sign_change + 1], y[sign_change], y[sign_change + 1]
    crossings = t0 - y0 * (t1 - t0) / (y1 - y0)
    wd = math.pi / float(np.mean(np.diff(crossings)))
    bounds = np.concatenate([[0], sign_change + 1, [y.size]])
    peak_t, peak_y = [], []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        if hi - lo >= 3:
            k = lo + int(np.argmax(np.abs(y[lo:hi])))
            peak_t.append(t[k])
            peak_y.append(abs(y[k]))
    slope, intercept = np.polyfit(peak_t, np.log(peak_y), 1)
    sigma = max(-slope, 1e-6 * wd)
    wn0 = math.hypot(wd, sigma)
    # The first lobe's sign fixes the sign of A (the phase starts near 0 after an impulse).
    first_lobe = y[: sign_change[0] + 1]
    amplitude0 = math.copysign(math.exp(intercept), first_lobe[np.argmax(np.abs(first_lobe))])
    p0 = (amplitude0, wn0, sigma / wn0, 0.0)
    popt, _ = curve_fit(_damped_sine, t, y, p0=p0, maxfev=20000, xtol=1e-12, ftol=1e-12)
    amplitude, wn, zeta, phase = (float(v) for v in popt)
    if wn < 0.0:  # sin(-x + p) = sin(x - p + pi): keep wn positive
        wn, phase = -wn, math.pi - phase
    phase = (phase + math.pi) % (2.0 * math.pi) - math.pi
    if phase > 0.5 * math.pi or phase <= -0.5 * math.pi:
        amplitude, phase = -amplitude, phase - math.copysign(math.pi, phase)
    residual = y - _damped_sine(t, amplitude, wn, zeta, phase)
    rms = float(np.sqrt(np.mean(residual**2)) / np.sqrt(np.mean(y**2)))
    return SecondOrderFit(amplitude=amplitude, wn=wn, zeta=zeta, phase=phase, rms_residual=rms)


# -- Table I ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Table1Result:
    """System identification of the simulated drum, as in Sec. IV-A.

    Attributes
    ----------
    t : numpy.ndarray, shape (T,)
        Sample times, s.
    impulses : numpy.ndarray, shape (2, 2)
        Row 0: the impulse about x ``[J, 0]``; row 1: about y ``[0, J]``, N m s.
    outputs : numpy.ndarray, shape (2, T, 2)
        Nonlinear sensor traces ``[y1, y2]`` (N) after each impulse.
    fit_x, fit_y : SecondOrderFit
        Fits of sensor A's trace after the x and the y impulse.
    gains : tuple of float
        ``(K1, K2)`` of Eq. 28 recovered from the fits, in newtons of sensor force per
        newton of ``F_z`` (lever arm ``R = membrane_radius``).
    expected : dict
        The parameter set's own linear values of ``wn1, zeta1, wn2, zeta2, K1, K2``.
    """

    t: np.ndarray
    impulses: np.ndarray
    outputs: np.ndarray
    fit_x: SecondOrderFit
    fit_y: SecondOrderFit
    gains: tuple[float, float]
    expected: dict

    @property
    def recovered(self) -> dict:
        """Identified ``wn1, zeta1, wn2, zeta2, K1, K2``."""
        return {
            "wn1": self.fit_x.wn,
            "zeta1": self.fit_x.zeta,
            "wn2": self.fit_y.wn,
            "zeta2": self.fit_y.zeta,
            "K1": self.gains[0],
            "K2": self.gains[1],
        }

    @staticmethod
    def paper_values() -> dict:
        """Table I as printed (K1, K2 in prototype sensor units)."""
        return {
            "wn1": PAPER_WN_THETA,
            "zeta1": PAPER_ZETA_THETA,
            "wn2": PAPER_WN_PSI,
            "zeta2": PAPER_ZETA_PSI,
            "K1": PAPER_K1,
            "K2": PAPER_K2,
        }

    def relative_errors(self, reference: dict | None = None) -> dict:
        """``recovered / reference - 1`` for ``wn1, zeta1, wn2, zeta2`` (default: Table I)."""
        reference = self.paper_values() if reference is None else reference
        got = self.recovered
        return {k: got[k] / reference[k] - 1.0 for k in ("wn1", "zeta1", "wn2", "zeta2")}

    def format(self) -> str:
        """Table of recovered values against Table I and against the model's linear values."""
        paper, got, model = self.paper_values(), self.recovered, self.expected
        lines = [f"{'name':<6} {'Table I':>10} {'recovered':>12} {'error':>10} {'model (linear)':>15}"]
        for key, unit in (("wn1", "rad/s"), ("zeta1", ""), ("wn2", "rad/s"), ("zeta2", "")):
            lines.append(
                f"{key:<6} {paper[key]:>10.4f} {got[key]:>12.5f} "
                f"{100 * (got[key] / paper[key] - 1):>9.3f}% {model[key]:>15.5f} {unit}"
            )
        for key in ("K1", "K2"):
            lines.append(
                f"{key:<6} {paper[key]:>10.2f} {got[key]:>12.5f} {'n/a':>10} {model[key]:>15.5f}"
                " N/N (Table I: prototype sensor units, not comparable)"
            )
        lines.append(
            f"fit residual (RMS, relative): x impulse {self.fit_x.rms_residual:.2e}, "
            f"y impulse {self.fit_y.rms_residual:.2e}"
        )
        return "\n".join(lines)


def reproduce_table1(
    params: DrumParams | None = None, tilt_deg: float = 1.0, duration_s: float = 0.4, sample_rate_hz: float = 10_000.0
) -> Table1Result:
    """Identify ``wn, zeta`` of both axes from simulated impulse responses (Table I).

    An impulse about x and one about y, each sized for a ``tilt_deg`` swing, are integrated
    through the nonlinear model; a second-order model (:func:`second_order_fit`) is fitted
    to sensor A's trace of each. Sensor A sees both axes (Eq. 13: ``y_1 = k r (c_psi s_theta
    s_alpha - s_psi c_alpha)``). The gains follow from the fitted amplitude: the impulse
    response of ``(K / R) wn^2 / (s^2 + 2 zeta wn s + wn^2)`` to an impulse ``J`` is
    ``J (K / R) (wn^2 / wd) e^{-zeta wn t} sin(wd t)``, so ``K = A R wd / (J wn^2)``, signed
    as in Eq. 28 (``Y_1 / D_2 = -K_2 / R ...``).

    Parameters
    ----------
    params : DrumParams, optional
        Default ``DrumParams.paper()``.
    tilt_deg : float
        Peak drum tilt of each impulse, degrees.
    duration_s, sample_rate_hz : float
        Record length and sampling of the fitted traces.

    Returns
    -------
    Table1Result
    """
    params = DrumParams.paper() if params is None else params
    t = np.arange(int(round(duration_s * sample_rate_hz)) + 1) / sample_rate_hz
    tilt = math.radians(tilt_deg)
    impulses = np.array(
        [
            [tilt * math.sqrt(params.k_ss * params.inertia_xx), 0.0],
            [0.0, tilt * math.sqrt(params.k_cc * params.inertia_yy)],
        ]
    )
    states = simulate_nonlinear(params, impulse_states(params, impulses), t)
    outputs = nonlinear_outputs(params, states)
    fit_x = second_order_fit(t, outputs[0, :, 0])
    fit_y = second_order_fit(t, outputs[1, :, 0])
    lever = params.membrane_radius
    k1 = fit_x.amplitude * lever * fit_x.wd / (impulses[0, 0] * fit_x.wn**2)
    k2 = -fit_y.amplitude * lever * fit_y.wd / (impulses[1, 1] * fit_y.wn**2)  # Y1/D2 = -K2/R ...
    wn, zeta = params.natural_frequencies, params.damping_ratios
    expected = {"wn1": wn[0], "zeta1": zeta[0], "wn2": wn[1], "zeta2": zeta[1]}
    try:
        axes = linear.second_order_form(params)
        expected.update(K1=float(axes.gain[0, 0]), K2=float(-axes.gain[0, 1]))
    except ValueError:  # coupled layout: Eq. 28 has no K
        expected.update(K1=math.nan, K2=math.nan)
    return Table1Result(
        t=t,
        impulses=impulses,
        outputs=outputs,
        fit_x=fit_x,
        fit_y=fit_y,
        gains=(float(k1), float(k2)),
        expected=expected,
    )
