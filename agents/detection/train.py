"""Training of the leak classifier/regressor: the epoch loop, early stopping and the run's summary.

The loop ties together the run's parts, each in its own module: the data
(:mod:`.training_data`), the windows and their labels (:mod:`.trace_tensors`,
:mod:`.labels`), an epoch (:mod:`.epoch`), its validation (:mod:`.validation_loss`), the
threshold and calibration (:mod:`.validation_fits`), the checkpoints (:mod:`.checkpoints`)
and resume (:mod:`.resume`).

Each epoch draws, from every training trace, one detector call (a W-sample window, see
:mod:`leakgym.datasets.generate`): for a leak trace one whose lag lies in
``training.positive_lag_range``, for a leak-free trace any call. So the windows a model sees
move across epochs like the environment's calls do. The draws and the weight initialisation
come from torch generators seeded by ``config.seed``; with the same thread count a run is
deterministic on the CPU, and ``--resume`` from ``last.pt`` continues it exactly (the
optimiser, scheduler and generator states are in the checkpoint).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import torch

from leakgym.version import __version__
from leakgym.io.jsonfiles import atomic_write_json, json_safe
from leakgym.io.locks import locks_output
from leakgym.learned.model import LeakNet

from .checkpoints import detector_info, run_info, save_best, save_last, training_state
from .config import ClassifierConfig, classifier_config
from .epoch import lr_schedule, train_epoch, weight_average
from .resume import resume_training
from .tensorboard import TensorBoard
from .training_data import load_training_data, normalisation_stats
from .validation_fits import calibrate
from .validation_loss import evaluate_windows


@locks_output("out_dir", command="classifier")
def train_classifier(
    config: ClassifierConfig | Mapping[str, Any] | str | os.PathLike,
    data: str | os.PathLike,
    out_dir: str | os.PathLike,
    resume: str | os.PathLike | None = None,
    progress: bool = True,
    on_epoch_end: Callable[[int, dict], None] | None = None,
) -> dict[str, Any]:
    """Train a :class:`~.model.LeakNet` on the dataset at ``data``; write checkpoints to ``out_dir``.

    Writes ``out_dir/last.pt`` after every epoch, ``out_dir/best.pt`` whenever the validation
    loss improves (with the threshold for ``training.threshold_false_alarm_rate`` set on the
    validation negatives), ``history.json`` and, at the end, ``summary.json``.

    Parameters
    ----------
    config : ClassifierConfig, mapping or YAML path
    data : path
        A dataset directory from :func:`leakgym.datasets.generate_dataset`.
    out_dir : path
    resume : path, optional
        A ``last.pt`` to continue from (same model architecture and dataset layout).
    progress : bool
        Show tqdm progress bars.
    on_epoch_end : callable, optional
        ``on_epoch_end(epoch, metrics)`` after each epoch's checkpoint is written.

    Returns
    -------
    dict
        The summary (also in ``summary.json``).
    """
    config = classifier_config(config)
    tc = config.training
    torch.set_num_threads(config.threads)
    data, out_dir = Path(data), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loaded = load_training_data(config, data)
    dataset, train, val = loaded.dataset, loaded.train, loaded.val
    window, stride = train.window, train.stride
    generator = torch.Generator().manual_seed(config.seed)
    band, oob, skip = tc.positive_lag_range, tc.out_of_band_fraction, tc.skip_recrossed_out_of_band
    val_draw = val.draw_calls(torch.Generator().manual_seed(config.seed + 1), band, oob, skip)
    stats_draw = train.draw_calls(torch.Generator().manual_seed(config.seed + 2), band, oob, skip)
    with torch.random.fork_rng(devices=[]):  # weight init draws from torch's global RNG: keep it local
        torch.manual_seed(config.seed)
        model = LeakNet(window, config.model)
    model.set_normalisation(normalisation_stats(train, *stats_draw))
    averaged = weight_average(model, tc.weight_average_decay)
    optimizer = torch.optim.AdamW(model.parameters(), lr=tc.learning_rate, weight_decay=tc.weight_decay)
    steps_per_epoch = -(-len(train) // tc.batch_size)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lr_schedule(tc.epochs * steps_per_epoch, tc.warmup_fraction)
    )
    state = {"epoch": 0, "best_loss": math.inf, "best_epoch": 0, "stale": 0, "history": [], "elapsed_s": 0.0}
    if resume is not None:
        resume_training(resume, config, data, window, model, optimizer, scheduler, generator, averaged, state)
    board = TensorBoard(out_dir / "tensorboard", config.tensorboard)
    if board.reason and config.tensorboard and progress:
        print(f"note: TensorBoard logging off: {board.reason}")
    base = run_info(config, data, dataset)
    detector = detector_info(config, dataset, window, stride, loaded.mf_spec)
    started = time.perf_counter() - state["elapsed_s"]
    neg_rows = torch.nonzero(val.leak < 0.5).squeeze(1)
    try:
        while state["epoch"] < tc.epochs and state["stale"] < tc.patience:
            epoch = state["epoch"] + 1
            train_loss = train_epoch(
                model, train, generator, tc, optimizer, scheduler, averaged, f"epoch {epoch}/{tc.epochs}", progress
            )
            metrics = {"epoch": epoch, "train_loss": train_loss, "learning_rate": scheduler.get_last_lr()[0]}
            saved = model if averaged is None else averaged.module  # what is validated and saved
            metrics.update({f"val_{k}": v for k, v in evaluate_windows(saved, val, *val_draw, config).items()})
            state["elapsed_s"] = time.perf_counter() - started
            metrics["elapsed_s"] = state["elapsed_s"]
            improved = metrics["val_loss"] < state["best_loss"]
            state["epoch"] = epoch
            if improved:
                state.update(best_loss=metrics["val_loss"], best_epoch=epoch, stale=0)
            else:
                state["stale"] += 1
            state["history"].append(metrics)
            board.scalars(epoch, metrics, "epoch")
            training = training_state(optimizer, scheduler, generator, averaged, state)
            payload = {**base, "normalisation": model.normalisation(), "training": training}
            if improved:
                calibration = calibrate(saved, val, neg_rows, val_draw, tc, detector["standstill_speed"])
                if "phi_concentration_power" in calibration:
                    metrics["phi_concentration_power"] = calibration["phi_concentration_power"]
                metrics["phi_concentration_scale"] = calibration["phi_concentration_scale"]
                save_best(out_dir, payload, saved, detector, calibration, metrics)
            save_last(out_dir, payload, model, detector, metrics)
            atomic_write_json(out_dir / "history.json", json_safe(state["history"]))
            if progress:
                print(
                    f"epoch {epoch}: train {metrics['train_loss']:.4f}  val {metrics['val_loss']:.4f}  "
                    f"AUC {metrics['val_auc']:.4f}  phi MAE {metrics['val_phi_mae_deg']:.2f} deg"
                    f"{'  *' if improved else ''}  ({metrics['elapsed_s']:.0f} s)"
                )
            if on_epoch_end is not None:
                on_epoch_end(epoch, metrics)
            # Stop when another epoch like the last one would pass the time limit.
            epoch_s = state["elapsed_s"] - (state["history"][-2]["elapsed_s"] if len(state["history"]) > 1 else 0.0)
            if tc.time_limit_s and state["elapsed_s"] + epoch_s > tc.time_limit_s:
                break
    finally:
        board.close()
    summary = training_summary(state, config, len(train), len(val), out_dir)
    atomic_write_json(out_dir / "summary.json", json_safe(summary))
    return summary


def training_summary(
    state: Mapping[str, Any], config: ClassifierConfig, train_traces: int, val_traces: int, out_dir: Path
) -> dict[str, Any]:
    """What ``summary.json`` says of a finished run: epochs, the best one and its metrics, the time taken."""
    return {
        "leakgym_version": __version__,
        "epochs": state["epoch"],
        "best_epoch": state["best_epoch"],
        "best_val_loss": state["best_loss"],
        "train_time_s": state["elapsed_s"],
        "train_traces": train_traces,
        "val_traces": val_traces,
        "threads": config.threads,
        "best": state["history"][state["best_epoch"] - 1] if state["best_epoch"] else None,
        "checkpoint": os.fspath(out_dir / "best.pt"),
    }
