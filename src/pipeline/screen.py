"""``clog screen``: the CA swept over a (D, mu) grid, recorded in a study, summarized as a map."""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from clog.fingerprint import fingerprint
from clog.outcomes import FLOWED, JAMMED, TIMEOUT, UNSTABLE
from clog.pipeline.csvfile import write_csv
from clog.pipeline.errors import ClogError
from clog.pipeline.models import get_model, params_dict
from clog.pipeline.results import ScreenResult
from clog.pipeline.store import Study, is_being_created, is_study, write_atomic
from clog.pipeline.sweep import PointsTask, SweepSize, execute, missing_ranges, sweep_size
from clog.rng import grid_seeding_keys

if TYPE_CHECKING:  # pandas loads off the start-up path (clog.pipeline.screen)
    import pandas as pd

DEFAULT_D = "1:6:0.25"
DEFAULT_MU = "0:1:0.05"
DEFAULT_RUNS = 200
DEFAULT_SEED = 1


@dataclasses.dataclass(frozen=True)
class ScreenSpec:
    D: tuple[float, ...]
    mu: tuple[float, ...]
    runs: int = DEFAULT_RUNS
    seed: int = DEFAULT_SEED
    ca: dict = dataclasses.field(default_factory=dict)  # further CAParams fields (n_grains too)

    def __post_init__(self):
        if self.runs < 1:
            raise ClogError(f"runs must be at least 1, got {self.runs}")
        if self.seed < 0:
            raise ClogError(f"seed must be a non-negative integer, got {self.seed}")
        if not self.D or not self.mu:
            raise ClogError("the (D, mu) grid is empty")
        for name, values in (("D", self.D), ("mu", self.mu)):
            if any(v == 0 and math.copysign(1.0, v) < 0 for v in values):
                raise ClogError(f"{name} holds -0.0; give 0.0 (the study keys points by number)")

    def params(self, pairs=None) -> list:
        """The CAParams of every grid point (or of the (D, mu) ``pairs`` given)."""
        model = get_model("ca")
        pairs = ((D, mu) for D in self.D for mu in self.mu) if pairs is None else pairs
        out = []
        for D, mu in pairs:
            try:
                out.append(model.params(D=float(D), mu=float(mu), **self.ca))
            except (ValueError, TypeError) as exc:
                raise ClogError(str(exc).splitlines()[0]) from None
        return out

    def validate(self) -> None:
        """Check every D and every mu (along the grid's two edges) without building the grid:
        each CAParams field is checked on its own, so the edges find any bad value."""
        self.params([(D, self.mu[0]) for D in self.D] + [(self.D[0], mu) for mu in self.mu])

    def as_meta(self) -> dict:
        return {
            "D": list(self.D),
            "mu": list(self.mu),
            "runs": self.runs,
            "seed": self.seed,
            "ca": dict(self.ca),
            "fingerprint": fingerprint("ca"),
        }

    @classmethod
    def from_meta(cls, meta: dict) -> ScreenSpec:
        return cls(
            D=tuple(meta["D"]),
            mu=tuple(meta["mu"]),
            runs=int(meta["runs"]),
            seed=int(meta["seed"]),
            ca=dict(meta.get("ca", {})),
        )


def screen_size(out: Path, spec: ScreenSpec) -> SweepSize:
    """The screen's size and CPU estimate, before anything is written (the rate is the study's
    own, if ``out`` is already a study with CA realizations)."""
    n_points = len(spec.D) * len(spec.mu)
    n_grains = int(spec.ca.get("n_grains", 200))
    if is_study(out):
        try:
            with Study.open(out) as study:
                return sweep_size("ca", n_points, spec.runs, n_grains, study)
        except ClogError:
            if not is_being_created(Path(out)):  # broken: refused before anything runs
                raise
            # else another process has just begun to create this study (no schema yet)
    return sweep_size("ca", n_points, spec.runs, n_grains)


BATCH_POINTS = 16384
"""Grid points registered, checked and planned at a time: memory holds one batch, not the grid."""


def _grid_batches(n_D: int, n_mu: int, size: int = BATCH_POINTS):
    """Flat indices ``idx`` of the grid's points in :meth:`ScreenSpec.params` order (D outer,
    mu inner), ``size`` at a time, with their (iD, imu)."""
    total = n_D * n_mu
    for a in range(0, total, size):
        idx = np.arange(a, min(a + size, total))
        yield idx, idx // n_mu, idx % n_mu


class _Warm(threading.Thread):
    """``model.warm(params)`` on a thread of its own, then ``then()`` (if given); :meth:`wait`
    joins it and raises what it raised."""

    def __init__(self, model, params, then: Callable[[], None] | None = None):
        super().__init__(name="clog-warm", daemon=True)
        self.model, self.params, self.then, self.error = model, params, then, None
        self.start()

    def run(self) -> None:
        try:
            self.model.warm(self.params)
        except BaseException as exc:  # re-raised in the planning thread by wait()
            self.error = exc
        finally:
            if self.then is not None:
                self.then()

    def wait(self) -> None:
        self.join()
        if self.error is not None:
            raise self.error


SUM_COUNTS = (
    "runs", "n_jammed", "n_flowed", "n_timeout", "n_unstable", "n_ok",
    "s_n_out", "ss_n_out", "s_remaining", "ss_remaining",
)  # fmt: skip
"""The integer sums of :meth:`Study.summaries`, in its column order (cpu_s follows them)."""


class _GridSums:
    """The per-point sums of :meth:`Study.summaries` of the realizations a screen runs at the
    points it registered itself (``fresh``), added up as their chunks come back: the screen's
    table needs SQL only for the points it found already registered, which may hold stored
    realizations. Positions are the grid's flat indices (D outer, mu inner); the memory is a
    dozen numbers per point, the output table's order of size."""

    def __init__(self, n_points: int):
        self.pid = np.zeros(n_points, dtype=np.int64)
        self.fresh = np.zeros(n_points, dtype=bool)
        self.ints = np.zeros((len(SUM_COUNTS), n_points), dtype=np.int64)
        self.cpu = np.zeros(n_points)

    def add(self, where: np.ndarray, counts: np.ndarray, result: dict) -> None:
        """Add a chunk's realizations (``counts[i]`` consecutive rows at point ``where[i]``)."""
        at = np.repeat(where, counts)
        keep = self.fresh[at]
        if not keep.any():
            return
        at = at[keep]
        o = np.asarray(result["outcome"])[keep]
        ok = o != UNSTABLE
        n_out = np.where(ok, np.asarray(result["n_out"], dtype=np.int64)[keep], 0)
        rem = np.where(ok, np.asarray(result["remaining"], dtype=np.int64)[keep], 0)
        values = (
            np.ones(at.size, dtype=np.int64), o == JAMMED, o == FLOWED, o == TIMEOUT, ~ok, ok,
            n_out, n_out * n_out, rem, rem * rem,
        )  # fmt: skip
        for row, v in zip(self.ints, values, strict=True):
            np.add.at(row, at, v.astype(np.int64))
        cpu = np.asarray(result["cpu_s"], dtype=np.float64)[keep]
        np.add.at(self.cpu, at, np.where(np.isfinite(cpu), cpu, 0.0))  # NULL in the store

    def columns(self, D: np.ndarray, mu: np.ndarray) -> dict[str, np.ndarray]:
        """The sums of the fresh points, the columns of :meth:`Study.summaries` but variant (a
        screen's points have none), in the grid's order."""
        idx = np.flatnonzero(self.fresh)
        cols = {"point_id": self.pid[idx], "D": D[idx // mu.size], "mu": mu[idx % mu.size]}
        cols.update({c: self.ints[k, idx] for k, c in enumerate(SUM_COUNTS)})
        cols["cpu_s"] = self.cpu[idx]
        return cols

    def frame(self, D: np.ndarray, mu: np.ndarray) -> pd.DataFrame:
        """The sums of the fresh points as :meth:`Study.summaries` gives them."""
        import pandas as pd

        items = list(self.columns(D, mu).items())
        variant = ("variant", np.full(len(items[0][1]), "", dtype=object))
        return pd.DataFrame(dict([*items[:3], variant, *items[3:]]))


class _ScreenPlan:
    """The screen's tasks, planned batch by batch as the executor asks for them: each batch of
    points is registered (one transaction), its stored realizations looked up, and its missing
    ones grouped into tasks of about ``chunk`` realizations (many points per task when runs is
    small). A batch's points are one family in the store (no per-point parameter text); per
    point there is one hash (its seeding key), and seeds, kernel arguments and results move as
    arrays."""

    def __init__(self, study: Study, spec: ScreenSpec, chunk: int, on_stored, then=None):
        self.study, self.spec, self.chunk, self.on_stored = study, spec, chunk, on_stored
        self.model = get_model("ca")
        self.D = np.asarray(spec.D, dtype=np.float64)
        self.mu = np.asarray(spec.mu, dtype=np.float64)
        first = self.model.params(D=float(self.D[0]), mu=float(self.mu[0]), **spec.ca)
        self.base_params = first
        self.base = params_dict(first)
        self.args = self.model.grid_args(first, self.D, self.mu)
        self._ids: list[np.ndarray] = []  # the point ids, batch by batch
        self.old_ids: list[int] = []  # points registered before this screen
        # in-memory sums of the points it registers (a grid of distinct values: one point each)
        distinct = np.unique(self.D).size == self.D.size and np.unique(self.mu).size == self.mu.size
        self.sums = _GridSums(self.D.size * self.mu.size) if distinct else None
        self.others: dict[str, int] = {}
        # points of older code can only predate this screen: one look, not one per batch
        self.check_others = study.has_other_fingerprints("ca")
        # the kernels load from Numba's cache (a quarter second) while the first batch is
        # planned; then ``then`` (the outputs' imports: they wait, so as not to hold the
        # kernels' loading up on the interpreter's lock). In a study that holds points already
        # (a resume) they load only when a batch has realizations to run: a screen found
        # stored whole loads none.
        self._then = then
        self._warm: _Warm | None = None
        if study.max_point_id() == 0:
            self._warm_up()

    def _warm_up(self) -> _Warm:
        if self._warm is None:
            self._warm = _Warm(self.model, self.base_params, self._then)
        return self._warm

    @property
    def point_ids(self) -> np.ndarray:
        """The ids of the grid points planned so far, in the grid's order."""
        return np.concatenate(self._ids) if self._ids else np.zeros(0, dtype=np.int64)

    def join_warm(self) -> bool:
        """Wait for the kernels' loading (and ``then``) if it started; True if it did."""
        if self._warm is None:
            return False
        self._warm.join()
        return True

    def __iter__(self):
        spec, runs, chunk = self.spec, self.spec.runs, self.chunk
        pending: list[tuple] = []
        size = 0
        for flat, iD, imu in _grid_batches(self.D.size, self.mu.size):
            Ds, mus = self.D[iD], self.mu[imu]
            known = self.study.max_point_id()
            ids = self.study.grid_block_ids("ca", self.base, self.D, self.mu, flat[0], flat[-1] + 1)
            self._ids.append(ids)
            old = ids[ids <= known].tolist()  # only points seen before can hold runs
            self.old_ids.extend(old)
            if self.sums is not None:
                self.sums.pid[flat] = ids
                self.sums.fresh[flat] = ids > known
            done = self.study.done_all(old, spec.seed) if old else {}
            stored = sum(sum(1 for r in done[i] if r < runs) for i in old)
            if stored:
                self.on_stored(stored)
            if stored == len(ids) * runs:
                continue
            if self.check_others:
                for fp, n in self.study.other_fingerprints("ca", grid=(self.base, Ds, mus)).items():
                    self.others[fp] = self.others.get(fp, 0) + n
            self._warm_up().wait()
            keys = grid_seeding_keys("ca", self.base, Ds, mus)
            if not old and runs <= chunk:  # new points: each misses its runs, in one item
                cols = (ids, keys, np.zeros(len(ids), np.int64),
                        np.full(len(ids), runs, np.int64), iD, imu, flat)  # fmt: skip
                per, a = chunk // runs, 0  # a task takes per whole points
                if pending:
                    a = min(len(ids), (chunk - size) // runs)
                    pending.extend(zip(*(c[:a] for c in cols), strict=True))
                    size += a * runs
                    if a == len(ids):
                        continue
                    yield self._task(pending)
                    pending, size = [], 0
                while len(ids) - a > per:  # the last slice waits, as a last item does below
                    yield self._task_of(*(c[a : a + per] for c in cols))
                    a += per
                pending = list(zip(*(c[a:] for c in cols), strict=True))
                size = len(pending) * runs
                continue
            for k, pid in enumerate(ids.tolist()):
                for rg in missing_ranges(done.get(pid, ()), runs):
                    for a in range(rg.start, rg.stop, chunk):
                        b = min(a + chunk, rg.stop)
                        if size + (b - a) > chunk and pending:
                            yield self._task(pending)
                            pending, size = [], 0
                        pending.append((pid, keys[k], a, b - a, iD[k], imu[k], flat[k]))
                        size += b - a
        if pending:
            yield self._task(pending)

    def _task(self, items) -> PointsTask:
        pid, key, r0, counts, iD, imu, flat = zip(*items, strict=True)
        return self._task_of(pid, key, r0, counts, iD, imu, flat)

    def _task_of(self, pid, key, r0, counts, iD, imu, flat) -> PointsTask:
        """The task of the points ``pid`` (sequences, one entry per point)."""
        return PointsTask(
            self.model, np.asarray(pid, np.int64), np.asarray(key, np.int64),
            np.asarray(r0, np.int64), np.asarray(counts, np.int64), self.args.rows(iD, imu),
            self.spec.seed, np.asarray(flat, np.int64),
        )  # fmt: skip

    def on_result(self, task: PointsTask, result: dict) -> None:
        """Add a recorded chunk to the in-memory sums."""
        if self.sums is not None:
            self.sums.add(task.where, task.counts, result)

    def table(self) -> pd.DataFrame:
        """The screen's table (:func:`screen_table`): the sums of the points this screen
        registered from memory, those of the points it found registered from SQL."""
        if self.sums is None:
            return screen_table(self.study, self.point_ids, self.spec, self.base)
        fresh = self.sums.frame(self.D, self.mu)
        self.sums = None  # its arrays go before the table's are made
        return screen_table(self.study, self.old_ids, self.spec, self.base, fresh=fresh)

    def columns(self) -> dict[str, np.ndarray]:
        """:meth:`table`'s columns as arrays; where every point is the screen's own (a new
        grid: its sums are all in memory) they are made without pandas."""
        if self.sums is None or self.old_ids:
            table = self.table()
            return {c: table[c].to_numpy() for c in table.columns}
        from clog.pipeline.stats import sums_columns

        sums = self.sums.columns(self.D, self.mu)
        self.sums = None  # its arrays go before the table's are made
        order = _order_by_D_mu(sums["D"], sums["mu"])
        if order is not None:
            sums = {c: v[order] for c, v in sums.items()}
        cols = sums_columns(sums)
        n_grains = np.full(len(cols["D"]), int(self.base["n_grains"]), dtype=np.int64)
        pid = cols.pop("point_id")
        D, mu = cols.pop("D"), cols.pop("mu")
        return {"point_id": pid, "D": D, "mu": mu, "n_grains": n_grains, **cols}


def run_screen(
    out: Path,
    spec: ScreenSpec,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
    confirm: Callable[[SweepSize], None] | None = None,
    kind: str = "screen",
    calibration_id: str = "",
) -> ScreenResult:
    """Run (or resume) the screen into the study ``out``; store its result, write its table,
    map and the study's ``transition.csv``; return the result
    (:class:`clog.pipeline.results.ScreenResult`).

    ``kind`` names the screen: "screen" (the raw CA: ``screen.csv``, the map the refine starts
    from) or "screen_calibrated" (the calibrated CA of ``clog screen --calibration``, whose
    calibration ``calibration_id`` names: its own ``screen_calibrated.csv`` and map, beside the
    raw screen in the same study). The result's transition rows (one per friction) are
    :func:`clog.pipeline.transition.screen_rows` of its table.

    ``progress(total, 0)`` is called at the start and may return a callback that is told how
    many realizations each finished chunk held (and, through its ``skip(n)`` method where it
    has one, how many were found already stored; else they are passed to the callback itself).
    Points this code has not run yet, but that the study holds from another code version
    (another physics fingerprint), are run anew and never pooled with the old ones; the
    result's ``other`` counts the old realizations kept apart. ``confirm(size)``, called before
    anything is built or written, may refuse the sweep by raising (the CLI's size guard:
    :data:`clog.pipeline.sweep.CONFIRM_CPU_S`).

    Points are registered and planned in batches of :data:`BATCH_POINTS` while the first ones
    run, and a task carries many points when ``runs`` is below the model's chunk, so memory
    and per-point work do not grow with the grid beyond its output table. A screen of new
    points never loads pandas (about half a CPU second).
    """
    from clog.pipeline import transition as tr

    if kind not in tr.SCREEN_MODELS:
        raise ValueError(f"kind must be one of {', '.join(tr.SCREEN_MODELS)}, got {kind!r}")
    spec.validate()
    if confirm is not None:
        Study.check_target(out)
        confirm(screen_size(Path(out), spec))
    total = len(spec.D) * len(spec.mu) * spec.runs
    cb = progress(total, 0) if progress else None
    # the outputs' libraries load on a thread of their own while the realizations run
    preload = threading.Thread(target=_preload_outputs, name="clog-preload", daemon=True)

    def on_stored(n: int) -> None:
        if cb is not None:
            getattr(cb, "skip", cb)(n)

    with Study.create(out) as study:
        chunk = executor.chunk(get_model("ca").chunk)
        tasks = _ScreenPlan(study, spec, chunk, on_stored, then=preload.start)
        execute(study, tasks, executor, cb, on_result=tasks.on_result)
        columns = tasks.columns()
        rows, note = tr.screen_rows(columns, tr.SCREEN_MODELS[kind])
        result = ScreenResult(
            kind=kind, spec=spec, fingerprint=fingerprint("ca"), table=columns,
            transition=rows, other=dict(tasks.others), calibration_id=calibration_id,
            d50_note=note,
        )  # fmt: skip
        meta = spec.as_meta()
        screens = [m for m in study.get_meta("screens", []) if m != meta]
        study.set_meta("screens", [*screens, meta])
        study.put_result(kind, result)
    if tasks.join_warm():  # it starts the preload
        preload.join()
    write_outputs(Path(out), columns, kind)
    from clog.pipeline.study_results import write_transition

    write_transition(Path(out))
    return result


def _preload_outputs() -> None:
    """Import what :func:`write_outputs` needs (matplotlib, pyarrow's Parquet writer): about a
    second of a small screen's wall time when done at the end."""
    import pyarrow.parquet  # noqa: F401

    from clog.pipeline import figures, stats  # noqa: F401


def _order_by_D_mu(D: np.ndarray, mu: np.ndarray) -> np.ndarray | None:
    """The rows' order by D, then mu (stable, as the SQL sums are ordered), or None where they
    are in it already (a grid's own points, ascending axes: no copy then)."""
    order = np.lexsort((mu, D))
    return order if (np.diff(order) < 0).any() else None


def screen_table(
    study: Study,
    point_ids: Sequence[int],
    spec: ScreenSpec,
    base: dict | None = None,
    fresh: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Per-point summary of this screen's realizations (its points, seed and r < runs), from SQL
    sums; the silo's grain count and every CA parameter that varies are columns (none does
    within one screen: its points differ in D and mu alone). ``fresh``: the sums of further
    points, made elsewhere (:class:`_GridSums`), in the table beside them, ordered by D, mu."""
    import pandas as pd

    from clog.pipeline.stats import from_sums

    if fresh is None or len(point_ids):
        sums = study.summaries("ca", seed=spec.seed, r_max=spec.runs, point_ids=point_ids)
    if fresh is not None:
        sums = pd.concat([sums, fresh], ignore_index=True) if len(point_ids) else fresh
        order = _order_by_D_mu(sums["D"].to_numpy(), sums["mu"].to_numpy())
        if order is not None:
            sums = sums.iloc[order].reset_index(drop=True)
    table = from_sums(sums)
    if base is None:
        first = get_model("ca").params(D=float(spec.D[0]), mu=float(spec.mu[0]), **spec.ca)
        base = params_dict(first)
    table.insert(table.columns.get_loc("mu") + 1, "n_grains", int(base["n_grains"]))
    return table.drop(columns=["variant"]).reset_index(drop=True)


def _write_parquet(path: Path, columns: dict) -> None:
    """The columns (NumPy numeric arrays) as a Parquet file, NaN as null (as pandas's
    ``to_parquet`` stores it), through Arrow arrays on the columns' own buffers: ``pa.array``
    would load pandas to look for its types (0.3-0.5 CPU s)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {}
    for c, v in columns.items():
        v = np.ascontiguousarray(v)
        if v.dtype.kind not in "fiu" or not v.dtype.isnative:  # booleans are bits in Arrow
            arrays[c] = pa.array(v, from_pandas=True)
            continue
        valid, nulls = None, 0
        if v.dtype.kind == "f":
            missing = np.isnan(v)
            nulls = int(missing.sum())
            if nulls:
                valid = pa.py_buffer(np.packbits(~missing, bitorder="little"))
        typ = pa.from_numpy_dtype(v.dtype)
        arrays[c] = pa.Array.from_buffers(typ, len(v), [valid, pa.py_buffer(v)], null_count=nulls)
    pq.write_table(pa.table(arrays), path)


KINDS = {"screen": "CA screen", "screen_calibrated": "calibrated CA screen"}


def write_outputs(out: Path, table, kind: str = "screen") -> dict[str, Path]:
    """``{kind}.csv``, ``{kind}.parquet`` and the map ``{kind}_pjam.png`` of a screen's table
    (a DataFrame or a mapping of its columns' arrays), each written atomically. The Parquet
    file is pyarrow's own, without pandas's index metadata (there is no index to keep): pandas
    reads it back as the same frame."""
    if hasattr(table, "to_csv"):
        table = {str(c): table[c].to_numpy() for c in table.columns}
    table = {c: v for c, v in table.items() if c != "point_id"}
    paths = {"csv": out / f"{kind}.csv", "png": out / f"{kind}_pjam.png"}
    write_atomic(paths["csv"], lambda tmp: write_csv(tmp, table))
    paths["parquet"] = out / f"{kind}.parquet"
    write_atomic(paths["parquet"], lambda tmp: _write_parquet(tmp, table))
    if len(table["D"]):
        from clog.pipeline import figures

        ax = figures.pjam_heatmap(
            table, ax=figures.fixed_axes(), title=KINDS[kind] + r": $P_\mathrm{jam}(D, \mu)$"
        )
        figures.save(ax, paths["png"])
    return paths
