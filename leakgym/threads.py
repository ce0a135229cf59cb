"""Thread pools that leakgym manages itself, so that a plain user script gets the full rate.

The detectors' dense algebra is many small GEMMs and solves. OpenBLAS would run them on its
own threads, which then spin-wait and fight the compiled kernel's threads for the cores
(measured: about 1.7x slower env steps at N = 1024 on 2 cores). Users should not have to set
``OPENBLAS_NUM_THREADS=1`` for that, so the hot path limits BLAS to one thread around its own
calls and restores the caller's setting afterwards.

One thread is also what makes a product's rows independent of the batch (a threaded GEMM
splits the rows among threads, and where the split falls changes a row's kernel), so the
batch-invariant products (:mod:`leakgym.detectors.products`) always run inside the limit.
The limit nests: an inner block inside an outer one costs a lock and a counter, not another
switch.
"""

from __future__ import annotations

import contextlib
import functools
import sys
import threading

# Every batch is limited, however small: OpenBLAS threads products from a size threshold of
# its own (16 to 48 windows of one speed bin against the wide templates were threaded, as
# measured), and its idle workers then spin for the cores: v1's native env at N = 48 at one
# speed stepped 12x slower, and LeakNet at N = 16 4-5x slower (torch's threads starved). The
# switch is two library calls and a lock.
MIN_ROWS = 1

_lock = threading.Lock()
_holders = 0
_saved: list = []


@functools.lru_cache(maxsize=1)
def _blas_controllers() -> tuple:
    """``(get, set)`` thread-count functions of each BLAS library in the process: the
    libraries' own symbols where threadpoolctl exposes them (a call costs well under a
    microsecond), else threadpoolctl's methods."""
    from threadpoolctl import ThreadpoolController

    pairs = []
    for controller in ThreadpoolController().select(user_api="blas").lib_controllers:
        symbol = getattr(controller, "_get_symbol", None)
        get = symbol("openblas_get_num_threads") if symbol and controller.internal_api == "openblas" else None
        put = symbol("openblas_set_num_threads") if symbol and controller.internal_api == "openblas" else None
        if get is None or put is None:
            get, put = controller.get_num_threads, controller.set_num_threads
        pairs.append((get, put))
    return tuple(pairs)


def _acquire() -> None:
    global _holders, _saved
    with _lock:
        if _holders == 0:
            _saved = []
            for get, put in _blas_controllers():
                threads = get()
                _saved.append(threads)
                if threads != 1:
                    put(1)
        _holders += 1


def _release() -> None:
    global _holders
    with _lock:
        _holders -= 1
        if _holders == 0:
            for (_, put), threads in zip(_blas_controllers(), _saved):
                if threads is not None and threads != 1:
                    put(threads)


class _OneThread:
    """The limit as a plain context manager (a generator-based one costs more than the switch)."""

    __slots__ = ()

    def __enter__(self) -> None:
        _acquire()

    def __exit__(self, *exc) -> None:
        _release()


_ONE_THREAD = _OneThread()
_NO_LIMIT = contextlib.nullcontext()


def single_threaded_blas(rows: int = MIN_ROWS, always: bool = False):
    """A context manager that runs its block with BLAS limited to one thread when
    ``rows >= MIN_ROWS`` (any non-empty batch) or ``always``, and restores the caller's
    setting after it.

    Parameters
    ----------
    rows : int
        The batch size of the work inside; an empty batch skips the switch.
    always : bool
        Limit whatever the batch size (the batch-invariant products need it).
    """
    return _ONE_THREAD if always or rows >= MIN_ROWS else _NO_LIMIT


@contextlib.contextmanager
def torch_threads_kept():
    """Run the block, then give torch (if the process has imported it) back the thread count
    it had before. The filter bank's calibration runs the compiled kernel's threads inside
    the BLAS limit, and that left OpenMP's thread count, which torch reads, at the core
    count (numba 0.68's OpenMP layer, torch 2.13): a user's ``torch.set_num_threads(1)``
    (the speed policies' ``torch_threads``) was silently undone by building an environment.
    leakgym does not import torch for this."""
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None else None
    try:
        yield
    finally:
        if threads is not None and torch.get_num_threads() != threads:
            torch.set_num_threads(threads)


# Up to this many rows torch scores a batch on one thread: its OpenMP workers then have too
# little work each and, when the cores are busy, wait for each other at every operation's
# barrier (a 16-row LeakNet call took 10-15x longer on two threads than on one on a loaded
# 2-core machine). The outputs have the same bits on one thread as on several
# (``tests/test_torch_detector.py`` checks it on the shipped LeakNet).
TORCH_ONE_THREAD_MAX_ROWS = 64


class _TorchOneThread:
    """Torch on one intra-op thread inside the block, the caller's count restored after it."""

    __slots__ = ("_saved", "_torch")

    def __enter__(self) -> None:
        self._torch = sys.modules.get("torch")
        self._saved = self._torch.get_num_threads() if self._torch is not None else 1
        if self._saved != 1:
            self._torch.set_num_threads(1)

    def __exit__(self, *exc) -> None:
        if self._saved != 1:
            self._torch.set_num_threads(self._saved)


def single_threaded_torch(rows: int):
    """A context manager that runs torch on one thread for a batch of at most
    :data:`TORCH_ONE_THREAD_MAX_ROWS` ``rows`` and leaves larger batches to the caller's
    thread count (a switch and its undo cost well under a microsecond). leakgym does not
    import torch for this."""
    return _TorchOneThread() if rows <= TORCH_ONE_THREAD_MAX_ROWS else _NO_LIMIT


def blas_threads() -> list:
    """The thread count of each BLAS library in the process (``None`` where unknown)."""
    return [get() for get, _ in _blas_controllers()]
