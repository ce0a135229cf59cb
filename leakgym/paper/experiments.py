"""The paper's experiments on the simulated drum (Sec. IV): impulse responses, Fig. 5, and the
observability report.

The experiments of the paper are impulsive torques on the drum, so they are simulated as
initial angular velocities (a torque impulse ``J`` about an axis adds ``J / I`` to the rate
about it) and integrated through the nonlinear model of Eq. 12
(``physics.drum.drum_derivatives``) with ``scipy.integrate.solve_ivp`` at tight tolerance.
The linear model of Eq. 19-23 gives the predictions they are compared with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics import linear
from ..physics.drum import drum_derivatives, sensor_forces
from ..physics.drum_params import DrumParams
from ..physics.observability import observability_rule_analysis

# Fig. 5: impulses at phi_i = i pi / 4, i = 0..7, panels [a]-[h].
FIG5_ANGLES = tuple(i * math.pi / 4 for i in range(8))
FIG5_PANELS = "abcdefgh"


# -- simulation ---------------------------------------------------------------------------


def simulate_nonlinear(
    params: DrumParams, initial_states, t_eval, rtol: float = 1e-10, atol: float = 1e-13
) -> np.ndarray:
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

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), x0.ravel(), method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol)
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
                f"{sizes_n[i, 0]:.3f} {sizes_n[i, 1]:.3f} | {sizes_l[i, 0]:.3f} {sizes_l[i, 1]:.3f}"
            )
        same = bool(np.array_equal(signs_n, signs_l))
        lines.append(
            f"peak signs nonlinear == linear: {same}; largest size difference "
            f"{np.abs(sizes_n - sizes_l).max():.2e}; nonlinear vs linear relative L2 "
            f"{self.relative_error():.2e}; smallest distance between panels "
            f"{self.min_pair_distance():.3f}"
        )
        return "\n".join(lines)


def reproduce_fig5(
    params: DrumParams | None = None,
    tilt_deg: float = 1.0,
    duration_s: float = 0.25,
    sample_rate_hz: float = 4_000.0,
    phi=FIG5_ANGLES,
) -> Fig5Result:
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
    return Fig5Result(
        t=t,
        phi=phi,
        impulses=impulses,
        nonlinear=nonlinear,
        linear=lin,
        sensitivity=linear.sensor_sensitivity(params, phi),
    )


def linear_nonlinear_error(
    params: DrumParams | None = None,
    tilt_deg: float = 0.5,
    phi: float = math.pi / 8,
    duration_s: float = 0.25,
    sample_rate_hz: float = 4_000.0,
) -> float:
    """Relative L2 distance between nonlinear and linear sensor traces after one impulse.

    The impulse is in the leak-torque direction at ``phi`` (default ``pi/8``, which moves
    both axes, so the weak nonlinear coupling that linearisation drops is exercised), sized
    for a ``tilt_deg`` swing. Returns ``||y_nl - y_lin|| / ||y_lin||``.
    """
    result = reproduce_fig5(params, tilt_deg=tilt_deg, duration_s=duration_s, sample_rate_hz=sample_rate_hz, phi=[phi])
    return result.relative_error()


# -- observability ----------------------------------------------------------------------


def observability_report(params: DrumParams | None = None, n_beta: int = 360) -> str:
    """Text report: design checks (Sec. III-C), Optimality Rule (Sec. III-D) and the
    Observability Rule analysis of :func:`leakgym.physics.observability.observability_rule_analysis`."""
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
        observability_rule_analysis(params.replace(require_observable=False), alpha=alpha, n_beta=n_beta).summary(),
    ]
    return "\n".join(lines)
