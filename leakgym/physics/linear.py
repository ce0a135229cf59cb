"""Linearised drum model (paper Eq. 14-23) and its system-theoretic analysis (Eq. 19-28).

The model is ``xdot = A x + B d``, ``y = C x`` (Eq. 19-20) with ``x = [theta, theta_dot, psi,
psi_dot]`` and ``d = [M_x, M_y]``. A, B and C are built from the per-spring sums for any
geometry, not only the symmetric layout of Eq. 24.

Analysis: controllability and state observability (Kalman rank), input observability
(left invertibility of ``G(s)``), the sensitivity of Eq. 25-27 with a check of the
Optimality Rule, and the transfer functions of Eq. 28. The sweep that shows which of these
criteria the paper's Observability Rule ``beta != alpha + m pi`` follows is in
:mod:`leakgym.physics.observability`.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class DrumLike(Protocol):
    """What the linearisation reads of a drum: :class:`leakgym.physics.drum_params.DrumParams` has it.

    A protocol rather than an import: ``DrumParams`` checks its own observability with
    this module, so this module cannot import it.
    """

    k_ss: float
    k_sc: float
    k_cc: float
    b_ss: float
    b_sc: float
    b_cc: float
    inertia_xx: float
    inertia_yy: float
    bearing_damping_theta: float
    bearing_damping_psi: float
    sensor_angles_rad: tuple[float, ...]
    sensor_radius: float
    sensor_stiffness: float
    membrane_radius: float
    natural_frequencies: tuple[float, float]
    damping_ratios: tuple[float, float]


def linear_model(params: DrumLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space matrices ``(A, B, C)`` of Eq. 21-23 about ``theta = psi = 0``.

    .. math::

        A = \\begin{bmatrix} 0 & 1 & 0 & 0 \\\\
            -K_{ss}/I_{xx} & -(B_{ss}+c_\\theta)/I_{xx} & K_{sc}/I_{xx} & B_{sc}/I_{xx} \\\\
            0 & 0 & 0 & 1 \\\\
            K_{sc}/I_{yy} & B_{sc}/I_{yy} & -K_{cc}/I_{yy} & -(B_{cc}+c_\\psi)/I_{yy}
            \\end{bmatrix},\\;
        B = \\begin{bmatrix} 0 & 0 \\\\ 1/I_{xx} & 0 \\\\ 0 & 0 \\\\ 0 & 1/I_{yy} \\end{bmatrix},\\;
        C = k r \\begin{bmatrix} s_\\alpha & 0 & -c_\\alpha & 0 \\\\
                                s_\\beta & 0 & -c_\\beta & 0 \\end{bmatrix}

    The bearing terms ``c_theta, c_psi`` are zero in the paper and extend Eq. 21.
    """
    ixx, iyy = params.inertia_xx, params.inertia_yy
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    a[1] = [
        -params.k_ss / ixx,
        -(params.b_ss + params.bearing_damping_theta) / ixx,
        params.k_sc / ixx,
        params.b_sc / ixx,
    ]
    a[3] = [params.k_sc / iyy, params.b_sc / iyy, -params.k_cc / iyy, -(params.b_cc + params.bearing_damping_psi) / iyy]
    b = np.zeros((4, 2))
    b[1, 0], b[3, 1] = 1.0 / ixx, 1.0 / iyy
    c = output_rows(params.sensor_stiffness * params.sensor_radius, params.sensor_angles_rad)
    return a, b, c


def output_rows(gain: float, angles) -> np.ndarray:
    """Rows of C (Eq. 18, 23) for sensors at ``angles``: ``k r [s_a, 0, -c_a, 0]``.

    Parameters
    ----------
    gain : float
        ``k r`` of the spring behind the sensors, N/rad.
    angles : array_like
        Sensor angles about z, rad; any shape.

    Returns
    -------
    numpy.ndarray, shape ``angles.shape + (4,)``
    """
    angles = np.asarray(angles, dtype=np.float64)
    rows = np.zeros(angles.shape + (4,))
    rows[..., 0] = gain * np.sin(angles)
    rows[..., 2] = -gain * np.cos(angles)
    return rows


def controllability_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Kalman controllability matrix ``[B, AB, ..., A^{n-1} B]``."""
    blocks, block = [], b
    for _ in range(a.shape[0]):
        blocks.append(block)
        block = a @ block
    return np.hstack(blocks)


def observability_matrix(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Kalman observability matrix ``[C; CA; ...; CA^{n-1}]``."""
    return controllability_matrix(a.T, c.T).T


# Rank threshold on sigma_min / sigma_max of a physically scaled Kalman matrix. Rounding
# residue sits near 1e-17 relative; genuinely independent directions of the prototype sit
# above 1e-4 (one sensor seeing both close modes, 159 and 147 rad/s, gives 3e-4).
RANK_RTOL = 1e-9


def _time_scale(a: np.ndarray) -> float:
    """The system's characteristic rate, ``max |eig(A)|`` (rad/s; ``wn`` for the drum); 1 for ``A = 0``."""
    rate = float(np.abs(np.linalg.eigvals(a)).max()) if a.size else 0.0
    return rate if rate > 0.0 else 1.0


def _full_rank(blocks, n: int) -> bool:
    """Whether the Kalman matrix made of ``blocks`` (``M A^k``, ``k = 0..n-1``) has rank ``n``.

    Physical scaling: block ``k`` is divided by ``omega^k``, with ``omega`` the system's
    characteristic rate. That is measuring time in units of ``1 / omega``, which makes the
    rate and angle entries commensurate without looking at the entries themselves. The
    rank then counts the singular values above ``RANK_RTOL * sigma_max``. Scaling each row
    or column by its own largest entry (as an earlier version did) turns rounding residue
    such as ``k r cos(pi / 2) = 1.6e-15`` into order-one entries.
    """
    matrix = np.hstack(blocks)
    sigma = np.linalg.svd(matrix, compute_uv=False)
    return bool(sigma.size >= n and sigma[n - 1] > RANK_RTOL * sigma[0])


def _scaled_powers(a: np.ndarray, m: np.ndarray) -> list[np.ndarray]:
    """``[M, (A / omega) M, ..., (A / omega)^{n-1} M]`` for a column block ``M``."""
    scaled = a / _time_scale(a)
    blocks, block = [], m
    for _ in range(a.shape[0]):
        blocks.append(block)
        block = scaled @ block
    return blocks


def is_controllable(a: np.ndarray, b: np.ndarray) -> bool:
    """Kalman rank test: ``rank [B, AB, ...] = n`` (singular values, time-scaled)."""
    return _full_rank(_scaled_powers(a, b), a.shape[0])


def is_observable(a: np.ndarray, c: np.ndarray) -> bool:
    """Kalman rank test: ``rank [C; CA; ...] = n`` (singular values, time-scaled)."""
    return _full_rank(_scaled_powers(a.T, c.T), a.shape[0])


def is_input_observable(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray | None = None) -> bool:
    """Left invertibility of ``G(s) = C (sI - A)^{-1} B + D`` (Hou & Patton 1998).

    The input ``d(t)`` can be reconstructed from ``y(t)`` iff ``G(s)`` has full column normal
    rank, i.e. the Rosenbrock matrix ``[[A - sI, B], [C, D]]`` has rank ``n + m`` at a generic
    ``s``. Evaluated at a few fixed complex points away from the poles.
    """
    n, m = b.shape
    d = np.zeros((c.shape[0], m)) if d is None else d
    scale = max(1.0, float(np.sqrt(np.abs(np.linalg.eigvals(a)).max())))
    for s in (0.37 + 1.13j, -0.71 + 0.29j, 1.9 - 0.6j):
        s = s * scale**2
        top = np.hstack([a - s * np.eye(n), b])
        bottom = np.hstack([c, d]).astype(complex)
        rosenbrock = np.vstack([top, bottom])
        scaled = rosenbrock / np.abs(rosenbrock).max(axis=1, keepdims=True)
        if np.linalg.matrix_rank(scaled, tol=1e-9) == n + m:
            return True
    return False


# -- sensitivity (Eq. 25-27) ---------------------------------------------------------------


def _rotation_direction(phi) -> np.ndarray:
    """State direction of a unit rotation about ``e_phi`` (Eq. 26): ``[-s_phi, 0, c_phi, 0]``."""
    phi = np.asarray(phi, dtype=np.float64)
    direction = np.zeros(phi.shape + (4,))
    direction[..., 0] = -np.sin(phi)
    direction[..., 2] = np.cos(phi)
    return direction


def sensor_sensitivity(params: DrumLike, phi) -> np.ndarray:
    """Sensitivity ``dy/dchi`` of both sensors to a small drum rotation about ``e_phi`` (Eq. 27).

    A leak at angle ``phi`` tilts the drum about the axis ``e_phi`` (Eq. 7). A rotation
    ``delta chi`` about that axis is ``delta theta = -s_phi delta chi``,
    ``delta psi = c_phi delta chi`` (Eq. 26); substituted into the linearised outputs (Eq. 25):

    .. math::

        \\frac{\\delta y_j}{\\delta \\chi} = -k r (s_{a_j} s_\\phi + c_{a_j} c_\\phi)
                                          = -k r \\cos(a_j - \\phi),
        \\qquad a_1 = \\alpha,\\ a_2 = \\beta

    Parameters
    ----------
    params : DrumParams
    phi : array_like
        Leak angles, rad; any shape.

    Returns
    -------
    numpy.ndarray, shape ``phi.shape + (2,)``
        ``[dy1/dchi, dy2/dchi]`` in N/rad.
    """
    _, _, c = linear_model(params)
    return _rotation_direction(phi) @ c.T


@dataclass(frozen=True)
class OptimalityRuleCheck:
    """Numerical check of the paper's Optimality Rule (Sec. III-D).

    Attributes
    ----------
    phi : numpy.ndarray, shape (P,)
        Leak angles tested, rad.
    best_sensor_angle : numpy.ndarray, shape (P,)
        Sensor angle in ``[0, pi)`` that maximises ``|dy/dchi|`` for each leak angle, found
        by scanning sensor angles (not from the closed form).
    max_error_rad : float
        Largest distance, modulo ``pi``, between ``best_sensor_angle`` and ``phi``.
    resolution_rad : float
        Step of the sensor-angle scan.
    peak_sensitivity : float
        Largest ``|dy/dchi|`` found, N/rad (the closed form says ``k r``).
    design_sensitivity : numpy.ndarray, shape (P, 2)
        ``dy/dchi`` of the actual sensors ``(alpha, beta)`` at each ``phi``, N/rad.
    design_norm_range : tuple of float
        Min and max over ``phi`` of ``||dy/dchi||`` of the two actual sensors. For orthogonal
        sensors (``beta = alpha + pi/2``) it is ``k r`` at every ``phi``: the pair is equally
        sensitive to a leak at any angle.
    """

    phi: np.ndarray
    best_sensor_angle: np.ndarray
    max_error_rad: float
    resolution_rad: float
    peak_sensitivity: float
    design_sensitivity: np.ndarray
    design_norm_range: tuple[float, float]

    @property
    def holds(self) -> bool:
        """True when every optimum sits at ``phi + m pi`` to within the scan resolution."""
        return self.max_error_rad <= self.resolution_rad


def optimality_rule_check(params: DrumLike, phi=None, n_sensor_angles: int = 3600) -> OptimalityRuleCheck:
    """Check the Optimality Rule ``a* = phi + m pi`` (Sec. III-D) by brute force.

    For each leak angle the sensitivity of Eq. 27 is evaluated for a sensor at every angle
    of a fine grid over ``[0, pi)`` (a sensor at ``a + pi`` has the same ``|dy/dchi|``), and
    the maximiser is compared with ``phi`` modulo ``pi``.

    Parameters
    ----------
    params : DrumParams
        Supplies ``k r`` and the actual sensor angles.
    phi : array_like, optional
        Leak angles, rad; default 64 angles over ``[0, 2 pi)``.
    n_sensor_angles : int
        Grid size of the sensor-angle scan over ``[0, pi)``.

    Returns
    -------
    OptimalityRuleCheck
    """
    phi = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False) if phi is None else np.asarray(phi, float)
    phi = np.atleast_1d(phi)
    step = math.pi / n_sensor_angles
    angles = np.arange(n_sensor_angles) * step
    rows = output_rows(params.sensor_stiffness * params.sensor_radius, angles)  # (S, 4)
    sensitivity = _rotation_direction(phi) @ rows.T  # (P, S), Eq. 27 for each trial sensor
    best = angles[np.argmax(np.abs(sensitivity), axis=1)]
    # Distance modulo pi, folded into [0, pi/2].
    error = np.abs((best - phi + 0.5 * math.pi) % math.pi - 0.5 * math.pi)
    design = sensor_sensitivity(params, phi)
    norms = np.linalg.norm(design, axis=1)
    return OptimalityRuleCheck(
        phi=phi,
        best_sensor_angle=best,
        max_error_rad=float(error.max()),
        resolution_rad=step,
        peak_sensitivity=float(np.abs(sensitivity).max()),
        design_sensitivity=design,
        design_norm_range=(float(norms.min()), float(norms.max())),
    )


# -- transfer functions (Eq. 28) -----------------------------------------------------------


@dataclass(frozen=True)
class TransferMatrix:
    """The 2x2 transfer matrix ``G(s) = C (sI - A)^{-1} B`` from ``d = [M_x, M_y]`` to ``y``.

    Attributes
    ----------
    num : numpy.ndarray, shape (p, m, n + 1)
        Numerator of ``G[j, i]`` (output j, input i), highest power of ``s`` first.
    den : numpy.ndarray, shape (n + 1,)
        Common denominator ``det(sI - A)``, monic, highest power first.
    """

    num: np.ndarray
    den: np.ndarray

    def __call__(self, s) -> np.ndarray:
        """``G(s)`` at complex ``s`` (any shape), shape ``s.shape + (p, m)``."""
        s = np.asarray(s, dtype=complex)
        powers = s[..., None] ** np.arange(self.den.size - 1, -1, -1)  # (..., n+1)
        numerator = np.einsum("...k,jik->...ji", powers, self.num)
        return numerator / (powers @ self.den)[..., None, None]

    @property
    def dc_gain(self) -> np.ndarray:
        """``G(0) = -C A^{-1} B``, N per N m, shape (p, m)."""
        return self.num[..., -1] / self.den[-1]


def transfer_functions(params: DrumLike) -> TransferMatrix:
    """Transfer functions from the leak torque to the sensors (Eq. 28), for any geometry.

    Computed from ``(A, B, C)`` of Eq. 21-23 with ``scipy.signal.ss2tf``, one input at a
    time, so all four entries share the fourth-order denominator ``det(sI - A)``. For the
    decoupled layout of Eq. 24 each entry reduces to the second-order form of Eq. 28 after
    a pole-zero cancellation; :func:`second_order_form` gives those parameters directly.

    Parameters
    ----------
    params : DrumParams

    Returns
    -------
    TransferMatrix
        ``G[j, i](s) = Y_j(s) / D_i(s)``, with ``D_1 = M_x = -F_z R s_phi`` and
        ``D_2 = M_y = F_z R c_phi``.
    """
    from scipy.signal import ss2tf  # late: keeps scipy.signal off the import path of the kernel

    a, b, c = linear_model(params)
    d = np.zeros((c.shape[0], b.shape[1]))
    nums, den = [], None
    for i in range(b.shape[1]):
        num_i, den = ss2tf(a, b, c, d, input=i)
        nums.append(num_i)
    return TransferMatrix(num=np.stack(nums, axis=1), den=np.asarray(den, dtype=np.float64))


@dataclass(frozen=True)
class SecondOrderAxes:
    """Parameters of Eq. 28 for a drum whose theta and psi axes are decoupled.

    ``G[j, i](s) = (gain[j, i] / R) wn_i^2 / (s^2 + 2 zeta_i wn_i s + wn_i^2)``, where input
    ``i = 0`` is ``M_x`` (theta axis) and ``i = 1`` is ``M_y`` (psi axis).

    Attributes
    ----------
    wn : tuple of float
        ``(wn_1, wn_2)``, rad/s.
    zeta : tuple of float
        ``(zeta_1, zeta_2)``.
    gain : numpy.ndarray, shape (2, 2)
        Signed ``K`` of Eq. 28: newtons of sensor force per newton of ``F_z`` at steady state.
        The paper writes ``[[K1, -K2], [K1, K2]]`` for its layout; its Table I values are in
        prototype sensor units and are not comparable with these.
    lever_arm : float
        ``R``, m.
    """

    wn: tuple[float, float]
    zeta: tuple[float, float]
    gain: np.ndarray
    lever_arm: float

    def __call__(self, s) -> np.ndarray:
        """``G(s)`` of Eq. 28, shape ``s.shape + (2, 2)``."""
        s = np.asarray(s, dtype=complex)[..., None]
        wn, zeta = np.asarray(self.wn), np.asarray(self.zeta)
        modes = wn**2 / (s * s + 2.0 * zeta * wn * s + wn**2)  # (..., 2) per input axis
        return self.gain / self.lever_arm * modes[..., None, :]


def second_order_form(params: DrumLike, rtol: float = 1e-9) -> SecondOrderAxes:
    """Eq. 28: the two second-order axes of a decoupled drum (``K_sc = B_sc = 0``).

    With ``A_23 = A_24 = A_41 = A_42 = 0`` (Eq. 24 makes them vanish) the theta and psi
    axes are independent oscillators,

    .. math::

        w_{n,1}^2 = K_{ss}/I_{xx},\\quad 2\\zeta_1 w_{n,1} = (B_{ss} + c_\\theta)/I_{xx},\\quad
        w_{n,2}^2 = K_{cc}/I_{yy},\\quad 2\\zeta_2 w_{n,2} = (B_{cc} + c_\\psi)/I_{yy}

    and ``Y_j / D_1 = k r s_{a_j} / (I_xx (s^2 + ...))``, ``Y_j / D_2 = -k r c_{a_j} / (I_yy
    (s^2 + ...))``, so the steady-state gains per unit ``F_z`` (lever arm ``R``) are
    ``K_j1 = R k r s_{a_j} / K_ss`` and ``K_j2 = -R k r c_{a_j} / K_cc``.

    Raises
    ------
    ValueError
        If the layout couples the axes (``|K_sc|`` or ``|B_sc|`` not negligible).
    """
    if abs(params.k_sc) > rtol * (params.k_ss + params.k_cc) or abs(params.b_sc) > rtol * max(
        params.b_ss + params.b_cc, 1e-300
    ):
        raise ValueError(
            f"the spring layout couples theta and psi (K_sc={params.k_sc:.3g}, B_sc={params.b_sc:.3g}); "
            "Eq. 28 holds only for a decoupled drum: use transfer_functions()"
        )
    gain_kr = params.sensor_stiffness * params.sensor_radius
    lever = params.membrane_radius
    alpha_beta = np.asarray(params.sensor_angles_rad)
    gain = np.stack(
        [lever * gain_kr * np.sin(alpha_beta) / params.k_ss, -lever * gain_kr * np.cos(alpha_beta) / params.k_cc],
        axis=1,
    )
    return SecondOrderAxes(wn=params.natural_frequencies, zeta=params.damping_ratios, gain=gain, lever_arm=lever)
