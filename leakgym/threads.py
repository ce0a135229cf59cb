"""Thread pools that leakgym manages itself, so that a plain user script gets the full rate.

The detectors' dense algebra is many small GEMMs and solves. OpenBLAS would run them on its
own threads, which then spin-wait and fight the compiled kernel's threads for the cores
(measured: about 1.7x slower env steps at N = 1024 on 2 cores). Users should not have to set
``OPENBLAS_NUM_THREADS=1`` for that, so the hot path limits BLAS to one thread around its own
calls and restores the caller's setting afterwards.
"""

from __future__ import annotations

import contextlib
import functools
from typing import Iterator

# Below this batch size OpenBLAS does not thread a GEMM anyway, and the ~25 us of switching
# would be a visible share of a small step.
MIN_ROWS = 64


@functools.lru_cache(maxsize=1)
def _blas_pools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController().select(user_api="blas")


@contextlib.contextmanager
def single_threaded_blas(rows: int = MIN_ROWS) -> Iterator[None]:
    """Run the block with BLAS limited to one thread when ``rows >= MIN_ROWS``.

    Parameters
    ----------
    rows : int
        The batch size of the work inside; small batches skip the switch.
    """
    if rows < MIN_ROWS:
        yield
        return
    pools = _blas_pools()
    if not pools.lib_controllers:
        yield
        return
    with pools.limit(limits=1):
        yield
