"""The one builder of the env shells: config, detector, core and the per-robot spaces.

The single env, the native vector env and the SB3 adapter differ only in their API; each
builds its parts here, so they check their arguments and build the same core and spaces
the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from ..detectors.factory import make_detector
from .config import InspectionConfig, build_config
from .core import InspectionCore

RENDER_MODES = ("rgb_array",)


def env_detector(spec: Any, config: InspectionConfig):
    """The detector an env of ``config`` runs for ``spec``: ``make_detector`` on the
    config's simulation, with its ``episode.batch_invariant`` (code that builds a detector
    once and shares it between envs should build it here)."""
    return make_detector(spec, config.simulator, batch_invariant=config.episode.batch_invariant)


@dataclass(frozen=True)
class EnvParts:
    """What an env shell is made of.

    Attributes
    ----------
    config : InspectionConfig
    detector : LeakDetector
    core : InspectionCore
        ``num_envs`` robots.
    observation_space, action_space : gymnasium.spaces.Box
        One robot's (float32): the core's observation bounds, and the speed command in [-1, 1].
    """

    config: InspectionConfig
    detector: Any
    core: InspectionCore
    observation_space: spaces.Box
    action_space: spaces.Box


def build_env_parts(
    num_envs: int = 1, config: Any = None, detector: Any = None, render_mode: str | None = None, **sections: Any
) -> EnvParts:
    """Check the shell arguments and build its parts.

    Parameters
    ----------
    num_envs : int
        Robots in the core, a positive int.
    config, detector, **sections
        As for :class:`~leakgym.envs.PipeInspectionEnv`: ``build_config(config, **sections)``
        and :func:`env_detector` ``(detector, config)``.
    render_mode : {None, "rgb_array"}
        Only checked here.
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode={render_mode!r} is not supported; use one of {list(RENDER_MODES)} or None")
    built = build_config(config, **sections)
    made = env_detector(detector, built)
    core = InspectionCore(int(num_envs), built, made)
    low, high = core.observation_bounds()
    return EnvParts(
        config=built,
        detector=made,
        core=core,
        observation_space=spaces.Box(low, high, dtype=np.float32),
        action_space=spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32),
    )
