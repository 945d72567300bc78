"""Where the batches of a run execute: this process, one persistent pool of ``spawn`` workers, or Ray.

A command opens one :class:`Executor` (:func:`open_executor`) and every batch it runs (an
evaluation's episodes, a study's ask/tell batches and re-scores, reproduce's settings) goes to
it: the worker processes are spawned once, on the first map that needs them, and reused until
the executor closes. :meth:`Executor.map` yields the outcomes as they finish (in any order); a
result depends only on its task, so every executor gives the same results. On an error or an
abandoned map the tasks not started yet are cancelled.

A local worker runs numba's parallel kernels on ``cpu_count // workers`` threads (one when the pool
already uses every core; numba's thread count is process-wide,
:func:`ehagym.physics.jit.set_threads`), a Ray task on one; in this process (``workers=1``) the
vector env of a batch spreads its envs over numba's threads. Results do not depend on the thread
count.

A local worker dies with the process that started it (Linux: ``PR_SET_PDEATHSIG``), so a killed
command leaves no worker behind, and with them goes the ``multiprocessing`` resource tracker
(it exits when the last process holding its pipe is gone).
"""

from __future__ import annotations

import atexit
import ctypes
import gc
import importlib
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

__all__ = ["Executor", "iter_ray", "one_thread", "open_executor", "pool_starts", "quick_exit", "warm_up"]

T = TypeVar("T")
R = TypeVar("R")

#: Local process pools started in this process (:func:`pool_starts`).
_POOL_STARTS = 0
#: Whether :func:`quick_exit` is registered in this process.
_QUICK_EXIT = False


def pool_starts() -> int:
    """The number of local worker pools this process has started (one per command run)."""
    return _POOL_STARTS


def _die_with_parent(parent: int | None = None) -> None:
    """Ask the kernel to kill this process when its parent dies (Linux; elsewhere nothing).

    ``parent``: the pid of the process that started the pool. A parent killed while this worker was
    still starting (before the call) has already handed it to a reaper, which is not necessarily
    pid 1 in a container, so the check compares with the pid it was started by.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        return
    if os.getppid() == 1 or (parent is not None and os.getppid() != parent):
        os._exit(1)  # the parent died before the call


def quick_exit() -> None:
    """Let this process skip the interpreter's last garbage collection when it exits.

    A process that loaded numba's kernels spends about half a second of its exit (more on a loaded
    machine) in the final collection of objects that die with it anyway; :func:`gc.freeze` at exit
    leaves them to the operating system. The other exit handlers still run, and every file the
    harness writes is closed before (atomic writes), so nothing is lost. Registered once per
    process: in each worker (the pool's shutdown waits for their exits) and by the ``ehagym``
    command.
    """
    global _QUICK_EXIT
    if not _QUICK_EXIT:
        atexit.register(gc.freeze)
        _QUICK_EXIT = True


def one_thread(threads: int = 1, parent: int | None = None) -> None:
    """Initializer of a worker process: numba's kernels on ``threads`` threads; die with the parent.

    ``parent``: the pid of the process that started the pool (see :func:`_die_with_parent`).
    """
    _die_with_parent(parent)
    quick_exit()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    from ehagym.physics import jit

    jit.set_threads(max(1, int(threads)))


def warm_up(env_id: str | None = None) -> None:
    """Load ehagym and the step kernels of ``env_id`` (one vector step), as a worker's first task."""
    if env_id is None:
        return
    import gymnasium as gym
    import numpy as np

    import ehagym  # noqa: F401 - registers the envs

    try:
        venv = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        step = getattr(venv, "step_arrays", None)
        if callable(step):
            step(np.zeros((1, venv.single_action_space.shape[0])), np.zeros(1, dtype=np.int64))
        venv.close()
    except Exception:  # noqa: BLE001 - a warm-up only; the batches report real errors
        return


def _one_thread_call(fn: Callable[[T], R], task: T) -> R:
    """``fn(task)`` after :func:`one_thread` (the body of a Ray task)."""
    from ehagym.physics import jit

    jit.set_threads(1)
    return fn(task)


class Executor:
    """One command's executor: this process, a persistent local pool, or Ray (see the module docstring).

    Parameters
    ----------
    workers : int
        Local worker processes (1: this process). Ray ignores it.
    backend : {"local", "ray"}
        Where tasks run.
    ray_address : str or None
        ``ray.init(address=...)`` (``None``: a local Ray unless one is initialized).
    ray_init_kwargs : mapping, optional
        Extra ``ray.init`` arguments.

    Raises
    ------
    ValueError
        On ``workers < 1`` or an unknown backend.
    """

    def __init__(self, workers: int = 1, backend: str = "local", ray_address: str | None = None,
                 ray_init_kwargs: Mapping[str, Any] | None = None) -> None:
        if backend not in ("local", "ray"):
            raise ValueError(f"unknown backend {backend!r}; valid backends are ['local', 'ray']")
        if isinstance(workers, bool) or int(workers) != workers or workers < 1:
            raise ValueError(f"workers must be an int >= 1, got {workers!r}")
        self.workers = int(workers)
        self.backend = backend
        self.ray_address = ray_address
        self.ray_init_kwargs = dict(ray_init_kwargs or {})
        self._pool: ProcessPoolExecutor | None = None

    @property
    def parallel(self) -> int:
        """How many tasks run at once (the batches a map should be cut into, at least)."""
        if self.backend == "ray":
            ray = importlib.import_module("ray")
            if ray.is_initialized():
                return max(1, int(ray.cluster_resources().get("CPU", 1)))
            return os.cpu_count() or 1
        return self.workers

    def _local_pool(self) -> ProcessPoolExecutor:
        global _POOL_STARTS
        if self._pool is None:
            ctx = multiprocessing.get_context("spawn")
            # fewer workers than cores: each worker spreads its batch's envs over the cores it has
            threads = max(1, (os.cpu_count() or 1) // self.workers)
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=one_thread,
                                             initargs=(threads, os.getpid()))
            _POOL_STARTS += 1
        return self._pool

    def start(self, env_id: str | None = None) -> None:
        """Spawn the local workers now and let each load what a batch needs (numba's cached kernels).

        The workers then start up while this process prepares the run (the warm-up is a task like
        any other; the first batches queue behind it). Nothing happens in this process or on Ray.
        """
        if self.backend != "local" or self.workers <= 1 or self._pool is not None:
            return
        pool = self._local_pool()
        self._warm = [pool.submit(warm_up, env_id) for _ in range(self.workers)]

    def map(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterable[R]:
        """Yield ``fn(task)`` for every task, in completion order."""
        tasks = list(tasks)
        if self.backend == "ray":
            yield from iter_ray(fn, tasks, self.ray_address, self.ray_init_kwargs)
            return
        if self.workers <= 1 or len(tasks) <= 1 and self._pool is None:
            for t in tasks:
                yield fn(t)
            return
        pool = self._local_pool()
        futs: set[Future[R]] = {pool.submit(fn, t) for t in tasks}
        try:
            while futs:
                done, futs = wait(futs, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            for f in futs:  # an error or an abandoned map: drop the tasks not started yet
                f.cancel()

    def close(self, terminate: bool = False) -> None:
        """Stop the worker processes: after their running tasks, or at once with ``terminate``.

        The tasks not started are cancelled either way; ``terminate`` (an error, Ctrl-C, SIGTERM)
        kills the workers instead of waiting for the batches they are running.
        """
        if self._pool is None:
            return
        pool, self._pool = self._pool, None
        if terminate:
            for p in list(getattr(pool, "_processes", {}).values()):
                p.kill()
        pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(terminate=exc_type is not None)


def open_executor(workers: int | None = None, backend: str = "local", ray_address: str | None = None,
                  ray_init_kwargs: Mapping[str, Any] | None = None) -> Executor:
    """The executor of one command run (``workers=None``: one per CPU); use it as a context manager."""
    n = workers if workers is not None else (os.cpu_count() or 1)
    return Executor(n, backend, ray_address, ray_init_kwargs)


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
