"""Reference speed policies: constant speeds over a grid, and a hand-written adaptive heuristic.

All act on the observation vector of every leakgym env id (features found by name,
:func:`leakgym.envs.layout.observation_columns`) and expose stable-baselines3's ``predict``
signature, so evaluation drives them exactly like a trained model, batched over robots.
The privileged :class:`OraclePolicy` also reads the true leak positions from the core.

The heuristic is the obvious hand policy for the task:

* cruise fast on open pipe and slow down within ``joint_zone_m`` of a joint (from the pipe
  map: leaks cluster near joints);
* after a sub-threshold detector response (``recheck_min_score <= s / threshold < 1``),
  reverse to ``backup_m`` behind the response and pass it again slowly, once per spot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leakgym.envs.config import InspectionConfig
from leakgym.envs.layout import SCALAR_FEATURES
from leakgym.envs.layout import observation_columns, observation_size
from leakgym.config.checks import (
    FRACTION,
    POSITIVE,
    ConfigError,
    checked,
    in_range,
    require_positive,
    require_range,
    validate,
)

CRUISE, REVERSING, REPASSING = 0, 1, 2
# Seconds of steady cruising before responses count (the detector window and the drum settle
# after a speed change).
_SETTLE_S = 0.2


def feature_index(window_samples: int) -> dict[str, int]:
    """Column of each scalar feature in an observation with ``window_samples`` per channel."""
    return {name: 2 * window_samples + i for i, name in enumerate(SCALAR_FEATURES)}


def _check_obs(obs, size: int) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim == 1:
        obs = obs[None]
    if obs.ndim != 2 or obs.shape[1] != size:
        raise ValueError(f"observation must have shape (N, {size}), got {np.shape(obs)}")
    return obs


class ConstantSpeedPolicy:
    """Always command the same normalised speed ``command`` (``v = command * v_max``).

    Parameters
    ----------
    command : float
        Normalised speed in (0, 1].
    max_speed : float
        ``robot.max_speed``, m/s (only for the name and :attr:`speed`).
    """

    def __init__(self, command: float, max_speed: float) -> None:
        self.command = require_range("ConstantSpeedPolicy.command", command, 0.0, 1.0)
        if self.command == 0.0:
            raise ConfigError("ConstantSpeedPolicy.command must be > 0 (the robot would never move)")
        self.speed = self.command * require_positive("ConstantSpeedPolicy.max_speed", max_speed)
        self.name = f"constant {self.speed:.2f} m/s"

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """``(actions (N, 1) float32, None)`` as ``stable_baselines3`` models return them."""
        n = np.atleast_2d(np.asarray(observation)).shape[0]
        return np.full((n, 1), self.command, dtype=np.float32), None


@dataclass(frozen=True)
class HeuristicParams:
    """Settings of :class:`HeuristicPolicy`. Commands are normalised speeds (x ``v_max``).

    The defaults were chosen on training sections (seeds 5000-5059, never used for
    evaluation) for return with the default environment and the matched filter. Re-checks
    rarely pay there: most sub-threshold responses at cruise speed come from deposits, whose
    slow second pass then raises a false alarm, so the default only re-checks responses
    within 10 % of the threshold.

    Parameters
    ----------
    cruise_command : float
        Speed on open pipe.
    joint_command : float
        Speed within ``joint_zone_m`` of a joint, either side.
    joint_zone_m : float
        Half-width of the slow zone around each joint, m.
    recheck_min_score : float
        A response of at least this fraction of the detector threshold (and below it, so no
        alarm was raised) triggers a re-check.
    reverse_command : float
        Speed while backing up (negative).
    recheck_command : float
        Speed of the second, slow pass.
    decision_m : float
        How far the robot travels past a response before deciding to re-check it (a rising
        response may still cross the threshold), m.
    backup_m : float
        How far behind the response the robot backs up, m.
    pass_m : float
        How far past the response the slow pass lasts, m.
    exclusion_m : float
        A spot within this distance of one already re-checked is not re-checked again, m.
    rechecks : bool
        Re-check at all (without, the policy is a memoryless function of the observation).
    """

    cruise_command: float = checked(0.8, in_range(0, 1, low_open=True))
    joint_command: float = checked(0.4, in_range(0, 1, low_open=True))
    joint_zone_m: float = checked(1.1, POSITIVE)
    recheck_min_score: float = checked(0.9, FRACTION)
    reverse_command: float = checked(-0.6, in_range(-1, 0, high_open=True))
    recheck_command: float = checked(0.3, in_range(0, 1, low_open=True))
    decision_m: float = checked(0.2, POSITIVE)
    backup_m: float = checked(0.3, POSITIVE)
    pass_m: float = checked(0.3, POSITIVE)
    exclusion_m: float = checked(0.6, POSITIVE)
    rechecks: bool = True

    def __post_init__(self) -> None:
        validate(self)


class HeuristicPolicy:
    """Slow near joints, reverse to re-check sub-threshold responses (see the module docstring).

    The policy keeps a small state per robot (mode, re-check target, spots already
    re-checked); ``episode_start`` (as SB3 passes it) clears a robot's state.

    Parameters
    ----------
    config : InspectionConfig
        The environment's configuration (observation window, section length, joint spacing).
    params : HeuristicParams, optional
    max_rechecks : int
        Re-checks per episode at most (memory of re-checked spots).
    """

    name = "heuristic"

    def __init__(self, config: InspectionConfig, params: HeuristicParams | None = None, max_rechecks: int = 32) -> None:
        self.params = params or HeuristicParams()
        self.index = observation_columns(config)
        missing = [
            k
            for k in ("progress", "next_joint_distance", "last_joint_distance", "detector_score", "speed")
            if k not in self.index
        ]
        if missing:
            raise ConfigError(
                f"HeuristicPolicy needs the observation features {missing}; observation.mode="
                f"{config.observation.mode!r} has none"
            )
        self.size = observation_size(config)
        self.section_length = config.scenario.section_length
        self.joint_spacing = config.scenario.joint_spacing
        self.max_rechecks = max_rechecks
        decision_s = config.timing.control_period_s * config.decision_steps
        self.settle_steps = max(1, int(np.ceil(_SETTLE_S / decision_s - 1e-9)))
        self._n = 0

    def reset(self, n: int) -> None:
        """Forget all state and prepare for ``n`` robots."""
        self._n = n
        self.mode = np.full(n, CRUISE, dtype=np.int64)
        self.target = np.zeros(n)
        self.checked = np.full((n, self.max_rechecks), np.nan)
        self.checked_count = np.zeros(n, dtype=np.int64)
        self.steady = np.zeros(n, dtype=np.int64)
        self.peak_score = np.zeros(n)
        self.peak_position = np.zeros(n)

    def _clear(self, rows: np.ndarray) -> None:
        self.mode[rows] = CRUISE
        self.target[rows] = 0.0
        self.checked[rows] = np.nan
        self.checked_count[rows] = 0
        self.steady[rows] = 0
        self.peak_score[rows] = 0.0
        self.peak_position[rows] = 0.0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """``(actions (N, 1) float32, None)``; ``episode_start`` (N,) bool clears those robots."""
        obs = _check_obs(observation, self.size)
        n = obs.shape[0]
        if n != self._n:
            self.reset(n)
        if episode_start is not None:
            self._clear(np.flatnonzero(np.asarray(episode_start, dtype=bool)))
        p, col = self.params, self.index
        position = obs[:, col["progress"]] * self.section_length
        # Distances to the nearest joints, in m (both saturate at one spacing).
        near_joint = (
            np.minimum(obs[:, col["next_joint_distance"]], obs[:, col["last_joint_distance"]]) * self.joint_spacing
        ) < p.joint_zone_m
        command = np.where(near_joint, p.joint_command, p.cruise_command)

        # Track the strongest response seen while cruising steadily on open pipe (transients
        # of speed changes and joint beads are not evidence of a leak).
        score = obs[:, col["detector_score"]]
        steady_now = (self.mode == CRUISE) & ~near_joint & (np.abs(obs[:, col["speed"]] - p.cruise_command) < 0.05)
        self.steady = np.where(steady_now, self.steady + 1, 0)
        update = (self.steady >= self.settle_steps) & (score > self.peak_score)
        self.peak_score = np.where(update, score, self.peak_score)
        self.peak_position = np.where(update, position, self.peak_position)
        # An alarm there already answers the question; so does a response too weak to chase.
        passed = position - self.peak_position >= p.decision_m
        self.peak_score = np.where(
            (score >= 1.0) | (passed & (self.peak_score < p.recheck_min_score)), 0.0, self.peak_score
        )
        seen = np.any(np.abs(self.checked - self.peak_position[:, None]) < p.exclusion_m, axis=1)
        ready = (self.mode == CRUISE) & passed & (self.peak_score >= p.recheck_min_score)
        start = ready & ~seen & (self.checked_count < self.max_rechecks) & p.rechecks
        rows = np.flatnonzero(start)
        self.mode[rows] = REVERSING
        self.target[rows] = self.peak_position[rows]
        self.checked[rows, self.checked_count[rows]] = self.peak_position[rows]
        self.checked_count[rows] += 1
        self.peak_score[ready] = 0.0

        backed = (self.mode == REVERSING) & (position <= self.target - p.backup_m)
        self.mode[backed] = REPASSING
        passed = (self.mode == REPASSING) & (position >= self.target + p.pass_m)
        self.mode[passed] = CRUISE
        command = np.where(self.mode == REVERSING, p.reverse_command, command)
        command = np.where(self.mode == REPASSING, p.recheck_command, command)
        return command.astype(np.float32)[:, None], None


@dataclass(frozen=True)
class OracleParams:
    """Settings of :class:`OraclePolicy` (normalised commands).

    Parameters
    ----------
    cruise_command : float
        Speed away from leaks (top speed).
    finding_command : float
        Speed from ``before_m`` ahead of each leak to ``after_m`` past it.
    before_m, after_m : float
        Extent of the slow zone around each leak, m (``before_m`` includes the braking
        distance from top speed: 1.3 m/s to 0.5 m/s at 2 m/s^2 takes about 0.35 m).
    """

    cruise_command: float = checked(1.0, in_range(0, 1, low_open=True))
    finding_command: float = checked(0.4, in_range(0, 1, low_open=True))
    before_m: float = checked(0.6, POSITIVE)
    after_m: float = checked(0.4, POSITIVE)

    def __post_init__(self) -> None:
        validate(self)


class OraclePolicy:
    """Privileged upper bound: knows where every leak is (a real robot does not).

    It drives at ``cruise_command`` except within ``[leak - before_m, leak + after_m]`` of a
    leak, where it drives at ``finding_command`` (the speed that finds leaks best; see
    :class:`OracleParams`). It never reverses. The rollout hands it the inspection core
    through :meth:`attach` (``run_episodes`` does this for any policy with that method);
    it reads only the true leak positions and the robot positions from it.
    """

    name = "oracle"
    privileged = True

    def __init__(self, config: InspectionConfig, params: OracleParams | None = None) -> None:
        self.params = params or OracleParams()
        self.core = None

    def attach(self, core) -> None:
        self.core = core

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if self.core is None:
            raise RuntimeError("OraclePolicy needs attach(core) before predict (run_episodes does it)")
        p = self.params
        position = self.core.sim.position[:, None]
        leaks = self.core.leak_position
        with np.errstate(invalid="ignore"):
            near = (position >= leaks - p.before_m) & (position <= leaks + p.after_m)
        command = np.where(near.any(axis=1), p.finding_command, p.cruise_command)
        return command.astype(np.float32)[:, None], None


def constant_speed_grid(config: InspectionConfig, commands=(0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)):
    """One :class:`ConstantSpeedPolicy` per normalised command (the default grid is denser
    where recall falls off, and its slowest speed still covers the default section within
    the time limit)."""
    return [ConstantSpeedPolicy(c, config.robot.max_speed) for c in commands]


def baseline_policies(config: InspectionConfig, commands=None, heuristic: HeuristicParams | None = None):
    """The constant-speed grid followed by the heuristic, all for ``config``."""
    grid = constant_speed_grid(config) if commands is None else constant_speed_grid(config, commands)
    return [*grid, HeuristicPolicy(config, heuristic)]


__all__ = [
    "ConstantSpeedPolicy",
    "HeuristicParams",
    "HeuristicPolicy",
    "OracleParams",
    "OraclePolicy",
    "baseline_policies",
    "constant_speed_grid",
    "feature_index",
]
