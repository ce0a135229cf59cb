"""Configuration of classifier training: model, optimisation, early stopping and threshold.

Read strictly from YAML (``configs/classifier/*.yaml``) with ``--set key=value`` overrides;
unknown keys, wrong types and bad values raise :class:`~leakgym.config.checks.ConfigError`
naming the field.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Mapping

from leakgym.learned.model import ModelParams
from leakgym.config.checks import (
    NONNEGATIVE,
    POSITIVE,
    checked,
    in_range,
    int_pair,
    integer,
    one_of,
    optional,
    validate,
)
from leakgym.config.build import from_dict, to_dict
from leakgym.config.files import read_mapping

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
    skip_recrossed_out_of_band : bool
        Leak traces whose robot crosses the leak again (a reversal over it) give no
        out-of-band call: the lag is counted from one crossing, so the window holding the
        other would be trained as "no leak here" (off by default, as the shipped model was
        trained).
    label_every_crossing : bool
        Add, for each such trace, a copy labelled at each other crossing of the leak, so that
        every pass over it is trained as a leak at its own lags (off by default).
    standstill_guard : bool
        The checkpoint's ``standstill_speed`` is ``2 v_eps`` (``contact.smoothing_speed``): a
        window touching a standstill scores 0 in ``TorchDetector`` and in the threshold fit
        (the default, as the shipped model was trained). False stores 0: every window is
        scored, as the training draws them whatever their speeds (with stops and reversals in
        the data, the calls of a leak crossed at a reversal mostly touch the standstill).
    max_train_traces, max_val_traces : int
        Use at most this many traces of each split (0: all).
    train_split, val_split : str
        Split names in the dataset.
    threshold_false_alarm_rate : float
        The detector's threshold is the score exceeded by this fraction of the validation
        negatives' windows (every call of every leak-free trace).
    time_limit_s : float
        Stop after an epoch when one more like it would pass this wall time (0: no limit).
    angle_calibration : {"temperature", "power"}
        How the angle concentration is calibrated on validation
        (:mod:`leakgym.learned.calibration`): ``"temperature"``, one factor fitted on the
        windows holding a leak in the band; ``"power"``, ``tau kappa^beta`` fitted on each
        leak trace's strongest call (where the evaluation and the environment's alarms take
        their estimates), which calibrates faint and clear leaks at once.
    weight_average_decay : float
        Validate and save an exponential moving average of the weights (and the batch-norm
        statistics), ``w_avg <- d w_avg + (1 - d) w`` after every step; 0 saves the weights
        themselves. An average over the last ~``1 / (1 - d)`` steps is a smoother function
        than any one step's weights.
    centred_lag_range : (int, int), optional
        For a model with ``ModelParams.centring``: the lags (samples, inclusive) at which a
        leak counts as centred in its window (the centring head's target).
    centring_windows : {"leak", "all"}
        The windows the centring head is trained on: those holding a leak (at any lag), or
        every window (leak-free ones and those the leak has not reached included, target 0).
    loss : LossWeights
    """

    epochs: int = checked(30, integer(minimum=1))
    batch_size: int = checked(512, integer(minimum=2))
    learning_rate: float = checked(3e-3, POSITIVE)
    warmup_fraction: float = checked(0.03, in_range(0, 1, high_open=True))
    weight_decay: float = checked(1e-4, NONNEGATIVE)
    patience: int = checked(5, integer(minimum=1))
    positive_lag_range: tuple[int, int] = checked((8, 72), int_pair(minimum=0))
    out_of_band_fraction: float = checked(0.3, in_range(0, 1, high_open=True))
    skip_recrossed_out_of_band: bool = False
    label_every_crossing: bool = False
    standstill_guard: bool = True
    max_train_traces: int = checked(0, integer(minimum=0))
    max_val_traces: int = checked(0, integer(minimum=0))
    train_split: str = "train"
    val_split: str = "val"
    threshold_false_alarm_rate: float = checked(1e-3, in_range(0, 1, low_open=True, high_open=True))
    time_limit_s: float = checked(0.0, NONNEGATIVE)
    angle_calibration: str = checked("temperature", one_of(("temperature", "power")))
    weight_average_decay: float = checked(0.0, in_range(0, 1, high_open=True))
    centred_lag_range: tuple[int, int] | None = checked(None, optional(int_pair(minimum=0)))
    centring_windows: str = checked("leak", one_of(("leak", "all")))
    loss: LossWeights = field(default_factory=LossWeights)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class ClassifierConfig:
    """Everything ``python train.py classifier`` needs besides the dataset.

    Parameters
    ----------
    seed : int
        Seeds the weight initialisation and the window draws (torch generators; global
        random state is left alone).
    threads : int
        ``torch.set_num_threads``: the project's benchmarks run on 2 cores.
    tensorboard : bool
        Log scalars for TensorBoard under ``OUT/tensorboard`` if ``tensorboard`` is installed.
    model : ModelParams
    training : TrainingParams
    """

    seed: int = checked(0, integer(minimum=0))
    threads: int = checked(2, integer(minimum=1))
    tensorboard: bool = True
    model: ModelParams = field(default_factory=ModelParams)
    training: TrainingParams = field(default_factory=TrainingParams)

    def __post_init__(self) -> None:
        validate(self)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


def classifier_config(
    config: str | os.PathLike | Mapping[str, Any] | ClassifierConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> ClassifierConfig:
    """Build a :class:`ClassifierConfig` from a YAML path or mapping plus nested overrides."""
    if isinstance(config, ClassifierConfig):
        config = config.to_dict()
    return from_dict(ClassifierConfig, read_mapping(config, "classifier config", overrides))
