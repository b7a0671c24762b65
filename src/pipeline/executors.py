"""Executors: where chunks of realizations run.

The sweep talks to one small interface: ``map_unordered(fn, tasks)`` yields ``(task, result)``
pairs as they finish. :class:`LocalExecutor` runs chunks on a thread pool: the model kernels are
compiled Numba functions that release the GIL, so threads give real parallelism, kernels are
compiled once per process, and nothing is pickled.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class LocalExecutor:
    """All local cores: one chunk per thread at a time."""

    name = "local"

    def __init__(self, workers: int | None = None):
        self.workers = int(workers) if workers else default_workers()
        self._pool: ThreadPoolExecutor | None = None

    def __enter__(self) -> LocalExecutor:
        self._pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="clog")
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._pool is not None
        # On an interrupt, drop what has not started; running chunks are abandoned (their
        # results were never recorded, so a rerun redoes them).
        self._pool.shutdown(wait=exc_type is None, cancel_futures=True)
        self._pool = None

    def map_unordered(self, fn: Callable, tasks: Iterable) -> Iterator[tuple[object, object]]:
        assert self._pool is not None, "use the executor as a context manager"
        tasks = iter(tasks)
        pending: dict[Future, object] = {}
        limit = 2 * self.workers  # bounded look-ahead: tasks are not all materialized at once
        for task in tasks:
            pending[self._pool.submit(fn, task)] = task
            if len(pending) >= limit:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                task = pending.pop(fut)
                yield task, fut.result()
                nxt = next(tasks, None)
                if nxt is not None:
                    pending[self._pool.submit(fn, nxt)] = nxt
