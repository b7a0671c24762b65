"""Sweeps: grid points x realizations, run in chunks on an executor, recorded as they finish.

Realization ``r`` of a point with parameters ``p`` under ``--seed s`` draws from
``SeedSequence(entropy=(s, *point_key(p)), spawn_key=(r,))`` (:mod:`clog.rng`): its result does
not depend on the chunking, on the number of workers, on which other points are swept, or on
whether the sweep was interrupted and resumed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from clog.rng import point_key, realization_seeds
from pipeline.models import ModelSpec, params_dict
from pipeline.store import Study


@dataclass(frozen=True)
class Task:
    model: ModelSpec
    point_id: int
    params: object
    seed: int
    rs: Sequence[int]  # realization indices (a range when contiguous)


def seeding_key(model: str, params) -> tuple[int, ...]:
    return point_key(model=model, **params_dict(params))


def task_states(task: Task) -> np.ndarray:
    key = seeding_key(task.model.name, task.params)
    rs = task.rs
    if isinstance(rs, range) and rs.step == 1:
        return realization_seeds(task.seed, key, rs.start, rs.stop)
    return np.concatenate([realization_seeds(task.seed, key, r, r + 1) for r in rs])


def run_task(task: Task) -> dict:
    """Executed on a worker: plain arrays in, plain arrays out."""
    return task.model.run(task.params, task_states(task))


@dataclass
class Plan:
    """The missing realizations of a sweep, yielded lazily as tasks (memory does not grow with
    the number of realizations); ``todo`` counts them."""

    model: ModelSpec
    points: list  # (point_id, params, missing ranges)
    seed: int
    chunk: int

    @property
    def todo(self) -> int:
        return sum(len(r) for _, _, ranges in self.points for r in ranges)

    def __iter__(self):
        for pid, p, ranges in self.points:
            for rg in ranges:
                for i in range(rg.start, rg.stop, self.chunk):
                    yield Task(
                        self.model, pid, p, self.seed, range(i, min(i + self.chunk, rg.stop))
                    )


def _missing_ranges(done: set[int], runs: int) -> list[range]:
    out, start = [], None
    for r in range(runs):
        if r in done:
            if start is not None:
                out.append(range(start, r))
                start = None
        elif start is None:
            start = r
    if start is not None:
        out.append(range(start, runs))
    return out


def plan(
    study: Study,
    model: ModelSpec,
    params_list: Sequence,
    runs: int,
    seed: int,
    variant: str = "",
    chunk: int | None = None,
) -> Plan:
    """Tasks for the realizations ``0 .. runs-1`` of each point not yet in the study.

    ``chunk`` realizations go in one task (default: the model's own chunk size).
    """
    points = []
    for p in params_list:
        pid = study.point_id(model.name, params_dict(p), variant)
        ranges = _missing_ranges(study.done(pid, seed), runs)
        if ranges:
            points.append((pid, p, ranges))
    return Plan(model, points, seed, chunk or model.chunk)


def execute(
    study: Study, tasks: Iterable[Task], executor, progress: Callable[[int], None] | None = None
) -> int:
    """Run ``tasks`` on ``executor`` and record each chunk as it finishes; returns rows added."""
    added = 0
    for task, result in executor.map_unordered(run_task, tasks):
        added += study.record(task.point_id, task.seed, task.rs, result)
        if progress is not None:
            progress(len(task.rs))
    return added
