"""Matrix products whose rows do not depend on the batch they are computed in.

A detector scores a batch of windows with one matrix product per speed bin, and a single
env scores a batch of one. OpenBLAS (through NumPy's ``matmul``) gives every row of an
(n, K) @ (K, M) product the same bits for any n >= 2, but a one-row product goes another
way (a matrix-vector kernel, summing in another order), so its last bit may differ. The
single env and a sub-env of a vector env then drift apart, and so does a row that happens
to be alone in its speed bin. :func:`rows_matmul` computes a one-row product as the first
row of a two-row one, which costs next to nothing and gives the bits of any larger batch.
``tests/test_batch_invariance.py`` checks this on the detector's product shapes.
"""

from __future__ import annotations

import numpy as np


def rows_matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a @ b`` for a 2-D ``a`` of n rows, each row with the bits it has in any batch.

    Parameters
    ----------
    a : (n, K) float64
    b : (K, M) float64
    out : (n, M) float64, optional
        Written in place when given (as ``np.matmul(a, b, out=out)``).
    """
    if a.shape[0] != 1:
        return np.matmul(a, b, out=out)
    pair = np.matmul(np.concatenate((a, a)), b)
    if out is None:
        return pair[:1]
    out[...] = pair[:1]
    return out


__all__ = ["rows_matmul"]
