"""Pipe noise and the force-sensor (FSR) model: counter-based normals, roughness, vibration.

All of this is beyond the paper (modelling choices, see ``docs/physics.md``).

Randomness inside the compiled kernel is counter-based: each episode draws a 64-bit key from
its ``numpy.random.Generator`` at reset, and the normal number ``j`` of stream ``k`` is a pure
hash of ``(key, j, k)`` (SplitMix64 finaliser plus Box-Muller). The result depends only on the
key and the sample index, so a sub-environment of a vector env and a single env seeded alike
see bit-identical noise, in any batch layout and on any number of threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from .exact import power

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@register_jitable
def splitmix64(x):
    """SplitMix64 finaliser: a bijective 64-bit mix with full avalanche (uint64 in and out)."""
    x = x + _GOLDEN
    x = (x ^ (x >> _S30)) * _MIX1
    x = (x ^ (x >> _S27)) * _MIX2
    return x ^ (x >> _S31)


@register_jitable
def counter_base(key, counter, stream):
    """The hash of ``(key, counter, stream)`` (uint64) that seeds a pair of normals."""
    return splitmix64(key ^ splitmix64(counter * np.uint64(8) + stream))


@register_jitable
def counter_normals(key, counter, stream):
    """Two independent standard normals for ``(key, counter, stream)`` (Box-Muller).

    ``key``, ``counter`` and ``stream`` are uint64. Uniforms are 53-bit, in (0, 1].
    """
    base = counter_base(key, counter, stream)
    u1 = (np.float64(splitmix64(base) >> _S11) + 1.0) * _INV_2_53
    u2 = np.float64(splitmix64(base + _GOLDEN) >> _S11) * _INV_2_53
    radius = np.sqrt(-2.0 * np.log(u1))
    angle = 2.0 * np.pi * u2
    return radius * np.cos(angle), radius * np.sin(angle)


@register_jitable
def ou_decay(dt, correlation_time):
    """Decay and innovation scale of an exact Ornstein-Uhlenbeck step of length ``dt``.

    ``r <- r a + sigma sqrt(1 - a^2) xi`` with ``a = exp(-dt / tau)`` keeps the stationary
    standard deviation at ``sigma`` (band-limited noise with corner ``1 / (2 pi tau)``).
    """
    a = np.exp(-dt / correlation_time)
    return a, np.sqrt(1.0 - a * a)


@register_jitable
def roughness_intensity(speed, std_at_ref, ref_speed, exponent):
    """Standard deviation of the wall-roughness torque at ``speed``, N m: grows as |v|^p."""
    return std_at_ref * power(np.abs(speed) / ref_speed, exponent)


@register_jitable
def fsr_reading(force, preload, saturation, lsb):
    """What a force-sensing resistor reports for a spring force ``force`` (N), tared.

    The sensor sits behind a preloaded spring, reads compression only, saturates, and its
    ADC quantises to ``lsb`` newtons (``lsb = 0`` disables quantisation). The preload is
    subtracted again, so a quiet drum reads 0.
    """
    total = np.minimum(np.maximum(force + preload, 0.0), saturation)
    if lsb > 0.0:
        total = np.round(total / lsb) * lsb
    return total - preload


@register_jitable
def spatial_ou_decay(distance, correlation_length):
    """Decay and innovation scale of an Ornstein-Uhlenbeck field over a travelled ``distance``.

    The wall's roughness is a field ``u(s)`` of the axial position with autocorrelation
    ``exp(-|ds| / L)``; a robot that moves ``|v| T_s`` per sample sees
    ``u <- a u + sqrt(1 - a^2) xi`` with ``a = exp(-|v| T_s / L)`` (correlation time ``L / |v|``).
    """
    a = math.exp(-distance / correlation_length)
    return a, math.sqrt(max(1.0 - a * a, 0.0))


@register_jitable
def stick_slip_intensity(speed, peak_std, peak_speed):
    """Std of the membrane's stick-slip torque, N m: ``sigma (|v|/v_c) exp(1 - |v|/v_c)``
    (zero at rest, largest at ``v_c``, fading at speed)."""
    x = abs(speed) / peak_speed
    return peak_std * x * math.exp(1.0 - x)


@register_jitable
def fsr_curve(force, preload, half_force, exponent, nonlinear):
    """The FSR's reading of a total compression ``force`` (N), in newtons after a linear
    calibration at the preload: ``P + (V(F) - V(P)) / V'(P)`` with the voltage-divider
    output ``V = x / (1 + x)``, ``x = (F / F_h)^n``. ``nonlinear = 0`` gives ``F``."""
    if nonlinear <= 0.0:
        return force
    vp, slope = fsr_calibration(preload, half_force, exponent)
    return calibrated_fsr_curve(force, preload, half_force, exponent, vp, slope)


@register_jitable
def fsr_calibration(preload, half_force, exponent):
    """``(V(P), V'(P))``: the divider output at the preload and its slope there, the
    constants of ``fsr_curve``'s linear calibration (the kernel computes them once)."""
    xp = (max(preload, 1e-12) / half_force) ** exponent
    vp = xp / (1.0 + xp)
    slope = exponent * xp / max(preload, 1e-12) / ((1.0 + xp) * (1.0 + xp))  # dV/dF at P
    return vp, slope


@register_jitable
def calibrated_fsr_curve(force, preload, half_force, exponent, vp, slope):
    """``fsr_curve`` (nonlinear) given ``(vp, slope) = fsr_calibration(preload, half_force, exponent)``."""
    x = power(max(force, 0.0) / half_force, exponent)
    v = x / (1.0 + x)
    return preload + (v - vp) / slope


@register_jitable
def hysteresis_update(state, force, previous_force, log_scale, force_floor):
    """Advance the FSR's hysteresis state ``m`` in [-1, 1] after its total force moved from
    ``previous_force`` to ``force`` (N).

    ``m`` turns towards ``s = sign(dF)`` over a *relative* change of the force,
    ``dm = (s - m) |d ln(F + F_0)| / rho``, integrated exactly for a monotone change:
    ``m <- s + (m - s) exp(-|ln((F + F_0) / (F_prev + F_0))| / rho)``. Rate-independent, and
    with ``rho > h`` the reading stays monotone in the force at every turning point.
    """
    if force == previous_force:
        return state
    target = 1.0 if force > previous_force else -1.0
    step = abs(math.log((force + force_floor) / (previous_force + force_floor)))
    return target + (state - target) * math.exp(-step / log_scale)


@register_jitable
def fsr_reading_v1(
    force, drift, white, preload, saturation, lsb, hysteresis, state, tare, half_force, exponent, nonlinear
):
    """The v1 FSR: ``(reading, total force)`` for a spring force ``force`` (Eq. 13, N).

    The sensor is compressed by ``F = clip(force + preload + drift, 0, saturation)`` (drift
    is creep of the element); it reports ``c(F) (1 - hysteresis state / 2)`` (``fsr_curve``),
    plus the electronics' ``white`` noise, quantised by the ADC to ``lsb``, minus ``tare``
    (the reading at rest). ``state`` is the hysteresis state after this sample's force.
    """
    vp, slope = fsr_calibration(preload, half_force, exponent)
    return calibrated_fsr_reading_v1(
        force,
        drift,
        white,
        preload,
        saturation,
        lsb,
        hysteresis,
        state,
        tare,
        half_force,
        exponent,
        nonlinear,
        vp,
        slope,
    )


@register_jitable
def calibrated_fsr_reading_v1(
    force, drift, white, preload, saturation, lsb, hysteresis, state, tare, half_force, exponent, nonlinear, vp, slope
):
    """``fsr_reading_v1`` given ``(vp, slope) = fsr_calibration(preload, half_force, exponent)``."""
    total = min(max(force + preload + drift, 0.0), saturation)
    curve = calibrated_fsr_curve(total, preload, half_force, exponent, vp, slope) if nonlinear > 0.0 else total
    reading = curve * (1.0 - 0.5 * hysteresis * state)
    reading = max(reading + white, 0.0)
    if lsb > 0.0:
        reading = np.round(reading / lsb) * lsb
    return reading - tare, total
