"""The robots-innermost kernel (v4): the drum's RK4 vectorised across robots, the rest per robot.

``kernel.py`` runs each robot's whole control step in turn, one dependency chain at a time.
Here a control step runs in three passes over a block of robots:

1. **drive** (per robot, scalar): everything that does not depend on the drum. The speed
   loop, the friction sign, the noise torques and the wall features' torque per unit lever
   arm at each RK4 stage position (Eq. 7) are functions of the robot's motion only, so they
   are computed for the whole step first, with the functions it shares with ``kernel.py``
   (``_kernel_common.py``); the block's ziggurat normals come first, their first draw vectorised (``lane_normals.py``).
2. **drum** (robots innermost): Eq. 12 by RK4, one substep for every robot of the block in a
   loop that LLVM vectorises (four robots per AVX2 instruction). The loop has no calls and
   no branches: Eq. 12's inertias are applied as reciprocals, the stage sines and cosines
   come from angle addition (Taylor series by multiplication), and they are anchored to libm
   every ``ANCHOR_SAMPLES`` samples of the robot's own counter. A robot whose substep could
   touch the envelope (end stop, lifted springs, membrane detachment) or take a large angle
   step is flagged, and its substep is computed again by the full scalar path.
3. **sensors** (per robot, scalar): Eq. 13, drift, white noise and the FSR model, and the
   wall forces' truth scaled by the contact fraction.

The physics is ``kernel.py``'s (the same functions of ``drum.py``, ``contact.py``,
``noise.py`` and ``envelope.py``); only the rounding differs, so this is a new environment
version. Each robot's arithmetic does not depend on its block, its lane or the thread
count: results are bit-identical between a single env and any sub-env of a vector env.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import drum_params as dp
from . import model_params as mp
from ._kernel_common import (
    REACH_SLACK,
    SHIFT_MAX,
    add_stop_and_springs,
    call_normals,
    contact_sign,
    noise_factors,
    noise_torques_at,
    read_sensor,
    slack_bounds,
    wall_fraction,
)
from .borrow import borrowed
from .contact import presliding_decay, presliding_step
from .drum import drum_net_torque, sensor_pair_trig
from .envelope import contact_fraction
from .feature_scan import candidate_range, feature_forces, feature_summary
from .kernel_columns import (
    K_POSITION,
    K_SPEED,
    N_DRIFT,
    N_WHITE,
    R_DRIFT_1,
    R_DRIFT_2,
    R_FORCE_1,
    R_FORCE_2,
    R_HYST_1,
    R_HYST_2,
    R_POSITION,
    R_PRESLIDE,
    R_ROUGH_X,
    R_ROUGH_Y,
    R_SPEED,
    R_VIB_PHASE,
    T_LEAK_FZ,
    T_OTHER_FZ,
)
from .lane_normals import BLOCK_ROBOTS, block_normal_index
from .lane_normals import block_normals as draw_block_normals
from .noise import fsr_calibration

_jit = numba.njit(cache=True)
_inline = numba.njit(cache=True, inline="always")

# The stage sines and cosines are re-anchored to libm when the robot's sample counter is a
# multiple of this: 20 angle additions drift by a few 1e-16 each, far below the noise.
ANCHOR_SAMPLES = 20
# Reciprocals of the Taylor denominators of sin d and cos d (computed, so exact to rounding).
_R6, _R20, _R42, _R72 = 1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 72.0
_R12, _R30, _R56, _R90 = 1.0 / 12.0, 1.0 / 30.0, 1.0 / 56.0, 1.0 / 90.0
_SIXTH = 1.0 / 6.0
# A flagged tilt is checked within this relative slack of its squared threshold, far above
# the roundings of ``sqrt(th^2 + ps^2)``, so no robot that needs the full path skips it.
_TILT_SLACK = 1.0 - 1e-9
# Rows of a block's work array ``work[row * BLOCK_ROBOTS + b]``: the angle state (sin/cos
# carried with it), the next substep's state, the full-path flag and the drum table.
(W_TH, W_THD, W_PS, W_PSD, W_ST, W_CT, W_SP, W_CP) = range(8)
W_NEXT = 8  # W_NEXT + W_TH ... W_NEXT + W_CP
W_FLAG = 16
(
    W_K_SS,
    W_K_SC,
    W_K_CC,
    W_B_SS,
    W_B_SC,
    W_B_CC,
    W_RXX,
    W_RYY,
    W_C_TH,
    W_C_PS,
    W_LEVER,
    W_SLACK_SCALE,
    W_SLACK_REACH,
) = range(17, 30)
WORK_ROWS = 30
# Rows per substep of a block's drive array ``drive[(t * DRIVE_ROWS + row) * BLOCK_ROBOTS + b]``:
# the features' torque per unit lever arm at the three RK4 stage positions, and the noise torque.
(V_ARM0_X, V_ARM0_Y, V_ARM1_X, V_ARM1_Y, V_ARM2_X, V_ARM2_Y, V_NOISE_X, V_NOISE_Y) = range(8)
DRIVE_ROWS = 8


@_inline
def shifted_fast(s, c, d):
    """``(sin(a + d), cos(a + d))`` from ``s = sin a``, ``c = cos a`` by angle addition, with
    the Taylor series of ``sin d`` and ``cos d`` to ``d^10`` evaluated by multiplications
    (exact to rounding for ``|d| < SHIFT_MAX``)."""
    d2 = d * d
    sd = d * (1.0 - d2 * _R6 * (1.0 - d2 * _R20 * (1.0 - d2 * _R42 * (1.0 - d2 * _R72))))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * _R12 * (1.0 - d2 * _R30 * (1.0 - d2 * _R56 * (1.0 - d2 * _R90))))
    return s * cd + c * sd, c * cd - s * sd


@_inline
def _shifted_any(angle, s, c, d):
    """``shifted_fast``, or libm for steps of ``SHIFT_MAX`` and more (the full path only)."""
    if abs(d) >= SHIFT_MAX:
        return math.sin(angle + d), math.cos(angle + d)
    return shifted_fast(s, c, d)


@_inline
def _w(row, b):
    """Index of robot ``b``'s ``row`` in a block's work array (unsigned: numba then adds no
    negative-index wraparound, which would hide the index's stride from LLVM's vectoriser)."""
    return np.uint64(row * BLOCK_ROBOTS + b)


@_inline
def _v(t, row, b):
    """Index of robot ``b``'s ``row`` at substep ``t`` in a block's drive array (unsigned)."""
    return np.uint64((t * DRIVE_ROWS + row) * BLOCK_ROBOTS + b)


@_inline
def _acceleration(st, ct, sp, cp, thd, psd, tx, ty, work, b):
    """Eq. 12 for robot ``b`` of the block: the net torques times the reciprocal inertias."""
    net_x, net_y = drum_net_torque(
        st,
        ct,
        sp,
        cp,
        thd,
        psd,
        tx,
        ty,
        work[_w(W_K_SS, b)],
        work[_w(W_K_SC, b)],
        work[_w(W_K_CC, b)],
        work[_w(W_B_SS, b)],
        work[_w(W_B_SC, b)],
        work[_w(W_B_CC, b)],
        work[_w(W_C_TH, b)],
        work[_w(W_C_PS, b)],
    )
    return net_x * work[_w(W_RXX, b)], net_y * work[_w(W_RYY, b)]


@_inline
def _envelope_torque(arm_x, arm_y, lever, noise_x, noise_y, th, thd, ps, psd, st, ct, sp, cp, model, scale, reach):
    """The external torque of Eq. 12 at one stage with the envelope: noise, the features'
    torque scaled by the wall contact left (Eq. 7), the end stop and the lifted springs."""
    fraction = 1.0
    tilt = math.sqrt(th * th + ps * ps)
    if model[mp.M_DETACH] > 0.0:
        fraction = contact_fraction(tilt, model[mp.M_DETACH_START], model[mp.M_DETACH_END])
    tx = noise_x + lever * (arm_x * fraction)
    ty = noise_y + lever * (arm_y * fraction)
    return add_stop_and_springs(tx, ty, tilt, th, thd, ps, psd, st, ct, sp, cp, model, scale, reach)


@_jit
def _full_substep(work, drive, t, b, h, model):
    """One RK4 substep of robot ``b`` with every envelope torque at its stage state (the path
    of flagged robots), from the state rows into the ``W_NEXT`` rows. (No ``borrowed`` views
    here: with them, numba 0.68 dropped this function's stores to ``work``.)"""
    th, thd, ps, psd = work[_w(W_TH, b)], work[_w(W_THD, b)], work[_w(W_PS, b)], work[_w(W_PSD, b)]
    st, ct, sp, cp = work[_w(W_ST, b)], work[_w(W_CT, b)], work[_w(W_SP, b)], work[_w(W_CP, b)]
    nx, ny = drive[_v(t, V_NOISE_X, b)], drive[_v(t, V_NOISE_Y, b)]
    lever, scale, reach = work[_w(W_LEVER, b)], work[_w(W_SLACK_SCALE, b)], work[_w(W_SLACK_REACH, b)]
    tx, ty = _envelope_torque(
        drive[_v(t, V_ARM0_X, b)],
        drive[_v(t, V_ARM0_Y, b)],
        lever,
        nx,
        ny,
        th,
        thd,
        ps,
        psd,
        st,
        ct,
        sp,
        cp,
        model,
        scale,
        reach,
    )
    k1a, k1b = _acceleration(st, ct, sp, cp, thd, psd, tx, ty, work, b)
    th2, thd2, ps2, psd2 = th + 0.5 * h * thd, thd + 0.5 * h * k1a, ps + 0.5 * h * psd, psd + 0.5 * h * k1b
    st2, ct2 = _shifted_any(th, st, ct, 0.5 * h * thd)
    sp2, cp2 = _shifted_any(ps, sp, cp, 0.5 * h * psd)
    arm1_x, arm1_y = drive[_v(t, V_ARM1_X, b)], drive[_v(t, V_ARM1_Y, b)]
    tx, ty = _envelope_torque(
        arm1_x, arm1_y, lever, nx, ny, th2, thd2, ps2, psd2, st2, ct2, sp2, cp2, model, scale, reach
    )
    k2a, k2b = _acceleration(st2, ct2, sp2, cp2, thd2, psd2, tx, ty, work, b)
    th3, thd3, ps3, psd3 = th + 0.5 * h * thd2, thd + 0.5 * h * k2a, ps + 0.5 * h * psd2, psd + 0.5 * h * k2b
    st3, ct3 = _shifted_any(th, st, ct, 0.5 * h * thd2)
    sp3, cp3 = _shifted_any(ps, sp, cp, 0.5 * h * psd2)
    tx, ty = _envelope_torque(
        arm1_x, arm1_y, lever, nx, ny, th3, thd3, ps3, psd3, st3, ct3, sp3, cp3, model, scale, reach
    )
    k3a, k3b = _acceleration(st3, ct3, sp3, cp3, thd3, psd3, tx, ty, work, b)
    th4, thd4, ps4, psd4 = th + h * thd3, thd + h * k3a, ps + h * psd3, psd + h * k3b
    st4, ct4 = _shifted_any(th, st, ct, h * thd3)
    sp4, cp4 = _shifted_any(ps, sp, cp, h * psd3)
    tx, ty = _envelope_torque(
        drive[_v(t, V_ARM2_X, b)],
        drive[_v(t, V_ARM2_Y, b)],
        lever,
        nx,
        ny,
        th4,
        thd4,
        ps4,
        psd4,
        st4,
        ct4,
        sp4,
        cp4,
        model,
        scale,
        reach,
    )
    k4a, k4b = _acceleration(st4, ct4, sp4, cp4, thd4, psd4, tx, ty, work, b)
    dth = h * (thd + h * (k1a + k2a + k3a) * _SIXTH)
    dps = h * (psd + h * (k1b + k2b + k3b) * _SIXTH)
    work[_w(W_NEXT + W_TH, b)], work[_w(W_NEXT + W_PS, b)] = th + dth, ps + dps
    work[_w(W_NEXT + W_THD, b)] = thd + h * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) * _SIXTH
    work[_w(W_NEXT + W_PSD, b)] = psd + h * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) * _SIXTH
    work[_w(W_NEXT + W_ST, b)], work[_w(W_NEXT + W_CT, b)] = _shifted_any(th, st, ct, dth)
    work[_w(W_NEXT + W_SP, b)], work[_w(W_NEXT + W_CP, b)] = _shifted_any(ps, sp, cp, dps)


@_jit
def _drum_substeps(work, drive, t, n, h, tilt2_max, preload, slack_on):
    """One RK4 substep for robots ``0..n-1`` of the block, vectorised: no envelope torque and
    no libm, from the state rows into the ``W_NEXT`` rows. ``W_FLAG`` marks (with 1) the
    robots whose substep needs ``_full_substep``: a stage tilt beyond ``sqrt(tilt2_max)``
    (end stop, detachment), a spring that may lift (``slack_on``, ``preload``), or a step of
    ``SHIFT_MAX`` or more."""
    for b in range(n):
        th, thd, ps, psd = work[_w(W_TH, b)], work[_w(W_THD, b)], work[_w(W_PS, b)], work[_w(W_PSD, b)]
        st, ct, sp, cp = work[_w(W_ST, b)], work[_w(W_CT, b)], work[_w(W_SP, b)], work[_w(W_CP, b)]
        nx, ny, lever = drive[_v(t, V_NOISE_X, b)], drive[_v(t, V_NOISE_Y, b)], work[_w(W_LEVER, b)]
        tx, ty = nx + lever * drive[_v(t, V_ARM0_X, b)], ny + lever * drive[_v(t, V_ARM0_Y, b)]
        k1a, k1b = _acceleration(st, ct, sp, cp, thd, psd, tx, ty, work, b)
        d1, e1 = 0.5 * h * thd, 0.5 * h * psd
        st2, ct2 = shifted_fast(st, ct, d1)
        sp2, cp2 = shifted_fast(sp, cp, e1)
        thd2, psd2 = thd + 0.5 * h * k1a, psd + 0.5 * h * k1b
        tx, ty = nx + lever * drive[_v(t, V_ARM1_X, b)], ny + lever * drive[_v(t, V_ARM1_Y, b)]
        k2a, k2b = _acceleration(st2, ct2, sp2, cp2, thd2, psd2, tx, ty, work, b)
        d2, e2 = 0.5 * h * thd2, 0.5 * h * psd2
        st3, ct3 = shifted_fast(st, ct, d2)
        sp3, cp3 = shifted_fast(sp, cp, e2)
        thd3, psd3 = thd + 0.5 * h * k2a, psd + 0.5 * h * k2b
        k3a, k3b = _acceleration(st3, ct3, sp3, cp3, thd3, psd3, tx, ty, work, b)  # stage 2's position and torque
        d3, e3 = h * thd3, h * psd3
        st4, ct4 = shifted_fast(st, ct, d3)
        sp4, cp4 = shifted_fast(sp, cp, e3)
        thd4, psd4 = thd + h * k3a, psd + h * k3b
        tx, ty = nx + lever * drive[_v(t, V_ARM2_X, b)], ny + lever * drive[_v(t, V_ARM2_Y, b)]
        k4a, k4b = _acceleration(st4, ct4, sp4, cp4, thd4, psd4, tx, ty, work, b)
        dth = h * (thd + h * (k1a + k2a + k3a) * _SIXTH)
        dps = h * (psd + h * (k1b + k2b + k3b) * _SIXTH)
        step = max(
            max(max(abs(d1), abs(e1)), max(abs(d2), abs(e2))), max(max(abs(d3), abs(e3)), max(abs(dth), abs(dps)))
        )
        tilt2 = max(
            max(th * th + ps * ps, (th + d1) * (th + d1) + (ps + e1) * (ps + e1)),
            max((th + d2) * (th + d2) + (ps + e2) * (ps + e2), (th + d3) * (th + d3) + (ps + e3) * (ps + e3)),
        )
        reach = work[_w(W_SLACK_REACH, b)] * REACH_SLACK
        lift = max(
            max(reach * (abs(cp * st) + abs(sp)), reach * (abs(cp2 * st2) + abs(sp2))),
            max(reach * (abs(cp3 * st3) + abs(sp3)), reach * (abs(cp4 * st4) + abs(sp4))),
        )
        full = (step >= SHIFT_MAX) | (tilt2 > tilt2_max) | (slack_on & (lift >= preload))
        work[_w(W_FLAG, b)] = 1.0 if full else 0.0
        work[_w(W_NEXT + W_TH, b)], work[_w(W_NEXT + W_PS, b)] = th + dth, ps + dps
        work[_w(W_NEXT + W_THD, b)] = thd + h * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) * _SIXTH
        work[_w(W_NEXT + W_PSD, b)] = psd + h * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) * _SIXTH
        work[_w(W_NEXT + W_ST, b)], work[_w(W_NEXT + W_CT, b)] = shifted_fast(st, ct, dth)
        work[_w(W_NEXT + W_SP, b)], work[_w(W_NEXT + W_CP, b)] = shifted_fast(sp, cp, dps)


@_jit
def _drive_one(
    robot, counter, key, section, features, command, model, b, drive, normals, block_normals, kinematics_out, truth_out
):
    """Pass 1 for robot ``b`` of the block: its motion over the call; per substep ``t``, the
    features' torque per unit lever arm at the three RK4 stage positions and the noise
    torque (``drive``, rows ``V_*``); its normals; and the wall forces at each sample's end
    (``truth_out``, before the contact fraction)."""
    robot, section, features, model = borrowed(robot), borrowed(section), borrowed(features), borrowed(model)
    drive, normals = borrowed(drive), borrowed(normals)
    h = model[mp.M_SUBSTEP]
    n_sub = int(model[mp.M_SUBSTEPS_PER_SAMPLE])
    n_samples = kinematics_out.shape[0]
    dt_sample = h * n_sub
    target = command * model[mp.M_MAX_SPEED]
    tau = model[mp.M_SPEED_TAU]
    a_max = model[mp.M_MAX_ACCEL]
    mu = section[mp.S_MU]
    seal_time = model[mp.M_SEAL_TAU] * section[mp.S_SEAL_TIME]
    dahl = model[mp.M_DAHL] > 0.0
    v_eps = model[mp.M_VEPS]
    s, v = robot[R_POSITION], robot[R_SPEED]
    phase = robot[R_VIB_PHASE]
    rough_x, rough_y = robot[R_ROUGH_X], robot[R_ROUGH_Y]
    q = robot[R_PRESLIDE]
    n_features, max_reach, ordered = feature_summary(features)
    margin = (max(abs(v), model[mp.M_MAX_SPEED]) + a_max * dt_sample) * dt_sample
    start = -1
    drawn = normals[b]  # this robot's normals, which the sensor pass reads too
    if block_normals.shape[0] > 0:  # drawn for the whole block (lane_normals.block_normals)
        for j in range(n_samples):
            for c in range(8):
                drawn[j, c] = block_normals[block_normal_index(j, c, b)]
    else:
        drawn[:, :] = call_normals(key, counter, n_samples, model)
    # The speed's noise factors and Dahl decay, kept while the speed stays the same (a NaN
    # speed forces the first computation).
    factors, factors_speed = (0.0, 0.0, 0.0, 0.0), np.nan
    decay, decay_speed = 1.0, np.nan
    for j in range(n_samples):
        first, last, start = candidate_range(features, s, margin, n_features, max_reach, ordered, start)
        if v != factors_speed:  # functions of the speed alone: recomputed only when it changed
            factors, factors_speed = noise_factors(v, model), v
        noise_x, noise_y, rough_x, rough_y = noise_torques_at(drawn, j, v, phase, rough_x, rough_y, factors, model)
        for k in range(n_sub):
            t = j * n_sub + k
            drive[_v(t, V_NOISE_X, b)] = noise_x
            drive[_v(t, V_NOISE_Y, b)] = noise_y
            accel = min(max((target - v) / tau, -a_max), a_max)
            sign = contact_sign(q, v, dahl, first, last, v_eps)
            if first < last:  # the drive array starts at zero: no feature in range, no store
                for stage in range(3):  # at s, s + h v / 2 and s + h v, as kernel.py's stages 1, 2-3 and 4
                    _, _, arm_x, arm_y = feature_forces(
                        features, first, last, s + 0.5 * stage * h * v, v, sign, mu, seal_time, model
                    )
                    drive[_v(t, V_ARM0_X + 2 * stage, b)] = arm_x
                    drive[_v(t, V_ARM0_Y + 2 * stage, b)] = arm_y
            phase += 2.0 * math.pi * model[mp.M_VIB_HZ] * abs(v) * h
            if dahl:
                if v != decay_speed:
                    decay, decay_speed = presliding_decay(v, h, model[mp.M_PRESLIDING]), v
                q = presliding_step(q, v, decay)
            s += h * v
            v += h * accel
            if s < 0.0:  # the section starts at a wall: the robot cannot back out of it
                s = 0.0
                v = max(v, 0.0)
        if not 0.0 < phase < 2.0 * math.pi:
            phase = phase % (2.0 * math.pi)
        sign = contact_sign(q, v, dahl, first, last, v_eps)
        leak_fz, other_fz = 0.0, 0.0
        if first < last:
            leak_fz, other_fz, _, _ = feature_forces(features, first, last, s, v, sign, mu, seal_time, model)
        kinematics_out[j, K_POSITION] = s
        kinematics_out[j, K_SPEED] = v
        truth_out[j, T_LEAK_FZ] = leak_fz
        truth_out[j, T_OTHER_FZ] = other_fz
    robot[R_POSITION], robot[R_SPEED], robot[R_VIB_PHASE] = s, v, phase
    robot[R_ROUGH_X], robot[R_ROUGH_Y] = rough_x, rough_y
    robot[R_PRESLIDE] = q


@_jit
def _sense_one(robot, section, p, model, b, samples, normals, forces_out, truth_out):
    """Pass 3 for robot ``b``: both sensors per sample (Eq. 13, drift, white noise, FSR) from
    the drum angles at each sample's end (``samples``, the work rows ``W_TH .. W_CP`` per
    sample), and the truth times the membrane's wall contact."""
    robot, section, p, model = borrowed(robot), borrowed(section), borrowed(p), borrowed(model)
    samples, normals = borrowed(samples), borrowed(normals)
    gain_1, gain_2 = section[mp.S_GAIN_1], section[mp.S_GAIN_2]
    drift_1, drift_2 = robot[R_DRIFT_1], robot[R_DRIFT_2]
    hyst_1, hyst_2 = robot[R_HYST_1], robot[R_HYST_2]
    force_1, force_2 = robot[R_FORCE_1], robot[R_FORCE_2]
    fsr_vp, fsr_slope = fsr_calibration(model[mp.M_PRELOAD], model[mp.M_FSR_HALF], model[mp.M_FSR_EXP])
    for j in range(forces_out.shape[0]):
        at = j * 8 * BLOCK_ROBOTS + b
        th, ps = samples[at + W_TH * BLOCK_ROBOTS], samples[at + W_PS * BLOCK_ROBOTS]
        st, sp, cp = (
            samples[at + W_ST * BLOCK_ROBOTS],
            samples[at + W_SP * BLOCK_ROBOTS],
            samples[at + W_CP * BLOCK_ROBOTS],
        )
        y1, y2 = sensor_pair_trig(
            st,
            sp,
            cp,
            p[dp.D_SENSOR1_SIN_GAIN],
            p[dp.D_SENSOR1_COS_GAIN],
            p[dp.D_SENSOR2_SIN_GAIN],
            p[dp.D_SENSOR2_COS_GAIN],
        )  # Eq. 13
        y1 *= gain_1
        y2 *= gain_2
        if model[mp.M_DRIFT_STEP] > 0.0:
            drift_1 += model[mp.M_DRIFT_STEP] * normals[b, j, N_DRIFT]
            drift_2 += model[mp.M_DRIFT_STEP] * normals[b, j, N_DRIFT + 1]
        white_1 = 0.0
        white_2 = 0.0
        if model[mp.M_WHITE_STD] > 0.0:
            white_1 = model[mp.M_WHITE_STD] * normals[b, j, N_WHITE]
            white_2 = model[mp.M_WHITE_STD] * normals[b, j, N_WHITE + 1]
        y1, hyst_1, force_1 = read_sensor(y1, drift_1, white_1, hyst_1, force_1, model, fsr_vp, fsr_slope)
        y2, hyst_2, force_2 = read_sensor(y2, drift_2, white_2, hyst_2, force_2, model, fsr_vp, fsr_slope)
        if model[mp.M_DETACH] > 0.0:
            fraction = wall_fraction(th, ps, model)
            truth_out[j, T_LEAK_FZ] *= fraction
            truth_out[j, T_OTHER_FZ] *= fraction
        forces_out[j, 0] = y1
        forces_out[j, 1] = y2
    robot[R_DRIFT_1], robot[R_DRIFT_2] = drift_1, drift_2
    robot[R_HYST_1], robot[R_HYST_2] = hyst_1, hyst_2
    robot[R_FORCE_1], robot[R_FORCE_2] = force_1, force_2


@_inline
def _copy_rows(to, to_row, source, from_row, rows, n):
    """Copy robots ``0..n-1`` of ``rows`` rows (a short block copies only its robots, and no
    temporary is made where ``to`` is ``source``)."""
    for r in range(rows):
        for b in range(n):
            to[_w(to_row + r, b)] = source[_w(from_row + r, b)]


@_jit
def _envelope_tilt2(model):
    """The squared tilt beyond which the envelope may act (inf with neither the end stop nor
    membrane detachment), lowered by ``_TILT_SLACK``."""
    tilt = np.inf
    if model[mp.M_STOP] > 0.0:
        tilt = min(tilt, model[mp.M_STOP_TILT])
    if model[mp.M_DETACH] > 0.0:
        tilt = min(tilt, model[mp.M_DETACH_START])
    return tilt * tilt * _TILT_SLACK


@_jit
def _advance_block(
    rows,
    drum_state,
    robot_state,
    counters,
    keys,
    drum_table,
    section_table,
    features,
    commands,
    model,
    forces_out,
    kinematics_out,
    truth_out,
):
    """Advance the robots ``rows`` (at most ``BLOCK_ROBOTS``) by one call: the three passes of
    the module docstring."""
    n = rows.shape[0]
    n_samples = forces_out.shape[1]
    n_sub = int(model[mp.M_SUBSTEPS_PER_SAMPLE])
    h = model[mp.M_SUBSTEP]
    B = BLOCK_ROBOTS
    work = np.empty(WORK_ROWS * B)  # every loop stops at robot n: a short block's other lanes are never read
    # The block's robots start at zero, row by row: the drive pass stores the features' torque
    # only where a feature is in range (its scattered stores, a robot's rows being
    # BLOCK_ROBOTS apart, cost more than these streaming ones).
    drive = np.empty(n_samples * n_sub * DRIVE_ROWS * B)
    for row in range(n_samples * n_sub * DRIVE_ROWS):
        drive[row * B : row * B + n] = 0.0
    normals = np.empty((n, n_samples, 8))
    # v3's ziggurat normals, drawn for the block in a vectorised loop (empty: per robot, Box-Muller).
    block_normals = (
        draw_block_normals(rows, keys, counters, n_samples, model) if model[mp.M_ZIGGURAT] > 0.0 else np.empty(0)
    )
    samples = np.empty(n_samples * 8 * B)
    for b in range(n):
        i = rows[b]
        _drive_one(
            robot_state[i],
            counters[i],
            keys[i],
            section_table[i],
            features[i],
            commands[i],
            model,
            b,
            drive,
            normals,
            block_normals,
            kinematics_out[i],
            truth_out[i],
        )
        p = drum_table[i]
        work[_w(W_K_SS, b)], work[_w(W_K_SC, b)], work[_w(W_K_CC, b)] = p[dp.D_K_SS], p[dp.D_K_SC], p[dp.D_K_CC]
        work[_w(W_B_SS, b)], work[_w(W_B_SC, b)], work[_w(W_B_CC, b)] = p[dp.D_B_SS], p[dp.D_B_SC], p[dp.D_B_CC]
        work[_w(W_RXX, b)], work[_w(W_RYY, b)] = 1.0 / p[dp.D_INERTIA_XX], 1.0 / p[dp.D_INERTIA_YY]
        work[_w(W_C_TH, b)] = p[dp.D_BEARING_DAMPING_THETA]
        work[_w(W_C_PS, b)] = p[dp.D_BEARING_DAMPING_PSI]
        work[_w(W_LEVER, b)] = p[dp.D_LEVER_ARM]
        work[_w(W_SLACK_SCALE, b)], work[_w(W_SLACK_REACH, b)] = slack_bounds(model, p)
        th, ps = drum_state[i, 0], drum_state[i, 2]
        work[_w(W_TH, b)], work[_w(W_THD, b)] = th, drum_state[i, 1]
        work[_w(W_PS, b)], work[_w(W_PSD, b)] = ps, drum_state[i, 3]
        work[_w(W_ST, b)], work[_w(W_CT, b)] = math.sin(th), math.cos(th)
        work[_w(W_SP, b)], work[_w(W_CP, b)] = math.sin(ps), math.cos(ps)
    tilt2_max = _envelope_tilt2(model)
    preload, slack_on = model[mp.M_PRELOAD], model[mp.M_SLACK] > 0.0
    for j in range(n_samples):
        for k in range(n_sub):
            t = j * n_sub + k
            _drum_substeps(work, drive, t, n, h, tilt2_max, preload, slack_on)
            for b in range(n):
                if work[_w(W_FLAG, b)] > 0.0:
                    _full_substep(work, drive, t, b, h, model)
            _copy_rows(work, W_TH, work, W_NEXT, 8, n)
        for b in range(n):
            if (counters[rows[b]] + j + 1) % ANCHOR_SAMPLES == 0:  # back to libm's sines and cosines
                th, ps = work[_w(W_TH, b)], work[_w(W_PS, b)]
                work[_w(W_ST, b)], work[_w(W_CT, b)] = math.sin(th), math.cos(th)
                work[_w(W_SP, b)], work[_w(W_CP, b)] = math.sin(ps), math.cos(ps)
        _copy_rows(samples, 8 * j + W_TH, work, W_TH, 8, n)
    for b in range(n):
        i = rows[b]
        _sense_one(
            robot_state[i], section_table[i], drum_table[i], model, b, samples, normals, forces_out[i], truth_out[i]
        )
        drum_state[i, 0], drum_state[i, 1] = work[_w(W_TH, b)], work[_w(W_THD, b)]
        drum_state[i, 2], drum_state[i, 3] = work[_w(W_PS, b)], work[_w(W_PSD, b)]
        counters[i] += n_samples


@numba.njit(parallel=True, cache=True)
def advance_lanes_parallel(
    drum_state,
    robot_state,
    counters,
    keys,
    drum_table,
    section_table,
    features,
    commands,
    model,
    active,
    forces_out,
    kinematics_out,
    truth_out,
    n_threads,
):
    """``kernel.advance_batch_parallel``'s contract (same arguments, same outputs) by the
    robots-innermost passes, one block of up to ``BLOCK_ROBOTS`` active robots per task, and
    at least one block per thread of ``n_threads``."""
    rows = np.flatnonzero(active)
    n_blocks = (rows.shape[0] + BLOCK_ROBOTS - 1) // BLOCK_ROBOTS
    n_blocks = max(n_blocks, min(n_threads, rows.shape[0]))
    for block in numba.prange(n_blocks):
        lo = block * rows.shape[0] // n_blocks
        hi = (block + 1) * rows.shape[0] // n_blocks
        if lo < hi:
            _advance_block(
                rows[lo:hi],
                drum_state,
                robot_state,
                counters,
                keys,
                drum_table,
                section_table,
                features,
                commands,
                model,
                forces_out,
                kinematics_out,
                truth_out,
            )


@numba.njit(cache=True)
def advance_lanes_serial(
    drum_state,
    robot_state,
    counters,
    keys,
    drum_table,
    section_table,
    features,
    commands,
    model,
    active,
    forces_out,
    kinematics_out,
    truth_out,
    n_threads=1,
):
    """``advance_lanes_parallel`` on the calling thread (a separate function for numba's cache)."""
    rows = np.flatnonzero(active)
    for lo in range(0, rows.shape[0], BLOCK_ROBOTS):
        _advance_block(
            rows[lo : lo + BLOCK_ROBOTS],
            drum_state,
            robot_state,
            counters,
            keys,
            drum_table,
            section_table,
            features,
            commands,
            model,
            forces_out,
            kinematics_out,
            truth_out,
        )
