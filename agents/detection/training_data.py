"""Loading a dataset for training: its two splits as tensors, checked against the training config."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from leakgym.config.checks import ConfigError
from leakgym.datasets.storage import TraceDataset, load_dataset
from leakgym.learned.model import LeakNet

from .config import ClassifierConfig
from .trace_tensors import TraceTensors


@dataclass
class TrainingData:
    """The dataset, its training and validation traces, and the matched filter's settings
    (``mf_spec``, None for a model without ``mf_inputs``)."""

    dataset: TraceDataset
    train: TraceTensors
    val: TraceTensors
    mf_spec: dict[str, Any] | None


def load_training_data(config: ClassifierConfig, data: Path) -> TrainingData:
    """Open ``data``, take its two splits (with the matched filter's inputs if the model reads
    them) and check the config's lag ranges against its windows (:class:`ConfigError`)."""
    tc = config.training
    dataset = load_dataset(data)
    for split in (tc.train_split, tc.val_split):
        if split not in dataset.split_names:
            raise ConfigError(
                f"training.{'train' if split == tc.train_split else 'val'}_split={split!r} is not a "
                f"split of {os.fspath(data)!r} (splits: {dataset.split_names})"
            )
    train = TraceTensors.from_split(dataset.split(tc.train_split), tc.max_train_traces)
    val = TraceTensors.from_split(dataset.split(tc.val_split), tc.max_val_traces)
    if tc.label_every_crossing:
        train, val = train.with_every_crossing(), val.with_every_crossing()
    check_lag_ranges(config, train.window, train.stride)
    mf_spec = None
    if config.model.mf_inputs:
        from leakgym.learned.mf_inputs import MatchedFilterInputs

        # The filter calibrated on the training split's simulation; the checkpoint stores its
        # settings so that TorchDetector rebuilds it and computes the same inputs online.
        inputs = MatchedFilterInputs(
            dataset.config.split_params(tc.train_split)[0], train.window, config.model.mf_calibration_samples
        )
        train.attach_matched_filter(inputs)
        val.attach_matched_filter(inputs)
        mf_spec = inputs.spec()
    return TrainingData(dataset, train, val, mf_spec)


def check_lag_ranges(config: ClassifierConfig, window: int, stride: int) -> None:
    """The positive lags lie in the ``window``, are at least a control step (``stride``) wide,
    and a centring model has its centred lags."""
    tc = config.training
    if tc.positive_lag_range[1] >= window:
        raise ConfigError(
            f"training.positive_lag_range={list(tc.positive_lag_range)} must lie inside the {window}-sample window"
        )
    if tc.positive_lag_range[1] - tc.positive_lag_range[0] + 1 < stride:
        raise ConfigError(
            f"training.positive_lag_range={list(tc.positive_lag_range)} is narrower than the "
            f"{stride}-sample control step, so some leaks are never in it"
        )
    if config.model.centring and tc.centred_lag_range is None:
        raise ConfigError("model.centring needs training.centred_lag_range (the lags of a centred leak), got None")


def normalisation_stats(
    tensors: TraceTensors, rows: torch.Tensor, calls: torch.Tensor, target: torch.Tensor
) -> dict[str, list]:
    """Input and target statistics of training windows (see :mod:`.model`)."""
    b = tensors.batch(rows, calls, target)
    x, cond = LeakNet.raw_inputs(b["forces"], b["speed"], b["pressure"])
    force_scale = x[:, :2].std(dim=(0, 2)).clamp_min(1e-6)
    speed_scale = x[:, 2].std().clamp_min(1e-3).reshape(1)
    positive = b["present"] > 0.5
    if positive.sum() < 2:
        raise ConfigError("the training split needs at least two leak windows")
    size = torch.stack([torch.log(b["fz"][positive]), torch.log(b["diameter"][positive])], dim=1)
    stats = {
        "force_scale": force_scale.tolist(),
        "speed_scale": speed_scale.tolist(),
        "cond_mean": cond.mean(0).tolist(),
        "cond_std": cond.std(0).clamp_min(1e-6).tolist(),
        "size_mean": size.mean(0).tolist(),
        "size_std": size.std(0).clamp_min(1e-6).tolist(),
    }
    if "mf" in b:
        stats.update(mf_mean=b["mf"].mean(0).tolist(), mf_std=b["mf"].std(0).clamp_min(1e-6).tolist())
    stats["speed_max"] = [float(cond[:, 0].max())]  # the fastest window (ModelParams.speed_envelope)
    return stats
