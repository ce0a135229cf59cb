"""Random pipe sections: leaks, joints, deposits, line pressure and drum spread (all seeded).

A scenario is everything fixed for one episode. ``sample_scenario`` draws one from an
explicit ``numpy.random.Generator``; nothing here touches global random state. The
distributions are modelling choices of leakgym (``docs/physics.md``, "Scenario").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .physics import contact
from .physics.contact import FEATURE_COLUMNS, FEATURE_DEPOSIT, FEATURE_JOINT, FEATURE_LEAK
from .physics import model_params as mp
from .physics.drum_params import DrumParams, LumpedDrum
from .config.checks import (
    FRACTION,
    NONNEGATIVE,
    POSITIVE,
    ConfigError,
    checked,
    in_range,
    int_pair,
    interval,
    validate,
)

BAR = 1.0e5  # Pa


@dataclass(frozen=True)
class ScenarioParams:
    """How pipe sections are drawn. Lengths in m unless the name says mm; pressures in bar.

    Parameters
    ----------
    section_length : float
        Length of the inspected section, m.
    joints : bool
        Place pipe joints every ``joint_spacing`` m (jittered by ``joint_jitter``).
    joint_force_range, joint_length_range : (float, float)
        Peak normal force (N) and axial length (m) of a joint's bead, uniform.
    leak_count_range : (int, int)
        Inclusive range of the number of leaks per section, uniform.
    leak_diameter_mm_range : (float, float)
        Hole diameter, log-uniform, mm.
    pressure_bar_range : (float, float)
        Line pressure of the section, uniform, bar (known to the robot).
    leak_near_joint_probability : float
        Chance that a leak sits near a joint (Gaussian spread ``leak_joint_spread``, m);
        otherwise its position is uniform.
    deposits : bool
        Place debris/deposits, leak-like confounders at random angles.
    deposit_count_range : (int, int)
        Inclusive range of the number of deposits.
    deposit_force_range, deposit_length_range : (float, float)
        Peak normal force (N) and axial length (m), uniform.
    min_feature_gap : float
        Minimum axial distance between any two leaks or deposits and from leaks to joints, m.
    start_margin : float
        No feature closer than this to either end of the section, m.
    drum_variation : float
        Relative (log-normal) spread of every drum parameter per episode.
    leak_at_joint_fraction : float
        Share of leaks that sit *at* a joint: on its bead, centred on it to within half the
        bead's length, exempt from ``min_feature_gap`` to that joint. The rest are placed
        as above.
    friction_coefficient_range : (float, float) or None
        Coulomb coefficient ``mu`` of the section, uniform; ``None`` keeps
        ``ContactParams.friction_coefficient`` in every section.
    seal_time_variation : float
        Log-normal spread of the membrane's seal time constant per section (dwell seal model).
    sensor_gain_variation : float
        Extra log-normal spread of each FSR's gain per section, on top of ``drum_variation``'s.

    Notes
    -----
    The last three are drawn after everything else, and only when set, so a section that
    does not use them draws exactly what it drew before they existed.
    """

    section_length: float = checked(24.0, POSITIVE)
    joints: bool = True
    joint_spacing: float = checked(6.0, POSITIVE)
    joint_jitter: float = checked(0.2, NONNEGATIVE)
    joint_force_range: tuple[float, float] = checked((0.01, 0.05), interval(positive=True))
    joint_length_range: tuple[float, float] = checked((0.004, 0.02), interval(positive=True))
    leak_count_range: tuple[int, int] = checked((0, 3), int_pair(minimum=0))
    leak_diameter_mm_range: tuple[float, float] = checked((1.0, 8.0), interval(positive=True))
    pressure_bar_range: tuple[float, float] = checked((1.0, 6.0), interval(positive=True))
    leak_near_joint_probability: float = checked(0.85, FRACTION)
    leak_joint_spread: float = checked(0.3, POSITIVE)
    deposits: bool = True
    deposit_count_range: tuple[int, int] = checked((0, 3), int_pair(minimum=0))
    deposit_force_range: tuple[float, float] = checked((0.05, 0.5), interval(positive=True))
    deposit_length_range: tuple[float, float] = checked((0.005, 0.05), interval(positive=True))
    min_feature_gap: float = checked(0.4, NONNEGATIVE)
    start_margin: float = checked(1.0, NONNEGATIVE)
    drum_variation: float = checked(0.03, in_range(0, 0.5))
    leak_at_joint_fraction: float = checked(0.0, FRACTION)
    friction_coefficient_range: tuple[float, float] | None = checked(None, interval(positive=True, optional=True))
    seal_time_variation: float = checked(0.0, in_range(0, 2))
    sensor_gain_variation: float = checked(0.0, in_range(0, 0.5))

    def __post_init__(self) -> None:
        validate(self)
        if 2.0 * self.start_margin >= self.section_length:
            raise ConfigError(
                f"ScenarioParams.start_margin={self.start_margin!r} leaves no room in "
                f"section_length={self.section_length!r}"
            )

    @property
    def max_joints(self) -> int:
        return int(math.floor(self.section_length / self.joint_spacing)) + 1 if self.joints else 0

    @property
    def max_features(self) -> int:
        deposits = self.deposit_count_range[1] if self.deposits else 0
        return self.max_joints + self.leak_count_range[1] + deposits


@dataclass(frozen=True)
class Scenario:
    """One episode's pipe section and drum.

    Attributes
    ----------
    features : (F, FEATURE_COLUMNS) float64
        Feature rows (see ``physics.contact``), kind 0 after the last.
    joint_positions : (J,) float64
        Axial joint positions, m (the pipe map the robot knows).
    pressure : float
        Line pressure, Pa.
    drum : LumpedDrum
        This episode's drum (a batch of one).
    noise_key : int
        64-bit key of the episode's counter-based noise.
    vibration_phase : float
        Initial vibration phase, rad.
    section_length : float
        m.
    section : (SECTION_SIZE,) float64 or None
        Per-section physics (``model_params.SECTION_FIELDS``: mu, seal time factor, sensor
        gains); ``None`` means the nominal values.
    """

    features: np.ndarray
    joint_positions: np.ndarray
    pressure: float
    drum: LumpedDrum
    noise_key: int
    vibration_phase: float
    section_length: float
    section: np.ndarray | None = None

    def _rows(self, kind: int) -> np.ndarray:
        return self.features[self.features[:, contact.COL_KIND] == kind]

    @property
    def leaks(self) -> np.ndarray:
        """Leak rows, sorted by position."""
        rows = self._rows(FEATURE_LEAK)
        return rows[np.argsort(rows[:, contact.COL_POSITION])]

    @property
    def leak_positions(self) -> np.ndarray:
        return self.leaks[:, contact.COL_POSITION].copy()

    @property
    def leak_angles(self) -> np.ndarray:
        return self.leaks[:, contact.COL_PHI].copy()

    @property
    def leak_diameters(self) -> np.ndarray:
        return self.leaks[:, contact.COL_SIZE].copy()


def feature_row(
    kind: int, position: float, phi: float, size: float, load: float, band_length: float, approach_length: float
) -> np.ndarray:
    """One packed feature row (see ``physics.contact`` for the columns)."""
    return np.asarray(_feature_values(kind, position, phi, size, load, band_length, approach_length))


def _feature_values(
    kind: int, position: float, phi: float, size: float, load: float, band_length: float, approach_length: float
) -> list[float]:
    """:func:`feature_row` as a list: :func:`sample_scenario` stacks its rows once (a NumPy
    row each cost a third of a scenario's draw)."""
    row = [0.0] * FEATURE_COLUMNS
    row[contact.COL_KIND] = float(kind)
    row[contact.COL_POSITION] = float(position)
    row[contact.COL_PHI] = float(phi)
    row[contact.COL_SIN_PHI] = math.sin(phi)
    row[contact.COL_COS_PHI] = math.cos(phi)
    row[contact.COL_SIZE] = float(size)
    row[contact.COL_LOAD] = float(load)
    row[contact.COL_REACH] = contact.feature_reach_scalar(int(kind), float(size), band_length, approach_length)
    return row


def _free_position(
    rng: np.random.Generator,
    taken: list[float],
    low: float,
    high: float,
    gap: float,
    centre: float | None = None,
    spread: float = 0.0,
) -> float | None:
    """A position in [low, high] at least ``gap`` from all ``taken`` (None after 50 tries)."""
    for _ in range(50):
        x = rng.uniform(low, high) if centre is None else centre + spread * rng.standard_normal()
        if low <= x <= high and all(abs(x - t) >= gap for t in taken):
            return float(x)
    return None


def draws_section_physics(params: ScenarioParams) -> bool:
    """Whether sections draw their own physics (``draw_section_physics``)."""
    return (
        params.friction_coefficient_range is not None
        or params.seal_time_variation > 0.0
        or params.sensor_gain_variation > 0.0
    )


def draw_section_physics(
    params: ScenarioParams, rng: np.random.Generator, n: int, friction_coefficient: float
) -> np.ndarray:
    """Per-section physics rows (``model_params.SECTION_FIELDS``) for ``n`` sections.

    ``mu`` is uniform over ``friction_coefficient_range`` (or ``friction_coefficient``), the
    seal time factor ``exp(seal_time_variation N(0, 1))`` and each sensor's extra gain
    ``exp(sensor_gain_variation N(0, 1))``. Draws only the parts that are switched on.
    """
    out = np.ones((n, mp.SECTION_SIZE))
    out[:, mp.S_MU] = friction_coefficient
    if params.friction_coefficient_range is not None:
        out[:, mp.S_MU] = rng.uniform(*params.friction_coefficient_range, n)
    if params.seal_time_variation > 0.0:
        out[:, mp.S_SEAL_TIME] = np.exp(params.seal_time_variation * rng.standard_normal(n))
    if params.sensor_gain_variation > 0.0:
        out[:, mp.S_GAIN_1 : mp.S_GAIN_2 + 1] = np.exp(params.sensor_gain_variation * rng.standard_normal((n, 2)))
    return out


def sample_scenario(
    params: ScenarioParams,
    rng: np.random.Generator,
    drum: DrumParams,
    band_length: float,
    approach_length: float,
    friction_coefficient: float = 0.5,
) -> Scenario:
    """Draw one pipe section. ``band_length`` and ``approach_length`` set each feature's reach;
    ``friction_coefficient`` is the nominal ``mu`` (used when the section draws none)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    length = params.section_length
    low, high = params.start_margin, length - params.start_margin
    rows: list[list[float]] = []
    joints: list[float] = []
    beads: list[float] = []
    if params.joints:
        for k in range(params.max_joints):
            x = (k + 0.5) * params.joint_spacing + params.joint_jitter * rng.uniform(-1.0, 1.0)
            if low <= x <= high:
                joints.append(x)
                rows.append(
                    _feature_values(
                        FEATURE_JOINT,
                        x,
                        rng.uniform(0.0, 2.0 * math.pi),
                        rng.uniform(*params.joint_length_range),
                        rng.uniform(*params.joint_force_range),
                        band_length,
                        approach_length,
                    )
                )
                beads.append(float(rows[-1][contact.COL_SIZE]))
    pressure = rng.uniform(*params.pressure_bar_range) * BAR
    taken: list[float] = []
    n_leaks = int(rng.integers(params.leak_count_range[0], params.leak_count_range[1] + 1))
    log_d = np.log(np.asarray(params.leak_diameter_mm_range) * 1e-3)
    for _ in range(n_leaks):
        x = None
        if joints and params.leak_at_joint_fraction > 0.0 and rng.uniform() < params.leak_at_joint_fraction:
            # A leak at a joint (the hardest case: the bead's pulse overlaps the leak's).
            j = int(rng.integers(len(joints)))
            x = _free_position(
                rng,
                taken,
                max(low, joints[j] - 0.5 * beads[j]),
                min(high, joints[j] + 0.5 * beads[j]),
                params.min_feature_gap,
            )
        else:
            near = joints and rng.uniform() < params.leak_near_joint_probability
            centre = float(joints[int(rng.integers(len(joints)))]) if near else None
            # Leaks keep clear of the joint bead itself so each alarm has one true cause.
            x = _free_position(rng, taken + joints, low, high, params.min_feature_gap, centre, params.leak_joint_spread)
        if x is None:
            continue
        taken.append(x)
        rows.append(
            _feature_values(
                FEATURE_LEAK,
                x,
                rng.uniform(0.0, 2.0 * math.pi),
                float(np.exp(rng.uniform(*log_d))),
                pressure,
                band_length,
                approach_length,
            )
        )
    if params.deposits:
        n_deposits = int(rng.integers(params.deposit_count_range[0], params.deposit_count_range[1] + 1))
        for _ in range(n_deposits):
            x = _free_position(rng, taken, low, high, params.min_feature_gap)
            if x is None:
                continue
            taken.append(x)
            rows.append(
                _feature_values(
                    FEATURE_DEPOSIT,
                    x,
                    rng.uniform(0.0, 2.0 * math.pi),
                    rng.uniform(*params.deposit_length_range),
                    rng.uniform(*params.deposit_force_range),
                    band_length,
                    approach_length,
                )
            )
    features = np.zeros((max(params.max_features, 1), FEATURE_COLUMNS))
    if rows:
        table = np.asarray(rows, dtype=np.float64)
        features[: len(rows)] = table[np.argsort(table[:, contact.COL_POSITION])]
    drum_batch = LumpedDrum.randomized(drum, 1, rng, params.drum_variation)
    noise_key = int(rng.integers(0, 2**63, dtype=np.int64))
    phase = float(rng.uniform(0.0, 2.0 * math.pi))
    section = draw_section_physics(params, rng, 1, friction_coefficient)[0] if draws_section_physics(params) else None
    return Scenario(
        features,
        np.asarray(joints, dtype=np.float64),
        float(pressure),
        drum_batch,
        noise_key,
        phase,
        float(length),
        section,
    )
