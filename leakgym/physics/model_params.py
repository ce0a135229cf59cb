"""Parameters of the robot, contact, pipe noise, sensor and time grid (frozen dataclasses).

SI units unless the field name says otherwise. Each part can be switched off with its
boolean flag. ``pack_model`` flattens them into the float vector the compiled kernel reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .noise import ou_decay
from ..validation import ConfigError, require_int, require_nonnegative, require_positive


def _validate(obj, positive=(), nonnegative=()) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.type in ("bool", bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{type(obj).__name__}.{f.name} must be true or false, got {value!r}")
        elif f.name in positive:
            require_positive(f"{type(obj).__name__}.{f.name}", value)
        elif f.name in nonnegative:
            require_nonnegative(f"{type(obj).__name__}.{f.name}", value)


@dataclass(frozen=True)
class TimingParams:
    """Time grid: integrator substep, sensor sampling and control step.

    Parameters
    ----------
    substep_s : float
        Fixed RK4 step, s. Must divide the sensor period.
    sample_rate_hz : float
        Sensor sampling rate, Hz.
    samples_per_control_step : int
        Sensor samples per environment step (20 at 1 kHz is a 20 ms control step).
    """

    substep_s: float = 1e-3
    sample_rate_hz: float = 1000.0
    samples_per_control_step: int = 20

    def __post_init__(self) -> None:
        _validate(self, positive=("substep_s", "sample_rate_hz"))
        require_int("TimingParams.samples_per_control_step", self.samples_per_control_step, minimum=1)
        ratio = 1.0 / (self.sample_rate_hz * self.substep_s)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"TimingParams.substep_s={self.substep_s!r} must divide the sensor period "
                f"1/sample_rate_hz={1.0 / self.sample_rate_hz!r} a whole number of times"
            )

    @property
    def sample_period_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def substeps_per_sample(self) -> int:
        return int(round(1.0 / (self.sample_rate_hz * self.substep_s)))

    @property
    def control_period_s(self) -> float:
        return self.samples_per_control_step / self.sample_rate_hz


@dataclass(frozen=True)
class RobotParams:
    """Drive limits: the speed follows the command through a first-order lag, rate-limited.

    Parameters
    ----------
    max_speed : float
        Speed for a normalised command of +-1, m/s.
    speed_time_constant_s : float
        Time constant of the speed loop, s.
    max_acceleration : float
        Bound on |dv/dt|, m/s^2.
    """

    max_speed: float = 1.3
    speed_time_constant_s: float = 0.15
    max_acceleration: float = 2.0

    def __post_init__(self) -> None:
        _validate(self, positive=("max_speed", "speed_time_constant_s", "max_acceleration"))


@dataclass(frozen=True)
class ContactParams:
    """Membrane-wall contact: Eq. 1-2 plus leakgym's seal and approach choices.

    Parameters
    ----------
    friction_coefficient : float
        ``mu`` in the Coulomb law ``F_z = mu F`` (the default ``g`` of Eq. 2).
    band_length : float
        Axial length ``l_c`` of the membrane's contact band, m.
    smoothing_speed : float
        ``v_eps`` in ``tanh(v / v_eps)``, which smooths the friction sign at v = 0, m/s.
    approach_suction : bool
        Pre-contact suction (Fig. 1 a-b); ``approach_gain`` of full strength.
    approach_gain, approach_length : float
        Strength (fraction of full) and decay length (m) of the pre-contact suction.
    seal_loss : bool
        If true, the seal efficiency ``1 / (1 + (|v| / v_s)^2)`` with
        ``v_s = seal_speed_ref * d / seal_diameter_ref_mm`` weakens small leaks at speed.
    seal_speed_ref, seal_diameter_ref_mm : float
        ``v_s`` (m/s) at the reference hole diameter (mm).
    bump_impact_per_speed : float
        Joints and deposits push harder at speed: force factor ``1 + c |v|``, s/m.
    """

    friction_coefficient: float = 0.5
    band_length: float = 0.010
    smoothing_speed: float = 0.01
    approach_suction: bool = True
    approach_gain: float = 0.1
    approach_length: float = 0.005
    seal_loss: bool = True
    seal_speed_ref: float = 1.0
    seal_diameter_ref_mm: float = 2.0
    bump_impact_per_speed: float = 0.5

    def __post_init__(self) -> None:
        _validate(
            self,
            positive=("friction_coefficient", "band_length", "smoothing_speed", "approach_length",
                      "seal_speed_ref", "seal_diameter_ref_mm"),
            nonnegative=("approach_gain", "bump_impact_per_speed"),
        )


@dataclass(frozen=True)
class NoiseParams:
    """Pipe and sensor noise. Each source has a switch; ``NoiseParams.off()`` disables all.

    Parameters
    ----------
    sensor_white : bool
        White sensor noise of ``sensor_noise_std`` (N) per sample.
    roughness : bool
        Band-limited wall-roughness torque on both axes (Ornstein-Uhlenbeck with correlation
        time ``roughness_correlation_time_s``), std ``roughness_std_at_ref`` (N m) at
        ``roughness_ref_speed`` (m/s), scaling as ``|v| ** roughness_exponent``.
    vibration : bool
        Wheel/motor vibration torque ``vibration_torque_per_speed * |v|`` (N m per m/s) at
        frequency ``vibration_hz_per_speed * |v|`` (Hz per m/s), random phase per episode.
    drift : bool
        Random-walk sensor offset, ``drift_std_per_sqrt_s`` N per sqrt(s).
    """

    sensor_white: bool = True
    sensor_noise_std: float = 0.01
    roughness: bool = True
    roughness_std_at_ref: float = 2.0e-3
    roughness_ref_speed: float = 1.0
    roughness_exponent: float = 1.0
    roughness_correlation_time_s: float = 2.0e-3
    vibration: bool = True
    vibration_torque_per_speed: float = 1.0e-3
    vibration_hz_per_speed: float = 30.0
    drift: bool = True
    drift_std_per_sqrt_s: float = 0.005

    def __post_init__(self) -> None:
        _validate(
            self,
            positive=("roughness_ref_speed", "roughness_correlation_time_s"),
            nonnegative=("sensor_noise_std", "roughness_std_at_ref", "roughness_exponent",
                         "vibration_torque_per_speed", "vibration_hz_per_speed", "drift_std_per_sqrt_s"),
        )

    @classmethod
    def off(cls) -> "NoiseParams":
        """All noise sources switched off."""
        return cls(sensor_white=False, roughness=False, vibration=False, drift=False)

    def scaled(self, factor: float) -> "NoiseParams":
        """A copy with every noise magnitude multiplied by ``factor``."""
        from dataclasses import replace

        factor = require_nonnegative("noise scale factor", factor)
        return replace(
            self,
            sensor_noise_std=self.sensor_noise_std * factor,
            roughness_std_at_ref=self.roughness_std_at_ref * factor,
            vibration_torque_per_speed=self.vibration_torque_per_speed * factor,
            drift_std_per_sqrt_s=self.drift_std_per_sqrt_s * factor,
        )


@dataclass(frozen=True)
class SensorParams:
    """Force-sensing resistor (FSR 400) effects on the Eq. 13 spring forces.

    Parameters
    ----------
    fsr_effects : bool
        Apply preload, compression-only reading, saturation and quantisation.
    preload : float
        Spring preload seen by the sensor at rest, N (tared out of the reading).
    saturation : float
        Largest force the sensor reports, N.
    adc_lsb : float
        ADC quantisation step, N (0 disables quantisation).
    """

    fsr_effects: bool = True
    preload: float = 2.0
    saturation: float = 20.0
    adc_lsb: float = 0.002

    def __post_init__(self) -> None:
        _validate(self, positive=("saturation",), nonnegative=("preload", "adc_lsb"))
        if self.preload >= self.saturation:
            raise ConfigError(
                f"SensorParams.preload={self.preload!r} must be below saturation={self.saturation!r}"
            )


# Indices into the packed model vector read by the kernel.
(
    M_SUBSTEP, M_SUBSTEPS_PER_SAMPLE, M_SAMPLES_PER_STEP,
    M_MAX_SPEED, M_SPEED_TAU, M_MAX_ACCEL,
    M_MU, M_BAND, M_VEPS, M_APPROACH_GAIN, M_APPROACH_LENGTH, M_SEAL_SPEED,
    M_SEAL_DIAMETER, M_BUMP_IMPACT,
    M_WHITE_STD, M_ROUGH_STD, M_ROUGH_REF_SPEED, M_ROUGH_EXP, M_ROUGH_DECAY, M_ROUGH_INNOV,
    M_VIB_TORQUE, M_VIB_HZ, M_DRIFT_STEP,
    M_FSR, M_PRELOAD, M_SATURATION, M_LSB,
    M_SIZE,
) = range(28)


def pack_model(contact: ContactParams, noise: NoiseParams, sensor: SensorParams,
               robot: RobotParams, timing: TimingParams) -> np.ndarray:
    """Flatten the model parameters into the float64 vector the kernel reads.

    Switched-off parts are packed as zero magnitudes, so the kernel has no flags to test.
    """
    out = np.zeros(M_SIZE)
    dt_sample = timing.sample_period_s
    decay, innovation = ou_decay(dt_sample, noise.roughness_correlation_time_s)
    out[M_SUBSTEP] = timing.substep_s
    out[M_SUBSTEPS_PER_SAMPLE] = timing.substeps_per_sample
    out[M_SAMPLES_PER_STEP] = timing.samples_per_control_step
    out[M_MAX_SPEED] = robot.max_speed
    out[M_SPEED_TAU] = robot.speed_time_constant_s
    out[M_MAX_ACCEL] = robot.max_acceleration
    out[M_MU] = contact.friction_coefficient
    out[M_BAND] = contact.band_length
    out[M_VEPS] = contact.smoothing_speed
    out[M_APPROACH_GAIN] = contact.approach_gain if contact.approach_suction else 0.0
    out[M_APPROACH_LENGTH] = contact.approach_length
    # An infinite seal speed makes the seal efficiency exactly 1 (seal loss off).
    out[M_SEAL_SPEED] = contact.seal_speed_ref if contact.seal_loss else math.inf
    out[M_SEAL_DIAMETER] = contact.seal_diameter_ref_mm * 1e-3
    out[M_BUMP_IMPACT] = contact.bump_impact_per_speed
    out[M_WHITE_STD] = noise.sensor_noise_std if noise.sensor_white else 0.0
    out[M_ROUGH_STD] = noise.roughness_std_at_ref if noise.roughness else 0.0
    out[M_ROUGH_REF_SPEED] = noise.roughness_ref_speed
    out[M_ROUGH_EXP] = noise.roughness_exponent
    out[M_ROUGH_DECAY] = decay
    out[M_ROUGH_INNOV] = innovation
    out[M_VIB_TORQUE] = noise.vibration_torque_per_speed if noise.vibration else 0.0
    out[M_VIB_HZ] = noise.vibration_hz_per_speed
    out[M_DRIFT_STEP] = noise.drift_std_per_sqrt_s * math.sqrt(dt_sample) if noise.drift else 0.0
    out[M_FSR] = 1.0 if sensor.fsr_effects else 0.0
    out[M_PRELOAD] = sensor.preload
    out[M_SATURATION] = sensor.saturation
    out[M_LSB] = sensor.adc_lsb
    return out
