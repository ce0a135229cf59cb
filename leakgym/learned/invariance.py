"""Batch-invariant LeakNet inference: each window's outputs have the same bits in any batch.

A batch-invariant environment (``episode.batch_invariant``, v2 and later) promises that a
single env and sub-env ``i`` of a vector env play the same episodes. torch's CPU kernels
(MKL's sgemm, oneDNN's convolutions) give a row of a batch bits that depend on the batch,
in two ways, both seen on the shipped LeakNet:

- **Small batches.** Below 8 rows other kernels run, and every output differs. A batch
  padded to a multiple of ``ROW_BLOCK`` rows is computed by the same kernels at any size.
- **Row alignment.** A ``Linear`` with few outputs whose input width is not a multiple of 4
  floats gives rows different bits by their place in the batch (MKL's kernel for it
  treats unaligned rows another way): with padded batches, the size head (107 inputs, 4
  outputs) gave rows different bits by their place, while the other layers did not. Zero
  columns that pad the input width
  to a multiple of ``ROW_BLOCK`` floats (64-byte rows) remove it, and change no value but
  the rounding; every unaligned ``Linear`` gets them, as a layer's shape decides.

:func:`row_invariant_model` makes such a copy of a model, and :func:`pad_rows` the batch;
``TorchDetector(batch_invariant=True)`` uses both. ``tests/test_batch_invariance.py`` checks
a native vector env against single envs with the shipped LeakNet, bit for bit.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..detectors import products

# Rows per padded batch, and the input width a Linear is padded to a multiple of.
ROW_BLOCK = 16


class AlignedLinear(nn.Module):
    """A ``Linear`` with its input width padded by zero columns to a multiple of ``ROW_BLOCK``
    (the same values; rows of equal alignment, so bits that do not depend on the batch)."""

    def __init__(self, linear: nn.Linear) -> None:
        super().__init__()
        width = linear.in_features
        self.in_features, self.padding = width, -width % ROW_BLOCK
        weight = F.pad(linear.weight.detach(), (0, self.padding))
        self.register_buffer("weight", weight.contiguous())
        self.register_buffer("bias", None if linear.bias is None else linear.bias.detach().clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(F.pad(x, (0, self.padding)), self.weight, self.bias)


def row_invariant_model(model: nn.Module) -> nn.Module:
    """An inference copy of ``model`` (eval mode) whose ``Linear`` layers of unaligned input
    width are :class:`AlignedLinear`; ``model`` itself is not changed."""
    twin = copy.deepcopy(model).eval()
    for module in list(twin.modules()):
        for child_name, child in list(module.named_children()):
            if isinstance(child, nn.Linear) and child.in_features % ROW_BLOCK:
                setattr(module, child_name, AlignedLinear(child))
    return twin


def pad_rows(array: np.ndarray) -> np.ndarray:
    """``array`` padded with copies of its first row to whole ``ROW_BLOCK``-row blocks
    (:func:`leakgym.detectors.products.pad_rows`)."""
    return products.pad_rows(array, ROW_BLOCK)


__all__ = ["ROW_BLOCK", "AlignedLinear", "pad_rows", "row_invariant_model"]
