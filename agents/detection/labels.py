"""Labelling rules of detector-call windows: where a leak trace crosses its leak, and the centring target."""

from __future__ import annotations

import torch


def _side_changes(speed: torch.Tensor, event: torch.Tensor) -> torch.Tensor:
    """(N, L - 1) bool: between samples j and j + 1 the robot crosses the event's position.

    The position relative to the event sample ``t_e``, ``x(t) - x(t_e) = sum v T_s``, changes
    sign at each crossing; a sample exactly there is no side, so it takes the last side before
    it. The sample time only scales the position, so it is not needed."""
    position = torch.cumsum(speed.to(torch.float64), dim=1)
    at_event = position.gather(1, event.clamp(0, speed.shape[1] - 1)[:, None])
    side = torch.sign(position - at_event)
    index = torch.where(side != 0, torch.arange(side.shape[1]), 0)
    filled = side.gather(1, torch.cummax(index, dim=1).values)
    return (filled[:, 1:] * filled[:, :-1]) < 0


def recrossed_leaks(speed: torch.Tensor, event: torch.Tensor, leak: torch.Tensor) -> torch.Tensor:
    """(N,) bool: leak traces in which the robot crosses the leak's position more than once
    (a reversal over it). ``speed`` (N, L), ``event`` (N,) int (the stored label: the sample
    nearest the leak), ``leak`` (N,) bool."""
    if speed.shape[0] == 0:
        return torch.zeros(0, dtype=torch.bool)
    return leak & (event >= 0) & (_side_changes(speed, event).sum(dim=1) >= 2)


def other_crossings(
    speed: torch.Tensor, event: torch.Tensor, recrossed: torch.Tensor, min_separation: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(rows, samples)``: every crossing of the ``recrossed`` leaks (:func:`recrossed_leaks`)
    more than ``min_separation`` samples from the event sample (the sample just after the sign
    change), one entry each."""
    rows = torch.nonzero(recrossed).squeeze(1)
    if rows.numel() == 0:
        return rows, rows.clone()
    changes = _side_changes(speed[rows], event[rows])
    r, j = torch.nonzero(changes, as_tuple=True)
    sample = j + 1
    far = (sample - event[rows][r]).abs() > min_separation
    return rows[r[far]], sample[far]


def with_centred(batch: dict[str, torch.Tensor], tc) -> dict[str, torch.Tensor]:
    """``batch`` plus the centring head's target ``centred`` (a leak in the window at a lag in
    ``tc.centred_lag_range``) and the rows it is trained on, ``centre_rows``
    (``tc.centring_windows``: those holding a leak, or all), when the range is given."""
    if tc.centred_lag_range is not None:
        lo, hi = tc.centred_lag_range
        present = batch["present"] > 0.5
        batch["centred"] = (present & (batch["lag"] >= lo) & (batch["lag"] <= hi)).to(torch.float32)
        batch["centre_rows"] = present if tc.centring_windows == "leak" else torch.ones_like(present)
    return batch
