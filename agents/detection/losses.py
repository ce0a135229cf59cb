"""Training losses of LeakNet: detection, von Mises angle, Gaussian sizes and lag."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import torch
from torch.nn import functional as F

from leakgym.learned.model import LeakNet
from leakgym.config.checks import NONNEGATIVE, checked, validate


def angular_loss(angle: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """von Mises negative log-likelihood (up to ``log 2 pi``) of ``phi`` per row, from the
    angle head ``a = kappa (cos mu, sin mu)``: ``|a| - a . (cos phi, sin phi) + log I0e(|a|)``.
    Periodic and smooth in ``phi``: no seam at ``0 / 2 pi``."""
    kappa = torch.sqrt((angle**2).sum(dim=1) + 1e-12)
    return kappa - (angle[:, 0] * torch.cos(phi) + angle[:, 1] * torch.sin(phi)) + torch.log(torch.special.i0e(kappa))


def direction_loss(angle: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """``1 - cos(mu - phi)`` per row: the angle head's direction alone, whatever its ``kappa``.

    The von Mises term's pull on ``mu`` scales with ``kappa`` (its gradient is
    ``kappa sin(mu - phi)``), so a faint leak's direction is hardly trained once its
    concentration is low; this term weighs every leak's direction alike, as phi MAE does."""
    kappa = torch.sqrt((angle**2).sum(dim=1) + 1e-12)
    return 1.0 - (angle[:, 0] * torch.cos(phi) + angle[:, 1] * torch.sin(phi)) / kappa


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (detection has weight 1)."""

    angle: float = checked(1.0, NONNEGATIVE)
    size: float = checked(0.2, NONNEGATIVE)
    lag: float = checked(1.0, NONNEGATIVE)
    centre: float = checked(1.0, NONNEGATIVE)  # only for a model with ModelParams.centring
    direction: float = checked(0.0, NONNEGATIVE)  # 1 - cos(mu - phi), every leak alike (direction_loss)

    def __post_init__(self) -> None:
        validate(self)


def loss_terms(
    model: LeakNet, heads: Mapping[str, torch.Tensor], batch: Mapping[str, torch.Tensor], weights: LossWeights
) -> dict[str, torch.Tensor]:
    """Per-term mean losses and their weighted ``total``.

    ``batch`` holds the detection target ``leak`` (B,) float 0/1 and, optionally, ``present``
    (B,) 0/1, the rows whose window holds a leak to estimate (default: ``leak``); for those,
    ``phi`` (rad), ``fz`` (N), ``diameter`` (m) and ``lag`` (samples), and, for a model with
    a centring head, ``centred`` (0/1: a leak at a lag in ``training.centred_lag_range``) and
    ``centre_rows`` (the rows its loss covers; default ``present``). Other
    rows may hold anything there (NaN included).
    """
    leak = batch["leak"]
    detection = F.binary_cross_entropy_with_logits(heads["logit"], leak)
    positive = batch.get("present", leak) > 0.5
    zero = heads["logit"].sum() * 0.0
    if positive.any():
        angle = angular_loss(heads["angle"][positive], batch["phi"][positive]).mean()
        direction = (
            direction_loss(heads["angle"][positive], batch["phi"][positive]).mean() if weights.direction > 0.0 else zero
        )
        target = torch.stack([torch.log(batch["fz"][positive]), torch.log(batch["diameter"][positive])], dim=1)
        log_var = heads["size_log_var"][positive].clamp(-12.0, 6.0)
        residual = heads["size"][positive] - (target - model.size_mean) / model.size_std
        size = 0.5 * (residual**2 * torch.exp(-log_var) + log_var).mean()
        lag = ((heads["lag"][positive] - batch["lag"][positive] / model.window_samples) ** 2).mean()
    else:
        angle = size = lag = direction = zero
    total = detection + weights.angle * angle + weights.size * size + weights.lag * lag
    terms = {"total": total, "detection": detection, "angle": angle, "size": size, "lag": lag}
    if weights.direction > 0.0:
        terms.update(direction=direction, total=total + weights.direction * direction)
    if "centre" in heads:
        rows = batch.get("centre_rows", positive)
        centre = (
            F.binary_cross_entropy_with_logits(heads["centre"][rows], batch["centred"][rows]) if rows.any() else zero
        )
        terms.update(centre=centre, total=total + weights.centre * centre)
    return terms
