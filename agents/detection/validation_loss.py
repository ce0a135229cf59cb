"""Validation figures of an epoch: loss terms, window ROC-AUC and phi MAE on fixed windows."""

from __future__ import annotations

import numpy as np
import torch

from leakgym.angles import angle_error
from leakgym.learned.model import LeakNet, window_score

from .config import ClassifierConfig
from .labels import with_centred
from .losses import loss_terms
from .metrics import roc_auc
from .trace_tensors import TraceTensors


def evaluate_windows(
    model: LeakNet,
    tensors: TraceTensors,
    rows: torch.Tensor,
    calls: torch.Tensor,
    target: torch.Tensor,
    config: ClassifierConfig,
) -> dict[str, float]:
    """Validation loss terms, window ROC-AUC and phi MAE (deg) on fixed windows."""
    sums: dict[str, float] = {}
    n_pos = 0
    scores, leaks, phi_err = [], [], []
    model.eval()
    with torch.inference_mode():
        for start in range(0, rows.numel(), 4096):
            b = with_centred(
                tensors.batch(rows[start : start + 4096], calls[start : start + 4096], target[start : start + 4096]),
                config.training,
            )
            heads = model(b["forces"], b["speed"], b["pressure"], b.get("mf"))
            terms = loss_terms(model, heads, b, config.training.loss)
            m = b["leak"].numel()
            p = int((b["present"] > 0.5).sum())
            for key, value in terms.items():
                weight = m if key == "detection" else p
                sums[key] = sums.get(key, 0.0) + float(value) * weight
            n_pos += p
            decoded = model.decode(heads)
            scores.append(window_score(heads, model.params.centring_use).numpy())
            leaks.append(b["leak"].numpy() > 0.5)
            pos = b["leak"] > 0.5  # phi MAE on the well-placed leak windows
            phi_err.append(angle_error(decoded["phi"][pos].numpy(), b["phi"][pos].numpy()))
    model.train()
    n = rows.numel()
    out = {key: value / (n if key == "detection" else max(n_pos, 1)) for key, value in sums.items() if key != "total"}
    w = config.training.loss
    out["loss"] = (
        out["detection"]
        + w.angle * out["angle"]
        + w.size * out["size"]
        + w.lag * out["lag"]
        + w.centre * out.get("centre", 0.0)
        + w.direction * out.get("direction", 0.0)
    )
    s, lk = np.concatenate(scores), np.concatenate(leaks)
    out["auc"] = roc_auc(s[lk], s[~lk])
    errors = np.concatenate(phi_err)
    out["phi_mae_deg"] = float(np.degrees(errors.mean())) if errors.size else float("nan")
    return out
