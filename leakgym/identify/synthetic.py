"""Simulated recordings with known ("hidden") parameters: taps of the drum at rest and leak-free constant-speed runs.

They stand in for a real robot's recordings in round-trip tests, the identification
benchmark and the shipped example (which says it is simulated). Taps go through the
nonlinear drum (Eq. 12) and the sensor chain (:mod:`.sensor`) with white noise, drift and
the ADC step; runs are driven through the batched simulator itself on a section with no
joints, deposits or leaks.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..envs.config import LATEST_VERSION, build_config
from ..paper.experiments import simulate_nonlinear
from ..physics.drum import sensor_forces
from ..physics.drum_params import DrumParams
from ..recordings import Recording
from ..simulator import BatchSimulator, SimulatorParams
from .drum import drum_from_modes
from .sensor import sensor_readings

# Leak-free runs at these speeds (m/s; 0 is a recording at rest) identify the noise model.
DEFAULT_RUN_SPEEDS = (0.0, 0.05, 0.2, 0.5, 0.9)


@dataclass(frozen=True)
class HiddenParams:
    """Parameters a synthetic robot is simulated with (what identification should recover).

    Attributes
    ----------
    simulator : SimulatorParams
        Every physical parameter (the drum, the noise and the sensor among them).
    """

    simulator: SimulatorParams

    @property
    def drum(self) -> DrumParams:
        return self.simulator.drum


def base_simulator(version: str = LATEST_VERSION, **sections) -> SimulatorParams:
    """The simulator of env ``version`` on a clean section: no joints, deposits or leaks,
    no per-section draws of the drum, friction, seal or sensor gains."""
    scenario = {
        "joints": False,
        "deposits": False,
        "leak_count_range": [0, 0],
        "drum_variation": 0.0,
        "friction_coefficient_range": None,
        "seal_time_variation": 0.0,
        "sensor_gain_variation": 0.0,
        **sections.pop("scenario", {}),
    }
    return build_config(version=version, scenario=scenario, **sections).simulator


def draw_hidden(rng: np.random.Generator, base: SimulatorParams | None = None, spread: float = 1.0) -> HiddenParams:
    """Draw a robot: the base drum's modes and sensor B angle and every noise level perturbed.

    The drum's frequencies vary log-normally by ``0.1 spread``, its damping ratios by
    ``0.25 spread``, sensor B's angle by ``3 spread`` degrees; each noise level is scaled
    log-uniformly in ``[0.5, 2]`` (``spread=1``: the span of the datasets' noise
    randomisation), the roughness exponent is uniform in [0, 0.5], the correlation length
    log-uniform in [2, 10] mm and the vibration frequency per speed uniform in [20, 40] Hz s/m.
    The sensor is the base's (identification keeps its hysteresis fraction).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    base = base_simulator() if base is None else base
    wn, zeta = base.drum.natural_frequencies, base.drum.damping_ratios
    g = rng.standard_normal(5)
    drum = drum_from_modes(
        base.drum,
        wn[0] * math.exp(0.1 * spread * g[0]),
        zeta[0] * math.exp(0.25 * spread * g[1]),
        wn[1] * math.exp(0.1 * spread * g[2]),
        zeta[1] * math.exp(0.25 * spread * g[3]),
        base.drum.sensor_angles_rad[1] + math.radians(3.0 * spread) * g[4],
    )

    def scale() -> float:
        return float(math.exp(rng.uniform(math.log(0.5), math.log(2.0)) * spread))

    n = base.noise
    noise = dataclasses.replace(
        n,
        sensor_noise_std=n.sensor_noise_std * scale(),
        roughness_std_at_ref=n.roughness_std_at_ref * scale(),
        roughness_exponent=float(rng.uniform(0.0, 0.5)),
        roughness_correlation_length=float(math.exp(rng.uniform(math.log(2e-3), math.log(10e-3)))),
        roughness_correlation_time_s=n.roughness_correlation_time_s * scale(),
        stick_slip_torque_std=n.stick_slip_torque_std * scale(),
        drift_std_per_sqrt_s=n.drift_std_per_sqrt_s * scale(),
        vibration_torque_per_speed=n.vibration_torque_per_speed * scale(),
        vibration_hz_per_speed=float(rng.uniform(20.0, 40.0)),
    )
    return HiddenParams(dataclasses.replace(base, drum=drum, noise=noise))


def simulate_taps(
    hidden: HiddenParams,
    rng: np.random.Generator,
    directions_deg=(0.0, 90.0, 45.0),
    tilt_deg: float = 1.0,
    duration_s: float = 0.5,
    pre_s: float = 0.05,
) -> list[Recording]:
    """Tap the drum at rest once per direction: an impulse about the axis at that angle
    (0: about x, 90: about y) sized for a ``tilt_deg`` swing, recorded ``pre_s`` before it
    and ``duration_s`` in all at the simulator's rate."""
    p = hidden.simulator
    drum = p.drum
    rate = p.timing.sample_rate_hz
    t = np.arange(round(duration_s * rate)) / rate
    onset = pre_s + rng.uniform(0.0, 1.0) / rate
    wn = drum.natural_frequencies
    out = []
    for k, direction in enumerate(directions_deg):
        a = math.radians(direction)
        rates = math.radians(tilt_deg) * np.array([wn[0] * math.cos(a), wn[1] * math.sin(a)])
        after = t >= onset
        grid = np.concatenate([[onset], t[after]])
        states = simulate_nonlinear(drum, [[0.0, rates[0], 0.0, rates[1]]], grid, rtol=1e-9, atol=1e-12)[0][1:]
        forces = np.zeros((t.size, 2))
        forces[after] = sensor_forces(states, drum)
        out.append(_read(forces, p, rng, t, np.zeros(t.size), f"simulated tap {k} ({direction:g} deg)"))
    return out


def _read(forces, p: SimulatorParams, rng, t, speed, source) -> Recording:
    n = p.noise
    dt = 1.0 / p.timing.sample_rate_hz
    white = rng.standard_normal(forces.shape) * (n.sensor_noise_std if n.sensor_white else 0.0)
    drift = np.cumsum(rng.standard_normal(forces.shape), axis=0) * (
        n.drift_std_per_sqrt_s * math.sqrt(dt) if n.drift else 0.0
    )
    readings = sensor_readings(forces, p.sensor, drift=drift, white=white)
    return Recording(time=t, force_a=readings[:, 0], force_b=readings[:, 1], speed=speed, source=source)


def simulate_runs(
    hidden: HiddenParams,
    rng: np.random.Generator,
    speeds=DEFAULT_RUN_SPEEDS,
    duration_s: float = 8.0,
    settle_s: float = 1.0,
) -> list[Recording]:
    """Leak-free runs at constant ``speeds`` (m/s) on a clean section, one robot each, through
    the batched simulator; ``settle_s`` of each is dropped (the drum and the noise reach
    steady state). A speed of 0 is a recording at rest."""
    p = hidden.simulator
    if max(speeds) > p.robot.max_speed:
        raise ValueError(f"speeds must not exceed robot.max_speed={p.robot.max_speed!r}, got {max(speeds)!r}")
    sim = BatchSimulator(p, len(speeds))
    for i, v in enumerate(speeds):
        scenario = p.sample_scenario(rng)
        sim.load(i, scenario, position=p.scenario.start_margin, speed=float(v))
    commands = np.asarray(speeds, dtype=np.float64) / p.robot.max_speed
    steps = math.ceil((duration_s + settle_s) / p.timing.control_period_s)
    forces, kin = [], []
    for _ in range(steps):
        out = sim.step(commands)
        forces.append(out.forces)
        kin.append(out.kinematics)
    forces = np.concatenate(forces, axis=1)
    kin = np.concatenate(kin, axis=1)
    rate = p.timing.sample_rate_hz
    skip = round(settle_s * rate)
    t = np.arange(forces.shape[1] - skip) / rate
    return [
        Recording(
            time=t,
            force_a=forces[i, skip:, 0],
            force_b=forces[i, skip:, 1],
            speed=kin[i, skip:, 1],
            source=f"simulated run {i} ({v:g} m/s)",
        )
        for i, v in enumerate(speeds)
    ]


def write_example(path, seed: int = 0) -> HiddenParams:
    """Write the small shipped example (``examples/recording_example.csv``): three taps and four
    short leak-free runs of one simulated robot in one CSV (a ``segment`` per recording), with
    the hidden values it was simulated with in its comment header. Returns those values."""
    from ..recordings import write_csv
    from .drum import drum_truth
    from .noise import noise_truth

    rng = np.random.default_rng(seed)
    hidden = draw_hidden(rng, spread=0.5)
    taps = simulate_taps(hidden, rng, duration_s=0.4)
    runs = simulate_runs(hidden, rng, speeds=(0.0, 0.05, 0.3, 0.8), duration_s=1.0, settle_s=0.5)
    truth = {**drum_truth(hidden.drum), **noise_truth(hidden.simulator.noise)}
    comment = "\n".join(
        [
            "SIMULATED recording, not measured: leakgym's simulator (PipeInspection-v4 physics) with hidden",
            f"parameters drawn by leakgym.identify.synthetic.write_example(seed={seed}).",
            "Segments 0-2: taps of the drum at rest; 3-6: leak-free runs at 0, 0.05, 0.3 and 0.8 m/s.",
            "Hidden values: " + ", ".join(f"{k}={v:.6g}" for k, v in truth.items()),
        ]
    )
    write_csv([*taps, *runs], path, comment=comment, digits=4)
    return hidden
