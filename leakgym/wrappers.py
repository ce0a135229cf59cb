"""Documented wrappers for agents that learn from scratch: an action whose zero is a cruising speed.

The env's action is the normalised speed command itself (``v = a * v_max``). A policy
network that starts with zero output, like the Gaussian policies of PPO and SAC
implementations (mean 0, clipped exploration noise around it), then commands 0 m/s: the
robot jitters about the start, earns only the time cost and the misses until the 120 s
truncation, and no reward tells it that moving forward pays (returns of -15 to -60 are
what such a start shows). :func:`cruise_action` shifts the action so that zero is a
forward cruising speed, through Gymnasium's own ``RescaleAction``: the agent acts in
``[-1 - c, 1 - c]`` and the env receives ``a + c``, so every command the env accepts,
reversing at full speed included, stays reachable and nothing else changes (the task's
dynamics, reward and observation are the env's).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RescaleAction
from gymnasium.wrappers.vector import RescaleAction as VectorRescaleAction

from .config.checks import require_range

# Half the top speed (0.65 m/s at the default 1.3 m/s): a middle point of the constant-speed
# front, where leaks are still found and a section is covered well within the time limit.
DEFAULT_ZERO_COMMAND = 0.5


def _zero(zero_command: float) -> float:
    c = require_range("zero_command", zero_command, -1.0, 1.0)
    if abs(c) == 1.0:
        raise ValueError(f"zero_command must lie strictly inside (-1, 1), got {zero_command!r}")
    return c


def cruise_action(env: gym.Env | gym.vector.VectorEnv, zero_command: float = DEFAULT_ZERO_COMMAND):
    """``env`` (a single or a vector env of the pipe inspection) with action ``a`` sent as the
    speed command ``a + zero_command``; the agent's action space is ``[-1 - c, 1 - c]``.

    Parameters
    ----------
    env : gymnasium.Env or gymnasium.vector.VectorEnv
        An env with the ``Box(-1, 1, (1,))`` speed command.
    zero_command : float
        The normalised command of the action 0, in (-1, 1) (default 0.5: 0.65 m/s).

    Examples
    --------
    >>> envs = cruise_action(gym.make_vec("leakgym/PipeInspection-v4", num_envs=4))  # doctest: +SKIP
    """
    c = _zero(zero_command)
    space = env.single_action_space if isinstance(env, gym.vector.VectorEnv) else env.action_space
    if not (isinstance(space, gym.spaces.Box) and np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        raise ValueError(f"cruise_action needs a Box(-1, 1) action space, got {space}")
    low = np.full(space.shape, -1.0 - c, dtype=space.dtype)
    high = np.full(space.shape, 1.0 - c, dtype=space.dtype)
    if isinstance(env, gym.vector.VectorEnv):
        return VectorRescaleAction(env, low, high)
    return RescaleAction(env, low, high)


def cruise_command(action, zero_command: float = DEFAULT_ZERO_COMMAND) -> np.ndarray:
    """The env's speed command for the action of an agent trained behind :func:`cruise_action`
    (``clip(a + c, -1, 1)``): what its callable returns when it plays the unwrapped env, as
    :func:`leakgym.benchmark.protocol.evaluate_agent` runs it."""
    return np.clip(np.asarray(action, dtype=np.float64) + _zero(zero_command), -1.0, 1.0)


__all__ = ["DEFAULT_ZERO_COMMAND", "cruise_action", "cruise_command"]
