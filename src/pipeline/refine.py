"""``clog refine``: the DEM finds its own transition, in deterministic rounds.

A *line* is a scene variant at one friction. Its prior is the CA's D50 at that friction
(:func:`clog.pipeline.transition.at_friction` of the screen's transition rows: the row's where
the CA grid has the friction, else linear in mu between the two grid frictions around it): the
calibrated CA's where the study has a current calibrated screen and the line has no DEM
realizations yet, else the raw CA's; a line that the study's earlier refine ran keeps the prior
it had. Two designs place its DEM points:

* ``adaptive`` (default, :mod:`clog.pipeline.design`): two points at quantiles of the prior,
  then each round ``batch`` realizations at the two lattice widths that shrink the D50
  posterior most, until the line's D50 (:func:`clog.pipeline.transition.estimate`, the value
  ``transition.csv`` reports) has a 95 % interval within ``target_d50`` and measured points
  bracket P = 0.5; settled points get no more.
* ``fixed``: ``points`` widths spread evenly across the CA's band 0.1 < P < 0.9 at the line's
  friction, each refined to the Wilson half-width ``target_ci``.

*Slices* (``slice_D``) are lattice widths that every line measures to ``target_ci``, so that the
DEM's P_jam, N_out and remaining grains against friction at fixed D have intervals.

Each point's allocation rule is ``n' = min(max_runs, max(n + batch, min(2 n, ceil(n (h /
target)^2))))`` for a Wilson half-width h above the target (slices and the fixed design). Every
decision of a round depends only on stored realizations of known indices (``r < n``), so an
interrupted refine that is rerun replays the same rounds and ends with the same result as one
that never stopped. Only the wall-clock budget (or a job's deadline) cuts a refine short;
rerunning continues it. A round runs its realizations in index order across its points (every
point's r-th before any point's (r + 1)-th), so a round cut short leaves its points evenly
measured rather than the last frictions unmeasured. The refine runs the DEM only: it neither
calibrates the CA nor screens it (the main job, :mod:`clog.pipeline.job`, orders the stages).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from clog.fingerprint import fingerprint
from clog.outcomes import JAMMED, UNSTABLE
from clog.pipeline import design as dz
from clog.pipeline import transition as tr
from clog.pipeline.config import StudyConfig
from clog.pipeline.errors import ClogError
from clog.pipeline.identity import check_comparable
from clog.pipeline.models import get_model, params_dict
from clog.pipeline.progress import close as close_progress
from clog.pipeline.results import RefineResult
from clog.pipeline.stats import point_table, wilson
from clog.pipeline.store import Study, write_atomic
from clog.pipeline.study_results import StudyResults, write_transition
from clog.pipeline.study_results import load as load_results
from clog.pipeline.sweep import Task, execute


@dataclasses.dataclass(frozen=True)
class RefinePoint:
    point_id: int
    variant: str
    mu: float
    D: float
    scene: object
    role: str = "design"  # "design" or "slice"


@dataclasses.dataclass(frozen=True)
class Line:
    """A variant at one friction: its prior D50 (d), which CA gave it, and its scene fields."""

    variant: str
    mu: float
    prior_D50: float
    kw: dict
    prior: str = "raw CA"  # "raw CA" or "calibrated CA"


LINE_COLUMNS = ("variant", "mu", "prior_D50", "prior")
POINT_COLUMNS = ("variant", "role", "mu", "D", "point_id", "target_runs")
HISTORY_COLUMNS = (
    "round", "variant", "mu", "runs", "cpu_s", "D50", "D50_low", "D50_high", "halfwidth",
    "bracketed",
)  # fmt: skip
CURVE_COLUMNS = ("variant", "mu", "D", "p_jam", "p_jam_low", "p_jam_high", "slice")


def next_target(n: int, k: int, n_ok: int, target: float, max_runs: int, step: int = 4) -> int:
    """Realizations a point should have after the next round (see module docstring)."""
    lo, hi = wilson(k, n_ok)
    h = (hi - lo) / 2
    if h <= target or n >= max_runs:
        return n
    need = math.ceil(n * (h / target) ** 2)
    return min(max_runs, max(n + step, min(2 * n, need)))


def check_screen(results: StudyResults, study: Study, cfg: StudyConfig):
    """The current raw screen the refine starts from; refused in one line when the study has
    none of this code, or when its silo differs from the refine's."""
    screen = results.screen
    if screen is None:
        why = results.notes.get("screen", "it has no CA screen; run clog screen")
        raise ClogError(f"cannot refine study {str(study.path)!r}: {why}")
    params = screen.spec.params([(screen.spec.D[0], screen.spec.mu[0])])[0]
    check_comparable(params, {"D": 4.0, "mu": 0.5, **cfg.silo.dem()}, "refine")
    if screen.d50_note:
        raise ClogError(f"cannot refine from the CA screen: {screen.d50_note}")
    return screen


def lines_of(results: StudyResults, cfg: StudyConfig, measured: set, previous=None) -> list[Line]:
    """Every (variant, friction) line the refine measures, with its prior (module docstring).
    ``measured``: the (variant, mu) of lines with DEM realizations already; ``previous``: the
    study's earlier refine result (its lines keep their priors)."""
    kept = {}
    if previous is not None and previous.lines is not None:
        for r in previous.lines.itertuples():
            kept[(r.variant, round(float(r.mu), 9))] = (float(r.prior_D50), str(r.prior))
    raw = results.screen.transition
    cal = results.calibrated.transition if results.calibrated is not None else None
    out = []
    for variant in [None, *cfg.variants]:
        name = variant.name if variant else ""
        mus = cfg.refine.mu if variant is None or variant.mu is None else variant.mu
        for mu in dict.fromkeys(float(m) for m in mus):
            key = (name, round(mu, 9))
            if key in kept and math.isfinite(kept[key][0]):
                prior, source = kept[key]
            elif cal is not None and key not in measured and name == "":
                prior, source = tr.at_friction(cal, mu), "calibrated CA"
            else:
                prior, source = tr.at_friction(raw, mu), "raw CA"
            if not math.isfinite(prior):
                raise ClogError(
                    f"the CA screen has no D50 near mu = {mu:g} (its P_jam does not cross 1/2"
                    f" within D = {min(results.screen.spec.D):g}..{max(results.screen.spec.D):g});"
                    " widen the screen's D range"
                )
            out.append(Line(name, mu, float(prior), cfg.dem_params(variant), source))
    return out


class _Points:
    """The refine's DEM points, registered in the study as they are first used."""

    def __init__(self, study: Study):
        self.study = study
        self.by_key: dict[tuple, RefinePoint] = {}

    def get(self, line: Line, D: float, role: str = "design") -> RefinePoint:
        key = (line.variant, line.mu, round(float(D), 6))
        if key not in self.by_key:
            try:
                scene = get_model("dem").params(**{**line.kw, "D": float(D), "mu": line.mu})
            except (TypeError, ValueError) as exc:
                where = f"variant {line.variant!r}: " if line.variant else ""
                raise ClogError(where + str(exc).splitlines()[0]) from None
            pid = self.study.point_id("dem", params_dict(scene), line.variant)
            self.by_key[key] = RefinePoint(pid, line.variant, line.mu, float(D), scene, role)
        elif role == "slice" and self.by_key[key].role != "slice":
            self.by_key[key] = dataclasses.replace(self.by_key[key], role="slice")
        return self.by_key[key]

    def of(self, line: Line) -> list[RefinePoint]:
        return [p for (v, m, _), p in self.by_key.items() if (v, m) == (line.variant, line.mu)]


def _counts(study: Study, seed: int) -> pd.DataFrame:
    df = study.realizations("dem")
    return df[df["seed"] == seed]


def _point_counts(df: pd.DataFrame, p: RefinePoint, n: int) -> tuple[int, int]:
    """(jammed, classified) of the realizations r < n of point ``p``."""
    g = df[(df["point_id"] == p.point_id) & (df["r"] < n)]
    oc = g["outcome"].to_numpy()
    return int((oc == JAMMED).sum()), int((oc != UNSTABLE).sum())


def line_counts(df: pd.DataFrame, pts: list[RefinePoint], targets: dict) -> dz.Counts:
    D, k, n = [], [], []
    for p in pts:
        kk, nn = _point_counts(df, p, targets.get(p.point_id, 0))
        D.append(p.D)
        k.append(kk)
        n.append(nn)
    return dz.Counts.of(D, k, n)


def _measured_lines(study: Study) -> set:
    """The (variant, mu) of every DEM line the study holds realizations of (any seed)."""
    sums = study.summaries("dem")
    if not len(sums):
        return set()
    return {(str(v or ""), round(float(m), 9))
            for v, m in zip(sums["variant"], sums["mu"], strict=True)}  # fmt: skip


def _used(df: pd.DataFrame, pts: list[RefinePoint], targets: dict) -> pd.DataFrame:
    """The realizations r < target of the points ``pts``."""
    ids = {p.point_id: targets.get(p.point_id, 0) for p in pts}
    return df[df["point_id"].map(ids).fillna(0).to_numpy() > df["r"].to_numpy()]


def _band_widths(line: Line, screen, n_points: int) -> list[float]:
    """The fixed design's widths: ``n_points`` across the CA's band 0.1 < P < 0.9 at the line's
    friction (its raw CA row, interpolated in mu), clipped to the screened widths."""
    rows = screen.transition
    row = {c: tr.at_friction(rows, line.mu, c) for c in ("D50", "width")}
    lo, hi = tr.band(row, 0.1)
    lo, hi = max(lo, min(screen.spec.D)), min(hi, max(screen.spec.D))
    Ds = [0.5 * (lo + hi)] if n_points == 1 else np.linspace(lo, hi, n_points)
    return sorted({round(float(D), 3) for D in Ds})


def _initial(lines, points: _Points, screen, cfg: StudyConfig) -> dict[int, int]:
    rc = cfg.refine
    targets: dict[int, int] = {}
    for line in lines:
        if rc.design == "fixed":
            widths = _band_widths(line, screen, rc.points)
        else:
            widths = dz.initial_points(line.prior_D50)
        for D in widths:
            targets[points.get(line, D).point_id] = rc.min_runs
    for line in lines:
        for D in rc.slice_D:
            p = points.get(line, D, role="slice")
            targets[p.point_id] = max(targets.get(p.point_id, 0), rc.min_runs)
    return targets


def line_estimate(line: Line, counts: dz.Counts) -> tr.Estimate:
    """The line's D50 as ``transition.csv`` reports it (and the adaptive design stops on)."""
    return tr.estimate(counts.D, counts.k, counts.n, prior=line.prior_D50)


def _next(lines, points: _Points, targets: dict, df: pd.DataFrame, cfg: StudyConfig) -> dict:
    """The next round's targets: a pure function of the stored realizations r < target.

    Adaptive design: every open line gets ``batch`` more realizations at its best widths; a
    slice point is topped up to ``target_ci`` once its line's D50 is done (the transitions
    first, then the slices). Fixed design: every point is topped up to ``target_ci``.
    """
    rc = cfg.refine
    new = dict(targets)
    done_lines = set()
    for line in lines if rc.design == "adaptive" else ():
        pts = points.of(line)
        counts = line_counts(df, pts, targets)
        est = line_estimate(line, counts)
        if est.bracketed and est.halfwidth <= rc.target_d50:
            done_lines.add((line.variant, line.mu))
            continue
        post = dz.posterior(line.prior_D50, counts)
        runs_at = {p.D: targets[p.point_id] for p in pts}
        for D in dz.next_points(post, counts, runs_at, rc.batch, rc.max_runs):
            p = points.get(line, D)
            new[p.point_id] = max(new.get(p.point_id, 0), targets.get(p.point_id, 0) + rc.batch)
    for p in list(points.by_key.values()):
        topped = rc.design == "fixed" or (p.role == "slice" and (p.variant, p.mu) in done_lines)
        if not topped:
            continue
        k, n_ok = _point_counts(df, p, targets[p.point_id])
        if n_ok and dz.Counts.of([1.0], [k], [n_ok]).settled()[0]:
            continue
        n = next_target(targets[p.point_id], k, n_ok, rc.target_ci, rc.max_runs, rc.batch)
        new[p.point_id] = max(new[p.point_id], n)
    return new


def _history_rows(rnd: int, lines, points: _Points, targets: dict, df: pd.DataFrame) -> list:
    rows = []
    for line in lines:
        pts = points.of(line)
        est = line_estimate(line, line_counts(df, pts, targets))
        used = _used(df, pts, targets)
        rows.append((rnd, line.variant, line.mu, int(len(used)), float(used["cpu_s"].sum()),
                     est.D50, est.D50_low, est.D50_high, est.halfwidth, est.bracketed))  # fmt: skip
    return rows


def _widest(rows) -> float:
    """The widest D50 half-width of a round's history rows (NaN where none has one)."""
    h = [r[8] for r in rows if math.isfinite(r[8])]
    return max(h) if h else math.nan


def run_refine(
    path: Path,
    cfg: StudyConfig,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
    stop_at: Callable[[list[RefinePoint]], float] | None = None,
) -> RefineResult:
    """Run (or resume) the refinement of the study at ``path``; store and return its result
    (:class:`clog.pipeline.results.RefineResult`), and write ``refine.csv`` (one row per DEM
    point), ``refine.parquet`` and the study's ``transition.csv``.

    ``progress(total, done)`` may return a callback told of each finished chunk of DEM
    realizations; where it has them, its ``round`` method is told of each round as it starts
    (the round, the realizations done, the widest D50 half-width after the round before, the
    target and the budget) and its ``close`` method of the end, with the widest half-width the
    refine ended with (:mod:`clog.pipeline.progress`).

    ``stop_at(points)``: given the points that have realizations, with the one about to start,
    the ``time.monotonic()`` after which no realization is started (a deadline of a job that
    has work after the refine, :mod:`clog.pipeline.job`), on top of the budget; asked at each
    round's first realization and whenever a point would get its first. The result's
    ``stopped_by`` is "budget" or "deadline" when one of them cut the refine short.
    """
    rc = cfg.refine
    model = get_model("dem")
    t_end = time.monotonic() + rc.budget
    with Study.open(path) as study:
        results = load_results(study)
        screen = check_screen(results, study, cfg)
        previous = study.result("refine", RefineResult)
        lines = lines_of(results, cfg, _measured_lines(study), previous)
        points = _Points(study)
        targets = _initial(lines, points, screen, cfg)
        for variant in {ln.variant for ln in lines}:
            model.warm(next(p.scene for p in points.by_key.values() if p.variant == variant))
        bar = None
        stopped_by = ""
        rounds, announced = 0, None
        history: list = []
        while True:
            df = _counts(study, rc.seed)
            done = {pid: set(g["r"]) for pid, g in df.groupby("point_id")}
            pts = list(points.by_key.values())
            todo = [
                (r, i, p)
                for i, p in enumerate(pts)
                for r in range(targets.get(p.point_id, 0))
                if r not in done.get(p.point_id, ())
            ]
            todo.sort(key=lambda t: t[:2])  # every point's r-th realization before any r + 1-th
            tasks = [Task(model, p.point_id, p.scene, rc.seed, (r,)) for r, _, p in todo]
            total = sum(targets.values())
            if progress is not None:
                if bar is None:
                    bar = progress(total, total - len(tasks))
                else:
                    bar.total = total
                if announced != rounds and hasattr(bar, "round"):
                    widest = _widest([h for h in history if h[0] == rounds - 1])
                    target = rc.target_d50 if rc.design == "adaptive" else None
                    bar.round(rounds, total - len(tasks), widest, target, rc.budget)
                    announced = rounds
            if tasks:
                cut = []
                by_id = {p.point_id: p for p in pts}
                measured_ids = {pid for pid in done if pid in by_id}

                def timed(ts=tasks, cut=cut, measured=measured_ids, by_id=by_id):
                    t_stop, asked = t_end, False
                    for t in ts:
                        if stop_at is not None and (not asked or t.point_id not in measured):
                            measured.add(t.point_id)  # a point's first: the deadline moves up
                            t_stop = min(t_end, stop_at([by_id[i] for i in sorted(measured)]))
                            asked = True
                        if time.monotonic() >= t_stop:
                            cut.append(t_stop)
                            return
                        yield t

                execute(study, timed(), executor, bar)
                if cut:  # the budget ran out before this round's last task was started
                    stopped_by = "budget" if cut[0] >= t_end else "deadline"
                    break
                continue
            history += _history_rows(rounds, lines, points, targets, df)
            new = _next(lines, points, targets, df, cfg)
            if new == targets:
                break
            targets = new
            rounds += 1
        df = _counts(study, rc.seed)
        pts = list(points.by_key.values())
        if stopped_by:
            history += _history_rows(rounds, lines, points, targets, df)
        close_progress(bar, stopped_by, widest=_widest([h for h in history if h[0] == rounds]))
        result = RefineResult(
            config={k: v for k, v in dataclasses.asdict(rc).items()},
            silo=dataclasses.asdict(cfg.silo), dem=dict(cfg.dem),
            variants=tuple(dataclasses.asdict(v) for v in cfg.variants),
            fingerprint=fingerprint("dem"), seed=rc.seed, rounds=rounds, stopped_by=stopped_by,
            points=refine_table(df, pts, targets),
            lines=pd.DataFrame([(ln.variant, ln.mu, ln.prior_D50, ln.prior) for ln in lines],
                               columns=list(LINE_COLUMNS)),
            transition=transition_rows(lines, points, targets, df, rc.target_d50),
            history=pd.DataFrame(history, columns=list(HISTORY_COLUMNS)),
            curves=curve_rows(lines, points, targets, df, rc.slice_D),
        )  # fmt: skip
        study.put_result("refine", result)
    out = Path(path)
    table = result.points.drop(columns=["point_id", "target_runs"])
    write_atomic(
        out / "refine.csv", lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g")
    )
    write_atomic(out / "refine.parquet", lambda tmp: table.to_parquet(tmp, index=False))
    write_transition(out)
    return result


def transition_rows(lines, points: _Points, targets, df, target_d50: float) -> pd.DataFrame:
    """The DEM's rows of ``transition.csv``: one per line (:func:`line_estimate`), with every
    realization the refine used and its CPU seconds."""
    rows = []
    for line in lines:
        pts = points.of(line)
        est = line_estimate(line, line_counts(df, pts, targets))
        used = _used(df, pts, targets)
        rows.append(tr.row("dem", line.variant, line.mu, est, len(used), used["cpu_s"].sum(),
                           target=target_d50))  # fmt: skip
    return pd.DataFrame(rows, columns=list(tr.COLUMNS))


def curve_widths(counts: dz.Counts, slice_D) -> np.ndarray:
    """The widths a line's P_jam(D) curve is given at: the D lattice from 1/4 d below its
    narrowest measured width (and slice) to 1/4 d above its widest."""
    Ds = np.concatenate([counts.D, np.asarray(slice_D, float)])
    if not Ds.size:
        return Ds
    lo, hi = dz.snap(Ds.min() - 0.25), dz.snap(Ds.max() + 0.25)
    return np.arange(lo, hi + dz.LATTICE / 2, dz.LATTICE)


def curve_rows(lines, points: _Points, targets, df, slice_D) -> pd.DataFrame:
    """Each line's P_jam(D) from its logistic posterior on all its realizations (median and
    95 % band, :func:`clog.pipeline.transition.pjam_band`), at :func:`curve_widths`; ``slice``
    marks the slice widths."""
    rows = []
    slices = {round(float(d), 6) for d in slice_D}
    for line in lines:
        counts = line_counts(df, points.of(line), targets)
        grid = curve_widths(counts, slice_D)
        if not grid.size:
            continue
        med, lo, hi = tr.pjam_band(line.prior_D50, counts.D, counts.k, counts.n, grid)
        for D, m, a, b in zip(grid, med, lo, hi, strict=True):
            rows.append((line.variant, line.mu, float(D), float(m), float(a), float(b),
                         round(float(D), 6) in slices))  # fmt: skip
    return pd.DataFrame(rows, columns=list(CURVE_COLUMNS))


def refine_table(df: pd.DataFrame, points: list[RefinePoint], targets: dict) -> pd.DataFrame:
    """One row per DEM point: variant, role, mu, D, its id, the runs asked for and the
    statistics of its realizations r < that (:func:`clog.pipeline.stats.point_table`)."""
    rows = []
    for p in sorted(points, key=lambda p: (p.variant, p.mu, p.D)):
        n = targets.get(p.point_id, 0)
        g = df[(df["point_id"] == p.point_id) & (df["r"] < n)]
        s = point_table(g.assign(k=0), ["k"]).iloc[0].to_dict() if len(g) else {}
        s.pop("k", None)
        rows.append({"variant": p.variant, "role": p.role, "mu": p.mu, "D": p.D,
                     "point_id": p.point_id, "target_runs": n, **s})  # fmt: skip
    out = pd.DataFrame(rows)
    for c in POINT_COLUMNS:
        if c not in out:
            out[c] = pd.Series(dtype=object if c in ("variant", "role") else float)
    if "runs" not in out:
        out["runs"] = 0
    out["runs"] = out["runs"].fillna(0).astype(int)
    if "n_unstable" not in out:
        out["n_unstable"] = 0
    return out


def format_table(result: RefineResult) -> str:
    """A fixed-width text table of a refine result: its points, then its transition lines
    (intervals 95 %: Wilson for P_jam, 1.96 s.e.m. for N_out clipped to [0, N], the
    posterior's for D50)."""
    table, transition = result.points, result.transition
    N = float(result.silo.get("n_grains", math.inf))
    head = (
        f"{'variant':<14} {'role':<6} {'mu':>5} {'D':>6} {'runs':>5} {'P_jam':>6} {'95% CI':>15}"
        f" {'N_out [95%, in 0..N]':>21} {'remain':>7} {'CPU s':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in table.itertuples():
        lead = f"{(r.variant or 'base')[:14]:<14} {r.role:<6} {r.mu:5.2f} {r.D:6.3f}"
        if not getattr(r, "runs", 0):
            lines.append(f"{lead}     0")
            continue
        half = 1.959964 * np.nan_to_num(r.n_out_sem)
        lo, hi = max(0.0, r.n_out_mean - half), min(N, r.n_out_mean + half)
        lines.append(
            f"{lead} {r.runs:5d} {r.p_jam:6.3f} [{r.p_jam_low:5.3f}, {r.p_jam_high:5.3f}]"
            f" {r.n_out_mean:6.1f} [{lo:5.1f}, {hi:5.1f}]"
            f" {r.remaining_mean:7.1f} {r.cpu_s:8.1f}"
        )
    if transition is not None and len(transition):
        head = (
            f"{'model':<5} {'variant':<14} {'mu':>5} {'D50':>7} {'95% interval':>17}"
            f" {'width':>6} {'bracketed':>9} {'target':>6} {'runs':>6} {'CPU s':>8}"
        )
        lines += ["", "transition (transition.csv)", head, "-" * len(head)]
        for r in transition.itertuples():
            met = "met" if r.target_met else "open"
            lines.append(
                f"{r.model:<5} {(r.variant or 'base')[:14]:<14} {r.mu:5.2f} {r.D50:7.3f}"
                f" [{r.D50_low:6.3f}, {r.D50_high:6.3f}] {r.width:6.3f}"
                f" {'yes' if r.bracketed else 'no':>9} {met:>6} {r.runs:6d} {r.cpu_s:8.1f}"
            )
    return "\n".join(lines)


def executor_workers(executor) -> int | None:
    """Local threads for CA work beside an executor (its worker count, if it has one)."""
    w = getattr(executor, "workers", None)
    return w if isinstance(w, int) and w > 0 else None
