"""The batched simulator: N robots in N pipe sections, advanced one control step at a time.

``SimulatorParams`` groups every physical parameter. ``BatchSimulator`` owns the per-robot
state arrays, loads scenarios into rows, and calls the compiled kernel; it never
re-derives physics. The environments, the dataset generator and the benchmarks all drive
this one class.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .physics import kernel, kernel_columns
from .physics.contact import FEATURE_COLUMNS
from .physics.drum_params import LUMPED_FIELDS, DrumParams
from .physics import model_params as mp
from .physics.model_params import ContactParams, NoiseParams, RobotParams, SensorParams, TimingParams, pack_model
from .scenario import Scenario, ScenarioParams, sample_scenario
from .config.checks import ConfigError


@dataclass(frozen=True)
class SimulatorParams:
    """Every physical parameter of the simulation (nested frozen dataclasses)."""

    drum: DrumParams = field(default_factory=DrumParams.paper)
    contact: ContactParams = field(default_factory=ContactParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    robot: RobotParams = field(default_factory=RobotParams)
    timing: TimingParams = field(default_factory=TimingParams)
    scenario: ScenarioParams = field(default_factory=ScenarioParams)

    def __post_init__(self) -> None:
        expected = dict(
            drum=DrumParams,
            contact=ContactParams,
            noise=NoiseParams,
            sensor=SensorParams,
            robot=RobotParams,
            timing=TimingParams,
            scenario=ScenarioParams,
        )
        for name, cls in expected.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(
                    f"SimulatorParams.{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )

    def packed_model(self) -> np.ndarray:
        return pack_model(self.contact, self.noise, self.sensor, self.robot, self.timing, drum=self.drum)

    def sample_scenario(self, rng: np.random.Generator) -> Scenario:
        """Draw one episode's scenario from ``rng``."""
        return sample_scenario(
            self.scenario,
            rng,
            self.drum,
            self.contact.band_length,
            self.contact.approach_length,
            self.contact.friction_coefficient,
        )

    def nominal_section(self) -> np.ndarray:
        """The per-section physics row of a section that draws none (``SECTION_FIELDS``)."""
        row = np.ones(mp.SECTION_SIZE)
        row[mp.S_MU] = self.contact.friction_coefficient
        return row


@dataclass(frozen=True)
class StepOutput:
    """Per-sample outputs of one control step, each (N, S, 2) float64 and freshly allocated.

    ``forces``: measured sensor readings y1, y2 (N); ``kinematics``: position (m) and speed
    (m/s); ``truth``: tangential force from leaks and from other features (N).
    """

    forces: np.ndarray
    kinematics: np.ndarray
    truth: np.ndarray


class BatchSimulator:
    """State of N simulated robots, advanced together by the compiled kernel.

    Parameters
    ----------
    params : SimulatorParams
    n : int
        Batch size.
    samples_per_step : int, optional
        Sensor samples per ``step`` call; defaults to ``params.timing.samples_per_control_step``.
    """

    def __init__(self, params: SimulatorParams, n: int, samples_per_step: int | None = None):
        if not isinstance(n, int) or n < 1:
            raise ConfigError(f"n must be a positive integer, got {n!r}")
        self.params = params
        self.n = n
        self.samples_per_step = samples_per_step or params.timing.samples_per_control_step
        self.model = params.packed_model()
        f = max(params.scenario.max_features, 1)
        self.drum_state = np.zeros((n, 4))
        self.robot_state = np.zeros((n, kernel_columns.ROBOT_STATE_SIZE))
        self.counters = np.zeros(n, dtype=np.int64)
        self.keys = np.zeros(n, dtype=np.uint64)
        self.drum_table = np.zeros((n, len(LUMPED_FIELDS)))
        self.section_table = np.tile(params.nominal_section(), (n, 1))
        self.features = np.zeros((n, f, FEATURE_COLUMNS))
        self.pressure = np.zeros(n)
        self.section_length = np.zeros(n)
        self.time = np.zeros(n)
        self.scenarios: list[Scenario | None] = [None] * n

    def load(self, index: int, scenario: Scenario, position: float = 0.0, speed: float = 0.0) -> None:
        """Start row ``index`` on ``scenario``: drum at rest, robot at ``position`` and ``speed``."""
        if scenario.features.shape[0] > self.features.shape[1]:
            raise ConfigError(
                f"scenario has {scenario.features.shape[0]} features, more than the "
                f"simulator's {self.features.shape[1]}"
            )
        self.drum_state[index] = 0.0
        self.robot_state[index] = 0.0
        self.robot_state[index, kernel_columns.R_POSITION] = position
        self.robot_state[index, kernel_columns.R_SPEED] = speed
        self.robot_state[index, kernel_columns.R_VIB_PHASE] = scenario.vibration_phase
        # The membrane slid into place at the starting speed (Dahl state), and the FSRs sit
        # on their preload, tared in the middle of their hysteresis loop (state 0).
        self.robot_state[index, kernel_columns.R_PRESLIDE] = float(np.sign(speed))
        self.robot_state[index, kernel_columns.R_FORCE_1 : kernel_columns.R_FORCE_2 + 1] = self.params.sensor.preload
        self.counters[index] = 0
        self.keys[index] = np.uint64(scenario.noise_key)
        self.drum_table[index] = scenario.drum.packed()[0]
        self.section_table[index] = self.params.nominal_section() if scenario.section is None else scenario.section
        self.features[index] = 0.0
        self.features[index, : scenario.features.shape[0]] = scenario.features
        self.pressure[index] = scenario.pressure
        self.section_length[index] = scenario.section_length
        self.time[index] = 0.0
        self.scenarios[index] = scenario

    def step(self, commands: np.ndarray, active: np.ndarray | None = None) -> StepOutput:
        """Advance the active rows by one control step under normalised speed ``commands``."""
        commands = np.ascontiguousarray(commands, dtype=np.float64).reshape(self.n)
        active = np.ones(self.n, dtype=bool) if active is None else np.ascontiguousarray(active, dtype=bool)
        shape = (self.n, self.samples_per_step, 2)
        # The kernel writes every entry of the active rows; inactive rows read as zeros.
        alloc = np.empty if active.all() else np.zeros
        forces, kinematics, truth = alloc(shape), alloc(shape), alloc(shape)
        self.advance(commands, active, forces, kinematics, truth)
        self.time[active] += self.samples_per_step * self.params.timing.sample_period_s
        return StepOutput(forces, kinematics, truth)

    def advance(
        self, commands: np.ndarray, active: np.ndarray, forces: np.ndarray, kinematics: np.ndarray, truth: np.ndarray
    ) -> None:
        """The kernel alone: advance the ``active`` rows under ``commands`` (both (N,),
        contiguous, float64 and bool) by ``forces.shape[1]`` samples, written into ``forces``,
        ``kinematics`` and ``truth`` (N, samples, 2) as :meth:`step` returns them; ``time`` is
        left to the caller. The kernel's bits do not depend on how a run of samples is split
        into calls, so one call may cover several control steps."""
        kernel.advance_batch(
            self.drum_state,
            self.robot_state,
            self.counters,
            self.keys,
            self.drum_table,
            self.section_table,
            self.features,
            commands,
            self.model,
            active,
            forces,
            kinematics,
            truth,
        )

    @property
    def position(self) -> np.ndarray:
        return self.robot_state[:, kernel_columns.R_POSITION].copy()

    @property
    def speed(self) -> np.ndarray:
        return self.robot_state[:, kernel_columns.R_SPEED].copy()
