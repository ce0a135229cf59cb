"""The force sensors' reading chain on a whole trace: Eq. 13's spring force through the FSR model, sample by sample.

The compiled kernel reads each sensor inside its integration loop; identification needs the
same chain on a given noise-free trace (a forward model), so this loop calls the kernel's own
per-sample functions (:mod:`leakgym.physics.noise`) in the same order: the hysteresis state
follows the total force, the reading is the calibrated FSR curve scaled by the loop, minus the
tare. White noise and drift are additive inputs (zero in a forward model).
"""

from __future__ import annotations

import numba
import numpy as np

from ..physics.model_params import SensorParams
from ..physics.noise import calibrated_fsr_reading_v1, fsr_calibration, fsr_reading, hysteresis_update


@numba.njit(cache=True)
def _chain(y, drift, white, fsr, preload, saturation, lsb, hyst, hyst_scale, hyst_floor, half, exponent, nonlinear):
    n, m = y.shape
    out = np.empty_like(y)
    vp, slope = fsr_calibration(preload, half, exponent)
    for j in range(m):
        state = 0.0
        previous = preload
        for i in range(n):
            if hyst > 0.0 or nonlinear > 0.0:
                total = min(max(y[i, j] + preload + drift[i, j], 0.0), saturation)
                if hyst > 0.0:
                    state = hysteresis_update(state, total, previous, hyst_scale, hyst_floor)
                reading, previous = calibrated_fsr_reading_v1(
                    y[i, j],
                    drift[i, j],
                    white[i, j],
                    preload,
                    saturation,
                    lsb,
                    hyst,
                    state,
                    preload,
                    half,
                    exponent,
                    nonlinear,
                    vp,
                    slope,
                )
                out[i, j] = reading
            else:
                value = y[i, j] + drift[i, j] + white[i, j]
                out[i, j] = fsr_reading(value, preload, saturation, lsb) if fsr > 0.0 else value
    return out


def sensor_readings(
    forces: np.ndarray,
    sensor: SensorParams,
    drift: np.ndarray | None = None,
    white: np.ndarray | None = None,
    quantise: bool = True,
) -> np.ndarray:
    """What the two FSRs report for spring forces ``forces`` (Eq. 13), as the simulator reads them.

    Parameters
    ----------
    forces : numpy.ndarray, shape (T, 2)
        Noise-free sensor forces ``[y1, y2]``, N, starting from rest (the hysteresis state
        and the previous force start as :meth:`leakgym.simulator.BatchSimulator.load` sets them).
    sensor : SensorParams
    drift, white : numpy.ndarray, shape (T, 2), optional
        Drift of the element and electronics' white noise, N (default zeros).
    quantise : bool
        Apply the ADC step ``sensor.adc_lsb`` (a forward model for least squares leaves it off:
        a staircase has no useful derivative).

    Returns
    -------
    numpy.ndarray, shape (T, 2)
        Tared readings, N.
    """
    y = np.ascontiguousarray(forces, dtype=np.float64)
    zeros = np.zeros_like(y)
    drift = zeros if drift is None else np.ascontiguousarray(drift, dtype=np.float64)
    white = zeros if white is None else np.ascontiguousarray(white, dtype=np.float64)
    effects = sensor.fsr_effects
    return _chain(
        y,
        drift,
        white,
        1.0 if effects else 0.0,
        sensor.preload,
        sensor.saturation,
        sensor.adc_lsb if (quantise and effects) else 0.0,
        sensor.hysteresis_fraction if (effects and sensor.hysteresis) else 0.0,
        sensor.hysteresis_log_scale,
        sensor.hysteresis_force_floor,
        sensor.fsr_half_force,
        sensor.fsr_exponent,
        1.0 if (effects and sensor.nonlinear) else 0.0,
    )


def small_signal_power_gain(sensor: SensorParams, std: float, rate_hz: float, band_hz=(15.0, 35.0)) -> float:
    """Power gain of the reading chain for a narrow-band force of standard deviation ``std`` (N).

    The hysteresis loop shrinks small oscillations about the preload (by about 13 % in
    amplitude for the v1 sensor at 0.01 N) and the FSR curve bends large ones, so a spectrum
    of the readings is the force's spectrum times this factor. The probe is a deterministic
    multisine of 64 tones spread over ``band_hz`` (the drum's resonance band, where the
    torque-driven noise lies) with Schroeder phases, 8 s at ``rate_hz``.

    Returns
    -------
    float
        ``var(reading) / var(force)`` (1 for a linear chain).
    """
    if not (std > 0.0 and np.isfinite(std)):
        return 1.0
    t = np.arange(round(8.0 * rate_hz)) / rate_hz
    k = np.arange(64)
    freqs = np.linspace(band_hz[0], band_hz[1], k.size)
    phases = np.pi * k * (k + 1) / k.size
    probe = np.sin(2.0 * np.pi * np.outer(t, freqs) + phases).sum(axis=1)
    probe *= std / probe.std()
    out = sensor_readings(np.stack([probe, probe], axis=1), sensor, quantise=False)[:, 0]
    out = out - out.mean()
    return float(out.var() / probe.var())
