"""Configuration of the inspection task: rewards, observation, episode limits, and loading.

``InspectionConfig`` holds everything an environment needs besides the detector. It is
built strictly from keyword arguments and/or a YAML file: unknown keys, wrong types and
non-physical values raise :class:`~leakgym.config.checks.ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..physics.drum_params import DrumParams
from ..simulator import SimulatorParams
from ..config.checks import NONNEGATIVE, OPTIONAL_POSITIVE, POSITIVE, ConfigError, checked, integer, one_of, validate
from ..config.build import from_dict, to_dict
from ..config.files import load_yaml, read_mapping
from ..config.plain import merge
from ..shipped import config_path


MISS_TIMINGS = ("episode_end", "passed")
OBSERVATION_MODES = ("both", "features", "traces")


@dataclass(frozen=True)
class RewardParams:
    """Reward terms (each reported separately in ``info``).

    Parameters
    ----------
    time_cost_per_s : float
        Charged per second of mission time.
    found_reward : float
        Per true leak found (first alarm matched to it).
    phi_accuracy_reward, phi_accuracy_scale_deg : float
        Extra reward ``phi_accuracy_reward * exp(-(err / scale)^2)`` for the angle error of
        that alarm, degrees.
    false_alarm_penalty : float
        Per alarm matched to no leak.
    missed_penalty : float
        Per leak never found.
    miss_timing : {"episode_end", "passed"}
        When the miss is charged. ``"episode_end"`` (v0): at the episode's end, per leak
        never found. ``"passed"`` (v1): as soon as the robot is more than
        ``episode.match_tolerance + miss_margin_m`` past a leak not yet found; a later alarm
        that finds it refunds the charge, and the episode's end charges the leaks never
        passed. Either way an episode's total is the same (each leak never found costs
        ``missed_penalty`` once), so returns stay comparable; only the timing differs.
    miss_margin_m : float
        Extra distance past the match tolerance before a passed leak is charged, m (the
        alarm of a leak is raised after its response has left the detector window, up to
        ``episode.alarm_hold_max_s`` later; charging earlier would charge and refund it).
    """

    time_cost_per_s: float = checked(0.25, NONNEGATIVE)
    found_reward: float = checked(10.0, NONNEGATIVE)
    phi_accuracy_reward: float = checked(5.0, NONNEGATIVE)
    phi_accuracy_scale_deg: float = checked(20.0, POSITIVE)
    false_alarm_penalty: float = checked(4.0, NONNEGATIVE)
    missed_penalty: float = checked(10.0, NONNEGATIVE)
    miss_timing: str = checked("episode_end", one_of(MISS_TIMINGS))
    miss_margin_m: float = checked(0.5, NONNEGATIVE)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class ObservationParams:
    """What the policy sees.

    Parameters
    ----------
    window_samples : int
        Most recent sensor samples per channel in the observation.
    force_scale : float
        Forces are divided by this (N) and clipped to ``+-force_clip``.
    force_clip : float
        Clip of the scaled forces.
    recent_peak_memory_s : float
        How long the strongest recent detector response is remembered, s.
    mode : {"both", "traces", "features"}
        ``"both"`` (v0): the force windows, then the scalar features. ``"traces"``: the
        force windows only. ``"features"`` (v1): the scalar features only (a detector in
        the loop already condenses the windows; to a speed policy they are mostly noise).
    history_bins : int
        Score history over position (0: none, as v0): the strongest detector response
        (score / threshold, [0, 4]) located in each of the ``2 * history_bins + 1`` bins
        of ``history_bin_m`` centred on the robot's bin, behind first. A response is
        binned where the detector places it, so the spots ahead hold what an earlier pass
        saw (after a reversal).
    history_bin_m : float
        Width of the score-history and pass-count bins, m.
    pass_features : bool
        Add how often the robot has entered the bin ``pass_lookahead_m`` ahead and the one
        as far behind (count / 4, [0, 1]): 1 pass is the first one, 3 means it was
        re-checked (forward, back, forward again).
    pass_lookahead_m : float
        Distance of those two spots from the robot, m.
    """

    window_samples: int = checked(100, integer(minimum=1))
    force_scale: float = checked(0.5, POSITIVE)
    force_clip: float = checked(20.0, POSITIVE)
    recent_peak_memory_s: float = checked(1.5, POSITIVE)
    mode: str = checked("both", one_of(OBSERVATION_MODES))
    history_bins: int = checked(0, integer(minimum=0))
    history_bin_m: float = checked(0.1, POSITIVE)
    pass_features: bool = False
    pass_lookahead_m: float = checked(0.3, POSITIVE)

    def __post_init__(self) -> None:
        validate(self)
        if self.mode == "traces" and (self.history_bins or self.pass_features):
            raise ConfigError(
                "ObservationParams.mode='traces' has no features: history_bins must be 0 and pass_features false"
            )


@dataclass(frozen=True)
class EpisodeParams:
    """Episode limits and alarm matching.

    Parameters
    ----------
    max_time_s : float
        Mission time limit; reaching it truncates the episode, s.
    match_tolerance : float
        An alarm within this axial distance of a true leak finds it, m.
    alarm_hold_max_s : float
        An above-threshold response lasting longer than this raises its alarm anyway, s.
    decision_period_s : float or None
        Time between the agent's decisions, s: each ``step`` holds the action for this many
        seconds of control steps (action repeat inside the core; the detector still scores
        every control step, and alarms and rewards accumulate over the repeat). ``None``
        (v0): one control step (``timing.control_period_s``). Must be a whole multiple of
        the control period. (It lives here, not in ``timing``: ``timing`` is the
        simulator's time grid, this is the task's.)
    batch_invariant : bool
        Each robot's results do not depend on the other robots of its batch, bit for bit
        (v2), so a single env and a sub-env of any vector env play the same episodes with
        the detector the env builds (``make_detector(..., batch_invariant=True)``). Two
        things differ from v0/v1, which keep ``False``: the detectors compute each window
        as in any other batch (the matched filter with
        :func:`leakgym.detectors.products.rows_matmul`), and a robot whose episode ends
        within a decision keeps its last detector score for the final observation (with
        ``False`` the later control steps of the decision reset it to 0 whenever other
        robots are still running).
    """

    max_time_s: float = checked(120.0, POSITIVE)
    match_tolerance: float = checked(0.15, POSITIVE)
    alarm_hold_max_s: float = checked(0.5, POSITIVE)
    decision_period_s: float | None = checked(None, OPTIONAL_POSITIVE)
    batch_invariant: bool = False

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class InspectionConfig(SimulatorParams):
    """Complete configuration of a pipe-inspection environment, any id (detector aside): the simulation's
    parameters plus the task's reward, observation and episode settings."""

    reward: RewardParams = field(default_factory=RewardParams)
    observation: ObservationParams = field(default_factory=ObservationParams)
    episode: EpisodeParams = field(default_factory=EpisodeParams)

    def __post_init__(self) -> None:
        super().__post_init__()
        self.decision_steps  # validates episode.decision_period_s against the control period

    @property
    def decision_steps(self) -> int:
        """Control steps per decision (``episode.decision_period_s / timing.control_period_s``)."""
        period = self.episode.decision_period_s
        control = self.timing.control_period_s
        if period is None:
            return 1
        ratio = period / control
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError(
                f"episode.decision_period_s={period!r} must be a whole multiple of the control "
                f"period timing.control_period_s={control!r}"
            )
        return int(round(ratio))

    @property
    def simulator(self) -> SimulatorParams:
        """The simulation part alone (what detectors calibrate against)."""
        return SimulatorParams(**{f.name: getattr(self, f.name) for f in dataclasses.fields(SimulatorParams)})


SECTIONS = ("drum", "contact", "noise", "sensor", "robot", "timing", "scenario", "reward", "observation", "episode")


# Environment behaviour versions, the Gymnasium way: a change that alters results is a new
# version, and each version's settings are a shipped overlay on the dataclass defaults
# (which are v0's and never change), so old results stay reproducible. Each version after
# v1 starts from the one before it: its file holds only what it changes.
ENV_VERSIONS = ("v0", "v1", "v2", "v3", "v4")
LATEST_VERSION = "v4"


def version_overrides(version: str) -> dict[str, Any]:
    """The settings by which ``version`` differs from the defaults: the overlays
    ``configs/env/v1.yaml`` up to ``configs/env/<version>.yaml``, merged in order."""
    if version not in ENV_VERSIONS:
        raise ConfigError(f"version={version!r} is unknown; valid: {', '.join(ENV_VERSIONS)}")

    data: dict[str, Any] = {}
    for step in ENV_VERSIONS[1 : ENV_VERSIONS.index(version) + 1]:
        data = merge(data, load_yaml(config_path(f"env/{step}.yaml")))
    return data


def build_config(
    config: str | os.PathLike | Mapping[str, Any] | InspectionConfig | None = None,
    *,
    version: str = "v0",
    **sections: Any,
) -> InspectionConfig:
    """Build an :class:`InspectionConfig`: the ``version``'s settings, then a YAML path or
    mapping, then keyword section overrides, each merged key by key over the last.

    ``drum`` may be the string ``"paper"`` (the default calibration) or a mapping of
    overrides to it. ``version`` is ``"v0"`` (the dataclass defaults) or one of ``"v1"`` to ``"v4"``; the
    registered ``leakgym/PipeInspection-vN`` passes its own.
    """
    if isinstance(config, InspectionConfig) and not sections:
        return config
    if isinstance(config, InspectionConfig):
        raise ConfigError("pass either an InspectionConfig or section overrides, not both")
    data = merge(version_overrides(version), read_mapping(config, "config"))
    data = merge(data, {k: v for k, v in sections.items() if v is not None})
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown config section(s) {', '.join(unknown)}; valid: {', '.join(SECTIONS)}")
    drum = data.pop("drum", None)
    if drum is None or drum == "paper":
        drum_params = DrumParams.paper()
    elif isinstance(drum, DrumParams):
        drum_params = drum
    elif isinstance(drum, Mapping):
        drum_params = from_dict(DrumParams, {**_paper_dict(), **drum}, prefix="drum.")
    else:
        raise ConfigError(f"drum must be 'paper' or a mapping of DrumParams fields, got {drum!r}")
    return dataclasses.replace(from_dict(InspectionConfig, data), drum=drum_params)


def _paper_dict() -> dict[str, Any]:
    return to_dict(DrumParams.paper())
