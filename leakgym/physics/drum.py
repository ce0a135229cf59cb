"""The nonlinear drum model (paper Eq. 3-13): equations of motion and sensor outputs.

The per-point functions (``drum_acceleration``, ``sensor_pair``) are plain arithmetic on
NumPy ufuncs, so one definition serves both NumPy arrays (the public batched API below)
and scalars inside the compiled kernel (``kernel.py`` jit-compiles these same functions).

Closed-form spring sums
-----------------------
With ``p'_K = r (cos k, sin k, 0)`` (Eq. 4) and ``R = Ry(psi) Rx(theta)`` (Eq. 3), Eq. 5-6
give every point's coordinates as

.. math::

    x_K = r (U c_\\kappa + V s_\\kappa),\\quad y_K = r\\, c_\\theta s_\\kappa,\\quad
    z_K = r (W s_\\kappa + X c_\\kappa),\\quad \\dot z_K = r (P s_\\kappa + Q c_\\kappa)

with ``U = c_psi``, ``V = s_psi s_theta``, ``W = c_psi s_theta``, ``X = -s_psi``,
``P = c_psi c_theta thetadot - s_psi s_theta psidot`` and ``Q = -c_psi psidot``. The
spring torques ``M_kx = k z y`` (Eq. 8) and ``M_ky = -k z x`` (Eq. 9) and the dashpot torques
``M_bx = b zdot y`` (Eq. 10) and ``M_by = -b zdot x`` (Eq. 11) then sum exactly to

.. math::

    \\sum M_{kx} = c_\\theta (W K_{ss} + X K_{sc}),\\quad
    \\sum M_{ky} = -(W V K_{ss} + (W U + X V) K_{sc} + X U K_{cc})

and likewise for the dashpots with ``(P, Q)`` and ``B_..``. This is the same nonlinear model
as the per-spring sum of Eq. 12, with far fewer operations per step.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from .drum_params import LumpedDrum, as_lumped


@register_jitable
def drum_acceleration(
    theta,
    theta_dot,
    psi,
    psi_dot,
    torque_x,
    torque_y,
    k_ss,
    k_sc,
    k_cc,
    b_ss,
    b_sc,
    b_cc,
    inertia_xx,
    inertia_yy,
    c_theta,
    c_psi,
):
    """Angular accelerations ``(theta_ddot, psi_ddot)`` of the drum (Eq. 12).

    .. math::

        I_{xx} \\ddot\\theta = M_x - \\sum_i (M_{b,x} + M_{k,x}) - c_\\theta \\dot\\theta,
        \\qquad
        I_{yy} \\ddot\\psi = M_y - \\sum_i (M_{b,y} + M_{k,y}) - c_\\psi \\dot\\psi

    ``c_theta`` and ``c_psi`` are optional gimbal bearing damping (beyond the paper).
    Works elementwise on floats or broadcastable arrays.
    """
    return drum_acceleration_trig(
        np.sin(theta),
        np.cos(theta),
        np.sin(psi),
        np.cos(psi),
        theta_dot,
        psi_dot,
        torque_x,
        torque_y,
        k_ss,
        k_sc,
        k_cc,
        b_ss,
        b_sc,
        b_cc,
        inertia_xx,
        inertia_yy,
        c_theta,
        c_psi,
    )


@register_jitable
def drum_acceleration_trig(
    st,
    ct,
    sp,
    cp,
    theta_dot,
    psi_dot,
    torque_x,
    torque_y,
    k_ss,
    k_sc,
    k_cc,
    b_ss,
    b_sc,
    b_cc,
    inertia_xx,
    inertia_yy,
    c_theta,
    c_psi,
):
    """``drum_acceleration`` given ``sin/cos`` of theta and psi (the integrator reuses them)."""
    net_x, net_y = drum_net_torque(
        st, ct, sp, cp, theta_dot, psi_dot, torque_x, torque_y, k_ss, k_sc, k_cc, b_ss, b_sc, b_cc, c_theta, c_psi
    )
    return net_x / inertia_xx, net_y / inertia_yy  # Eq. 12


@register_jitable(inline="always")  # inlined before LLVM runs: the robots-innermost loop must see no call
def drum_net_torque(
    st, ct, sp, cp, theta_dot, psi_dot, torque_x, torque_y, k_ss, k_sc, k_cc, b_ss, b_sc, b_cc, c_theta, c_psi
):
    """The right-hand sides of Eq. 12, N m: ``(I_xx theta_ddot, I_yy psi_ddot)``.

    .. math:: M_x - \\sum_i (M_{b,x} + M_{k,x}) - c_\\theta \\dot\\theta, \\qquad
              M_y - \\sum_i (M_{b,y} + M_{k,y}) - c_\\psi \\dot\\psi

    with the closed-form sums of the module docstring. ``drum_acceleration_trig`` divides
    them by the inertias; the robots-innermost kernel (``lanes.py``) multiplies by their
    reciprocals.
    """
    u, v, w, x = cp, sp * st, cp * st, -sp  # Eq. 5 coefficients of cos(kappa), sin(kappa)
    p = cp * ct * theta_dot - sp * st * psi_dot  # Eq. 6, coefficient of sin(kappa) in zdot
    q = -cp * psi_dot  # Eq. 6, coefficient of cos(kappa) in zdot
    spring_x = ct * (w * k_ss + x * k_sc)  # sum of Eq. 8
    spring_y = -(w * v * k_ss + (w * u + x * v) * k_sc + x * u * k_cc)  # sum of Eq. 9
    dash_x = ct * (p * b_ss + q * b_sc)  # sum of Eq. 10
    dash_y = -(p * v * b_ss + (p * u + q * v) * b_sc + q * u * b_cc)  # sum of Eq. 11
    return torque_x - spring_x - dash_x - c_theta * theta_dot, torque_y - spring_y - dash_y - c_psi * psi_dot


@register_jitable
def sensor_pair(theta, psi, gain1_sin, gain1_cos, gain2_sin, gain2_cos):
    """Noise-free spring forces behind sensors A and B (Eq. 13), N.

    .. math:: y_j = k r (c_\\psi s_\\theta s_{a_j} - s_\\psi c_{a_j})
    """
    return sensor_pair_trig(np.sin(theta), np.sin(psi), np.cos(psi), gain1_sin, gain1_cos, gain2_sin, gain2_cos)


@register_jitable
def sensor_pair_trig(st, sp, cp, gain1_sin, gain1_cos, gain2_sin, gain2_cos):
    """``sensor_pair`` given ``sin theta, sin psi, cos psi`` (the integrator reuses them)."""
    w = cp * st
    x = -sp
    return gain1_sin * w + gain1_cos * x, gain2_sin * w + gain2_cos * x


@register_jitable
def leak_torque(tangential_force, phi, lever_arm):
    """Torque ``(M_x, M_y)`` of a tangential force ``F_z`` at angle ``phi`` (Eq. 7), N m.

    .. math:: M_x = -F_z R \\sin\\phi,\\qquad M_y = F_z R \\cos\\phi
    """
    return leak_torque_trig(tangential_force, np.sin(phi), np.cos(phi), lever_arm)


@register_jitable
def leak_torque_trig(tangential_force, sin_phi, cos_phi, lever_arm):
    """``leak_torque`` given ``sin/cos`` of phi (the kernel keeps them per feature)."""
    return -tangential_force * lever_arm * sin_phi, tangential_force * lever_arm * cos_phi


def _check_batch(name: str, array, width: int) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must have shape (N, {width}), got {array.shape}")
    return array


def drum_derivatives(state, torque, params) -> np.ndarray:
    """Time derivative of the drum state (Eq. 12), batched.

    Parameters
    ----------
    state : array_like, shape (N, 4)
        ``[theta, theta_dot, psi, psi_dot]`` in rad and rad/s.
    torque : array_like, shape (N, 2)
        External torque ``[M_x, M_y]`` about G, N m (Eq. 7 for a leak).
    params : DrumParams or LumpedDrum
        One parameter set (broadcast) or a batch of N.

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        ``[theta_dot, theta_ddot, psi_dot, psi_ddot]``.
    """
    state = _check_batch("state", state, 4)
    torque = _check_batch("torque", torque, 2)
    if torque.shape[0] != state.shape[0]:
        raise ValueError(f"torque has {torque.shape[0]} rows but state has {state.shape[0]}")
    lumped = as_lumped(params)
    theta_ddot, psi_ddot = drum_acceleration(
        state[:, 0],
        state[:, 1],
        state[:, 2],
        state[:, 3],
        torque[:, 0],
        torque[:, 1],
        lumped.k_ss,
        lumped.k_sc,
        lumped.k_cc,
        lumped.b_ss,
        lumped.b_sc,
        lumped.b_cc,
        lumped.inertia_xx,
        lumped.inertia_yy,
        lumped.bearing_damping_theta,
        lumped.bearing_damping_psi,
    )
    return np.stack([state[:, 1], theta_ddot, state[:, 3], psi_ddot], axis=1)


def sensor_forces(state, params) -> np.ndarray:
    """Noise-free sensor outputs ``[y1, y2]`` of Eq. 13, shape (N, 2), in N."""
    state = _check_batch("state", state, 4)
    lumped: LumpedDrum = as_lumped(params)
    y1, y2 = sensor_pair(
        state[:, 0],
        state[:, 2],
        lumped.sensor1_sin_gain,
        lumped.sensor1_cos_gain,
        lumped.sensor2_sin_gain,
        lumped.sensor2_cos_gain,
    )
    return np.stack([y1, y2], axis=1)
