"""Functions of the substep and sample that both compiled kernels share: noise, sensors, envelope.

``kernel.py`` (one robot at a time) and ``lanes.py`` (robots innermost) call these same
functions, so the two kernels share one copy of the noise torques (Eq. 8-10), the sensor
model (Eq. 13 and the FSR) and the envelope torques.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import drum_params as dp
from . import model_params as mp
from .contact import friction_sign
from .envelope import contact_fraction, end_stop_torque, slack_spring_torque
from .kernel_columns import N_DRIFT, N_ROUGH, N_STICK, N_WHITE, STREAM_DRIFT, STREAM_ROUGH, STREAM_STICK, STREAM_WHITE
from .noise import (
    calibrated_fsr_reading_v1,
    counter_normals,
    fsr_reading,
    hysteresis_update,
    roughness_intensity,
    spatial_ou_decay,
    stick_slip_intensity,
)
from .ziggurat import counter_normals_ziggurat

_jit = numba.njit(cache=True)
_inline = numba.njit(cache=True, inline="always")


# Below this step the angle-addition shift is exact to rounding (the first omitted Taylor
# terms are < 1e-18 relative).
SHIFT_MAX = 0.05


@_jit
def wall_fraction(th, ps, model):
    """Fraction of the membrane still on the wall (1 unless ``membrane_detach`` is on)."""
    if model[mp.M_DETACH] > 0.0:
        return contact_fraction(math.sqrt(th * th + ps * ps), model[mp.M_DETACH_START], model[mp.M_DETACH_END])
    return 1.0


@_jit
def slack_bounds(model, p):
    """``(scale, reach)`` of the compression-only springs for drum ``p``: its stiffness over the
    nominal one, and the largest ``|scale k_i r_i|`` (0, 0 when the springs are off).

    ``slack_spring_torque``'s spring ``i`` pushes with ``scale k_i r_i (w s_k + x c_k)``, so
    none can lift (``P + f_i < 0``) while ``reach (|w| + |x|) < P``; the stage skips the sum then.
    """
    if model[mp.M_SLACK] <= 0.0:
        return 0.0, 0.0
    scale = (p[dp.D_K_SS] + p[dp.D_K_CC]) / model[mp.M_SLACK_K_REF]  # this drum's k_ss + k_cc over the nominal
    reach = 0.0
    springs = model[mp.M_SPRINGS :]
    for i in range(int(model[mp.M_N_SPRINGS])):
        reach = max(reach, abs(scale * springs[4 * i + 3] * springs[4 * i + 2]))
    return scale, reach


# Relative slack on the spring bound: far above the few roundings in each spring's force.
REACH_SLACK = 1.0 + 1e-9


@_inline
def add_stop_and_springs(tx, ty, tilt, th, thd, ps, psd, st, ct, sp, cp, model, slack_scale, slack_reach):
    """``(tx, ty)`` plus the end stop's torque at ``tilt`` and the lifted springs' torque,
    where the model has them (``kernel.py`` and ``lanes.py`` add them in this order)."""
    if model[mp.M_STOP] > 0.0:
        mx, my = 0.0, 0.0  # end_stop_torque's value below the stop tilt
        if tilt > model[mp.M_STOP_TILT]:
            mx, my = end_stop_torque(th, thd, ps, psd, model[mp.M_STOP_TILT], model[mp.M_STOP_K], model[mp.M_STOP_C])
        tx += mx
        ty += my
    if model[mp.M_SLACK] > 0.0:
        mx, my = 0.0, 0.0  # slack_spring_torque's value while no spring can lift
        if slack_reach * (abs(cp * st) + abs(sp)) * REACH_SLACK >= model[mp.M_PRELOAD]:
            mx, my = slack_spring_torque(
                st, ct, sp, cp, model[mp.M_PRELOAD], model[mp.M_SPRINGS :], int(model[mp.M_N_SPRINGS]), slack_scale
            )
        tx += mx
        ty += my
    return tx, ty


@_inline
def read_sensor(y, drift, white, hyst, previous, model, vp, slope):
    """One sensor's reading after Eq. 13: ``(reading, hysteresis state, total force)``.

    v0's FSR model (``fsr_reading``) unless hysteresis or the nonlinear curve is on;
    ``(vp, slope)`` is the FSR curve's ``fsr_calibration``."""
    if model[mp.M_HYST] > 0.0 or model[mp.M_NONLINEAR] > 0.0:
        preload = model[mp.M_PRELOAD]
        total = min(max(y + preload + drift, 0.0), model[mp.M_SATURATION])
        if model[mp.M_HYST] > 0.0:
            hyst = hysteresis_update(hyst, total, previous, model[mp.M_HYST_SCALE], model[mp.M_HYST_FLOOR])
        tare = preload  # the rest reading, tared in the middle of the loop (state 0)
        reading, total = calibrated_fsr_reading_v1(
            y,
            drift,
            white,
            preload,
            model[mp.M_SATURATION],
            model[mp.M_LSB],
            model[mp.M_HYST],
            hyst,
            tare,
            model[mp.M_FSR_HALF],
            model[mp.M_FSR_EXP],
            model[mp.M_NONLINEAR],
            vp,
            slope,
        )
        return reading, hyst, total
    y = y + drift + white
    if model[mp.M_FSR] > 0.0:
        y = fsr_reading(y, model[mp.M_PRELOAD], model[mp.M_SATURATION], model[mp.M_LSB])
    return y, hyst, previous


# Columns of ``call_normals``: the pair of normals of each noise stream.


@_inline
def _pair(key, c, stream, ziggurat):
    if ziggurat:
        return counter_normals_ziggurat(key, c, stream)
    return counter_normals(key, c, stream)


@_jit
def call_normals(key, counter, n_samples, model):
    """The normals of every noise stream the model uses, for samples ``counter ..
    counter + n_samples - 1`` (columns ``N_*``; unused streams are left unset), by
    Box-Muller or, in v3, by the ziggurat method (``model[M_ZIGGURAT]``).

    They depend on the key and counter only, so one loop draws them all before the
    dynamics: its iterations are independent, and the CPU overlaps their libm calls
    instead of waiting on each in the sample's dependency chain."""
    normals = np.empty((n_samples, 8))
    rough, stick = model[mp.M_ROUGH_STD] > 0.0, model[mp.M_STICK_STD] > 0.0
    drift, white = model[mp.M_DRIFT_STEP] > 0.0, model[mp.M_WHITE_STD] > 0.0
    zig = model[mp.M_ZIGGURAT] > 0.0
    for j in range(n_samples):
        c = np.uint64(counter + j)
        if rough:
            normals[j, N_ROUGH], normals[j, N_ROUGH + 1] = _pair(key, c, STREAM_ROUGH, zig)
        if stick:
            normals[j, N_STICK], normals[j, N_STICK + 1] = _pair(key, c, STREAM_STICK, zig)
        if drift:
            normals[j, N_DRIFT], normals[j, N_DRIFT + 1] = _pair(key, c, STREAM_DRIFT, zig)
        if white:
            normals[j, N_WHITE], normals[j, N_WHITE + 1] = _pair(key, c, STREAM_WHITE, zig)
    return normals


@_inline
def noise_factors(v, model):
    """The speed's part of the noise torques: ``(roughness std, spatial decay, spatial
    innovation, stick-slip std)`` at speed ``v`` (zeros for effects the model lacks)."""
    rough_std, decay, innovation, stick = 0.0, 0.0, 0.0, 0.0
    if model[mp.M_ROUGH_STD] > 0.0:
        rough_std = roughness_intensity(v, model[mp.M_ROUGH_STD], model[mp.M_ROUGH_REF_SPEED], model[mp.M_ROUGH_EXP])
        if model[mp.M_ROUGH_SPATIAL] > 0.0:
            decay, innovation = spatial_ou_decay(abs(v) * model[mp.M_SAMPLE_PERIOD], model[mp.M_ROUGH_LENGTH])
    if model[mp.M_STICK_STD] > 0.0:
        stick = stick_slip_intensity(v, model[mp.M_STICK_STD], model[mp.M_STICK_SPEED])
    return rough_std, decay, innovation, stick


@_inline
def noise_torques(normals, j, v, phase, rough_x, rough_y, model):
    """The pipe's noise torques held over sample ``j``: band-limited roughness (temporal, or
    a spatial field of the wall sampled every ``|v| T_s`` metres), speed-locked vibration and
    stick-slip. Returns ``(noise_x, noise_y, rough_x, rough_y)``, the last two the
    roughness state after the sample."""
    return noise_torques_at(normals, j, v, phase, rough_x, rough_y, noise_factors(v, model), model)


@_inline
def noise_torques_at(normals, j, v, phase, rough_x, rough_y, factors, model):
    """``noise_torques`` given ``noise_factors(v, model)``."""
    rough_std, decay, innovation, stick = factors
    noise_x = 0.0
    noise_y = 0.0
    if model[mp.M_ROUGH_STD] > 0.0:
        xi_x, xi_y = normals[j, N_ROUGH], normals[j, N_ROUGH + 1]
        if model[mp.M_ROUGH_SPATIAL] > 0.0:
            # A unit field of the wall, sampled every |v| T_s metres; the torque is sigma(v) u.
            rough_x = rough_x * decay + innovation * xi_x
            rough_y = rough_y * decay + innovation * xi_y
            noise_x += rough_std * rough_x
            noise_y += rough_std * rough_y
        else:
            rough_x = rough_x * model[mp.M_ROUGH_DECAY] + rough_std * model[mp.M_ROUGH_INNOV] * xi_x
            rough_y = rough_y * model[mp.M_ROUGH_DECAY] + rough_std * model[mp.M_ROUGH_INNOV] * xi_y
            noise_x += rough_x
            noise_y += rough_y
    if model[mp.M_VIB_TORQUE] > 0.0:
        vib = model[mp.M_VIB_TORQUE] * abs(v)
        noise_x += vib * math.sin(phase)
        noise_y += vib * math.cos(phase)
    if model[mp.M_STICK_STD] > 0.0:
        ss_x, ss_y = normals[j, N_STICK], normals[j, N_STICK + 1]
        noise_x += stick * ss_x
        noise_y += stick * ss_y
    return noise_x, noise_y, rough_x, rough_y


@_jit
def contact_sign(q, v, dahl, first, last, v_eps):
    """The friction sign: the Dahl state ``q``, else ``tanh(v / v_eps)`` when a feature is in
    range ``first..last-1`` (with none it multiplies nothing, and is not computed)."""
    if dahl:
        return q
    if first < last:
        return friction_sign(v, v_eps)
    return 0.0
