"""Every core for the evaluation: a pool of single-thread worker processes.

Two single-thread processes run the rollouts of this project about twice as fast as one, while
two torch threads in one process give no wall-clock gain (``docs/performance.md``, "All
cores"), so the evaluation jobs split their work into independent tasks (blocks of episodes,
chunks of gain pairs) and :class:`WorkerPool` runs them on ``workers`` processes. A task's
result depends only on the task (its episodes, gains, seeds), never on which worker ran it or
on how many there are: the results are those of one process, bit for bit.

``workers = 0`` means one per core this process may run on (:func:`default_workers`);
``workers = 1`` runs every task in this process (no pool).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

import torch

__all__ = ["default_workers", "resolve_workers", "WorkerPool"]


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int) -> int:
    """``workers``, or :func:`default_workers` for 0.

    Examples:
        >>> resolve_workers(3)
        3
        >>> resolve_workers(0) == default_workers()
        True
    """
    if int(workers) < 0:
        raise ValueError(f"workers must be >= 0 (0: one per core), got {workers}")
    return int(workers) or default_workers()


def _worker_init() -> None:
    torch.set_num_threads(1)


class WorkerPool:
    """``map(fn, tasks)`` on ``workers`` single-thread processes (in this process for one).

    The processes are forked where the platform can (they start in milliseconds and inherit
    the loaded modules), spawned elsewhere; they live until :meth:`close` (or the ``with``
    block's end), so a worker keeps what ``fn`` caches between tasks (the envs of a block
    size). ``fn`` must be a module-level function; the tasks and results are pickled.

    Examples:
        >>> with WorkerPool(1) as pool:
        ...     pool.map(abs, [-1, 2, -3])
        [1, 2, 3]
    """

    def __init__(self, workers: int):
        self.workers = resolve_workers(workers)
        self._pool = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
            self._pool = ProcessPoolExecutor(self.workers,
                                             mp_context=multiprocessing.get_context(method),
                                             initializer=_worker_init)
        return self._pool

    def map(self, fn: Callable, tasks: Iterable) -> list:
        """``[fn(t) for t in tasks]``, the tasks spread over the workers, results in order."""
        tasks = list(tasks)
        if self.workers == 1 or len(tasks) <= 1:
            return [fn(t) for t in tasks]
        return list(self._executor().map(fn, tasks))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
