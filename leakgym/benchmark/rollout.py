"""Play one evaluation episode per seed on an inspection core, batched, and collect the results.

Episode ``i`` is the one ``PipeInspectionEnv.reset(seed=seeds[i])`` would play: its
scenario is drawn from ``gymnasium.utils.seeding.np_random(seeds[i])``, as in the single
env and the native vector env. All episodes advance together in one
:class:`~leakgym.envs.core.InspectionCore`; a finished robot is held inactive (it neither
moves nor resets) until the last one ends, so every agent sees exactly the same sections
and no step is spent on episodes that are not counted.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gymnasium.utils import seeding

from ..envs.core import InspectionCore
from ..progress import progress_bar
from .metrics import EpisodeResults


def seed_rngs(seeds) -> list[np.random.Generator]:
    """One Generator per seed, exactly as ``gymnasium.Env.reset(seed=s)`` builds it."""
    return [seeding.np_random(int(s))[0] for s in seeds]


def play_episodes(
    core: InspectionCore,
    act: Callable[[np.ndarray, np.ndarray], np.ndarray],
    seeds,
    *,
    progress: bool = False,
    desc: str = "",
    on_step: Callable | None = None,
    reset: bool = True,
) -> EpisodeResults:
    """Play one episode per seed on ``core`` (``core.n == len(seeds)``) with ``act``.

    Parameters
    ----------
    core : InspectionCore
    act : callable
        ``act(obs (N, D) float32, episode_start (N,) bool) -> actions (N,) or (N, 1)``; the
        actions of robots already finished are ignored.
    seeds : sequence of int
    progress : bool
        Show a progress bar over decisions.
    on_step : callable, optional
        Called every decision as ``on_step(obs, actions, reward, active, done, info)``, with
        the observations the actions were chosen from; ``active`` marks the robots that stepped.
    reset : bool
        Start the episodes (``core.reset_rows`` with :func:`seed_rngs`); False when the
        caller has reset ``core`` with these seeds itself.

    Returns
    -------
    EpisodeResults
    """
    seeds = np.asarray(list(seeds), dtype=np.int64)
    n = seeds.size
    if n == 0:
        raise ValueError("seeds must not be empty")
    if core.n != n:
        raise ValueError(f"the core has {core.n} robots but {n} seeds were given")
    if reset:
        core.reset_rows(np.arange(n), seed_rngs(seeds))
    config = core.config
    active = np.ones(n, dtype=bool)
    episode_start = np.ones(n, dtype=bool)
    distance = np.zeros(n)
    steps = np.zeros(n, dtype=np.int64)
    terminated_all = np.zeros(n, dtype=bool)
    max_steps = int(np.ceil(config.episode.max_time_s / (config.timing.control_period_s * config.decision_steps))) + 1
    bar = progress_bar(max_steps, desc=desc or "episodes", unit="step", enabled=progress, leave=False, every=0.25)
    while active.any():
        obs = core.observe()
        actions = act(obs, episode_start)
        episode_start[:] = False
        actions = np.asarray(actions, dtype=np.float64)
        if actions.size != n:
            raise ValueError(f"the agent returned actions of shape {actions.shape} for {n} observations")
        actions = np.where(active, actions.reshape(n), 0.0)
        reward, terminated, truncated, info = core.step(actions, active)
        if on_step is not None:
            on_step(obs, actions, reward, active.copy(), terminated | truncated, info)
        steps += active
        distance = np.where(active, np.maximum(distance, info["position"]), distance)
        terminated_all |= terminated
        active &= ~(terminated | truncated)
        bar.update(1)
    bar.close()
    return EpisodeResults(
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


__all__ = ["play_episodes", "seed_rngs"]
