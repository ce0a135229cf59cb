"""Parameters of the robot, contact, pipe noise, sensor and time grid (frozen dataclasses).

SI units unless the field name says otherwise. Each part can be switched off with its
boolean flag. ``pack_model`` flattens them into the float vector the compiled kernel reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .noise import ou_decay
from ..config.checks import (
    FINITE,
    FRACTION,
    NONNEGATIVE,
    POSITIVE,
    ConfigError,
    checked,
    integer,
    one_of,
    require_nonnegative,
    validate,
)
from .packing import pack


KERNEL_LAYOUTS = ("per_robot", "robots_innermost")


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
    kernel_layout : {"per_robot", "robots_innermost"}
        How the compiled kernel orders its work: ``"per_robot"`` (v0-v3,
        ``physics/kernel.py``: each robot's control step in turn) or ``"robots_innermost"``
        (v4, ``physics/lanes.py``: each RK4 substep for a block of robots at once, vectorised).
        The same equations; the rounding differs.
    """

    substep_s: float = checked(1e-3, POSITIVE)
    sample_rate_hz: float = checked(1000.0, POSITIVE)
    samples_per_control_step: int = checked(20, integer(minimum=1))
    kernel_layout: str = checked("per_robot", one_of(KERNEL_LAYOUTS))

    def __post_init__(self) -> None:
        validate(self)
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

    max_speed: float = checked(1.3, POSITIVE)
    speed_time_constant_s: float = checked(0.15, POSITIVE)
    max_acceleration: float = checked(2.0, POSITIVE)

    def __post_init__(self) -> None:
        validate(self)


FRICTION_MODELS = ("tanh", "dahl")
SEAL_MODELS = ("speed", "dwell")
ROUGHNESS_MODELS = ("temporal", "spatial")
NORMAL_GENERATORS = ("box_muller", "ziggurat")
# Per-section physics (drawn per scenario, one row per robot in the kernel): Coulomb
# coefficient, factor on the seal time constant, and the two sensors' extra gain factors.
SECTION_FIELDS = ("friction_coefficient", "seal_time_factor", "sensor1_gain", "sensor2_gain")
S_MU, S_SEAL_TIME, S_GAIN_1, S_GAIN_2 = range(4)
SECTION_SIZE = 4
# Largest spring count the compression-only spring model packs into the kernel's vector.
MAX_ENVELOPE_SPRINGS = 8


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
    friction_model : {"tanh", "dahl"}
        ``"tanh"``: friction sign ``tanh(v / v_eps)`` (v0). ``"dahl"``: a presliding (Dahl)
        state ``q`` with ``dq/dx = sign(dx) - q`` per ``presliding_length``: friction follows
        the travelled distance, not the speed, so a robot that stops keeps its last friction
        force (the drum stays deflected) and a reversal turns it over ``~2 presliding_length``.
    presliding_length : float
        Distance over which the Dahl state turns over, m.
    static_friction_ratio : float
        ``mu_s / mu`` of the membrane on the wall; only used to state and check the holding
        envelope (a held force never exceeds ``mu F <= mu_s F``), not in the dynamics.
    seal_model : {"speed", "dwell"}
        ``"speed"``: ``eta = 1 / (1 + (|v| / v_s)^2)`` (v0). ``"dwell"``: the membrane seals
        with a first-order time constant ``tau_m`` while the hole dwells under it for
        ``t_d = d / |v|``: ``eta = 1 - exp(-t_d / tau_m)``, with
        ``tau_m = seal_time_constant_s (seal_pressure_ref_bar / dp) ** seal_pressure_exponent``.
    seal_time_constant_s, seal_pressure_ref_bar, seal_pressure_exponent : float
        ``tau_m`` at the reference pressure (s), that pressure (bar) and its exponent.
    end_stop : bool
        A stiff one-sided stop past the tilt ``end_stop_tilt_deg`` (``sqrt(theta^2 + psi^2)``).
    end_stop_tilt_deg, end_stop_stiffness, end_stop_damping : float
        Stop angle (deg), stiffness (N m/rad) and contact damping (N m s/rad).
    compression_only_springs : bool
        A spring lifts off its seat when its extension exceeds its preload (the sensor
        preload ``SensorParams.preload``, since each sensor sits behind a spring): it then
        pushes with zero force instead of a negative one.
    membrane_detach : bool
        The membrane leaves the wall as the drum tilts: every wall force (leaks, joints,
        deposits) is scaled by ``1 - smoothstep((tilt - start) / (end - start))``.
    detach_start_deg, detach_end_deg : float
        Tilts at which the membrane starts to leave and has left the wall, deg.
    """

    friction_coefficient: float = checked(0.5, POSITIVE)
    band_length: float = checked(0.010, POSITIVE)
    smoothing_speed: float = checked(0.01, POSITIVE)
    approach_suction: bool = True
    approach_gain: float = checked(0.1, NONNEGATIVE)
    approach_length: float = checked(0.005, POSITIVE)
    seal_loss: bool = True
    seal_speed_ref: float = checked(1.0, POSITIVE)
    seal_diameter_ref_mm: float = checked(2.0, POSITIVE)
    bump_impact_per_speed: float = checked(0.5, NONNEGATIVE)
    friction_model: str = checked("tanh", one_of(FRICTION_MODELS))
    presliding_length: float = checked(5.0e-4, POSITIVE)
    static_friction_ratio: float = checked(1.2, FINITE)
    seal_model: str = checked("speed", one_of(SEAL_MODELS))
    seal_time_constant_s: float = checked(2.5e-3, POSITIVE)
    seal_pressure_ref_bar: float = checked(2.0, POSITIVE)
    seal_pressure_exponent: float = checked(1.0, NONNEGATIVE)
    end_stop: bool = False
    end_stop_tilt_deg: float = checked(6.0, POSITIVE)
    end_stop_stiffness: float = checked(20.0, POSITIVE)
    end_stop_damping: float = checked(0.02, NONNEGATIVE)
    compression_only_springs: bool = False
    membrane_detach: bool = False
    detach_start_deg: float = checked(3.0, POSITIVE)
    detach_end_deg: float = checked(5.0, FINITE)

    def __post_init__(self) -> None:
        validate(self)
        if not self.static_friction_ratio >= 1.0:  # 'not >=': NaN fails too
            raise ConfigError(
                f"ContactParams.static_friction_ratio={self.static_friction_ratio!r} "
                "must be >= 1 (static friction is at least the sliding friction)"
            )
        if not self.detach_end_deg > self.detach_start_deg:
            raise ConfigError(
                f"ContactParams.detach_end_deg={self.detach_end_deg!r} must exceed "
                f"detach_start_deg={self.detach_start_deg!r}"
            )

    def leak_force_args(self) -> tuple[float, float, float, float, float]:
        """The contact arguments of :func:`~leakgym.physics.contact.leak_normal_force` that
        follow ``(offset, speed, diameter, pressure)``, SI, with the switches applied.

        Returns
        -------
        band_length, approach_gain, approach_length, seal_speed_ref, seal_diameter_ref : float
            ``approach_gain`` is 0 without ``approach_suction``; ``seal_speed_ref`` is
            infinite without ``seal_loss``, which makes the seal efficiency exactly 1.
        """
        return (
            self.band_length,
            self.approach_gain if self.approach_suction else 0.0,
            self.approach_length,
            self.seal_speed_ref if self.seal_loss else math.inf,
            self.seal_diameter_ref_mm * 1e-3,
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
    roughness_model : {"temporal", "spatial"}
        ``"temporal"`` (v0): the Ornstein-Uhlenbeck process runs in time with
        ``roughness_correlation_time_s``. ``"spatial"``: it runs in the travelled distance with
        ``roughness_correlation_length`` (m), so the correlation time is ``length / |v|``; the
        torque is ``sigma(v) u(s)`` with ``u`` a unit-variance field of the wall.
    roughness_correlation_length : float
        Correlation length of the wall's roughness field, m ("spatial" only).
    stick_slip : bool
        Membrane stick-slip at low speed: a white (per sample) torque on both axes with std
        ``stick_slip_torque_std (|v| / v_c) exp(1 - |v| / v_c)``, largest at
        ``v_c = stick_slip_speed`` and zero at rest.
    stick_slip_torque_std, stick_slip_speed : float
        Peak std (N m) and the speed of the peak (m/s).
    normal_generator : {"box_muller", "ziggurat"}
        How the kernel turns its counter hashes into standard normals: ``"box_muller"``
        (v0-v2, :func:`~leakgym.physics.noise.counter_normals`) or ``"ziggurat"`` (v3,
        :func:`~leakgym.physics.ziggurat.counter_normals_ziggurat`, the same distribution
        at about half the cost). Different bits, so a different version.
    """

    sensor_white: bool = True
    sensor_noise_std: float = checked(0.01, NONNEGATIVE)
    roughness: bool = True
    roughness_std_at_ref: float = checked(2.0e-3, NONNEGATIVE)
    roughness_ref_speed: float = checked(1.0, POSITIVE)
    roughness_exponent: float = checked(1.0, NONNEGATIVE)
    roughness_correlation_time_s: float = checked(2.0e-3, POSITIVE)
    vibration: bool = True
    vibration_torque_per_speed: float = checked(1.0e-3, NONNEGATIVE)
    vibration_hz_per_speed: float = checked(30.0, NONNEGATIVE)
    drift: bool = True
    drift_std_per_sqrt_s: float = checked(0.005, NONNEGATIVE)
    roughness_model: str = checked("temporal", one_of(ROUGHNESS_MODELS))
    roughness_correlation_length: float = checked(0.005, POSITIVE)
    stick_slip: bool = False
    stick_slip_torque_std: float = checked(5.0e-4, NONNEGATIVE)
    stick_slip_speed: float = checked(0.05, POSITIVE)
    normal_generator: str = checked("box_muller", one_of(NORMAL_GENERATORS))

    def __post_init__(self) -> None:
        validate(self)

    @classmethod
    def off(cls) -> "NoiseParams":
        """All noise sources switched off."""
        return cls(sensor_white=False, roughness=False, vibration=False, drift=False, stick_slip=False)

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
            stick_slip_torque_std=self.stick_slip_torque_std * factor,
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
    hysteresis : bool
        Rate-independent (Duhem/Dahl-type) hysteresis of the FSR: the reading of the total
        force ``F`` is ``c(F) (1 - h m / 2)``, with ``m`` turning towards ``sign(dF)`` over a
        relative force change, ``dm = (sign(dF) - m) |d ln(F + F_0)| / rho``. A saturated
        loop is ``h c(F)`` wide (unloading reads higher), ``h = hysteresis_fraction``; the
        sensor is tared in the middle of its loop (``m = 0``).
    hysteresis_fraction, hysteresis_log_scale, hysteresis_force_floor : float
        ``h``, ``rho`` (the relative force change over which ``m`` turns over; ``rho > h``
        keeps the reading monotone) and ``F_0`` (N).
    nonlinear : bool
        The FSR's conductance ``G = G_h (F / fsr_half_force) ** fsr_exponent`` read through
        a voltage divider, ``V = x / (1 + x)`` with ``x = G / G_h``, and converted back to
        newtons with the slope at the preload:
        ``c(F) = P + (V(F) - V(P)) / V'(P)``.
    fsr_half_force, fsr_exponent : float
        Force at which the FSR's resistance equals the divider resistor (``V = 1/2``), N,
        and the exponent of the conductance-force law.

    Notes
    -----
    With ``hysteresis`` or ``nonlinear`` on, drift (creep) acts on the force, the curve and
    hysteresis on the result, and the white noise (electronics) after them.
    """

    fsr_effects: bool = True
    preload: float = checked(2.0, NONNEGATIVE)
    saturation: float = checked(20.0, POSITIVE)
    adc_lsb: float = checked(0.002, NONNEGATIVE)
    hysteresis: bool = False
    hysteresis_fraction: float = checked(0.10, FRACTION)
    hysteresis_log_scale: float = checked(0.35, POSITIVE)
    hysteresis_force_floor: float = checked(0.1, POSITIVE)
    nonlinear: bool = False
    fsr_half_force: float = checked(10.0, POSITIVE)
    fsr_exponent: float = checked(1.0, POSITIVE)

    def __post_init__(self) -> None:
        validate(self)
        if not self.preload < self.saturation:
            raise ConfigError(f"SensorParams.preload={self.preload!r} must be below saturation={self.saturation!r}")


# Fields of the packed model vector read by the kernel, in column order. Each has a module
# constant ``M_<NAME>`` (its first column, as ``packing.column_indices`` numbers it); ``pack_model``
# fills them by name. Switched-off effects are packed as zeros (zero = off = v0).
MODEL_FIELDS = (
    "substep",
    "substeps_per_sample",
    "samples_per_step",
    "max_speed",
    "speed_tau",
    "max_accel",
    "mu",
    "band",
    "veps",
    "approach_gain",
    "approach_length",
    "seal_speed",
    "seal_diameter",
    "bump_impact",
    "white_std",
    "rough_std",
    "rough_ref_speed",
    "rough_exp",
    "rough_decay",
    "rough_innov",
    "vib_torque",
    "vib_hz",
    "drift_step",
    "fsr",
    "preload",
    "saturation",
    "lsb",
    # v1 effects (zero = off, which is v0's behaviour).
    "dahl",
    "presliding",
    "seal_dwell",
    "seal_tau",
    "seal_p_ref",
    "seal_p_exp",
    "stop",
    "stop_tilt",
    "stop_k",
    "stop_c",
    "slack",
    "slack_k_ref",
    "n_springs",
    "detach",
    "detach_start",
    "detach_end",
    "rough_spatial",
    "rough_length",
    "sample_period",
    "stick_std",
    "stick_speed",
    "hyst",
    "hyst_scale",
    "hyst_floor",
    "nonlinear",
    "fsr_half",
    "fsr_exp",
    "ziggurat",  # v3: normals by the ziggurat method instead of Box-Muller
    "lanes",  # v4: the robots-innermost kernel (physics/lanes.py)
    "springs",  # MAX_ENVELOPE_SPRINGS rows of (sin kappa, cos kappa, r, k), nominal drum (last)
)
MODEL_WIDTHS = {"springs": 4 * MAX_ENVELOPE_SPRINGS}
# First column of each field, and M_SIZE the table's width: written out so that grep, an IDE and
# a linter see them; tests/test_packing.py checks them against packing.column_indices.
M_SUBSTEP = 0
M_SUBSTEPS_PER_SAMPLE = 1
M_SAMPLES_PER_STEP = 2
M_MAX_SPEED = 3
M_SPEED_TAU = 4
M_MAX_ACCEL = 5
M_MU = 6
M_BAND = 7
M_VEPS = 8
M_APPROACH_GAIN = 9
M_APPROACH_LENGTH = 10
M_SEAL_SPEED = 11
M_SEAL_DIAMETER = 12
M_BUMP_IMPACT = 13
M_WHITE_STD = 14
M_ROUGH_STD = 15
M_ROUGH_REF_SPEED = 16
M_ROUGH_EXP = 17
M_ROUGH_DECAY = 18
M_ROUGH_INNOV = 19
M_VIB_TORQUE = 20
M_VIB_HZ = 21
M_DRIFT_STEP = 22
M_FSR = 23
M_PRELOAD = 24
M_SATURATION = 25
M_LSB = 26
M_DAHL = 27
M_PRESLIDING = 28
M_SEAL_DWELL = 29
M_SEAL_TAU = 30
M_SEAL_P_REF = 31
M_SEAL_P_EXP = 32
M_STOP = 33
M_STOP_TILT = 34
M_STOP_K = 35
M_STOP_C = 36
M_SLACK = 37
M_SLACK_K_REF = 38
M_N_SPRINGS = 39
M_DETACH = 40
M_DETACH_START = 41
M_DETACH_END = 42
M_ROUGH_SPATIAL = 43
M_ROUGH_LENGTH = 44
M_SAMPLE_PERIOD = 45
M_STICK_STD = 46
M_STICK_SPEED = 47
M_HYST = 48
M_HYST_SCALE = 49
M_HYST_FLOOR = 50
M_NONLINEAR = 51
M_FSR_HALF = 52
M_FSR_EXP = 53
M_ZIGGURAT = 54
M_LANES = 55
M_SPRINGS = 56
M_SIZE = 88


def pack_model(
    contact: ContactParams,
    noise: NoiseParams,
    sensor: SensorParams,
    robot: RobotParams,
    timing: TimingParams,
    drum=None,
) -> np.ndarray:
    """Flatten the model parameters into the float64 vector the kernel reads.

    Switched-off parts are packed as zero magnitudes, so the kernel has no flags to test.
    ``drum`` (a :class:`~leakgym.physics.drum_params.DrumParams`) supplies the nominal spring
    layout for ``compression_only_springs``; it is required only then.
    """
    values = dict(slack=0.0, slack_k_ref=0.0, n_springs=0.0, springs=0.0)  # compression-only springs off
    dt_sample = timing.sample_period_s
    decay, innovation = ou_decay(dt_sample, noise.roughness_correlation_time_s)
    values["substep"] = timing.substep_s
    values["substeps_per_sample"] = timing.substeps_per_sample
    values["samples_per_step"] = timing.samples_per_control_step
    values["max_speed"] = robot.max_speed
    values["speed_tau"] = robot.speed_time_constant_s
    values["max_accel"] = robot.max_acceleration
    values["mu"] = contact.friction_coefficient
    values["veps"] = contact.smoothing_speed
    (
        values["band"],
        values["approach_gain"],
        values["approach_length"],
        values["seal_speed"],
        values["seal_diameter"],
    ) = contact.leak_force_args()
    values["bump_impact"] = contact.bump_impact_per_speed
    values["white_std"] = noise.sensor_noise_std if noise.sensor_white else 0.0
    values["rough_std"] = noise.roughness_std_at_ref if noise.roughness else 0.0
    values["rough_ref_speed"] = noise.roughness_ref_speed
    values["rough_exp"] = noise.roughness_exponent
    values["rough_decay"] = decay
    values["rough_innov"] = innovation
    values["vib_torque"] = noise.vibration_torque_per_speed if noise.vibration else 0.0
    values["vib_hz"] = noise.vibration_hz_per_speed
    values["drift_step"] = noise.drift_std_per_sqrt_s * math.sqrt(dt_sample) if noise.drift else 0.0
    values["fsr"] = 1.0 if sensor.fsr_effects else 0.0
    values["preload"] = sensor.preload
    values["saturation"] = sensor.saturation
    values["lsb"] = sensor.adc_lsb
    # v1 effects.
    values["dahl"] = 1.0 if contact.friction_model == "dahl" else 0.0
    values["presliding"] = contact.presliding_length
    values["seal_dwell"] = 1.0 if (contact.seal_model == "dwell" and contact.seal_loss) else 0.0
    values["seal_tau"] = contact.seal_time_constant_s
    values["seal_p_ref"] = contact.seal_pressure_ref_bar * 1e5
    values["seal_p_exp"] = contact.seal_pressure_exponent
    values["stop"] = 1.0 if contact.end_stop else 0.0
    values["stop_tilt"] = math.radians(contact.end_stop_tilt_deg)
    values["stop_k"] = contact.end_stop_stiffness
    values["stop_c"] = contact.end_stop_damping
    values["detach"] = 1.0 if contact.membrane_detach else 0.0
    values["detach_start"] = math.radians(contact.detach_start_deg)
    values["detach_end"] = math.radians(contact.detach_end_deg)
    values["rough_spatial"] = 1.0 if noise.roughness_model == "spatial" else 0.0
    values["rough_length"] = noise.roughness_correlation_length
    values["sample_period"] = dt_sample
    values["stick_std"] = noise.stick_slip_torque_std if noise.stick_slip else 0.0
    values["stick_speed"] = noise.stick_slip_speed
    values["hyst"] = sensor.hysteresis_fraction if (sensor.hysteresis and sensor.fsr_effects) else 0.0
    values["hyst_scale"] = sensor.hysteresis_log_scale
    values["hyst_floor"] = sensor.hysteresis_force_floor
    values["nonlinear"] = 1.0 if (sensor.nonlinear and sensor.fsr_effects) else 0.0
    values["fsr_half"] = sensor.fsr_half_force
    values["fsr_exp"] = sensor.fsr_exponent
    values["ziggurat"] = 1.0 if noise.normal_generator == "ziggurat" else 0.0
    values["lanes"] = 1.0 if timing.kernel_layout == "robots_innermost" else 0.0
    if contact.compression_only_springs:
        if drum is None:
            raise ConfigError(
                "ContactParams.compression_only_springs needs the drum's spring layout "
                "(pack_model(..., drum=DrumParams))"
            )
        if drum.n_springs > MAX_ENVELOPE_SPRINGS:
            raise ConfigError(
                f"ContactParams.compression_only_springs supports at most "
                f"{MAX_ENVELOPE_SPRINGS} springs, the drum has {drum.n_springs}"
            )
        values["slack"] = 1.0
        values["slack_k_ref"] = drum.k_ss + drum.k_cc
        values["n_springs"] = drum.n_springs
        springs = np.zeros((MAX_ENVELOPE_SPRINGS, 4))
        for i, (kappa, r, k) in enumerate(zip(drum.spring_angles_rad, drum.spring_radii, drum.spring_stiffness)):
            springs[i] = (math.sin(kappa), math.cos(kappa), r, k)
        values["springs"] = springs.ravel()
    return pack(MODEL_FIELDS, values, MODEL_WIDTHS)
