"""One training epoch: the calls drawn, the optimiser steps under the learning-rate schedule, the weight average."""

from __future__ import annotations

import math
from typing import Callable

import torch

from leakgym.learned.model import LeakNet
from leakgym.progress import is_terminal, progress_bar

from .config import TrainingParams
from .labels import with_centred
from .losses import loss_terms
from .trace_tensors import TraceTensors


def lr_schedule(total_steps: int, warmup_fraction: float) -> Callable[[int], float]:
    warmup = max(1, int(round(warmup_fraction * total_steps)))

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, total_steps - warmup))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor


def weight_average(model: LeakNet, decay: float):
    """An exponential moving average of ``model``'s weights and buffers (None for decay 0)."""
    if decay == 0.0:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


def train_epoch(
    model: LeakNet,
    train: TraceTensors,
    generator: torch.Generator,
    tc: TrainingParams,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    averaged: torch.nn.Module | None,
    desc: str,
    progress: bool,
) -> float:
    """One pass over one call drawn from every training trace, in a shuffled order; the mean
    training loss per window."""
    model.train()
    rows, calls, target = train.draw_calls(
        generator, tc.positive_lag_range, tc.out_of_band_fraction, tc.skip_recrossed_out_of_band
    )
    order = torch.randperm(rows.numel(), generator=generator)
    rows, calls, target = rows[order], calls[order], target[order]
    running, count = 0.0, 0
    starts = range(0, rows.numel(), tc.batch_size)
    # a batch bar only on a terminal: in a log the per-epoch line says enough
    bar = progress_bar(len(starts), desc=desc, unit="batch", enabled=progress and is_terminal(), leave=False)
    for start in starts:
        sl = slice(start, start + tc.batch_size)
        b = with_centred(train.batch(rows[sl], calls[sl], target[sl]), tc)
        heads = model(b["forces"], b["speed"], b["pressure"], b.get("mf"))
        terms = loss_terms(model, heads, b, tc.loss)
        optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        optimizer.step()
        scheduler.step()
        if averaged is not None:
            averaged.update_parameters(model)
        running += float(terms["total"].detach()) * b["leak"].numel()
        count += b["leak"].numel()
        bar.update(1)
        if progress:
            bar.set_postfix_str(f"loss={running / count:.4f}")
    bar.close()
    return running / max(count, 1)
