"""The checkpoints of a training run: what ``last.pt`` and ``best.pt`` hold, and writing them."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

import torch

from leakgym.config.build import to_dict
from leakgym.datasets.storage import TraceDataset
from leakgym.io.integrity import sha256_file
from leakgym.learned.checkpoint import save_checkpoint
from leakgym.learned.model import LeakNet

from .config import ClassifierConfig


def dataset_info(data: Path, manifest: Mapping[str, Any]) -> dict[str, Any]:
    """Which dataset a run trained on: path, seed, manifest digest, the leakgym that wrote it and
    its provenance (env id, implementation options, physics digest; None for older datasets)."""
    return {
        "path": os.fspath(data),
        "seed": manifest["seed"],
        "manifest_sha256": sha256_file(data / "manifest.json"),
        "leakgym_version": manifest["leakgym_version"],
        "provenance": manifest.get("provenance"),
    }


def run_info(config: ClassifierConfig, data: Path, dataset: TraceDataset) -> dict[str, Any]:
    """The part of every checkpoint that the run fixes: its config, model, dataset and the
    provenance of its data (:func:`leakgym.provenance.provenance`)."""
    info = dataset_info(data, dataset.manifest)
    return {
        "config": config.to_dict(),
        "model": to_dict(config.model),
        "dataset": info,
        "provenance": info["provenance"],
    }


def detector_info(
    config: ClassifierConfig, dataset: TraceDataset, window: int, stride: int, mf_spec: dict[str, Any] | None
) -> dict[str, Any]:
    """The detector settings a checkpoint stores for ``TorchDetector`` (without the threshold)."""
    info = {
        "window_samples": window,
        "sample_rate_hz": dataset.sample_rate_hz,
        "stride": stride,
        "positive_lag_range": list(config.training.positive_lag_range),
        # windows touching a standstill score 0 (TorchDetector), as in the matched filter; 0: none
        "standstill_speed": 2.0 * dataset.config.simulator_params(None).contact.smoothing_speed
        if config.training.standstill_guard
        else 0.0,
    }
    if mf_spec is not None:
        info["matched_filter"] = mf_spec
    return info


def training_state(
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    generator: torch.Generator,
    averaged: torch.nn.Module | None,
    state: Mapping[str, Any],
) -> dict[str, Any]:
    """Everything ``--resume`` restores: optimiser, scheduler, generator, run state, weight average."""
    out = {
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "generator": generator.get_state(),
        **{k: state[k] for k in state},
    }
    if averaged is not None:
        out["averaged"] = averaged.state_dict()
    return out


def save_best(
    out_dir: Path,
    payload: Mapping[str, Any],
    saved: LeakNet,
    detector: Mapping[str, Any],
    calibration: Mapping[str, Any],
    metrics: Mapping[str, Any],
) -> None:
    """``best.pt``: the validated weights with the detector's threshold and calibration."""
    save_checkpoint(
        out_dir / "best.pt",
        {
            **payload,
            "training": {**payload["training"], "resume_point": False},  # its weights are not the run's
            "state_dict": saved.state_dict(),
            "detector": {**detector, **calibration},
            "metrics": metrics,
        },
    )


def save_last(
    out_dir: Path, payload: Mapping[str, Any], model: LeakNet, detector: Mapping[str, Any], metrics: Mapping[str, Any]
) -> None:
    """``last.pt``, which resumes training: the weights themselves (the average is in its training state)."""
    save_checkpoint(
        out_dir / "last.pt",
        {
            **payload,
            "training": {**payload["training"], "resume_point": True},
            "state_dict": model.state_dict(),
            "detector": {**detector, "threshold": math.inf, "false_alarm_rate": None},
            "metrics": metrics,
        },
    )
