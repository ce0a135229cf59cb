"""Contact forces between the membrane and the pipe wall: leaks (Eq. 1-2), joints, deposits.

Everything here beyond Eq. 1-2 is a modelling choice of leakgym (see ``docs/physics.md``).
The functions are plain arithmetic on NumPy ufuncs, so they work on arrays and, compiled by
``kernel.py``, on scalars inside the integrator.

A feature at axial position ``x_f`` is seen by a membrane whose contact band is centred at
the robot position ``s`` and has axial length ``l_c``. Each feature's tangential force is

.. math:: F_z = \\operatorname{tanh}(v / v_\\epsilon)\\, \\mu\\, \\eta(v)\\, F_n(s - x_f)

signed against the direction of travel (Eq. 2 with Coulomb friction, smoothed at v = 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from .exact import power

# Feature kinds in the scenario table.
FEATURE_NONE = 0
FEATURE_LEAK = 1
FEATURE_JOINT = 2
FEATURE_DEPOSIT = 3

# Columns of a feature row.
COL_KIND = 0
COL_POSITION = 1  # axial centre, m
COL_SIN_PHI = 2
COL_COS_PHI = 3
COL_SIZE = 4  # leak: hole diameter, m; joint/deposit: axial length of the bump, m
COL_LOAD = 5  # leak: line pressure, Pa; joint/deposit: peak normal force, N
COL_REACH = 6  # half-width beyond which the feature exerts no force, m
COL_PHI = 7
FEATURE_COLUMNS = 8


@register_jitable
def circle_cumulative_area(u, radius):
    """Area of a disc of ``radius`` on the side ``x <= u`` of a chord, m^2.

    .. math:: G(u) = a^2 \\left(t \\sqrt{1 - t^2} + \\arcsin t + \\pi / 2\\right),
              \\quad t = \\operatorname{clip}(u / a, -1, 1)
    """
    t = np.minimum(np.maximum(u / radius, -1.0), 1.0)
    return radius * radius * (t * np.sqrt(1.0 - t * t) + np.arcsin(t) + 0.5 * np.pi)


@register_jitable
def covered_hole_area(offset, diameter, band_length):
    """Part of a circular hole under the membrane's contact band (``A_covered`` of Eq. 1), m^2.

    ``offset = s - x_leak`` is the band centre relative to the hole centre.
    """
    radius = 0.5 * diameter
    half = 0.5 * band_length
    return circle_cumulative_area(half - offset, radius) - circle_cumulative_area(-half - offset, radius)


@register_jitable
def seal_efficiency(speed, diameter, seal_speed_ref, seal_diameter_ref):
    """Fraction of the leak's suction that seals onto the membrane (modelling choice).

    .. math:: \\eta = 1 / (1 + (|v| / v_s)^2), \\quad v_s = v_{s,ref}\\, d / d_{ref}

    Small holes lose their seal first as speed rises, so slowing down buys signal.
    """
    ratio = np.abs(speed) * seal_diameter_ref / (seal_speed_ref * diameter)
    return 1.0 / (1.0 + ratio * ratio)


@register_jitable
def leak_normal_force(
    offset, speed, diameter, pressure, band_length, approach_gain, approach_length, seal_speed_ref, seal_diameter_ref
):
    """Normal force of a leak on the membrane, ``F = dp A_covered`` (Eq. 1), N.

    Before contact (Fig. 1 a-b) the hole already pulls on the approaching membrane; that
    suction acts on the part of the hole the band has not reached yet, at ``approach_gain``
    times its full strength, decaying with the gap over ``approach_length`` (a modelling
    choice; set ``approach_gain = 0`` to remove it).
    """
    return (
        pressure
        * leak_suction_area(offset, speed, diameter, band_length, approach_gain, approach_length)
        * seal_efficiency(speed, diameter, seal_speed_ref, seal_diameter_ref)
    )


@register_jitable
def leak_suction_area(offset, speed, diameter, band_length, approach_gain, approach_length):
    """Effective area on which the line pressure pulls the membrane (covered part plus the
    approach suction of ``leak_normal_force``), m^2; ``F = dp * area * eta``."""
    area = covered_hole_area(offset, diameter, band_length)
    radius = 0.5 * diameter
    half = 0.5 * band_length
    # Distance of the hole centre ahead of the band centre, along the direction of travel.
    ahead = (1.0 - 2.0 * (speed >= 0.0)) * offset
    # The part of the hole not yet reached by the band's leading edge, so the force stays
    # continuous: it hands over smoothly to the covered area as contact begins.
    unreached = 0.25 * np.pi * diameter * diameter - circle_cumulative_area(half - ahead, radius)
    gap = np.maximum(ahead - half - radius, 0.0)
    approach = approach_gain * unreached * np.exp(-gap / approach_length)
    return area + approach


@register_jitable
def dwell_seal_efficiency(speed, diameter, pressure, time_constant_ref, pressure_ref, exponent):
    """Seal efficiency from the dwell time of the hole under the membrane (v1).

    The membrane closes onto the hole as a first-order process with time constant
    ``tau_m = tau_ref (p_ref / dp)^n`` (a larger pressure difference pulls it in faster),
    and the hole stays under it for ``t_d = d / |v|``:

    .. math:: \\eta = 1 - \\exp(-t_d / \\tau_m), \\qquad \\eta = 1 \\text{ at rest}
    """
    tau = time_constant_ref * power(pressure_ref / max(pressure, 1e-9), exponent)
    travel = abs(speed) * tau
    if travel <= 0.0:
        return 1.0
    return 1.0 - math.exp(-diameter / travel)


@register_jitable
def presliding_update(state, speed, dt, presliding_length):
    """Advance the Dahl presliding state ``q`` (the friction sign) over ``dt`` at ``speed``.

    ``dq/dt = (v - |v| q) / l_p`` integrated exactly for constant ``v``:
    ``q <- s + (q - s) exp(-|v| dt / l_p)``, ``s = sign(v)``. At rest ``q`` is frozen, so
    the friction force (and the drum's deflection) is held.
    """
    return presliding_step(state, speed, presliding_decay(speed, dt, presliding_length))


@register_jitable
def presliding_decay(speed, dt, presliding_length):
    """``exp(-|v| dt / l_p)``, the factor of ``presliding_update`` (a function of the speed
    alone, so a kernel may keep it while the speed does not change)."""
    return math.exp(-abs(speed) * dt / presliding_length)


@register_jitable
def presliding_step(state, speed, decay):
    """``presliding_update`` given its ``presliding_decay``."""
    if speed == 0.0:
        return state
    target = 1.0 if speed > 0.0 else -1.0
    return target + (state - target) * decay


@register_jitable
def bump_normal_force(offset, length, peak_force, band_length):
    """Normal force of a wall bump (joint bead or deposit) under the band, N.

    A raised-cosine profile of total axial width ``length + band_length`` (C1-smooth).
    """
    half = 0.5 * (length + band_length)
    x = np.minimum(np.abs(offset) / half, 1.0)
    return peak_force * 0.5 * (1.0 + np.cos(np.pi * x))


@register_jitable
def friction_sign(speed, smoothing_speed):
    """Smoothed sign of the velocity, ``tanh(v / v_eps)``: friction opposes travel."""
    return np.tanh(speed / smoothing_speed)


def _reaches(size, band_length, approach_length):
    """``(bump, leak)`` reach: half the feature plus the band, and for a leak the approach
    tail cut at 8 lengths beyond it (scalars or arrays alike)."""
    bump = 0.5 * (size + band_length)
    return bump, bump + 8.0 * approach_length


def feature_reach(kind, size, band_length, approach_length):
    """Half-width beyond which a feature exerts no force (leak approach tail cut at 8 lengths)."""
    bump, leak = _reaches(size, band_length, approach_length)
    return np.where(kind == FEATURE_LEAK, leak, bump)


def feature_reach_scalar(kind: int, size: float, band_length: float, approach_length: float) -> float:
    """:func:`feature_reach` of one feature, in Python floats (the same IEEE operations)."""
    bump, leak = _reaches(size, band_length, approach_length)
    return leak if kind == FEATURE_LEAK else bump
