"""Reproduce the paper's system identification (Table I), Fig. 5 and observability analysis.

Everything here drives the physics core; nothing re-derives it. The experiments of the paper
(Sec. IV) are impulsive torques on the drum, so they are simulated as initial angular
velocities (a torque impulse ``J`` about an axis adds ``J / I`` to the rate about it) and
integrated through the nonlinear model of Eq. 12 (``physics.drum.drum_derivatives``) with
``scipy.integrate.solve_ivp`` at tight tolerance. The linear model of Eq. 19-23 gives the
predictions they are compared with.

Command line::

    python -m leakgym.paper table1 [--plot PATH.png]
    python -m leakgym.paper fig5 --out PATH.png
    python -m leakgym.paper observability
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass

import numpy as np

from .physics import linear
from .physics.drum import drum_derivatives, sensor_forces
from .physics.drum_params import (PAPER_WN_PSI, PAPER_WN_THETA, PAPER_ZETA_PSI, PAPER_ZETA_THETA,
                                  DrumParams)

# Table I's gains, in the prototype's FSR sensor units (not newtons; see docs/physics.md).
PAPER_K1 = 4.24
PAPER_K2 = 4.15
# Fig. 5: impulses at phi_i = i pi / 4, i = 0..7, panels [a]-[h].
FIG5_ANGLES = tuple(i * math.pi / 4 for i in range(8))
FIG5_PANELS = "abcdefgh"


# -- simulation ---------------------------------------------------------------------------


def simulate_nonlinear(params: DrumParams, initial_states, t_eval, rtol: float = 1e-10,
                       atol: float = 1e-13) -> np.ndarray:
    """Free response of N drums from ``initial_states`` under the nonlinear Eq. 12.

    All N initial conditions are integrated together as one ``4 N`` system (the batched
    ``drum_derivatives`` makes one call per right-hand side evaluation).

    Parameters
    ----------
    params : DrumParams
    initial_states : array_like, shape (N, 4)
        ``[theta, theta_dot, psi, psi_dot]`` at ``t_eval[0]``.
    t_eval : array_like, shape (T,)
        Output times, s, increasing.
    rtol, atol : float
        Tolerances of the DOP853 integrator.

    Returns
    -------
    numpy.ndarray, shape (N, T, 4)
    """
    from scipy.integrate import solve_ivp

    x0 = np.atleast_2d(np.asarray(initial_states, dtype=np.float64))
    t_eval = np.asarray(t_eval, dtype=np.float64)
    n = x0.shape[0]
    lumped = params.lumped() if isinstance(params, DrumParams) else params
    zero_torque = np.zeros((n, 2))

    def rhs(_t, flat):
        return drum_derivatives(flat.reshape(n, 4), zero_torque, lumped).ravel()

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), x0.ravel(), method="DOP853", t_eval=t_eval,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y.reshape(n, 4, -1).transpose(0, 2, 1)


def simulate_linear(params: DrumParams, initial_states, t_eval) -> np.ndarray:
    """Free response ``x(t) = e^{A (t - t_0)} x_0`` of the linear model (Eq. 19, 21), batched.

    ``t_eval`` must be evenly spaced: the exact one-step map ``e^{A dt}`` is applied
    repeatedly. Returns shape (N, T, 4).
    """
    from scipy.linalg import expm

    x0 = np.atleast_2d(np.asarray(initial_states, dtype=np.float64))
    t_eval = np.asarray(t_eval, dtype=np.float64)
    steps = np.diff(t_eval)
    if steps.size and not np.allclose(steps, steps[0], rtol=1e-9, atol=0.0):
        raise ValueError("simulate_linear needs evenly spaced t_eval")
    a, _, _ = linear.linear_model(params)
    step = expm(a * (steps[0] if steps.size else 0.0))
    out = np.empty((x0.shape[0], t_eval.size, 4))
    x = x0.copy()
    for k in range(t_eval.size):
        out[:, k] = x
        x = x @ step.T
    return out


def linear_outputs(params: DrumParams, states: np.ndarray) -> np.ndarray:
    """Linearised sensor outputs ``y = C x`` (Eq. 18, 20) for states of shape (..., 4)."""
    _, _, c = linear.linear_model(params)
    return states @ c.T


def nonlinear_outputs(params: DrumParams, states: np.ndarray) -> np.ndarray:
    """Sensor outputs of Eq. 13 for states of shape (..., 4), N."""
    flat = states.reshape(-1, 4)
    return sensor_forces(flat, params).reshape(states.shape[:-1] + (2,))


def impulse_states(params: DrumParams, impulses) -> np.ndarray:
    """Drum states just after torque impulses ``[J_x, J_y]`` (N m s), from rest.

    An impulse ``J`` about x changes the angular momentum ``I_xx theta_dot`` by ``J``
    before the springs have moved: ``theta_dot(0+) = J_x / I_xx``, ``psi_dot(0+) = J_y / I_yy``.
    """
    impulses = np.atleast_2d(np.asarray(impulses, dtype=np.float64))
    states = np.zeros((impulses.shape[0], 4))
    states[:, 1] = impulses[:, 0] / params.inertia_xx
    states[:, 3] = impulses[:, 1] / params.inertia_yy
    return states


def leak_impulses(params: DrumParams, phi, tilt_rad: float) -> np.ndarray:
    """Impulses in the leak-torque direction of Eq. 7, ``J (-s_phi, c_phi)``, shape (P, 2).

    ``J = tilt sqrt(K_ss I_xx)`` makes the undamped theta amplitude of a pure x impulse
    equal to ``tilt_rad`` (``theta_max = J / (I_xx wn_1)``), so ``tilt_rad`` sets the size of
    the motion, and with it how far the nonlinear model departs from the linear one.
    """
    phi = np.atleast_1d(np.asarray(phi, dtype=np.float64))
    magnitude = tilt_rad * math.sqrt(params.k_ss * params.inertia_xx)
    return magnitude * np.stack([-np.sin(phi), np.cos(phi)], axis=1)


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
        return {"wn1": self.fit_x.wn, "zeta1": self.fit_x.zeta, "wn2": self.fit_y.wn,
                "zeta2": self.fit_y.zeta, "K1": self.gains[0], "K2": self.gains[1]}

    @staticmethod
    def paper_values() -> dict:
        """Table I as printed (K1, K2 in prototype sensor units)."""
        return {"wn1": PAPER_WN_THETA, "zeta1": PAPER_ZETA_THETA, "wn2": PAPER_WN_PSI,
                "zeta2": PAPER_ZETA_PSI, "K1": PAPER_K1, "K2": PAPER_K2}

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
            lines.append(f"{key:<6} {paper[key]:>10.4f} {got[key]:>12.5f} "
                         f"{100 * (got[key] / paper[key] - 1):>9.3f}% {model[key]:>15.5f} {unit}")
        for key in ("K1", "K2"):
            lines.append(f"{key:<6} {paper[key]:>10.2f} {got[key]:>12.5f} {'n/a':>10} {model[key]:>15.5f}"
                         " N/N (Table I: prototype sensor units, not comparable)")
        lines.append(f"fit residual (RMS, relative): x impulse {self.fit_x.rms_residual:.2e}, "
                     f"y impulse {self.fit_y.rms_residual:.2e}")
        return "\n".join(lines)


def reproduce_table1(params: DrumParams | None = None, tilt_deg: float = 1.0, duration_s: float = 0.4,
                     sample_rate_hz: float = 10_000.0) -> Table1Result:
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
    impulses = np.array([[tilt * math.sqrt(params.k_ss * params.inertia_xx), 0.0],
                         [0.0, tilt * math.sqrt(params.k_cc * params.inertia_yy)]])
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
    return Table1Result(t=t, impulses=impulses, outputs=outputs, fit_x=fit_x, fit_y=fit_y,
                        gains=(float(k1), float(k2)), expected=expected)


# -- Fig. 5 -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fig5Result:
    """Sensor responses to impulses in the leak-torque direction at ``phi_i = i pi / 4``.

    Attributes
    ----------
    t : numpy.ndarray, shape (T,)
        Times, s.
    phi : numpy.ndarray, shape (P,)
        Impulse angles, rad.
    impulses : numpy.ndarray, shape (P, 2)
        ``J (-s_phi, c_phi)`` (Eq. 7), N m s.
    nonlinear : numpy.ndarray, shape (P, T, 2)
        ``[y1, y2]`` (N) from the nonlinear model (Eq. 12-13).
    linear : numpy.ndarray, shape (P, T, 2)
        The same from the linear model (Eq. 19-23).
    sensitivity : numpy.ndarray, shape (P, 2)
        ``dy/dchi`` of Eq. 27 at each ``phi``, N/rad.
    """

    t: np.ndarray
    phi: np.ndarray
    impulses: np.ndarray
    nonlinear: np.ndarray
    linear: np.ndarray
    sensitivity: np.ndarray

    @staticmethod
    def signed_peaks(traces: np.ndarray) -> np.ndarray:
        """Value of each trace at its largest magnitude, shape (P, 2)."""
        index = np.argmax(np.abs(traces), axis=1)  # (P, 2)
        return np.take_along_axis(traces, index[:, None, :], axis=1)[:, 0, :]

    @classmethod
    def pattern(cls, traces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sign and relative size of each trace's peak: ``(signs (P, 2), sizes (P, 2))``.

        ``sizes`` is ``|peak|`` divided by the largest ``|peak|`` of all traces.
        """
        peaks = cls.signed_peaks(traces)
        return np.sign(peaks), np.abs(peaks) / np.abs(peaks).max()

    def min_pair_distance(self) -> float:
        """Smallest distance between two angles' response pairs ``(y1, y2)``, relative.

        ``min_{i != k} ||Y_i - Y_k|| / max(||Y_i||, ||Y_k||)`` over the nonlinear traces: a
        positive value means every impulse angle gives a distinct pair of signals
        (the paper's demonstration of input observability).
        """
        flat = self.nonlinear.reshape(self.phi.size, -1)
        norms = np.linalg.norm(flat, axis=1)
        best = math.inf
        for i in range(self.phi.size):
            for k in range(i + 1, self.phi.size):
                best = min(best, float(np.linalg.norm(flat[i] - flat[k]) / max(norms[i], norms[k])))
        return best

    def relative_error(self) -> float:
        """``||y_nonlinear - y_linear|| / ||y_linear||`` over all traces."""
        return float(np.linalg.norm(self.nonlinear - self.linear) / np.linalg.norm(self.linear))

    def format(self) -> str:
        """Per panel: Eq. 27 sensitivity, and peak sign/size of the nonlinear and linear traces."""
        signs_n, sizes_n = self.pattern(self.nonlinear)
        signs_l, sizes_l = self.pattern(self.linear)
        peaks = self.signed_peaks(self.nonlinear)
        lines = ["panel  phi(deg)  Eq.27 dy/dchi (N/rad)   peak y1, y2 (N)      size y1, y2 (nonlin | lin)"]
        for i, phi in enumerate(self.phi):
            lines.append(
                f"[{FIG5_PANELS[i]}]  {math.degrees(phi):7.1f}  {self.sensitivity[i, 0]:+8.3f} "
                f"{self.sensitivity[i, 1]:+8.3f}   {peaks[i, 0]:+8.4f} {peaks[i, 1]:+8.4f}   "
                f"{sizes_n[i, 0]:.3f} {sizes_n[i, 1]:.3f} | {sizes_l[i, 0]:.3f} {sizes_l[i, 1]:.3f}")
        same = bool(np.array_equal(signs_n, signs_l))
        lines.append(f"peak signs nonlinear == linear: {same}; largest size difference "
                     f"{np.abs(sizes_n - sizes_l).max():.2e}; nonlinear vs linear relative L2 "
                     f"{self.relative_error():.2e}; smallest distance between panels "
                     f"{self.min_pair_distance():.3f}")
        return "\n".join(lines)


def reproduce_fig5(params: DrumParams | None = None, tilt_deg: float = 1.0, duration_s: float = 0.25,
                   sample_rate_hz: float = 4_000.0, phi=FIG5_ANGLES) -> Fig5Result:
    """Impulses at ``phi_i = i pi / 4`` in the leak-torque direction of Eq. 7 (Fig. 5).

    Each impulse is ``J (-s_phi, c_phi)`` with ``J`` from :func:`leak_impulses`; both sensor
    traces come from the nonlinear model and, for comparison, from the linear one.

    Returns
    -------
    Fig5Result
    """
    params = DrumParams.paper() if params is None else params
    phi = np.asarray(phi, dtype=np.float64)
    t = np.arange(int(round(duration_s * sample_rate_hz)) + 1) / sample_rate_hz
    impulses = leak_impulses(params, phi, math.radians(tilt_deg))
    x0 = impulse_states(params, impulses)
    nonlinear = nonlinear_outputs(params, simulate_nonlinear(params, x0, t))
    lin = linear_outputs(params, simulate_linear(params, x0, t))
    return Fig5Result(t=t, phi=phi, impulses=impulses, nonlinear=nonlinear, linear=lin,
                      sensitivity=linear.sensor_sensitivity(params, phi))


def linear_nonlinear_error(params: DrumParams | None = None, tilt_deg: float = 0.5,
                           phi: float = math.pi / 8, duration_s: float = 0.25,
                           sample_rate_hz: float = 4_000.0) -> float:
    """Relative L2 distance between nonlinear and linear sensor traces after one impulse.

    The impulse is in the leak-torque direction at ``phi`` (default ``pi/8``, which moves
    both axes, so the weak nonlinear coupling that linearisation drops is exercised), sized
    for a ``tilt_deg`` swing. Returns ``||y_nl - y_lin|| / ||y_lin||``.
    """
    result = reproduce_fig5(params, tilt_deg=tilt_deg, duration_s=duration_s,
                            sample_rate_hz=sample_rate_hz, phi=[phi])
    return result.relative_error()


# -- figures ------------------------------------------------------------------------------


def _new_figure(width: float, height: float):
    # Figure + Agg canvas directly: no pyplot global state, no backend switching.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def save_figure_atomic(fig, path) -> str:
    """Write ``fig`` as PNG to ``path`` atomically (``leakgym.io.atomic_open``: a temporary
    file in the same folder, then ``os.replace``), so a reader never sees a half-written
    file. Returns the absolute path."""
    from .io import atomic_open

    path = os.path.abspath(os.fspath(path))
    with atomic_open(path, "wb") as handle:
        os.fchmod(handle.fileno(), 0o644)  # mkstemp makes 0600; a figure is meant to be shared
        fig.savefig(handle, format="png", dpi=120)
    return path


def _angle_label(phi: float) -> str:
    """TeX label of ``phi`` as a multiple of ``pi/4`` where it is one, else degrees."""
    from fractions import Fraction

    quarters = phi / (math.pi / 4)
    if abs(quarters - round(quarters)) > 1e-9:
        return f"{math.degrees(phi):.1f}^\\circ"
    q = Fraction(int(round(quarters)), 4)
    if q == 0:
        return "0"
    num = "" if q.numerator == 1 else str(q.numerator)
    return f"{num}\\pi" + ("" if q.denominator == 1 else f"/{q.denominator}")


def plot_fig5(result: Fig5Result, path) -> str:
    """Fig. 5 as a PNG: panels [a]-[h], ``y1`` black dashed, ``y2`` red solid (as the paper)."""
    fig = _new_figure(13.0, 5.5)
    axes = fig.subplots(2, 4, sharex=True, sharey=True)
    t_ms = 1e3 * result.t
    for i, ax in enumerate(axes.flat[: result.phi.size]):
        ax.plot(t_ms, result.nonlinear[i, :, 0], "k--", lw=1.2, label="$y_1$ (sensor A)")
        ax.plot(t_ms, result.nonlinear[i, :, 1], "r-", lw=1.2, label="$y_2$ (sensor B)")
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.set_title(f"[{FIG5_PANELS[i]}]  $\\phi = {_angle_label(result.phi[i])}$")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (ms)")
    for ax in axes[:, 0]:
        ax.set_ylabel("sensor force (N)")
    axes.flat[0].legend(loc="upper right", fontsize=8)
    fig.suptitle("Impulses on the drum at $\\phi_i = i\\pi/4$ (nonlinear model): a distinct "
                 "$(y_1, y_2)$ pair per angle")
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def plot_table1(result: Table1Result, path) -> str:
    """Sensor A's traces after the x and y impulses with their second-order fits, as PNG."""
    fig = _new_figure(11.0, 4.0)
    axes = fig.subplots(1, 2, sharey=False)
    t_ms = 1e3 * result.t
    for ax, k, fit, axis, idx in ((axes[0], 0, result.fit_x, "x", 1), (axes[1], 1, result.fit_y, "y", 2)):
        ax.plot(t_ms, result.outputs[k, :, 0], "k-", lw=1.5, label="simulated $y_1$ (nonlinear)")
        ax.plot(t_ms, fit(result.t), "r--", lw=1.0,
                label=f"fit: $w_{{n,{idx}}}$={fit.wn:.2f} rad/s, $\\zeta_{idx}$={fit.zeta:.4f}")
        ax.set_title(f"impulse about {axis}")
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("sensor force (N)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


# -- command line -------------------------------------------------------------------------


def observability_report(params: DrumParams | None = None, n_beta: int = 360) -> str:
    """Text report: design checks (Sec. III-C), Optimality Rule (Sec. III-D) and the
    Observability Rule analysis of :func:`leakgym.physics.linear.observability_rule_analysis`."""
    params = DrumParams.paper() if params is None else params
    a, b, c = linear.linear_model(params)
    alpha, beta = params.sensor_angles_rad
    optimum = linear.optimality_rule_check(params)
    lines = [
        f"Design: alpha = {math.degrees(alpha):.1f} deg, beta = {math.degrees(beta):.1f} deg",
        f"  controllable: {linear.is_controllable(a, b)}, observable: {linear.is_observable(a, c)}, "
        f"input-observable: {linear.is_input_observable(a, b, c)}",
        f"Optimality Rule (a* = phi + m*pi): holds = {optimum.holds} (largest deviation "
        f"{math.degrees(optimum.max_error_rad):.3f} deg, scan step {math.degrees(optimum.resolution_rad):.3f} deg); "
        f"peak |dy/dchi| = {optimum.peak_sensitivity:.3f} N/rad (k r = "
        f"{params.sensor_stiffness * params.sensor_radius:.3f}); ||dy/dchi|| of the design over phi in "
        f"[{optimum.design_norm_range[0]:.3f}, {optimum.design_norm_range[1]:.3f}] N/rad",
        "",
        linear.observability_rule_analysis(params.replace(require_observable=False), alpha=alpha,
                                           n_beta=n_beta).summary(),
    ]
    return "\n".join(lines)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m leakgym.paper",
                                     description="Reproduce the paper's Table I, Fig. 5 and observability analysis.")
    sub = parser.add_subparsers(dest="command", required=True)
    p_fig = sub.add_parser("fig5", help="impulses at phi_i = i pi/4: write Fig. 5 as PNG")
    p_fig.add_argument("--out", required=True, help="output PNG path")
    p_fig.add_argument("--tilt-deg", type=float, default=1.0, help="peak drum tilt of each impulse, degrees")
    p_tab = sub.add_parser("table1", help="identify wn, zeta from simulated impulses and compare with Table I")
    p_tab.add_argument("--plot", default=None, help="also write the fits as a PNG here")
    p_tab.add_argument("--tilt-deg", type=float, default=1.0, help="peak drum tilt of each impulse, degrees")
    p_obs = sub.add_parser("observability", help="controllability, observability and the Observability Rule")
    p_obs.add_argument("--n-beta", type=int, default=360, help="grid steps of beta over a full turn (even)")
    return parser


def main(argv=None) -> int:
    """Command-line entry point; ``argv`` defaults to ``sys.argv[1:]``. Returns 0 on success."""
    args = _build_parser().parse_args(argv)
    if args.command == "fig5":
        result = reproduce_fig5(tilt_deg=args.tilt_deg)
        print(result.format())
        print(f"wrote {plot_fig5(result, args.out)}")
    elif args.command == "table1":
        result = reproduce_table1(tilt_deg=args.tilt_deg)
        print(result.format())
        if args.plot:
            print(f"wrote {plot_table1(result, args.plot)}")
    else:
        print(observability_report(n_beta=args.n_beta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
