"""How far sampled pipe sections push the drum: static tilt demand and the envelope's bound.

For a leak of diameter ``d`` at line pressure ``dp``, the largest normal force is the whole
hole under the membrane at rest (``eta = 1``), ``F = dp pi d^2 / 4`` (Eq. 1), the largest
tangential force ``mu F`` (Eq. 2; ``|sign| <= 1`` for both friction laws), and the static
tilt it demands of the springs, about the leak's axis ``e_phi`` (Eq. 7, 12 at rest),

.. math:: \\tau_{demand} = \\mu F R / K, \\qquad K = K_{ss} = K_{cc}

(the Eq. 24 layout; the tilt is small enough here that ``sin tau ~ tau`` to 0.1 %). With
``membrane_detach`` the wall force is scaled by the contact fraction ``f(tau)``, so the
static tilt solves ``K tau = mu F R f(tau)`` and never exceeds ``detach_end``. A joint's
bead under a leak at the joint adds at most ``mu F_bead (1 + c v_max)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import contact
from .envelope import contact_fraction
from ..simulator import SimulatorParams


@dataclass(frozen=True)
class SectionSample:
    """Every leak of ``n_sections`` sampled sections, as flat arrays (one entry per leak)."""

    n_sections: int
    diameter: np.ndarray  # m
    pressure: np.ndarray  # Pa
    mu: np.ndarray
    at_joint: np.ndarray  # bool: on a joint's bead
    bead_force: np.ndarray  # N, the bead's peak normal force where at a joint, else 0


def sample_leaks(params: SimulatorParams, n_sections: int, rng: np.random.Generator) -> SectionSample:
    """Draw ``n_sections`` scenarios with ``params.sample_scenario`` and collect their leaks."""
    d, p, mu, at, bead = [], [], [], [], []
    for _ in range(n_sections):
        sc = params.sample_scenario(rng)
        rows = sc.features
        joints = rows[rows[:, contact.COL_KIND] == contact.FEATURE_JOINT]
        m = params.contact.friction_coefficient if sc.section is None else float(sc.section[0])
        for leak in sc.leaks:
            d.append(leak[contact.COL_SIZE])
            p.append(leak[contact.COL_LOAD])
            mu.append(m)
            gap = np.abs(joints[:, contact.COL_POSITION] - leak[contact.COL_POSITION]) if joints.size else np.zeros(0)
            on = bool(gap.size and gap.min() <= 0.5 * joints[int(np.argmin(gap)), contact.COL_SIZE])
            at.append(on)
            bead.append(float(joints[int(np.argmin(gap)), contact.COL_LOAD]) if on else 0.0)
    return SectionSample(
        n_sections, np.asarray(d), np.asarray(p), np.asarray(mu), np.asarray(at, bool), np.asarray(bead)
    )


def static_tilt_demand(params: SimulatorParams, sample: SectionSample) -> np.ndarray:
    """Static tilt (rad) the leaks would demand of linear two-way springs, no envelope."""
    drum, c = params.drum, params.contact
    stiffness = min(drum.k_ss, drum.k_cc)
    force = sample.pressure * math.pi * sample.diameter**2 / 4.0
    bead = sample.bead_force * (1.0 + c.bump_impact_per_speed * params.robot.max_speed)
    return sample.mu * (force + bead) * drum.membrane_radius / stiffness


def static_tilt(params: SimulatorParams, demand: np.ndarray) -> np.ndarray:
    """Static tilt (rad) with the envelope: the root of ``K tau = K tau_demand f(tau)``
    (bisection; ``f = 1`` without ``membrane_detach``), capped by the end stop's angle plus
    the stop's static give ``(K tau_demand - K tau_stop) / k_stop``."""
    c = params.contact
    stiffness = min(params.drum.k_ss, params.drum.k_cc)
    if c.membrane_detach:
        lo, hi = np.zeros_like(demand), np.minimum(demand, math.radians(c.detach_end_deg))
        start, end = math.radians(c.detach_start_deg), math.radians(c.detach_end_deg)
        fraction = np.vectorize(contact_fraction)
        for _ in range(60):  # g(tau) = tau - demand f(tau) is increasing: bisection converges
            mid = 0.5 * (lo + hi)
            below = mid < demand * fraction(mid, start, end)
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        tilt = 0.5 * (lo + hi)
    else:
        tilt = demand.copy()
    if c.end_stop:
        stop = math.radians(c.end_stop_tilt_deg)
        over = tilt > stop
        tilt[over] = stop + stiffness * (tilt[over] - stop) / (stiffness + c.end_stop_stiffness)
    return tilt


def sensor_force_at(params: SimulatorParams, tilt: np.ndarray) -> np.ndarray:
    """Largest Eq. 13 spring force (N) at a sensor for a drum tilted by ``tilt`` about the
    worst axis: ``k r sin(tilt)``."""
    drum = params.drum
    return drum.sensor_stiffness * drum.sensor_radius * np.sin(tilt)
