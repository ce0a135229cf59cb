"""The ziggurat normals of a block of robots for the robots-innermost kernel (v4), the first draw vectorised.

``_kernel_common.call_normals`` draws each robot's normals in turn. Here the 98.8 % path of the
ziggurat (one SplitMix64 word, the layer's look-up and test; ``ziggurat._layer_draw``) runs
for every robot of a block in one loop that LLVM vectorises, and the draws it rejects are
redrawn in full by ``ziggurat.ziggurat_normal``. Every normal has the bits of the per-robot
draw, whatever the block.
"""

from __future__ import annotations

import numba
import numpy as np

from . import model_params as mp
from .kernel_columns import N_DRIFT, N_ROUGH, N_STICK, N_WHITE, STREAM_DRIFT, STREAM_ROUGH, STREAM_STICK, STREAM_WHITE
from .noise import _GOLDEN, counter_base, splitmix64
from .ziggurat import _layer_draw, ziggurat_normal

_jit = numba.njit(cache=True)
_inline = numba.njit(cache=True, inline="always")
# A loop meant to vectorise: division by zero gives inf or NaN (NumPy's rule) instead of the
# branch to a Python exception that would keep it scalar.
_vector_jit = numba.njit(cache=True, error_model="numpy")

# Robots per block of the robots-innermost kernel. Its vectorised loops read and write rows
# of flat arrays whose rows are this many robots apart: a constant distance, from which LLVM
# sees that the rows never overlap (with a run-time row length it gives up on vectorising).
# A block's work arrays (about 0.7 kB per robot and sample) stay in the L2 cache.
BLOCK_ROBOTS = 128


@_inline
def block_normal_index(j, c, b):
    """Index of robot ``b``'s normal ``c`` (``kernel_columns.N_*`` columns) at sample ``j`` in a block's normals."""
    return np.uint64((j * 8 + c) * BLOCK_ROBOTS + b)


@_vector_jit
def _ziggurat_fast(block_normals, rejected, block_keys, block_counters, j, stream, column, n):
    """The pair of ``counter_normals_ziggurat`` of ``stream`` at sample ``j`` for robots
    ``0..n-1``, vectorised: each normal's first word, its layer's look-up and test (the
    98.8 % path); ``rejected`` marks (with 1) the normals that need the rest of the method."""
    for b in range(n):
        base = counter_base(block_keys[b], np.uint64(block_counters[b] + j), stream)
        x1, accepted_1, _, _ = _layer_draw(splitmix64(base))
        x2, accepted_2, _, _ = _layer_draw(splitmix64(base + _GOLDEN))
        block_normals[block_normal_index(j, column, b)] = x1
        block_normals[block_normal_index(j, column + 1, b)] = x2
        rejected[block_normal_index(j, column, b)] = 0.0 if accepted_1 else 1.0
        rejected[block_normal_index(j, column + 1, b)] = 0.0 if accepted_2 else 1.0


@_jit
def block_normals(rows, keys, counters, n_samples, model):
    """``_kernel_common.call_normals`` (ziggurat) for every robot of the block, columns ``N_*`` at
    ``block_normal_index(j, c, b)``: the vectorised first draw, then ``ziggurat_normal`` again, in full, for
    the 1.2 % it rejected. The same bits as the per-robot draws."""
    n = rows.shape[0]
    block_keys = np.empty(n, dtype=np.uint64)
    block_counters = np.empty(n, dtype=np.int64)
    for b in range(n):
        block_keys[b], block_counters[b] = keys[rows[b]], counters[rows[b]]
    block_normals = np.empty(n_samples * 8 * BLOCK_ROBOTS)
    rejected = np.empty(n_samples * 8 * BLOCK_ROBOTS)
    streams = (
        (model[mp.M_ROUGH_STD] > 0.0, STREAM_ROUGH, N_ROUGH),
        (model[mp.M_STICK_STD] > 0.0, STREAM_STICK, N_STICK),
        (model[mp.M_DRIFT_STEP] > 0.0, STREAM_DRIFT, N_DRIFT),
        (model[mp.M_WHITE_STD] > 0.0, STREAM_WHITE, N_WHITE),
    )
    for used, stream, column in streams:
        if not used:  # left unset, as call_normals leaves it
            continue
        for j in range(n_samples):
            _ziggurat_fast(block_normals, rejected, block_keys, block_counters, j, stream, column, n)
            for b in range(n):
                for half in range(2):
                    if rejected[block_normal_index(j, column + half, b)] > 0.0:
                        base = counter_base(block_keys[b], np.uint64(block_counters[b] + j), stream)
                        block_normals[block_normal_index(j, column + half, b)] = ziggurat_normal(
                            base + np.uint64(half) * _GOLDEN
                        )
    return block_normals
