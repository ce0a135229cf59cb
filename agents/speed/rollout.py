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

from leakgym.benchmark.metrics import EpisodeResults
from leakgym.benchmark.rollout import play_episodes, seed_rngs
from leakgym.envs.config import InspectionConfig
from leakgym.envs.core import InspectionCore
from leakgym.envs.render import render_frame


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
    """Play one episode per seed with ``policy`` (anything with SB3's ``predict``), batched
    (:func:`leakgym.benchmark.rollout.play_episodes`).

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
    trace = None
    if trace_row is not None:
        trace = EpisodeTrace(
            leak_position=core.leak_position[trace_row, : core.leak_count[trace_row]].copy(),
            joints=core.joints[trace_row][np.isfinite(core.joints[trace_row])].copy(),
            section_length=float(core.sim.section_length[trace_row]),
            threshold=float(detector.threshold),
            sample_period_s=config.timing.sample_period_s,
        )
    s = min(config.timing.samples_per_control_step * config.decision_steps, core.buffer_len)
    trace_steps = 0

    def act(obs, episode_start):
        return policy.predict(obs, episode_start=episode_start, deterministic=True)[0]

    def record(obs, actions, reward, active, done, info):
        nonlocal trace_steps
        if on_step is not None:
            on_step(obs, actions, reward, active, done)
        if trace is None or not active[trace_row]:
            return
        r = trace_row
        trace_steps += 1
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
        if render_every and (trace_steps - 1) % render_every == 0:
            trace.frames.append(render_frame(core, r))

    results = play_episodes(core, act, seeds, progress=progress, desc=desc, on_step=record, reset=False)
    if trace is not None:
        trace.leak_found = core.leak_found[trace_row, : core.leak_count[trace_row]].copy()
        if render_every:
            trace.frames.append(render_frame(core, trace_row))
    return results, trace
