"""The compiled, batched integrator: RK4 substeps of Eq. 12 with contact, noise and sensors.

One call advances every detector of a batch by one control step. Detectors are independent,
so the batch is split across threads with ``numba.prange``; each detector runs exactly the
same arithmetic whatever the batch size or thread count, so results are bit-identical
between a single env and any sub-environment of a vector env.

The physics is not rewritten here: the equation functions of ``drum.py``, ``contact.py``
and ``noise.py`` are compiled as they are and called per detector; ``feature_scan.py``
finds the wall features near each detector and sums their forces.

Per sensor sample (period ``T_s``) the kernel
1. draws the sample's noise torques (roughness, vibration), held over the sample;
2. runs ``substeps_per_sample`` RK4 steps of Eq. 12. The speed loop is advanced per substep
   and the leak/joint/deposit torques (Eq. 7) are evaluated at each RK4 stage time;
3. reads both sensors (Eq. 13) and applies drift, white noise and the FSR model.
"""

from __future__ import annotations

import math

import numba

from . import drum_params as dp
from . import model_params as mp
from ._kernel_common import (
    SHIFT_MAX,
    add_stop_and_springs,
    call_normals,
    contact_sign,
    noise_torques,
    read_sensor,
    slack_bounds,
    wall_fraction,
)
from .borrow import borrowed
from .contact import presliding_update
from .drum import drum_acceleration_trig, sensor_pair_trig
from .envelope import contact_fraction
from .exact import quotients4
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
from .lanes import advance_lanes_parallel, advance_lanes_serial
from .noise import fsr_calibration

_jit = numba.njit(cache=True)
# Functions of the substep loop, inlined by numba: LLVM leaves calls with this many arguments
# (each array is a dozen) out of line, and the calls cost more than the arithmetic.
_inline = numba.njit(cache=True, inline="always")


@_jit
def _derivative(st, ct, sp, cp, x1, x3, tx, ty, p):
    return drum_acceleration_trig(
        st,
        ct,
        sp,
        cp,
        x1,
        x3,
        tx,
        ty,
        p[dp.D_K_SS],
        p[dp.D_K_SC],
        p[dp.D_K_CC],
        p[dp.D_B_SS],
        p[dp.D_B_SC],
        p[dp.D_B_CC],
        p[dp.D_INERTIA_XX],
        p[dp.D_INERTIA_YY],
        p[dp.D_BEARING_DAMPING_THETA],
        p[dp.D_BEARING_DAMPING_PSI],
    )


@_jit
def _shifted(angle, s, c, d):
    """``(sin(angle + d), cos(angle + d))`` from ``s = sin(angle)``, ``c = cos(angle)``.

    RK4's intermediate stages move the angles by ``O(h * omega)``, far below ``SHIFT_MAX``;
    angle addition with Taylor series of ``sin d`` and ``cos d`` then gives the same values
    as calling sin and cos again, at a fraction of the cost. Large steps fall back to libm.
    """
    if abs(d) >= SHIFT_MAX:
        return math.sin(angle + d), math.cos(angle + d)
    d2 = d * d
    # sd = d (1 - d2/6 (1 - d2/20 (1 - d2/42 (1 - d2/72)))) and
    # cd = 1 - d2/2 (1 - d2/12 (1 - d2/30 (1 - d2/56 (1 - d2/90)))), the divisions four at a time.
    q6, q20, q42, q72 = quotients4(d2, 6.0, 20.0, 42.0, 72.0)
    q12, q30, q56, q90 = quotients4(d2, 12.0, 30.0, 56.0, 90.0)
    sd = d * (1.0 - q6 * (1.0 - q20 * (1.0 - q42 * (1.0 - q72))))
    cd = 1.0 - d2 / 2.0 * (1.0 - q12 * (1.0 - q30 * (1.0 - q56 * (1.0 - q90))))
    return s * cd + c * sd, c * cd - s * sd


@_inline
def _stage_torque(
    arm_x, arm_y, in_range, lever, noise_x, noise_y, th, thd, ps, psd, st, ct, sp, cp, model, slack_scale, slack_reach
):
    """External torque of Eq. 12 at one RK4 stage: noise, the wall features' torque per unit
    lever arm ``arm_x, arm_y`` (Eq. 7, when ``in_range``) and the envelope (end stop, lifted
    springs), the last two at the stage's drum state."""
    tx, ty = noise_x, noise_y
    detach = model[mp.M_DETACH] > 0.0 and in_range
    tilt = math.sqrt(th * th + ps * ps) if (detach or model[mp.M_STOP] > 0.0) else 0.0
    if in_range:
        if detach:
            fraction = contact_fraction(tilt, model[mp.M_DETACH_START], model[mp.M_DETACH_END])
            arm_x *= fraction
            arm_y *= fraction
        tx = noise_x + lever * arm_x
        ty = noise_y + lever * arm_y
    return add_stop_and_springs(tx, ty, tilt, th, thd, ps, psd, st, ct, sp, cp, model, slack_scale, slack_reach)


@_inline
def _arms(features, first, last, position, speed, sign, mu, seal_time, model):
    """The features' torque per unit lever arm at ``position`` (0, 0 with none in range)."""
    if first < last:
        _, _, arm_x, arm_y = feature_forces(features, first, last, position, speed, sign, mu, seal_time, model)
        return arm_x, arm_y
    return 0.0, 0.0


@_inline
def _rk4_substep(
    th,
    thd,
    ps,
    psd,
    st,
    ct,
    sp,
    cp,
    s,
    v,
    h,
    features,
    first,
    last,
    sign,
    mu,
    seal_time,
    lever,
    noise_x,
    noise_y,
    model,
    slack_scale,
    slack_reach,
    p,
):
    """One classic RK4 step of Eq. 12 from ``(th, thd, ps, psd)``, with ``st, ct, sp, cp`` the
    sines and cosines of ``th`` and ``ps``; the contact torque moves with the robot within it,
    and the state-dependent (envelope) torques follow the stage states. Stages 2 and 3 share
    the robot's position, so they share the features' torque."""
    state_dependent = model[mp.M_STOP] > 0.0 or model[mp.M_SLACK] > 0.0 or model[mp.M_DETACH] > 0.0
    in_range = first < last
    ax, ay = _arms(features, first, last, s, v, sign, mu, seal_time, model)
    tx, ty = _stage_torque(
        ax, ay, in_range, lever, noise_x, noise_y, th, thd, ps, psd, st, ct, sp, cp, model, slack_scale, slack_reach
    )
    k1a, k1b = _derivative(st, ct, sp, cp, thd, psd, tx, ty, p)
    th2, thd2, ps2, psd2 = th + 0.5 * h * thd, thd + 0.5 * h * k1a, ps + 0.5 * h * psd, psd + 0.5 * h * k1b
    st2, ct2 = _shifted(th, st, ct, 0.5 * h * thd)
    sp2, cp2 = _shifted(ps, sp, cp, 0.5 * h * psd)
    ax, ay = _arms(features, first, last, s + 0.5 * h * v, v, sign, mu, seal_time, model)
    tx, ty = _stage_torque(
        ax,
        ay,
        in_range,
        lever,
        noise_x,
        noise_y,
        th2,
        thd2,
        ps2,
        psd2,
        st2,
        ct2,
        sp2,
        cp2,
        model,
        slack_scale,
        slack_reach,
    )
    k2a, k2b = _derivative(st2, ct2, sp2, cp2, thd2, psd2, tx, ty, p)
    st3, ct3 = _shifted(th, st, ct, 0.5 * h * thd2)
    sp3, cp3 = _shifted(ps, sp, cp, 0.5 * h * psd2)
    thd3, psd3 = thd + 0.5 * h * k2a, psd + 0.5 * h * k2b
    if state_dependent:  # otherwise stage 3 has stage 2's torque
        tx, ty = _stage_torque(
            ax,
            ay,
            in_range,
            lever,
            noise_x,
            noise_y,
            th + 0.5 * h * thd2,
            thd3,
            ps + 0.5 * h * psd2,
            psd3,
            st3,
            ct3,
            sp3,
            cp3,
            model,
            slack_scale,
            slack_reach,
        )
    k3a, k3b = _derivative(st3, ct3, sp3, cp3, thd3, psd3, tx, ty, p)
    st4, ct4 = _shifted(th, st, ct, h * thd3)
    sp4, cp4 = _shifted(ps, sp, cp, h * psd3)
    thd4, psd4 = thd + h * k3a, psd + h * k3b
    ax, ay = _arms(features, first, last, s + h * v, v, sign, mu, seal_time, model)
    tx, ty = _stage_torque(
        ax,
        ay,
        in_range,
        lever,
        noise_x,
        noise_y,
        th + h * thd3,
        thd4,
        ps + h * psd3,
        psd4,
        st4,
        ct4,
        sp4,
        cp4,
        model,
        slack_scale,
        slack_reach,
    )
    k4a, k4b = _derivative(st4, ct4, sp4, cp4, thd4, psd4, tx, ty, p)
    return (
        th + h * (thd + h * (k1a + k2a + k3a) / 6.0),
        thd + h * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) / 6.0,
        ps + h * (psd + h * (k1b + k2b + k3b) / 6.0),
        psd + h * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) / 6.0,
    )


@_jit
def _advance_one(
    drum_state, robot, counter, key, p, section, features, command, model, forces_out, kinematics_out, truth_out
):
    # The loops below pass these arrays to inlined functions: without their reference counts
    # (``borrow.py``), same data, same results.
    drum_state, robot, p, section, features = (
        borrowed(drum_state),
        borrowed(robot),
        borrowed(p),
        borrowed(section),
        borrowed(features),
    )
    model, forces_out, kinematics_out, truth_out = (
        borrowed(model),
        borrowed(forces_out),
        borrowed(kinematics_out),
        borrowed(truth_out),
    )
    h = model[mp.M_SUBSTEP]
    n_sub = int(model[mp.M_SUBSTEPS_PER_SAMPLE])
    n_samples = forces_out.shape[0]
    dt_sample = h * n_sub
    lever = p[dp.D_LEVER_ARM]
    target = command * model[mp.M_MAX_SPEED]
    tau = model[mp.M_SPEED_TAU]
    a_max = model[mp.M_MAX_ACCEL]
    mu = section[mp.S_MU]
    seal_time = model[mp.M_SEAL_TAU] * section[mp.S_SEAL_TIME]
    gain_1, gain_2 = section[mp.S_GAIN_1], section[mp.S_GAIN_2]
    dahl = model[mp.M_DAHL] > 0.0
    th, thd, ps, psd = drum_state[0], drum_state[1], drum_state[2], drum_state[3]
    s, v = robot[R_POSITION], robot[R_SPEED]
    phase = robot[R_VIB_PHASE]
    rough_x, rough_y = robot[R_ROUGH_X], robot[R_ROUGH_Y]
    drift_1, drift_2 = robot[R_DRIFT_1], robot[R_DRIFT_2]
    q = robot[R_PRESLIDE]
    hyst_1, hyst_2 = robot[R_HYST_1], robot[R_HYST_2]
    force_1, force_2 = robot[R_FORCE_1], robot[R_FORCE_2]
    fsr_vp, fsr_slope = fsr_calibration(model[mp.M_PRELOAD], model[mp.M_FSR_HALF], model[mp.M_FSR_EXP])
    v_eps = model[mp.M_VEPS]
    slack_scale, slack_reach = slack_bounds(model, p)
    # sin/cos of the drum angles, carried from each substep to the sensors and the next substep.
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
    n_features, max_reach, ordered = feature_summary(features)
    # Travel bound over one sample, with slack for acceleration during it.
    margin = (max(abs(v), model[mp.M_MAX_SPEED]) + a_max * dt_sample) * dt_sample
    start = -1  # no hint for the first sample: bisect
    normals = call_normals(key, counter, n_samples, model)
    for j in range(n_samples):
        first, last, start = candidate_range(features, s, margin, n_features, max_reach, ordered, start)
        noise_x, noise_y, rough_x, rough_y = noise_torques(normals, j, v, phase, rough_x, rough_y, model)
        for _ in range(n_sub):
            # Speed loop: first-order lag towards the command, acceleration-limited.
            accel = min(max((target - v) / tau, -a_max), a_max)
            sign = contact_sign(q, v, dahl, first, last, v_eps)
            th, thd, ps, psd = _rk4_substep(
                th,
                thd,
                ps,
                psd,
                st,
                ct,
                sp,
                cp,
                s,
                v,
                h,
                features,
                first,
                last,
                sign,
                mu,
                seal_time,
                lever,
                noise_x,
                noise_y,
                model,
                slack_scale,
                slack_reach,
                p,
            )
            st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
            phase += 2.0 * math.pi * model[mp.M_VIB_HZ] * abs(v) * h
            if dahl:
                q = presliding_update(q, v, h, model[mp.M_PRESLIDING])
            s += h * v
            v += h * accel
            if s < 0.0:  # the section starts at a wall: the robot cannot back out of it
                s = 0.0
                v = max(v, 0.0)
        if not 0.0 < phase < 2.0 * math.pi:  # phase % 2 pi (Python's float modulo) is phase itself there
            phase = phase % (2.0 * math.pi)
        y1, y2 = sensor_pair_trig(
            st,
            sp,
            cp,
            p[dp.D_SENSOR1_SIN_GAIN],
            p[dp.D_SENSOR1_COS_GAIN],
            p[dp.D_SENSOR2_SIN_GAIN],
            p[dp.D_SENSOR2_COS_GAIN],
        )  # Eq. 13
        y1 *= gain_1  # the FSRs' part-to-part gain spread (1 unless drawn)
        y2 *= gain_2
        if model[mp.M_DRIFT_STEP] > 0.0:
            d1, d2 = normals[j, N_DRIFT], normals[j, N_DRIFT + 1]
            drift_1 += model[mp.M_DRIFT_STEP] * d1
            drift_2 += model[mp.M_DRIFT_STEP] * d2
        white_1 = 0.0
        white_2 = 0.0
        if model[mp.M_WHITE_STD] > 0.0:
            w1, w2 = normals[j, N_WHITE], normals[j, N_WHITE + 1]
            white_1 = model[mp.M_WHITE_STD] * w1
            white_2 = model[mp.M_WHITE_STD] * w2
        y1, hyst_1, force_1 = read_sensor(y1, drift_1, white_1, hyst_1, force_1, model, fsr_vp, fsr_slope)
        y2, hyst_2, force_2 = read_sensor(y2, drift_2, white_2, hyst_2, force_2, model, fsr_vp, fsr_slope)
        # The sample's candidates cover its end position too (the margin bounds its travel), and
        # feature_forces skips those out of reach, so the truth needs no second scan.
        sign = contact_sign(q, v, dahl, first, last, v_eps)
        leak_fz, other_fz = 0.0, 0.0
        if first < last:
            leak_fz, other_fz, _, _ = feature_forces(features, first, last, s, v, sign, mu, seal_time, model)
        if model[mp.M_DETACH] > 0.0:
            fraction = wall_fraction(th, ps, model)
            leak_fz *= fraction
            other_fz *= fraction
        forces_out[j, 0] = y1
        forces_out[j, 1] = y2
        kinematics_out[j, K_POSITION] = s
        kinematics_out[j, K_SPEED] = v
        truth_out[j, T_LEAK_FZ] = leak_fz
        truth_out[j, T_OTHER_FZ] = other_fz
    drum_state[0], drum_state[1], drum_state[2], drum_state[3] = th, thd, ps, psd
    robot[R_POSITION], robot[R_SPEED], robot[R_VIB_PHASE] = s, v, phase
    robot[R_ROUGH_X], robot[R_ROUGH_Y] = rough_x, rough_y
    robot[R_DRIFT_1], robot[R_DRIFT_2] = drift_1, drift_2
    robot[R_PRESLIDE] = q
    robot[R_HYST_1], robot[R_HYST_2] = hyst_1, hyst_2
    robot[R_FORCE_1], robot[R_FORCE_2] = force_1, force_2
    return counter + n_samples


@numba.njit(parallel=True, cache=True)
def advance_batch_parallel(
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
):
    """Advance every active detector by ``forces_out.shape[1]`` sensor samples, in place,
    spread over threads.

    Parameters
    ----------
    drum_state : (N, 4) float64, updated
        ``[theta, theta_dot, psi, psi_dot]``.
    robot_state : (N, ROBOT_STATE_SIZE) float64, updated
        Position, speed, vibration phase, roughness torques and sensor drifts.
    counters : (N,) int64, updated
        Per-episode sample counters of the counter-based noise.
    keys : (N,) uint64
        Per-episode noise keys.
    drum_table : (N, D_SIZE) float64
        ``LumpedDrum.packed()``, columns ``drum_params.D_*``.
    section_table : (N, SECTION_SIZE) float64
        Per-section physics (``model_params.SECTION_FIELDS``): mu, seal time factor, sensor gains.
    features : (N, F, FEATURE_COLUMNS) float64
        Scenario features (leaks, joints, deposits), kind 0 after the last.
    commands : (N,) float64
        Normalised speed commands in [-1, 1].
    model : (M_SIZE,) float64
        ``pack_model(...)``, columns ``model_params.M_*``.
    active : (N,) bool
        Detectors to advance; the others are left untouched.
    forces_out, kinematics_out, truth_out : (N, S, 2) float64, written
        Sensor readings (N), ``[position, speed]`` and ``[leak F_z, other F_z]`` per sample.
    """
    for i in numba.prange(drum_state.shape[0]):
        if active[i]:
            counters[i] = _advance_one(
                drum_state[i],
                robot_state[i],
                counters[i],
                keys[i],
                drum_table[i],
                section_table[i],
                features[i],
                commands[i],
                model,
                forces_out[i],
                kinematics_out[i],
                truth_out[i],
            )


@numba.njit(cache=True)
def advance_batch_serial(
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
):
    """``advance_batch_parallel`` on the calling thread. A separate function, not the same one
    compiled twice: numba's cache keys on the function, and two variants would collide."""
    for i in range(drum_state.shape[0]):
        if active[i]:
            counters[i] = _advance_one(
                drum_state[i],
                robot_state[i],
                counters[i],
                keys[i],
                drum_table[i],
                section_table[i],
                features[i],
                commands[i],
                model,
                forces_out[i],
                kinematics_out[i],
                truth_out[i],
            )


# Threads pay from a few robots on: one robot's control step (its drum substeps, noise and
# sensor models) costs far more than handing it to a thread. The bits do not depend on it (one
# robot per iteration).
PARALLEL_MIN_BATCH = 4


def advance_batch(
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
):
    """Advance the batch in place (arguments as ``advance_batch_parallel``), threaded when it
    has at least ``PARALLEL_MIN_BATCH`` robots, by this module's per-robot kernel or, where the
    model says so (v4), by the robots-innermost one of ``lanes.py``."""
    if model[mp.M_LANES] > 0.0:
        if drum_state.shape[0] < PARALLEL_MIN_BATCH:  # one thread: no thread count to ask numba for
            lanes_kernel, threads = advance_lanes_serial, 1
        else:
            lanes_kernel, threads = advance_lanes_parallel, numba.get_num_threads()
        lanes_kernel(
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
            threads,
        )
        return
    kernel = advance_batch_parallel if drum_state.shape[0] >= PARALLEL_MIN_BATCH else advance_batch_serial
    kernel(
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
    )
