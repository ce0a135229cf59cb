"""Gymnasium environments of leakgym and their registration."""

from .config import ENV_VERSIONS, LATEST_VERSION, InspectionConfig, build_config
from .core import InspectionCore
from .pipe_inspection import PipeInspectionEnv
from .vector import PipeInspectionVectorEnv

ENV_IDS = tuple(f"leakgym/PipeInspection-{version}" for version in ENV_VERSIONS)
LATEST_ENV_ID = f"leakgym/PipeInspection-{LATEST_VERSION}"


def register_envs() -> None:
    """Register every version with Gymnasium (idempotent); ``import leakgym`` calls it.

    Each id passes its ``version`` to the env, which starts from that version's settings
    (``configs/env/<version>.yaml`` over the v0 defaults); user keywords override them.
    """
    import gymnasium as gym

    for version, env_id in zip(ENV_VERSIONS, ENV_IDS):
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="leakgym.envs.pipe_inspection:PipeInspectionEnv",
            vector_entry_point="leakgym.envs.vector:PipeInspectionVectorEnv",
            max_episode_steps=None,
            kwargs={"version": version},
        )


__all__ = [
    "ENV_IDS",
    "ENV_VERSIONS",
    "LATEST_ENV_ID",
    "LATEST_VERSION",
    "InspectionConfig",
    "InspectionCore",
    "PipeInspectionEnv",
    "PipeInspectionVectorEnv",
    "build_config",
    "register_envs",
]
