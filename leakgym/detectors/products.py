"""Matrix products whose rows do not depend on the batch they are computed in.

A detector scores a batch of windows with one matrix product per speed bin, and a single
env scores a batch of one. The bits of a row of an (n, K) @ (K, M) product from OpenBLAS
(through NumPy's ``matmul``) can depend on n, for two reasons:

- **Edge rows.** The GEMM kernel computes rows in tiles of its M-unroll; rows left over
  at the end go through narrower kernels (and a one-row product through a matrix-vector
  kernel) that sum in another order. The AVX-512 kernels (SkylakeX, Zen 4) give every
  row the same bits for any n >= 2; the Haswell-family kernels, which AMD Zen 1-3 and
  Intel CPUs without AVX-512 use, tile rows by 4 and give the leftover ones other bits
  (measured on Zen 2: 416 of 848 batches of n = 1 to 2048 rows at four offsets differ
  from the same rows inside a larger batch; 0 with the batch padded to a multiple of 4).
- **Threads.** A threaded GEMM splits the rows among its threads, and a split that is not
  a multiple of the tile leaves edge rows in the middle of the batch.

:func:`rows_matmul` therefore computes the whole tiles of a batch as they are, pads the
last 1-3 rows to one tile of ``ROW_BLOCK`` rows, and runs with BLAS on one thread. A row
then gets the bits it has in any batch. ``tests/test_batch_invariance.py`` checks this on
the detector's product shapes, on whatever CPU runs the tests.
"""

from __future__ import annotations

import numpy as np

from ..threads import single_threaded_blas

# The row tile of OpenBLAS's Haswell-family dgemm kernel (DGEMM_DEFAULT_UNROLL_M = 4); a
# multiple of it is whole tiles for the AVX-512 kernels' edge handling too.
ROW_BLOCK = 4
# Below this many rows a batch that is not whole tiles is copied into one padded product;
# from it, copying the rows costs about what packing b a second time does.
PAD_COPY_MAX_ROWS = 64


def rows_matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a @ b`` for a 2-D ``a`` of n rows, each row with the bits it has in any batch.

    Parameters
    ----------
    a : (n, K) float64
    b : (K, M) float64
    out : (n, M) float64, optional
        Written in place when given (as ``np.matmul(a, b, out=out)``).
    """
    n = a.shape[0]
    whole = n - n % ROW_BLOCK
    if out is None and (whole == n or n >= PAD_COPY_MAX_ROWS):
        out = np.empty((n, b.shape[1]), dtype=np.result_type(a, b))
    with single_threaded_blas(always=True):
        if whole == n:
            if n:
                np.matmul(a, b, out=out)
        elif n < PAD_COPY_MAX_ROWS:
            # One product of the rows padded to whole tiles: the same bits as the two below
            # (each row's sums do not depend on the other rows of its tile), with one packing
            # of b instead of two, which is most of a small product's cost.
            padded = np.zeros((whole + ROW_BLOCK, a.shape[1]), dtype=a.dtype)
            padded[:n] = a
            product = np.matmul(padded, b)
            if out is None:  # the product's first rows: a C-contiguous view, no copy
                return product[:n]
            out[:] = product[:n]
        else:
            if whole:
                np.matmul(a[:whole], b, out=out[:whole])
            tile = np.zeros((ROW_BLOCK, a.shape[1]), dtype=a.dtype)
            tile[: n - whole] = a[whole:]
            out[whole:] = np.matmul(tile, b)[: n - whole]
    return out


def pad_rows(array: np.ndarray, block: int = ROW_BLOCK) -> np.ndarray:
    """``array`` (n >= 1 rows) with copies of its first row appended up to a multiple of
    ``block`` rows (at least one block): real inputs, so no padded row can overflow. The
    batch-invariant detectors pad what they cannot compute row by row this way."""
    n = array.shape[0]
    rows = max(block, -(-n // block) * block)
    if rows == n:
        return array
    padded = np.empty((rows,) + array.shape[1:], dtype=array.dtype)
    padded[:n] = array
    padded[n:] = array[:1]
    return padded


__all__ = ["ROW_BLOCK", "pad_rows", "rows_matmul"]
