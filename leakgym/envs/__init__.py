"""Gymnasium environments of leakgym and their registration."""

from .config import InspectionConfig, build_config
from .core import InspectionCore
from .pipe_inspection import PipeInspectionEnv
from .vector import PipeInspectionVectorEnv

ENV_IDS = ("leakgym/PipeInspection-v0",)


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent); ``import leakgym`` calls it."""
    import gymnasium as gym

    if "leakgym/PipeInspection-v0" in gym.registry:
        return
    gym.register(
        id="leakgym/PipeInspection-v0",
        entry_point="leakgym.envs.pipe_inspection:PipeInspectionEnv",
        vector_entry_point="leakgym.envs.vector:PipeInspectionVectorEnv",
        max_episode_steps=None,
    )


__all__ = ["ENV_IDS", "InspectionConfig", "InspectionCore", "PipeInspectionEnv", "PipeInspectionVectorEnv",
           "build_config", "register_envs"]
