"""Configuration of classifier training: model, optimisation, early stopping and threshold.

Read strictly from YAML (``configs/classifier/*.yaml``) with ``--set key=value`` overrides;
unknown keys, wrong types and bad values raise :class:`~leakgym.validation.ConfigError`
naming the field.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Mapping

from leakgym.learned.model import ModelParams
from leakgym.config import (ConfigError, from_dict, parse_overrides, read_mapping,  # noqa: F401  (parse_overrides re-exported)
                            require_int, require_nonnegative, require_positive, to_dict)

from .losses import LossWeights


@dataclass(frozen=True)
class TrainingParams:
    """Optimisation and stopping.

    Parameters
    ----------
    epochs : int
        Most epochs; one epoch draws one window (detector call) from every training trace.
    batch_size : int
    learning_rate : float
        Peak AdamW learning rate (linear warm-up over ``warmup_fraction`` of the steps,
        then cosine decay to zero at ``epochs``).
    warmup_fraction : float
    weight_decay : float
    patience : int
        Stop after this many epochs without a lower validation loss.
    positive_lag_range : (int, int)
        Inclusive lags (samples) at which a leak counts as present in a training window. A
        trace's leak moves through its calls ``S`` samples at a time, so a band at least
        ``S`` wide holds every leak at least once; calls with the leak outside the band
        are not trained on (they are neither clean negatives nor well-placed positives).
    out_of_band_fraction : float
        Share of leak traces that instead give a call with the leak at a lag outside the
        band, trained as "no leak here": the detector then peaks when the leak is well
        placed, and the strongest of the successive calls both locates it and gives its
        estimates.
    max_train_traces, max_val_traces : int
        Use at most this many traces of each split (0: all).
    train_split, val_split : str
        Split names in the dataset.
    threshold_false_alarm_rate : float
        The detector's threshold is the score exceeded by this fraction of the validation
        negatives' windows (every call of every leak-free trace).
    time_limit_s : float
        Stop after an epoch when one more like it would pass this wall time (0: no limit).
    loss : LossWeights
    """

    epochs: int = 30
    batch_size: int = 512
    learning_rate: float = 3e-3
    warmup_fraction: float = 0.03
    weight_decay: float = 1e-4
    patience: int = 5
    positive_lag_range: tuple[int, int] = (8, 72)
    out_of_band_fraction: float = 0.3
    max_train_traces: int = 0
    max_val_traces: int = 0
    train_split: str = "train"
    val_split: str = "val"
    threshold_false_alarm_rate: float = 1e-3
    time_limit_s: float = 0.0
    loss: LossWeights = field(default_factory=LossWeights)

    def __post_init__(self) -> None:
        name = type(self).__name__
        require_int(f"{name}.epochs", self.epochs, minimum=1)
        require_int(f"{name}.batch_size", self.batch_size, minimum=2)
        require_positive(f"{name}.learning_rate", self.learning_rate)
        require_nonnegative(f"{name}.weight_decay", self.weight_decay)
        if not 0.0 <= require_nonnegative(f"{name}.warmup_fraction", self.warmup_fraction) < 1.0:
            raise ConfigError(f"{name}.warmup_fraction must be in [0, 1), got {self.warmup_fraction!r}")
        require_int(f"{name}.patience", self.patience, minimum=1)
        lo = require_int(f"{name}.positive_lag_range[0]", self.positive_lag_range[0], minimum=0)
        require_int(f"{name}.positive_lag_range[1]", self.positive_lag_range[1], minimum=lo)
        if not 0.0 <= require_nonnegative(f"{name}.out_of_band_fraction", self.out_of_band_fraction) < 1.0:
            raise ConfigError(f"{name}.out_of_band_fraction must be in [0, 1), got {self.out_of_band_fraction!r}")
        require_int(f"{name}.max_train_traces", self.max_train_traces, minimum=0)
        require_int(f"{name}.max_val_traces", self.max_val_traces, minimum=0)
        rate = require_positive(f"{name}.threshold_false_alarm_rate", self.threshold_false_alarm_rate)
        if rate >= 1.0:
            raise ConfigError(f"{name}.threshold_false_alarm_rate must be below 1, got {rate!r}")
        require_nonnegative(f"{name}.time_limit_s", self.time_limit_s)


@dataclass(frozen=True)
class ClassifierConfig:
    """Everything ``python train.py classifier`` needs besides the dataset.

    Parameters
    ----------
    seed : int
        Seeds the weight initialisation and the window draws (torch generators; global
        random state is left alone).
    threads : int
        ``torch.set_num_threads``: this project's reference machine has 2 cores.
    tensorboard : bool
        Log scalars for TensorBoard under ``OUT/tensorboard`` if ``tensorboard`` is installed.
    model : ModelParams
    training : TrainingParams
    """

    seed: int = 0
    threads: int = 2
    tensorboard: bool = True
    model: ModelParams = field(default_factory=ModelParams)
    training: TrainingParams = field(default_factory=TrainingParams)

    def __post_init__(self) -> None:
        require_int("ClassifierConfig.seed", self.seed, minimum=0)
        require_int("ClassifierConfig.threads", self.threads, minimum=1)
        if not isinstance(self.tensorboard, bool):
            raise ConfigError(f"ClassifierConfig.tensorboard must be true or false, got {self.tensorboard!r}")

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


def classifier_config(config: str | os.PathLike | Mapping[str, Any] | ClassifierConfig | None = None,
                      overrides: Mapping[str, Any] | None = None) -> ClassifierConfig:
    """Build a :class:`ClassifierConfig` from a YAML path or mapping plus nested overrides."""
    if isinstance(config, ClassifierConfig):
        config = config.to_dict()
    return from_dict(ClassifierConfig, read_mapping(config, "classifier config", overrides))
