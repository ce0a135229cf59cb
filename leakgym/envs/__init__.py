"""Gymnasium environments of leakgym and their registration."""

from .config import ENV_VERSIONS, LATEST_VERSION, InspectionConfig, build_config
from .core import InspectionCore
from .pipe_inspection import PipeInspectionEnv
from .registry import ENV_IDS, ENV_TABLE, PAPER_ENV_ID, RECOMMENDED_ENV_ID, EnvIdInfo, env_info, register_envs
from .vector import PipeInspectionVectorEnv

__all__ = [
    "ENV_IDS",
    "ENV_TABLE",
    "ENV_VERSIONS",
    "LATEST_VERSION",
    "PAPER_ENV_ID",
    "RECOMMENDED_ENV_ID",
    "EnvIdInfo",
    "InspectionConfig",
    "InspectionCore",
    "PipeInspectionEnv",
    "PipeInspectionVectorEnv",
    "build_config",
    "env_info",
    "register_envs",
]
