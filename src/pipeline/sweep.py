"""Sweeps: grid points x realizations, run in chunks on an executor, recorded as they finish.

Realization ``r`` of a point with parameters ``p`` under ``--seed s`` draws from
``SeedSequence(entropy=(s, *point_key(p)), spawn_key=(r,))`` (:mod:`clog.rng`): its result does
not depend on the chunking, on the number of workers, on which other points are swept, or on
whether the sweep was interrupted and resumed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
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
    rs: tuple[int, ...]


def seeding_key(model: str, params) -> tuple[int, ...]:
    return point_key(model=model, **params_dict(params))


def task_states(task: Task) -> np.ndarray:
    key = seeding_key(task.model.name, task.params)
    return np.concatenate([realization_seeds(task.seed, key, r, r + 1) for r in task.rs])


def run_task(task: Task) -> dict:
    """Executed on a worker: plain arrays in, plain arrays out."""
    return task.model.run(task.params, task_states(task))


def plan(
    study: Study,
    model: ModelSpec,
    params_list: Sequence,
    runs: int,
    seed: int,
    variant: str = "",
    chunk: int | None = None,
) -> list[Task]:
    """Tasks for the realizations ``0 .. runs-1`` of each point not yet in the study.

    ``chunk`` realizations go in one task (default: the model's own chunk size).
    """
    chunk = chunk or model.chunk
    tasks = []
    for p in params_list:
        pid = study.point_id(model.name, params_dict(p), variant)
        done = study.done(pid, seed)
        missing = [r for r in range(runs) if r not in done]
        for i in range(0, len(missing), chunk):
            tasks.append(Task(model, pid, p, seed, tuple(missing[i : i + chunk])))
    return tasks


def execute(
    study: Study, tasks: Sequence[Task], executor, progress: Callable[[int], None] | None = None
) -> int:
    """Run ``tasks`` on ``executor`` and record each chunk as it finishes; returns rows added."""
    added = 0
    for task, result in executor.map_unordered(run_task, tasks):
        added += study.record(task.point_id, task.seed, task.rs, result)
        if progress is not None:
            progress(len(task.rs))
    return added
