"""The training environments of a speed policy: the SB3 adapter of a :class:`TrainConfig`, monitored and normalised."""

from __future__ import annotations

from typing import Any

from .config import TrainConfig, check_env_kwargs
from .residual import ResidualVecEnv
from .baselines import HeuristicPolicy
from leakgym.sb3 import PipeInspectionSB3VecEnv


def make_env(cfg: TrainConfig, n_envs: int, seed: int, training: bool, detector: Any = None):
    """The SB3 adapter for ``cfg.env_kwargs``, wrapped in ``VecMonitor`` and (if enabled)
    ``VecNormalize`` (``training=False``: frozen statistics, raw rewards)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    config = check_env_kwargs(cfg.env_kwargs, cfg.env_id)
    spec = cfg.env_kwargs.get("detector") if detector is None else detector
    env = PipeInspectionSB3VecEnv(n_envs, config=config, detector=spec, seed=seed)
    if cfg.residual:
        env = ResidualVecEnv(env, HeuristicPolicy(config), penalty=cfg.residual_penalty if training else 0.0)
    env = VecMonitor(env)
    norm = cfg.normalize
    if norm.enabled:
        env = VecNormalize(
            env,
            training=training,
            norm_obs=norm.norm_obs,
            norm_reward=norm.norm_reward and training,
            clip_obs=norm.clip_obs,
            clip_reward=norm.clip_reward,
            gamma=cfg.hyperparams.gamma,
        )
    return env


def _adapter(env):
    while hasattr(env, "venv"):
        env = env.venv
    return env
