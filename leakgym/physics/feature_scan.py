"""The wall features as the kernel sees them: which rows are near the robot, and their forces.

Each detector's feature table (``contact.COL_*`` columns, kind 0 after the last row) is
scanned once per sensor sample for the rows that can act during it (``candidate_range``);
the RK4 stages then sum the forces of those rows only (``feature_forces``: Eq. 2 with
Coulomb friction, and the torque of Eq. 7 per unit lever arm). Compiled with numba, called
from ``kernel.py``.
"""

from __future__ import annotations

import numba

from . import contact
from . import model_params as mp
from .contact import bump_normal_force, dwell_seal_efficiency, leak_normal_force, leak_suction_area
from .drum import leak_torque_trig

_jit = numba.njit(cache=True)


@_jit
def feature_forces(features, first, last, position, speed, sign, mu, seal_time, model):
    """Tangential forces of one detector's features ``first..last-1``: ``(leak F_z, other
    F_z, M_x / R, M_y / R)``, with ``M`` from Eq. 7.

    ``sign`` is the friction sign (``tanh(v / v_eps)`` or the Dahl state), ``mu`` the
    section's Coulomb coefficient and ``seal_time`` its membrane time constant at the
    reference pressure (dwell seal model only).
    """
    leak_fz = 0.0
    other_fz = 0.0
    arm_x = 0.0
    arm_y = 0.0
    for f in range(first, last):
        offset = position - features[f, contact.COL_POSITION]
        if abs(offset) >= features[f, contact.COL_REACH]:
            continue
        if features[f, contact.COL_KIND] == contact.FEATURE_LEAK:
            diameter, pressure = features[f, contact.COL_SIZE], features[f, contact.COL_LOAD]
            if model[mp.M_SEAL_DWELL] > 0.0:
                normal = (
                    pressure
                    * leak_suction_area(
                        offset,
                        speed,
                        diameter,
                        model[mp.M_BAND],
                        model[mp.M_APPROACH_GAIN],
                        model[mp.M_APPROACH_LENGTH],
                    )
                    * dwell_seal_efficiency(
                        speed, diameter, pressure, seal_time, model[mp.M_SEAL_P_REF], model[mp.M_SEAL_P_EXP]
                    )
                )
            else:
                normal = leak_normal_force(
                    offset,
                    speed,
                    diameter,
                    pressure,
                    model[mp.M_BAND],
                    model[mp.M_APPROACH_GAIN],
                    model[mp.M_APPROACH_LENGTH],
                    model[mp.M_SEAL_SPEED],
                    model[mp.M_SEAL_DIAMETER],
                )
            fz = sign * mu * normal  # Eq. 2 with Coulomb friction
            leak_fz += fz
        else:
            normal = bump_normal_force(
                offset, features[f, contact.COL_SIZE], features[f, contact.COL_LOAD], model[mp.M_BAND]
            )
            fz = sign * mu * normal * (1.0 + model[mp.M_BUMP_IMPACT] * abs(speed))
            other_fz += fz
        # Eq. 7 per unit lever arm; the caller scales the sum by R once.
        mx, my = leak_torque_trig(fz, features[f, contact.COL_SIN_PHI], features[f, contact.COL_COS_PHI], 1.0)
        arm_x += mx
        arm_y += my
    return leak_fz, other_fz, arm_x, arm_y


@_jit
def feature_summary(features):
    """``(count, largest reach, sorted)`` of one detector's feature table: the rows before
    the first of kind 0, the largest ``COL_REACH`` among them, and whether their positions
    are non-decreasing (as ``sample_scenario`` writes them)."""
    count = features.shape[0]
    reach = 0.0
    ordered = True
    for f in range(features.shape[0]):
        if features[f, contact.COL_KIND] == contact.FEATURE_NONE:
            count = f
            break
        reach = max(reach, features[f, contact.COL_REACH])
        if f > 0 and features[f, contact.COL_POSITION] < features[f - 1, contact.COL_POSITION]:
            ordered = False
    return count, reach, ordered


@_jit
def candidate_range(features, position, margin, count, reach, ordered, hint=-1):
    """Index range of the features that can act within ``margin`` of ``position``; the scan
    per sample keeps the per-stage work to the few nearby rows. Returns ``(first, last,
    start)``, ``start`` being the hint for the next position.

    ``count, reach, ordered`` are ``feature_summary(features)``. On position-sorted rows
    only those within ``reach + margin`` of ``position`` can qualify: the scan starts at the
    first row with ``position - x_f < reach + margin`` and stops at the first one beyond, so
    the cost does not grow with the length of the table; unsorted rows are all scanned. That
    first row is found by bisection, or, given the previous position's ``start`` as ``hint``
    (the robot moves a millimetre or so per sample), by stepping from it: the same row, with
    no unpredictable branches.
    """
    first = features.shape[0]
    last = 0
    start = 0
    bound = reach + margin
    if ordered:
        if hint < 0:
            hi = count
            while start < hi:  # first row with position - x_f < reach + margin
                mid = (start + hi) // 2
                if position - features[mid, contact.COL_POSITION] >= bound:
                    start = mid + 1
                else:
                    hi = mid
        else:
            start = min(hint, count)
            while start > 0 and position - features[start - 1, contact.COL_POSITION] < bound:
                start -= 1
            while start < count and position - features[start, contact.COL_POSITION] >= bound:
                start += 1
    for f in range(start, count):
        if ordered and features[f, contact.COL_POSITION] - position >= bound:
            break
        if abs(position - features[f, contact.COL_POSITION]) < features[f, contact.COL_REACH] + margin:
            first = min(first, f)
            last = f + 1
    return first, max(first, last), start
