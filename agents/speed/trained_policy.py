"""A trained speed policy: where its model file is, and the baselines' ``predict`` interface over it."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from leakgym.io.errors import CheckpointError

from .checkpoint import ObservationNormalizer
from leakgym.shipped import pretrained_path
from .config import env_name
from leakgym.envs.registry import ENV_IDS


class SB3Policy:
    """A trained SB3 model behind the baselines' ``predict`` interface (normalised obs,
    deterministic actions)."""

    def __init__(self, model, normalizer: ObservationNormalizer, name: str) -> None:
        self.model = model
        self.normalizer = normalizer
        self.name = name

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        action, _ = self.model.predict(self.normalizer(np.asarray(observation)), deterministic=True)
        return action, None


def resolve_policy_path(policy: str | os.PathLike, best: bool = False) -> Path:
    """A run directory's final model (or ``best_model.zip`` with ``best``), a zip itself, or
    ``"pretrained"``: the default policy shipped in the package."""

    if os.fspath(policy) == "pretrained":
        try:
            return pretrained_path("policy")
        except FileNotFoundError as exc:
            raise CheckpointError(str(exc)) from None
    path = Path(policy)
    if path.is_dir():
        names = ["best_model.zip"] if best else [f"{env_name(i)}.zip" for i in ENV_IDS]
        for name in names:
            if (path / name).is_file():
                return path / name
        raise CheckpointError(f"run directory {os.fspath(path)!r} has no {' or '.join(names)}")
    if not path.is_file():
        raise CheckpointError(f"policy {os.fspath(path)!r} is neither a run directory nor a model zip")
    return path
