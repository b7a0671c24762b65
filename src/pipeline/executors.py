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

    def chunk(self, model_chunk: int) -> int:
        """Realizations per task: the model's own chunk size."""
        return model_chunk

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


class DaskExecutor:
    """A Dask distributed cluster (``pip install clog[dask]``).

    Workers run :func:`pipeline.sweep.run_task` on chunks and return plain arrays; only this
    client writes the study. A chunk whose worker dies is rescheduled by Dask on another worker;
    since a realization is a pure function of its seed, the study ends identical to a local run.
    Numba kernels are compiled (or loaded from the on-disk cache) once per worker process.
    """

    name = "dask"

    def __init__(
        self,
        scheduler: str | None = None,
        scheduler_file: str | None = None,
        client=None,
        retries: int = 3,
    ):
        if client is None and not scheduler and not scheduler_file:
            from clog.pipeline.errors import ClogError

            raise ClogError(
                "--executor dask needs --scheduler tcp://host:port or --scheduler-file PATH"
            )
        self.scheduler, self.scheduler_file = scheduler, scheduler_file
        self.retries = retries
        self._client = client
        self._own = client is None

    @property
    def workers(self) -> int:
        info = self._client.scheduler_info()
        return max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def chunk(self, model_chunk: int) -> int:
        """Realizations per task: 4x the local chunk, to hide Dask's per-task overhead."""
        return 4 * model_chunk

    def __enter__(self) -> DaskExecutor:
        if self._client is None:
            from clog.pipeline.errors import ClogError

            try:
                from distributed import Client
            except ImportError:
                raise ClogError("the dask executor needs `pip install clog[dask]`") from None
            try:
                if self.scheduler_file:
                    self._client = Client(scheduler_file=self.scheduler_file, timeout="20s")
                else:
                    self._client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                where = self.scheduler or self.scheduler_file
                raise ClogError(f"cannot reach the Dask scheduler at {where}: {exc}") from None
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._own and self._client is not None:
            self._client.close()
            self._client = None

    def map_unordered(self, fn: Callable, tasks: Iterable) -> Iterator[tuple[object, object]]:
        from distributed import as_completed

        tasks = iter(tasks)
        pending = {}  # future key -> (future, task)

        def submit(task):
            fut = self._client.submit(fn, task, pure=False, retries=self.retries)
            pending[fut.key] = (fut, task)
            return fut

        ac = as_completed([submit(t) for _, t in zip(range(2 * self.workers), tasks, strict=False)])
        try:
            for fut in ac:
                _, task = pending.pop(fut.key)
                result = fut.result()
                fut.release()
                yield task, result
                nxt = next(tasks, None)
                if nxt is not None:
                    ac.add(submit(nxt))
        finally:  # an interrupt: drop what has not finished
            if pending:
                self._client.cancel([f for f, _ in pending.values()])
