"""Sweeps: grid points x realizations, run in chunks on an executor, recorded as they finish.

Realization ``r`` of a point of model ``m`` with parameters ``p`` under ``--seed s`` draws from
the states :func:`clog.rng.seeds` gives, ``SeedSequence(entropy=(s, *point_key(model=m, **p)),
spawn_key=(r,))``: its result does not depend on the chunking, on the number of workers, on which
other points are swept, or on whether the sweep was interrupted and resumed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from clog.pipeline.errors import raise_if_stopped
from clog.pipeline.models import ModelSpec, params_dict
from clog.pipeline.store import Study
from clog.rng import point_seeds, realization_seeds, seeding_key

DEFAULT_CPU_S = {"ca": 7e-5, "dem": 1.4}
"""CPU seconds of one realization of the reference scene (200 grains; bench/bench_ca.py,
bench/bench_dem.py), the rate a sweep's estimate uses when its study has measured none yet."""

CONFIRM_CPU_S = 3600.0
"""A sweep estimated above one CPU hour ..."""
CONFIRM_POINTS = 10**6
"""... or of more points than this needs a confirmation (``--yes`` off a terminal)."""


@dataclass(frozen=True)
class SweepSize:
    """What a sweep will cost before it runs: points, realizations still to run, CPU seconds."""

    model: str
    points: int
    runs: int
    todo: int
    cpu_s_each: float
    measured: bool  # the rate comes from this study's own realizations of the model

    @property
    def cpu_s(self) -> float:
        return self.todo * self.cpu_s_each

    @property
    def needs_confirmation(self) -> bool:
        return self.cpu_s > CONFIRM_CPU_S or self.points > CONFIRM_POINTS

    def describe(self) -> str:
        src = "measured in this study" if self.measured else "reference-scene rate"
        return (
            f"{self.points:,} points x {self.runs:,} runs = {self.points * self.runs:,}"
            f" realizations ({self.todo:,} to run), about {_duration(self.cpu_s)} of CPU"
            f" ({self.cpu_s_each:.2g} CPU s each, {src})"
        )


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"


def sweep_size(
    model: str, n_points: int, runs: int, n_grains: int = 200, study=None, todo=None
) -> SweepSize:
    """The size of a sweep of ``n_points`` x ``runs`` and its CPU estimate, from the study's own
    mean CPU seconds per realization of ``model`` where it has some, else
    :data:`DEFAULT_CPU_S` scaled by the grain count."""
    rate = study.mean_cpu_s(model) if study is not None else None
    measured = rate is not None
    if rate is None:
        rate = DEFAULT_CPU_S[model] * n_grains / 200
    todo = n_points * runs if todo is None else todo
    return SweepSize(model, n_points, runs, todo, rate, measured)


@dataclass(frozen=True)
class Task:
    model: ModelSpec
    point_id: int
    params: object
    seed: int
    rs: Sequence[int]  # realization indices (a range when contiguous)


def task_states(task: Task) -> np.ndarray:
    key = seeding_key(task.model.name, params_dict(task.params))
    rs = task.rs
    if isinstance(rs, range) and rs.step == 1:
        return realization_seeds(task.seed, key, rs.start, rs.stop)
    return np.concatenate([realization_seeds(task.seed, key, r, r + 1) for r in rs])


@dataclass(frozen=True)
class PointsTask:
    """Realizations of several points in one task (a sweep of few runs per point): point
    ``point_ids[i]`` (seeding key ``keys[i]``, :func:`clog.rng.seeding_key`) gets realizations
    ``r0[i] .. r0[i] + counts[i] - 1``; ``args`` are the model's kernel arguments of the points
    (:meth:`ModelSpec.run_points`). Plain arrays: cheap to build, to pickle and to record."""

    model: ModelSpec
    point_ids: np.ndarray
    keys: np.ndarray
    r0: np.ndarray
    counts: np.ndarray
    args: tuple
    seed: int
    where: np.ndarray | None = None  # the points' positions in their sweep (a screen's grid)

    @property
    def n(self) -> int:
        return int(self.counts.sum())


def points_task_states(task: PointsTask) -> np.ndarray:
    """The states of a :class:`PointsTask`'s realizations, point after point (one compiled
    call for all of them: :func:`clog.rng.point_seeds`)."""
    counts = task.counts
    offsets = np.cumsum(counts) - counts
    rs = np.repeat(task.r0 - offsets, counts) + np.arange(int(counts.sum()))
    return point_seeds(task.seed, np.repeat(task.keys, counts, axis=0), rs)


def run_task(task: Task | PointsTask) -> dict:
    """Executed on a worker: plain arrays in, plain arrays out."""
    if isinstance(task, PointsTask):
        return task.model.run_points(task.args, task.counts, points_task_states(task))
    return task.model.run(task.params, task_states(task))


def task_size(task: Task | PointsTask) -> int:
    """Realizations in a task."""
    return task.n if isinstance(task, PointsTask) else len(task.rs)


@dataclass
class Plan:
    """The missing realizations of a sweep, yielded lazily as tasks (memory does not grow with
    the number of realizations); ``todo`` counts them."""

    model: ModelSpec
    points: list  # (point_id, params, missing ranges)
    seed: int
    chunk: int
    point_ids: list  # every point of the sweep, done or not, in the order given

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


def missing_ranges(done: set[int], runs: int) -> list[range]:
    """The realization indices ``0 .. runs-1`` not in ``done``, as contiguous ranges."""
    if not done:
        return [range(runs)]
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
    params_list = list(params_list)
    ids = study.point_ids(model.name, [params_dict(p) for p in params_list], variant)
    done = study.done_all(ids, seed)
    points = []
    for pid, p in zip(ids, params_list, strict=True):
        ranges = missing_ranges(done[pid], runs)
        if ranges:
            points.append((pid, p, ranges))
    return Plan(model, points, seed, chunk or model.chunk, ids)


def execute(
    study: Study,
    tasks: Iterable[Task],
    executor,
    progress: Callable[[int], None] | None = None,
    on_result: Callable[[Task | PointsTask, dict], None] | None = None,
) -> int:
    """Run ``tasks`` on ``executor`` and record each chunk as it finishes; returns rows added.
    ``on_result(task, result)``, if given, sees each chunk once it is recorded."""
    added = 0
    for task, result in executor.map_unordered(run_task, tasks):
        if isinstance(task, PointsTask):
            added += study.record_points(task.point_ids, task.seed, task.r0, task.counts, result)
        else:
            added += study.record(task.point_id, task.seed, task.rs, result)
        if on_result is not None:
            on_result(task, result)
        if progress is not None:
            progress(task_size(task))
        raise_if_stopped()  # a stop signal whose exception a finaliser dropped: stop here
    return added
