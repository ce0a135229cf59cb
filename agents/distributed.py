"""Run independent tasks on Ray (a local instance or a cluster) or on a local process pool.

leakgym schedules nothing itself: with Ray installed, each task is a Ray task with
``max_retries`` (a worker that dies is retried by Ray); without it, the same functions run
in a ``concurrent.futures`` process pool, retried the same number of times when a worker
process dies. Both return the results in task order, so a caller's output cannot depend on
the backend or on which worker finished first.
"""

from __future__ import annotations

import concurrent.futures
import importlib.util
import multiprocessing
import os
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from leakgym.config import ConfigError, checked, integer, one_of, validate

BACKENDS = ("auto", "ray", "local")
# Each task is one process's work: its own thread pools would only oversubscribe the cores.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Backend:
    """Where tasks run.

    Parameters
    ----------
    kind : str
        ``"auto"`` (Ray if installed, else local), ``"ray"`` or ``"local"``.
    address : str or None
        A Ray cluster (``"auto"``, ``"ray://host:port"``); None starts a local Ray instance
        with ``workers`` CPUs.
    workers : int
        Parallel tasks (local pool size, or the local Ray instance's CPUs); 0 means
        ``os.cpu_count()``.
    max_retries : int
        Retries of a task whose worker dies.
    """

    kind: str = checked("auto", one_of(BACKENDS))
    address: str | None = None
    workers: int = checked(0, integer(minimum=0))
    max_retries: int = checked(2, integer(minimum=0))

    def __post_init__(self) -> None:
        validate(self)
        if self.kind == "local" and self.address:
            raise ConfigError(f"address={self.address!r} needs the Ray backend, not backend='local'")
        if self.kind == "ray" and not ray_available():
            raise ConfigError("backend='ray' needs Ray: pip install -e \".[distributed]\"")

    @property
    def resolved(self) -> str:
        """``"ray"`` or ``"local"``."""
        if self.kind == "auto":
            return "ray" if (ray_available() or self.address) else "local"
        return self.kind

    @property
    def parallelism(self) -> int:
        return self.workers or os.cpu_count() or 1


def _worker_setup(env: dict[str, str]) -> None:
    os.environ.update(env)


def ray_available() -> bool:
    return importlib.util.find_spec("ray") is not None


def init_ray(backend: Backend):
    """Connect to ``backend.address``, or start a local instance (idempotent)."""
    import ray

    if not ray.is_initialized():
        if backend.address:
            ray.init(address=backend.address, log_to_driver=False)
        else:
            ray.init(
                num_cpus=backend.parallelism,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": dict(WORKER_ENV)},
            )
    return ray


def run_tasks(
    function: Callable[..., Any],
    tasks: Sequence[tuple],
    backend: Backend,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``[function(*task) for task in tasks]``, in parallel on ``backend``, in task order.

    ``function`` must be importable by name (a module-level function) so that workers can
    load it. ``on_done(index, result)`` is called in the caller's process as each finishes.
    """
    if not tasks:
        return []
    if backend.resolved == "ray":
        return _run_ray(function, tasks, backend, on_done)
    return _run_local(function, tasks, backend, on_done)


def _run_ray(function, tasks, backend: Backend, on_done) -> list[Any]:
    ray = init_ray(backend)
    remote = ray.remote(max_retries=backend.max_retries, retry_exceptions=False)(function)
    refs = [remote.remote(*task) for task in tasks]
    index = {ref: i for i, ref in enumerate(refs)}
    results: list[Any] = [None] * len(refs)
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        i = index[done[0]]
        results[i] = ray.get(done[0])
        if on_done is not None:
            on_done(i, results[i])
    return results


def _run_local(function, tasks, backend: Backend, on_done, pool: "LocalPool | None" = None) -> list[Any]:
    owned = pool is None
    pool = pool or LocalPool(backend.parallelism)
    try:
        return pool.run(function, tasks, backend.max_retries, on_done)
    finally:
        if owned:
            pool.close()


class LocalPool:
    """A process pool kept across calls (workers keep their compiled kernels), rebuilt after
    a worker dies; the lost tasks are retried up to ``max_retries`` times each."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._executor: concurrent.futures.ProcessPoolExecutor | None = None

    def _pool(self) -> concurrent.futures.ProcessPoolExecutor:
        if self._executor is None:
            # spawn, not fork: the parent's numba and BLAS thread pools are not fork-safe
            self._executor = concurrent.futures.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_setup,
                initargs=(WORKER_ENV,),
            )
        return self._executor

    def run(self, function, tasks, max_retries: int, on_done=None) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        remaining = {i: max_retries for i in range(len(tasks))}
        todo = list(range(len(tasks)))
        while todo:
            broken: list[int] = []
            pool = self._pool()
            futures = {pool.submit(function, *tasks[i]): i for i in todo}
            for future in concurrent.futures.as_completed(futures):
                i = futures[future]
                try:
                    results[i] = future.result()
                except concurrent.futures.process.BrokenProcessPool:
                    # a worker died (killed, out of memory): every task still in the pool is lost
                    if remaining[i] == 0:
                        raise RuntimeError(
                            f"task {i} failed: its worker process died {max_retries + 1} times"
                        ) from None
                    remaining[i] -= 1
                    broken.append(i)
                    continue
                if on_done is not None:
                    on_done(i, results[i])
            if broken:
                self.close()
            todo = sorted(broken)
        return results

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None


def batch_mapper(backend: Backend) -> Callable[[Callable[..., Any], list[tuple]], list[Any]]:
    """A ``map_batches(function, tasks)`` for :func:`leakgym.datasets.generate_dataset`: one
    pool (or Ray instance) for every call, so workers compile the kernel once."""
    pool = LocalPool(backend.parallelism) if backend.resolved == "local" else None

    def map_batches(function: Callable[..., Any], tasks: list[tuple]) -> list[Any]:
        if pool is None:
            return run_tasks(function, tasks, backend)
        return _run_local(function, tasks, backend, None, pool)

    map_batches.close = pool.close if pool is not None else (lambda: None)  # type: ignore[attr-defined]
    return map_batches
