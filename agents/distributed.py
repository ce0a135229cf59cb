"""Run independent tasks on Ray (a local instance or a cluster) or on a local process pool.

leakgym schedules nothing itself: with Ray installed, each task is a Ray task with
``max_retries`` (a worker that dies is retried by Ray); without it, the same functions run
in a pool of spawned worker processes, where a task whose worker dies is retried the same
number of times and the other tasks run on undisturbed. Both return the results in task
order, so a caller's output cannot depend on the backend or on which worker finished first.
"""

from __future__ import annotations

import collections
import contextlib
import importlib.util
import multiprocessing
import multiprocessing.connection
import os
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from leakgym.config.checks import ConfigError, checked, integer, one_of, validate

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


@contextlib.contextmanager
def _environment(env: dict[str, str]):
    """``os.environ`` with ``env`` set, restored afterwards."""
    before = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in before.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def ray_available() -> bool:
    return importlib.util.find_spec("ray") is not None


def init_ray(backend: Backend):
    """Connect to ``backend.address``, or start a local instance (idempotent)."""
    import ray

    if not ray.is_initialized():
        if backend.address:
            # runtime_env reaches the workers of a remote cluster too (os.environ here would not)
            ray.init(address=backend.address, log_to_driver=False, runtime_env={"env_vars": dict(WORKER_ENV)})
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
    names: Sequence[str] | None = None,
) -> list[Any]:
    """``[function(*task) for task in tasks]``, in parallel on ``backend``, in task order.

    ``function`` must be importable by name (a module-level function) so that workers can
    load it. ``on_done(index, result)`` is called in the caller's process as each finishes.
    ``names`` (one per task) name a failed task in the error. A task whose worker dies is
    retried up to ``backend.max_retries`` times; the other tasks are not disturbed.
    """
    if not tasks:
        return []
    if names is not None and len(names) != len(tasks):
        raise ValueError(f"{len(names)} names for {len(tasks)} tasks")
    if backend.resolved == "ray":
        return _run_ray(function, tasks, backend, on_done, names)
    return _run_local(function, tasks, backend, on_done, names=names)


def _run_ray(function, tasks, backend: Backend, on_done, names=None) -> list[Any]:
    ray = init_ray(backend)
    # Ray retries each task on its own when its worker dies (max_retries): others are not touched.
    remote = ray.remote(max_retries=backend.max_retries, retry_exceptions=False)(function)
    refs = [remote.remote(*task) for task in tasks]
    index = {ref: i for i, ref in enumerate(refs)}
    results: list[Any] = [None] * len(refs)
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            i = index[done[0]]
            try:
                results[i] = ray.get(done[0])
            except Exception as exc:
                raise RuntimeError(f"task {_name(i, names)} failed: {type(exc).__name__}: {exc}") from exc
            if on_done is not None:
                on_done(i, results[i])
    except BaseException:
        for ref in pending:  # do not leave the other tasks running on the cluster
            with contextlib.suppress(Exception):
                ray.cancel(ref)
        raise
    return results


def _run_local(function, tasks, backend: Backend, on_done, pool: "LocalPool | None" = None, names=None) -> list[Any]:
    owned = pool is None
    pool = pool or LocalPool(backend.parallelism)
    try:
        return pool.run(function, tasks, backend.max_retries, on_done, names)
    finally:
        if owned:
            pool.close()


class LocalPool:
    """Worker processes kept across calls (they keep their compiled kernels), one task each
    at a time. A worker that dies costs only its own task a retry (up to ``max_retries``);
    the others keep running, and the worker alone is replaced."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._idle: list[_Worker] = []

    def run(self, function, tasks, max_retries: int, on_done=None, names: Sequence[str] | None = None) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        remaining = {i: max_retries for i in range(len(tasks))}
        queue = collections.deque(range(len(tasks)))
        busy: dict[_Worker, int] = {}
        left = len(tasks)
        try:
            while left:
                while queue and len(busy) < self.workers:
                    worker = self._idle.pop() if self._idle else _Worker()
                    i = queue.popleft()
                    if not worker.send(function, tasks[i]):  # it died while idle: not this task's fault
                        worker.close()
                        queue.appendleft(i)
                        continue
                    busy[worker] = i
                ready = set(multiprocessing.connection.wait([w.conn for w in busy] + [w.sentinel for w in busy]))
                for worker in [w for w in busy if w.conn in ready or w.sentinel in ready]:
                    i = busy.pop(worker)
                    reply = worker.receive()
                    if reply is None:  # the worker died running task i
                        code = worker.close()
                        if remaining[i] == 0:
                            raise RuntimeError(
                                f"task {_name(i, names)} failed: its worker process died {max_retries + 1} "
                                f"times (last exit code {code})"
                            )
                        remaining[i] -= 1
                        queue.appendleft(i)
                        continue
                    self._idle.append(worker)
                    ok, value = reply
                    if not ok:
                        raise value
                    results[i] = value
                    left -= 1
                    if on_done is not None:
                        on_done(i, value)
        finally:
            for worker in busy:  # an error: stop the tasks still running
                worker.close(kill=True)
        return results

    def close(self) -> None:
        while self._idle:
            self._idle.pop().close()


def _name(i: int, names: Sequence[str] | None) -> str:
    return f"{i} ({names[i]})" if names is not None else str(i)


def _worker_loop(conn, env: dict[str, str]) -> None:
    """A worker: run each ``(function, args)`` received, send back ``(ok, result or exception)``."""
    _worker_setup(env)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if job is None:
            return
        function, args = job
        try:
            reply = (True, function(*args))
        except BaseException as exc:  # sent back and raised in the caller
            reply = (False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # an unpicklable result or exception
            conn.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


class _Worker:
    """One spawned worker process and its pipe."""

    def __init__(self) -> None:
        # spawn, not fork: the parent's numba and BLAS thread pools are not fork-safe
        context = multiprocessing.get_context("spawn")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker_loop, args=(child, WORKER_ENV))
        # The child must start with WORKER_ENV: it imports numba (which reads NUMBA_NUM_THREADS
        # once) before its loop runs, and a kernel compiled after a later change would fail.
        with _environment(WORKER_ENV):
            self.process.start()
        child.close()
        self.sentinel = self.process.sentinel

    def send(self, function, args) -> bool:
        try:
            self.conn.send((function, args))
        except (BrokenPipeError, ConnectionResetError, EOFError):
            return False
        return True

    def receive(self):
        """The reply, or None if the worker died before sending one."""
        try:
            if self.conn.poll():
                return self.conn.recv()
        except (EOFError, OSError):
            pass
        return None

    def close(self, kill: bool = False) -> int | None:
        if kill:
            self.process.kill()
        else:
            with contextlib.suppress(OSError):
                self.conn.send(None)
        self.process.join(timeout=None if kill else 10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()
        return self.process.exitcode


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
