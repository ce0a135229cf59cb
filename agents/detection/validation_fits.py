"""Fits on the validation split that finish a trained LeakNet: the detection threshold and the
calibration of its angle concentration (what ``best.pt`` stores beside the weights)."""

from __future__ import annotations

import numpy as np
import torch

from leakgym.learned.calibration import fit_power_calibration, fit_temperature
from leakgym.learned.model import LeakNet, run_model
from leakgym.config.checks import ConfigError

from .config import TrainingParams
from .metrics import threshold_for_rate
from .trace_tensors import TraceTensors


def calibrate(
    model: LeakNet,
    val: TraceTensors,
    neg_rows: torch.Tensor,
    val_draw: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    tc: TrainingParams,
    standstill_speed: float,
) -> dict[str, float]:
    """The detector's threshold (:func:`threshold`) and angle calibration (:func:`power_calibration`
    or :func:`temperature`, by ``tc.angle_calibration``), as ``best.pt`` stores them."""
    out = threshold(model, val, neg_rows, tc.threshold_false_alarm_rate, standstill_speed)
    if tc.angle_calibration == "power":
        scale, power = power_calibration(model, val)
        out.update(phi_concentration_scale=scale, phi_concentration_power=power)
    else:
        out["phi_concentration_scale"] = temperature(model, val, *val_draw)
    return out


def threshold(
    model: LeakNet, val: TraceTensors, neg_rows: torch.Tensor, rate: float, standstill_speed: float = 0.0
) -> dict[str, float]:
    """Threshold for ``rate`` false alarms per window on every call of the validation negatives
    (scored as ``TorchDetector`` scores them: 0 where the window touches a standstill)."""
    if neg_rows.numel() == 0:
        raise ConfigError("the validation split has no leak-free traces to set the threshold on")
    rows, calls = val.all_calls(neg_rows)
    scores = []
    for start in range(0, rows.numel(), 8192):
        b = val.batch(rows[start : start + 8192], calls[start : start + 8192])
        score = run_model(model, b["forces"], b["speed"], b["pressure"], mf=b.get("mf"))["score"]
        score[b["speed"].abs().amin(dim=1).numpy() < standstill_speed] = 0.0
        scores.append(score)
    scores = np.concatenate(scores)
    return {
        "threshold": threshold_for_rate(scores, rate),
        "false_alarm_rate": rate,
        "threshold_windows": int(scores.size),
    }


def power_calibration(model: LeakNet, val: TraceTensors) -> tuple[float, float]:
    """``(tau, beta)`` of ``kappa' = tau kappa^beta`` (:func:`leakgym.learned.calibration.
    fit_power_calibration`), fitted on the strongest call of every validation leak trace (by
    the selection score, :func:`leakgym.learned.model.window_scores`): where the evaluation and
    the environment's alarms take their estimates from."""
    rows = torch.nonzero(val.leak > 0.5).squeeze(1)
    calls = val.calls
    score, kappa, phi_hat = [], [], []
    for start in range(0, rows.numel(), 2048):
        r, k = val.all_calls(rows[start : start + 2048])
        b = val.batch(r, k)
        out = run_model(model, b["forces"], b["speed"], b["pressure"], mf=b.get("mf"))
        score.append(out["selection"].reshape(-1, calls))
        kappa.append(out["phi_concentration"].reshape(-1, calls))
        phi_hat.append(out["phi"].reshape(-1, calls))
    if not score:
        return 1.0, 1.0
    score, kappa, phi_hat = np.concatenate(score), np.concatenate(kappa), np.concatenate(phi_hat)
    pick = np.arange(score.shape[0]), np.argmax(score, axis=1)
    return fit_power_calibration(kappa[pick], phi_hat[pick], val.phi[rows].numpy())


def temperature(
    model: LeakNet, val: TraceTensors, rows: torch.Tensor, calls: torch.Tensor, target: torch.Tensor
) -> float:
    """Temperature ``tau`` of the angle concentration (:mod:`leakgym.learned.calibration`),
    fitted on the validation windows holding a leak in the detection band."""
    keep = target > 0.5
    rows, calls = rows[keep], calls[keep]
    kappa, phi_hat, phi = [], [], []
    for start in range(0, rows.numel(), 8192):
        b = val.batch(rows[start : start + 8192], calls[start : start + 8192])
        out = run_model(model, b["forces"], b["speed"], b["pressure"], mf=b.get("mf"))
        kappa.append(out["phi_concentration"])
        phi_hat.append(out["phi"])
        phi.append(b["phi"].numpy())
    if not kappa:
        return 1.0
    return fit_temperature(np.concatenate(kappa), np.concatenate(phi_hat), np.concatenate(phi))
