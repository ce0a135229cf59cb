"""A LeakNet's inference as one traced graph: ``run_model``'s operations, bit for bit, with less overhead.

A call on a few windows spends most of its time in Python: some 80 torch operations and
a dozen module calls, each dispatched from the interpreter (1.4 ms for one window, of which
the arithmetic is a small part). :func:`trace_inference` records the forward pass, the
decoding and the scores once with ``torch.jit.trace`` and replays them without the
interpreter. The graph runs the same ATen kernels in the same order, so its outputs have
the same bits as the eager model's; it is checked against the eager model when it is built,
on batches of several sizes, and it is not used if any output differs or tracing fails. It
runs on TorchScript's simple executor, which applies no optimisation pass to the recorded
operations.

TorchScript is deprecated in torch 2.13 (its warning is silenced here) but still runs;
``run_model`` without a graph is the eager path, and it is what every caller gets when
tracing is unavailable.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from .model import OUTPUT_KEYS, LeakNet, window_scores
from .mf_inputs import N_MF

# Batch sizes the traced graph is compared on, bit for bit, before it is used: below and at
# the smallest kernels' blocks, and a ragged larger batch.
CHECK_ROWS = (1, 7, 16, 37)


class _Graph:
    """The traced module, run by TorchScript's simple executor: no profiling runs (which cost
    about 30 ms at the start) and no optimisation passes over the recorded operations."""

    __slots__ = ("module",)

    def __init__(self, module) -> None:
        self.module = module

    def __call__(self, *inputs):
        with torch.jit.optimized_execution(False):
            return self.module(*inputs)


class _Inference(nn.Module):
    """``run_model``'s per-chunk work, as one module with tensor outputs in ``OUTPUT_KEYS`` order."""

    def __init__(self, model: LeakNet) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, forces: torch.Tensor, speed: torch.Tensor, pressure: torch.Tensor, mf: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, ...]:
        heads = self.model(forces, speed, pressure, mf)
        decoded = self.model.decode(heads)
        decoded["score"], decoded["selection"] = window_scores(heads, self.model.params.centring_use)
        return tuple(decoded[key] for key in OUTPUT_KEYS)


def _example(model: LeakNet, rows: int, generator: torch.Generator):
    """Plausible windows: forces of a few newtons with noise, speeds of 0.2-1.2 m/s, 2-6 bar."""
    device = model.force_scale.device
    w = model.window_samples
    forces = 2.0 + 0.5 * torch.randn(rows, w, 2, generator=generator)
    speed = 0.2 + torch.rand(rows, 1, generator=generator) + 0.01 * torch.randn(rows, w, generator=generator)
    pressure = 2e5 + 4e5 * torch.rand(rows, generator=generator)
    inputs = [forces, speed, pressure]
    if model.params.mf_inputs:
        inputs.append(torch.randn(rows, N_MF, generator=generator))
    return tuple(t.to(device=device, dtype=torch.float32) for t in inputs)


def trace_inference(model: LeakNet):
    """The traced inference graph of ``model`` (in eval mode), or None if tracing fails or
    any output on the check batches differs from the eager model's in a single bit.

    The graph is called as ``graph(forces, speed, pressure[, mf])`` and returns the tensors
    of ``OUTPUT_KEYS``. It shares ``model``'s parameters."""
    if model.training:
        raise ValueError("trace_inference needs a model in eval mode")
    wrapper = _Inference(model).eval()
    generator = torch.Generator().manual_seed(0)
    try:
        with warnings.catch_warnings(), torch.inference_mode(), torch.jit.optimized_execution(False):
            warnings.simplefilter("ignore")  # TorchScript's deprecation and tracer warnings
            graph = _Graph(torch.jit.trace(wrapper, _example(model, 16, generator), check_trace=False, strict=False))
            for rows in CHECK_ROWS:
                inputs = _example(model, rows, generator)
                expected, got = wrapper(*inputs), graph(*inputs)
                if len(got) != len(expected) or not all(
                    a.shape == b.shape and a.dtype == b.dtype and torch.equal(a, b) for a, b in zip(got, expected)
                ):
                    return None
    except Exception:  # noqa: BLE001 - any failure to trace means the eager path
        return None
    return graph


__all__ = ["CHECK_ROWS", "trace_inference"]
