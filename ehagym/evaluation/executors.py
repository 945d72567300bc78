"""Where the episodes of a run execute: this process, local ``spawn`` worker processes, or Ray.

Each executor maps a picklable function over tasks and yields the outcomes as they finish (in any
order); a result depends only on its task, so every executor gives the same results. On an error
or an abandoned run the tasks not started yet are cancelled.

Worker processes (local and Ray) run numba's parallel kernels on one thread: the pool already uses
the cores, and numba's thread count is process-wide (:func:`ehagym.physics.fast.set_threads`).
Results do not depend on the thread count.
"""

from __future__ import annotations

import importlib
import multiprocessing
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

__all__ = ["iter_local", "iter_ray", "one_thread"]

T = TypeVar("T")
R = TypeVar("R")


def one_thread() -> None:
    """Initializer of a worker process: numba's parallel kernels on one thread."""
    from ehagym.physics import fast

    fast.set_threads(1)


def _one_thread_call(fn: Callable[[T], R], task: T) -> R:
    """``fn(task)`` after :func:`one_thread` (the body of a Ray task)."""
    one_thread()
    return fn(task)


def iter_local(fn: Callable[[T], R], tasks: Sequence[T], workers: int) -> Iterable[R]:
    """Yield ``fn(task)`` for every task: in this process (``workers <= 1``) or on ``spawn`` workers.

    Spawned workers are fresh interpreters (no inherited threads or state), with the same imports
    as Ray workers. Outcomes come in completion order.
    """
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield fn(t)
        return
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx, initializer=one_thread)
    try:
        futs = [pool.submit(fn, t) for t in tasks]
        for f in as_completed(futs):
            yield f.result()
    finally:
        # on an error or an abandoned run, drop the tasks not started yet instead of running them
        pool.shutdown(wait=True, cancel_futures=True)


def iter_ray(fn: Callable[[T], R], tasks: Sequence[T], address: str | None = None,
             init_kwargs: Mapping[str, Any] | None = None) -> Iterable[R]:
    """Yield ``fn(task)`` for every task, each a Ray task of one CPU (``ray.init`` if needed).

    Raises
    ------
    ImportError
        If Ray is not installed.
    """
    try:
        ray = importlib.import_module("ray")
    except ImportError as err:
        raise ImportError("backend='ray' needs ray: pip install 'ehagym[ray]'") from err
    if not ray.is_initialized():
        kw = {"include_dashboard": False, "log_to_driver": False}
        kw.update(init_kwargs or {})
        ray.init(address=address, **kw)
    remote = ray.remote(num_cpus=1)(_one_thread_call)
    pending = [remote.remote(fn, t) for t in tasks]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:  # an error or an abandoned run: do not leave tasks running
            ray.cancel(ref)
