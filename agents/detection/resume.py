"""Resuming a training run from its ``last.pt``: the checks, then the training state restored."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

import torch

from leakgym.config.build import to_dict
from leakgym.io.errors import CheckpointError
from leakgym.io.integrity import sha256_file
from leakgym.io.jsonfiles import json_safe
from leakgym.learned.checkpoint import read_checkpoint
from leakgym.learned.model import LeakNet

from .config import ClassifierConfig

# Settings a resumed run may change: where it runs and when it stops, not what it learns.
RESUME_MAY_CHANGE = ("threads", "tensorboard", "training.time_limit_s", "training.patience")


def _flatten(block: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in block.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def check_resume_point(
    ckpt: Mapping[str, Any], resume: str | os.PathLike, config: ClassifierConfig, data: Path
) -> None:
    """Refuse to resume from anything but the ``last.pt`` of a run on this dataset and config:
    a ``best.pt`` (its weights are the validated, possibly averaged ones, not the run's),
    another dataset (its manifest's SHA-256) or other training settings."""
    name = os.fspath(resume)
    flag = ckpt["training"].get("resume_point")
    if flag is None:  # written before the flag: last.pt is the one without a threshold
        flag = not math.isfinite(float(ckpt["detector"].get("threshold", 0.0)))
    if not flag:
        raise CheckpointError(
            f"--resume {name!r} is a best.pt (the validated weights of the best epoch, not the run's "
            "training state); resume from the run's last.pt"
        )
    stored = (ckpt.get("dataset") or {}).get("manifest_sha256")
    actual = sha256_file(data / "manifest.json")
    if stored != actual:
        raise CheckpointError(
            f"--resume {name!r} was trained on another dataset (manifest sha256 {stored}), "
            f"{os.fspath(data)!r} has {actual}: resume on the same dataset or start a new run"
        )
    before, now = _flatten(ckpt.get("config") or {}), _flatten(json_safe(config.to_dict()))
    changed = sorted(
        key
        for key in set(before) | set(now)
        if key not in RESUME_MAY_CHANGE and json_safe(before.get(key)) != now.get(key)
    )
    if changed:
        shown = ", ".join(f"{key}: {before.get(key)!r} -> {now.get(key)!r}" for key in changed[:5])
        raise CheckpointError(
            f"--resume {name!r} was trained with other settings ({shown}); only "
            f"{', '.join(RESUME_MAY_CHANGE)} may change on resume"
        )


def resume_training(
    path: str | os.PathLike,
    config: ClassifierConfig,
    data: Path,
    window: int,
    model: LeakNet,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    generator: torch.Generator,
    averaged: torch.nn.Module | None,
    state: dict[str, Any],
) -> None:
    """Load the weights, optimiser, scheduler, generator, weight average and ``state`` (its
    keys) from the checkpoint at ``path``; :class:`CheckpointError` if it holds another model,
    another window length, no training state, or is not a resume point of this dataset and
    config (:func:`check_resume_point`)."""
    ckpt = read_checkpoint(path)
    if ckpt["model"] != to_dict(config.model):
        raise CheckpointError(
            f"--resume {os.fspath(path)!r}: its model {ckpt['model']} differs from the config's {to_dict(config.model)}"
        )
    if ckpt["detector"]["window_samples"] != window or "training" not in ckpt:
        raise CheckpointError(
            f"--resume {os.fspath(path)!r} does not match this dataset's {window}-sample "
            "windows or holds no training state (resume from last.pt)"
        )
    check_resume_point(ckpt, path, config, data)
    model.load_state_dict(ckpt["state_dict"])
    optimizer.load_state_dict(ckpt["training"]["optimizer"])
    scheduler.load_state_dict(ckpt["training"]["scheduler"])
    generator.set_state(ckpt["training"]["generator"])
    if averaged is not None:
        averaged.load_state_dict(ckpt["training"]["averaged"])
    state.update({k: ckpt["training"][k] for k in state})
