"""One split's traces as CPU tensors: the detector-call layout, the calls drawn each epoch and their windows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from leakgym.datasets.storage import TraceSplit

from .labels import other_crossings, recrossed_leaks


LOG_EPS = 1e-6  # floor of |F_z| (N) inside the log target: a leak passed at speed can seal badly


@dataclass
class TraceTensors:
    """One split's traces as CPU tensors, and the detector-call layout."""

    forces: torch.Tensor  # (N, L, 2) float32
    speed: torch.Tensor  # (N, L) float32
    pressure: torch.Tensor  # (N,)
    leak: torch.Tensor  # (N,) float32 0/1
    phi: torch.Tensor
    fz: torch.Tensor
    diameter: torch.Tensor
    event: torch.Tensor  # (N,) int64, -1 without a feature
    window: int
    stride: int
    calls: int
    mf: torch.Tensor | None = None  # (N, C, N_MF) float32: the matched filter's inputs of every call
    recrossed: torch.Tensor | None = None  # (N,) bool: a leak trace whose robot crosses the leak again

    @classmethod
    def from_split(cls, split: TraceSplit, max_traces: int = 0) -> "TraceTensors":
        n = len(split) if max_traces <= 0 else min(max_traces, len(split))

        def get(name, dtype=torch.float32):
            return torch.from_numpy(np.array(split[name][:n])).to(dtype)

        return cls(
            forces=get("forces"),
            speed=get("speed"),
            pressure=get("pressure"),
            leak=get("leak"),
            phi=get("phi"),
            fz=get("fz_peak").clamp_min(LOG_EPS),
            diameter=get("diameter"),
            event=get("event_sample", torch.int64),
            window=split.window_samples,
            stride=split.stride,
            calls=split.calls,
        )

    def __len__(self) -> int:
        return int(self.leak.shape[0])

    def with_every_crossing(self) -> "TraceTensors":
        """These traces plus, for each leak the robot crosses again (a reversal over it), a
        copy labelled at each other crossing (:func:`other_crossings`, more than a control
        step from the stored event sample): every pass over the leak is then a positive at
        its own lags. The copies are recrossed, so ``skip_recrossed`` draws no out-of-band
        call from any of them. The matched filter's inputs are attached afterwards."""
        if self.mf is not None:
            raise RuntimeError("with_every_crossing goes before attach_matched_filter")
        recrossed = recrossed_leaks(self.speed, self.event, self.leak > 0.5)
        rows, sample = other_crossings(self.speed, self.event, recrossed, self.stride)
        every = torch.cat([torch.arange(len(self)), rows])

        def grow(t: torch.Tensor) -> torch.Tensor:
            return t[every]

        out = TraceTensors(
            forces=grow(self.forces),
            speed=grow(self.speed),
            pressure=grow(self.pressure),
            leak=grow(self.leak),
            phi=grow(self.phi),
            fz=grow(self.fz),
            diameter=grow(self.diameter),
            event=torch.cat([self.event, sample]),
            window=self.window,
            stride=self.stride,
            calls=self.calls,
        )
        out.recrossed = torch.cat([recrossed, torch.ones(rows.numel(), dtype=torch.bool)])
        return out

    def attach_matched_filter(self, inputs, chunk: int = 16384) -> None:
        """Compute the matched filter's inputs (:class:`leakgym.learned.mf_inputs.MatchedFilterInputs`)
        of every call of every trace once, for a model with ``mf_inputs``."""
        rows, calls = self.all_calls(torch.arange(len(self)))
        parts = []
        for start in range(0, rows.numel(), chunk):
            b = self.batch(rows[start : start + chunk], calls[start : start + chunk])
            parts.append(torch.from_numpy(inputs(b["forces"].numpy(), b["speed"].numpy())))
        self.mf = torch.cat(parts).reshape(len(self), self.calls, -1)

    def call_range(self, lag_range: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
        """Per trace the first and last eligible call (``first > last``: none)."""
        lo, hi = lag_range
        positive = self.leak > 0.5
        # lag = event - k S in [lo, hi]  <=>  k in [ceil((event - hi) / S), floor((event - lo) / S)]
        first = torch.div(self.event - hi + self.stride - 1, self.stride, rounding_mode="floor").clamp_min(0)
        last = torch.div(self.event - lo, self.stride, rounding_mode="floor").clamp_max(self.calls - 1)
        first = torch.where(positive, first, torch.zeros_like(first))
        last = torch.where(positive, last, torch.full_like(last, self.calls - 1))
        return first, last

    def draw_calls(
        self,
        generator: torch.Generator,
        lag_range: tuple[int, int],
        out_of_band_fraction: float = 0.0,
        skip_recrossed: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One call per trace: ``(rows, calls, target)``.

        A leak-free trace gives any call (target 0). A leak trace gives, with probability
        ``out_of_band_fraction``, a call whose window holds the leak at a lag outside
        ``lag_range`` (target 0: the detector should fire when the leak is well placed, so
        that the strongest of successive calls locates it), else a call with the lag in the
        band (target 1). With ``skip_recrossed``, a trace whose robot crosses the leak again
        (:attr:`recrossed`, from :func:`recrossed_leaks`) never gives the out-of-band call:
        its label counts lags from one crossing, so the other crossing would be trained as
        "no leak here". The random draws are the same either way. Traces without a fitting call are dropped.
        """
        first, last = self.call_range(lag_range)
        u = torch.rand(len(self), generator=generator, dtype=torch.float64)
        pick_out = torch.rand(len(self), generator=generator, dtype=torch.float64) < out_of_band_fraction
        span = (last - first + 1).clamp_min(1)
        calls = first + torch.minimum((u * span).long(), span - 1)
        positive = self.leak > 0.5
        # Calls holding the leak at all: lag = event - k S in [0, W).
        # (Under a policy-like speed profile the event may sit late in the trace, so the band
        # can be empty and every call that holds the leak lie before it.)
        k_min = torch.div(self.event - self.window + self.stride, self.stride, rounding_mode="floor").clamp_min(0)
        k_max = torch.div(self.event, self.stride, rounding_mode="floor").clamp_max(self.calls - 1)
        before = (torch.minimum(first, k_max + 1) - k_min).clamp_min(0)
        after_start = torch.maximum(last + 1, k_min)
        after = (k_max - after_start + 1).clamp_min(0)
        outside = before + after
        use_out = positive & pick_out & (outside > 0)
        if skip_recrossed:
            if self.recrossed is None:
                self.recrossed = recrossed_leaks(self.speed, self.event, positive)
            use_out = use_out & ~self.recrossed
        j = torch.minimum((u * outside.clamp_min(1)).long(), (outside - 1).clamp_min(0))
        out_calls = torch.where(j < before, k_min + j, after_start + (j - before))
        calls = torch.where(use_out, out_calls, calls)
        target = (positive & ~use_out).to(torch.float32)
        rows = torch.nonzero((last >= first) | use_out).squeeze(1)
        return rows, calls[rows], target[rows]

    def all_calls(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every call of the traces ``rows``."""
        k = torch.arange(self.calls)
        return rows.repeat_interleave(self.calls), k.repeat(rows.numel())

    def batch(
        self, rows: torch.Tensor, calls: torch.Tensor, target: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Windows and labels. ``leak`` (the detection target) is ``target`` if given (see
        ``draw_calls``); ``present`` marks windows that hold a leak at any lag in ``[0, W)``,
        on which the angle, size and lag are trained whatever the detection target."""
        idx = calls[:, None] * self.stride + torch.arange(self.window)[None, :]
        r = rows[:, None]
        lag = self.event[rows] - calls * self.stride
        present = (self.leak[rows] > 0.5) & (lag >= 0) & (lag < self.window)
        out = dict(
            forces=self.forces[r, idx],
            speed=self.speed[r, idx],
            pressure=self.pressure[rows],
            leak=self.leak[rows] if target is None else target,
            present=present.to(torch.float32),
            phi=self.phi[rows],
            fz=self.fz[rows],
            diameter=self.diameter[rows],
            lag=lag.to(torch.float32),
        )
        if self.mf is not None:
            out["mf"] = self.mf[rows, calls]
        return out
