"""A trained speed policy: where its model file is, its and its detector's hashes, and the baselines'
``predict`` interface over it."""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from leakgym.detectors.factory import detector_file
from leakgym.envs.core import InspectionCore
from leakgym.envs.registry import ENV_IDS
from leakgym.io.errors import CheckpointError
from leakgym.io.integrity import sha256_file
from leakgym.shipped import pretrained_path

from .baselines import HeuristicPolicy
from .checkpoint import ObservationNormalizer, load_model, read_meta
from .recurrent import ModelStep
from .config import env_name
from .residual import ResidualPolicy, augmented_space


class SB3Policy:
    """A trained SB3 model behind the baselines' ``predict`` interface (normalised obs,
    deterministic actions). A recurrent model's LSTM state is kept inside
    (:class:`~.recurrent.ModelStep`) and reset at ``episode_start``; the ``state`` argument
    is ignored and None returned, as the baselines do."""

    def __init__(self, model, normalizer: ObservationNormalizer, name: str) -> None:
        self.model = model
        self.normalizer = normalizer
        self.name = name
        self.step = ModelStep(model)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        action = self.step(self.normalizer(np.asarray(observation)), episode_start)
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


def trained_policy(path: str | os.PathLike, config, detector) -> tuple[Any, dict[str, Any]]:
    """The policy of the checkpoint ``path`` behind the baselines' ``predict`` interface, for
    the observations of ``config`` with ``detector``: an :class:`SB3Policy`, or a
    :class:`~.residual.ResidualPolicy` over the heuristic for a residual checkpoint; and the
    checkpoint's metadata. Its ``name`` is the algorithm's (``"PPO"``)."""
    meta = read_meta(path)
    low, high = InspectionCore(1, config, detector).observation_bounds()
    space = spaces.Box(low, high, dtype=np.float32)
    residual = bool(meta.get("residual", False))
    if residual:
        space = augmented_space(space)
    model, meta = load_model(path, space)
    name = str(meta.get("algo", "policy")).upper()  # report key stays "PPO"; "residual" says which kind
    normalizer = ObservationNormalizer(meta.get("normalization"))
    if residual:
        return ResidualPolicy(model, normalizer, HeuristicPolicy(config), name), meta
    return SB3Policy(model, normalizer, name), meta


def model_hashes(path: str | os.PathLike, meta: dict[str, Any], spec: Any) -> dict[str, Any]:
    """SHA-256 of a policy zip and of the detector it runs with, checked against the detector
    the policy recorded: another detector (or a policy that recorded none for a detector file)
    gives a warning naming both hashes and files.

    Returns
    -------
    dict
        ``policy_sha256``, ``detector_file`` (None for a detector without a file),
        ``detector_sha256`` and ``recorded_detector_sha256`` (None where the policy recorded none).
    """
    file = detector_file(spec)
    actual = None if file is None else sha256_file(file)
    recorded = meta.get("detector_sha256")
    if actual != recorded and (actual is not None or recorded is not None):
        warnings.warn(
            f"policy {os.fspath(path)!r} was trained with the detector of SHA-256 {recorded or 'unrecorded'} "
            f"({meta.get('detector', 'matched_filter')!r}); it runs now with {actual or 'no detector file'} "
            f"({os.fspath(file) if file is not None else spec!r}): its figures may differ",
            UserWarning,
            stacklevel=2,
        )
    return {
        "policy_sha256": sha256_file(path),
        "detector_file": None if file is None else os.fspath(file),
        "detector_sha256": actual,
        "recorded_detector_sha256": recorded,
    }
