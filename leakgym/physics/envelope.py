"""The drum's mechanical envelope (v1): end stop, compression-only springs, membrane detachment.

Each is a torque or a factor added around the unchanged Eq. 3-13 core: the kernel adds the
torques to the external torque of Eq. 12 and scales the wall forces by the contact fraction.
All three are modelling choices of leakgym (``docs/physics.md``, "Envelope"). The functions
are plain arithmetic, so they run on NumPy scalars and, compiled, inside the kernel.

The tilt is measured in the gimbal angles, ``tilt = sqrt(theta^2 + psi^2)``; it equals the
angle between the drum's axis and the chassis' z axis to within ``tilt^3 / 12`` rad.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable


@register_jitable
def end_stop_torque(theta, theta_dot, psi, psi_dot, tilt_max, stiffness, damping):
    """Torque ``(M_x, M_y)`` of a one-sided stop at ``tilt_max`` (rad), N m.

    .. math:: M = -\\max(k_s (\\tau - \\tau_{max}) + c_s \\dot\\tau, 0)\\, (\\theta, \\psi) / \\tau,
              \\quad \\tau > \\tau_{max}

    The stop pushes back along the tilt and never pulls (contact damping is cut at zero).
    """
    tilt = math.sqrt(theta * theta + psi * psi)
    if tilt <= tilt_max:
        return 0.0, 0.0
    rate = (theta * theta_dot + psi * psi_dot) / tilt
    push = max(stiffness * (tilt - tilt_max) + damping * rate, 0.0)
    return -push * theta / tilt, -push * psi / tilt


@register_jitable
def slack_spring_torque(st, ct, sp, cp, preload, springs, n_springs, stiffness_scale):
    """Torque ``(M_x, M_y)`` that removes the force of every spring that has lifted off, N m.

    Spring ``i`` pushes with ``P + f_i`` (preload ``P``, Eq. 8-9's ``f_i = k_i z_i``); it
    cannot pull, so when ``P + f_i < 0`` the tared Eq. 8-9 force ``f_i`` is replaced by
    ``-P``. The difference ``e_i = -(P + f_i)`` acts at ``K_i`` (Eq. 5):

    .. math:: M_x \\mathrel{+}= -e_i y_{K_i}, \\qquad M_y \\mathrel{+}= e_i x_{K_i}

    ``springs`` holds rows ``(sin kappa, cos kappa, r, k)`` of the nominal layout and
    ``stiffness_scale`` this drum's stiffness relative to it. The parallel dashpots stay.
    """
    u, v, w, x = cp, sp * st, cp * st, -sp  # Eq. 5 coefficients
    mx = 0.0
    my = 0.0
    for i in range(n_springs):
        s_k, c_k, r, k = springs[4 * i], springs[4 * i + 1], springs[4 * i + 2], springs[4 * i + 3]
        force = stiffness_scale * k * r * (w * s_k + x * c_k)  # k z_K (Eq. 5, 8)
        excess = -(preload + force)
        if excess > 0.0:
            mx -= excess * r * ct * s_k  # y_K = r c_theta s_kappa
            my += excess * r * (u * c_k + v * s_k)  # x_K = r (U c_kappa + V s_kappa)
    return mx, my


@register_jitable
def contact_fraction(tilt, start, end):
    """Fraction of the membrane's wall contact left at ``tilt`` (rad): 1 up to ``start``,
    0 beyond ``end``, a C1 smoothstep in between, ``1 - x^2 (3 - 2 x)``."""
    if tilt <= start:
        return 1.0
    if tilt >= end:
        return 0.0
    x = (tilt - start) / (end - start)
    return 1.0 - x * x * (3.0 - 2.0 * x)
