"""Batched evaluation episodes: run any speed policy on explicit seeds through the inspection core.

Episode ``i`` of a call is the one ``PipeInspectionEnv.reset(seed=seeds[i])`` would play: its
scenario is drawn from ``gymnasium.utils.seeding.np_random(seeds[i])``, as in the single env
and the native vector env. All episodes advance together in one
:class:`~leakgym.envs.core.InspectionCore`; finished robots are held inactive until the
last one ends, so every policy sees exactly the same sections.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from gymnasium.utils import seeding

from leakgym.envs.config import InspectionConfig
from leakgym.envs.core import InspectionCore
from leakgym.envs.render import render_frame
from leakgym.progress import progress_bar


@dataclass
class EpisodeTrace:
    """Per-step record of one episode (for the example-episode figure and ``--render``).

    Arrays are per control step except ``force_time`` / ``forces`` (per sensor sample).
    """

    time: list = field(default_factory=list)
    position: list = field(default_factory=list)
    speed: list = field(default_factory=list)
    command: list = field(default_factory=list)
    score: list = field(default_factory=list)
    forces: list = field(default_factory=list)
    alarm_time: list = field(default_factory=list)
    alarm_position: list = field(default_factory=list)
    alarm_matched: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    leak_position: np.ndarray | None = None
    leak_found: np.ndarray | None = None
    joints: np.ndarray | None = None
    section_length: float = 0.0
    threshold: float = 1.0
    sample_period_s: float = 1e-3

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step lists as arrays; forces flattened to (T * S, 2)."""
        out = {
            k: np.asarray(getattr(self, k), dtype=np.float64)
            for k in ("time", "position", "speed", "command", "score", "alarm_time", "alarm_position")
        }
        out["alarm_matched"] = np.asarray(self.alarm_matched, dtype=bool)
        out["forces"] = np.concatenate(self.forces) if self.forces else np.zeros((0, 2))
        return out


@dataclass(frozen=True)
class EpisodeResults:
    """Outcome of each episode of a rollout, arrays of shape (E,) unless noted.

    Attributes
    ----------
    seeds : int64
    episode_return : float64
        Undiscounted sum of rewards.
    mission_time : float64
        s.
    distance : float64
        Pipe inspected: the farthest position reached, m.
    leaks_total, leaks_found, false_alarms, alarms, rechecks, reversals, steps : int64
    terminated : bool
        Reached the end of the section (else truncated by the time limit).
    phi_errors : (E, L) float64
        Angle error of each found leak, rad (NaN where not found or absent).
    """

    seeds: np.ndarray
    episode_return: np.ndarray
    mission_time: np.ndarray
    distance: np.ndarray
    leaks_total: np.ndarray
    leaks_found: np.ndarray
    false_alarms: np.ndarray
    alarms: np.ndarray
    rechecks: np.ndarray
    reversals: np.ndarray
    steps: np.ndarray
    terminated: np.ndarray
    phi_errors: np.ndarray


def seed_rngs(seeds) -> list[np.random.Generator]:
    """One Generator per seed, exactly as ``gymnasium.Env.reset(seed=s)`` builds it."""
    return [seeding.np_random(int(s))[0] for s in seeds]


def run_episodes(
    config: InspectionConfig,
    detector,
    policy,
    seeds,
    *,
    trace_row: int | None = None,
    render_every: int = 0,
    progress: bool = False,
    desc: str = "",
    on_step=None,
) -> tuple[EpisodeResults, EpisodeTrace | None]:
    """Play one episode per seed with ``policy`` (anything with SB3's ``predict``), batched.

    Parameters
    ----------
    config : InspectionConfig
    detector : LeakDetector
    policy : object
        ``policy.predict(obs (N, D), episode_start=..., deterministic=True) -> (actions, _)``.
    seeds : sequence of int
    trace_row : int, optional
        Record the per-step trace of this episode.
    render_every : int
        With ``trace_row``, keep an rgb_array frame of it every this many steps (0: none).
    progress : bool
        Show a progress bar over control steps.
    on_step : callable, optional
        Called every step as ``on_step(obs, actions, reward, active, done)`` with the
        observations the actions were chosen from; ``active`` marks the robots that stepped.

    Returns
    -------
    EpisodeResults, EpisodeTrace or None
    """
    seeds = np.asarray(list(seeds), dtype=np.int64)
    n = seeds.size
    if n == 0:
        raise ValueError("seeds must not be empty")
    core = InspectionCore(n, config, detector)
    core.reset_rows(np.arange(n), seed_rngs(seeds))
    if hasattr(policy, "attach"):  # privileged policies (the oracle) read the core's ground truth
        policy.attach(core)
    active = np.ones(n, dtype=bool)
    episode_start = np.ones(n, dtype=bool)
    distance = np.zeros(n)
    steps = np.zeros(n, dtype=np.int64)
    terminated_all = np.zeros(n, dtype=bool)
    trace = None
    if trace_row is not None:
        trace = EpisodeTrace(
            leak_position=core.leak_position[trace_row, : core.leak_count[trace_row]].copy(),
            joints=core.joints[trace_row][np.isfinite(core.joints[trace_row])].copy(),
            section_length=float(core.sim.section_length[trace_row]),
            threshold=float(detector.threshold),
            sample_period_s=config.timing.sample_period_s,
        )
    max_steps = int(np.ceil(config.episode.max_time_s / (config.timing.control_period_s * config.decision_steps))) + 1
    bar = progress_bar(max_steps, desc=desc or "episodes", unit="step", enabled=progress, leave=False, every=0.25)
    s = min(config.timing.samples_per_control_step * config.decision_steps, core.buffer_len)
    while active.any():
        obs = core.observe()
        actions, _ = policy.predict(obs, episode_start=episode_start, deterministic=True)
        episode_start[:] = False
        actions = np.where(active, np.asarray(actions, dtype=np.float64).reshape(n), 0.0)
        reward, terminated, truncated, info = core.step(actions, active)
        if on_step is not None:
            on_step(obs, actions, reward, active.copy(), terminated | truncated)
        steps += active
        distance = np.where(active, np.maximum(distance, info["position"]), distance)
        if trace is not None and active[trace_row]:
            r = trace_row
            trace.time.append(info["time"][r])
            trace.position.append(info["position"][r])
            trace.speed.append(info["speed"][r])
            trace.command.append(core.last_command[r])
            trace.score.append(info["detector_score"][r] / max(float(detector.threshold), 1e-12))
            trace.forces.append(core.forces[r, -s:].copy())
            if info["alarm"][r]:
                trace.alarm_time.append(info["time"][r])
                trace.alarm_position.append(info["alarm_position"][r])
                trace.alarm_matched.append(bool(info["alarm_matched"][r]))
            if render_every and (steps[r] - 1) % render_every == 0:
                trace.frames.append(render_frame(core, r))
        terminated_all |= terminated
        active &= ~(terminated | truncated)
        bar.update(1)
    bar.close()
    if trace is not None:
        trace.leak_found = core.leak_found[trace_row, : core.leak_count[trace_row]].copy()
        if render_every:
            trace.frames.append(render_frame(core, trace_row))
    results = EpisodeResults(
        seeds=seeds,
        episode_return=core.episode_return.copy(),
        mission_time=core.sim.time.copy(),
        distance=np.minimum(distance, core.sim.section_length),
        leaks_total=core.leak_count.copy(),
        leaks_found=core.leak_found.sum(axis=1),
        false_alarms=core.false_alarms.copy(),
        alarms=core.alarm_count.copy(),
        rechecks=core.rechecks.copy(),
        reversals=core.reversals.copy(),
        steps=steps,
        terminated=terminated_all,
        phi_errors=core.leak_phi_error.copy(),
    )
    return results, trace
