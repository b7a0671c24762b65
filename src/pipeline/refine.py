"""``clog refine``: the DEM finds its own transition, in deterministic rounds.

A *line* is a scene variant at one friction. Two designs place its DEM points:

* ``adaptive`` (default, :mod:`clog.pipeline.design`): two points at quantiles of the CA's
  prediction (the prior), then each round ``batch`` realizations at the two lattice widths that
  shrink the D50 posterior most, until the line's 95 % D50 interval is within ``target_d50``
  and measured points bracket P = 0.5; settled points get no more.
* ``fixed`` (the open-loop design of clog 0.1): ``points`` widths spread evenly across the CA's
  band 0.1 < P < 0.9, each refined to the Wilson half-width ``target_ci``.

*Slices* (``slice_D``) are lattice widths that every line measures to ``target_ci``, so that the
DEM's P_jam, N_out and remaining grains against friction at fixed D have intervals.

Each point's allocation rule is ``n' = min(max_runs, max(n + batch, min(2 n, ceil(n (h /
target)^2))))`` for a Wilson half-width h above the target (slices and the fixed design). Every
decision of a round depends only on stored realizations of known indices (``r < n``), so an
interrupted refine that is rerun replays the same rounds and ends with the same table as one
that never stopped. Only the wall-clock budget (or a job's deadline) cuts a refine short;
rerunning continues it. A round runs its realizations in index order across its points (every
point's r-th before any point's (r + 1)-th), so a round cut short leaves its points evenly
measured rather than the last frictions unmeasured.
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
from clog.pipeline import calibrate
from clog.pipeline import design as dz
from clog.pipeline.config import Silo, StudyConfig
from clog.pipeline.errors import ClogError
from clog.pipeline.identity import check_comparable
from clog.pipeline.models import get_model, params_dict
from clog.pipeline.screen import ScreenSpec
from clog.pipeline.stats import from_sums, point_table, wilson
from clog.pipeline.store import Study, no_screen, write_atomic
from clog.pipeline.sweep import Task, execute
from clog.pipeline.transition import ca_prior, choose_points, fit_map


@dataclasses.dataclass(frozen=True)
class RefinePoint:
    point_id: int
    variant: str
    mu_ca: float
    D_ca: float
    scene: object
    role: str = "design"  # "design" or "slice"


@dataclasses.dataclass(frozen=True)
class Line:
    """A variant at one friction: its CA prior (mapped to DEM units) and its scene fields."""

    variant: str
    mu_ca: float
    mu_dem: float
    prior_D50: float
    kw: dict
    prior: str = "CA"  # "CA" (the screen's map) or "calibrated CA" (calibrate.calibrated_prior)


def next_target(n: int, k: int, n_ok: int, target: float, max_runs: int, step: int = 4) -> int:
    """Realizations a point should have after the next round (see module docstring)."""
    lo, hi = wilson(k, n_ok)
    h = (hi - lo) / 2
    if h <= target or n >= max_runs:
        return n
    need = math.ceil(n * (h / target) ** 2)
    return min(max_runs, max(n + step, min(2 * n, need)))


def ca_table(study: Study, silo: Silo | None = None) -> pd.DataFrame:
    """The CA map the refine starts from: the study's latest screen, its own points only.

    Its realizations are those of this code (this physics fingerprint) at exactly the screen's
    parameters, never pooled with other screens of the study. With ``silo``, a screen whose
    shared physics differs from it is refused (:func:`identity.check_comparable`).
    """
    meta = study.get_meta("screen")
    if meta is None:
        raise no_screen(study)
    spec = ScreenSpec.from_meta(meta)
    params = spec.params()
    if silo is not None:
        check_comparable(params[0], {"D": 4.0, "mu": 0.5, **silo.dem()}, "refine")
    ids = study.point_ids("ca", [params_dict(p) for p in params])
    table = from_sums(study.summaries("ca", seed=spec.seed, r_max=spec.runs, point_ids=ids))
    if table.empty:
        raise ClogError(
            f"the CA screen of {str(study.path)!r} was run by another version of the CA code"
            f" ({meta.get('fingerprint', 'unknown')}, now {fingerprint('ca')}); rerun clog screen"
            " into the study first (its old realizations are kept apart)"
        )
    return table.drop(columns=["variant"])


def lines_of(table: pd.DataFrame, cfg: StudyConfig) -> list[Line]:
    """Every (variant, friction) line the refine measures, with its CA prior."""
    mapping = cfg.refine.mapping
    out = []
    for variant in [None, *cfg.variants]:
        mus = cfg.refine.mu if variant is None or variant.mu is None else variant.mu
        for prior in ca_prior(table, mus).itertuples():
            out.append(
                Line(
                    variant.name if variant else "",
                    float(prior.mu_ca),
                    float(mapping.mu(prior.mu_ca)),
                    float(mapping.D(prior.D50_ca)),
                    cfg.dem_params(variant),
                )
            )
    return out


class _Points:
    """The refine's DEM points, registered in the study as they are first used."""

    def __init__(self, study: Study, mapping):
        self.study, self.mapping = study, mapping
        self.by_key: dict[tuple, RefinePoint] = {}

    def get(self, line: Line, D: float, role: str = "design") -> RefinePoint:
        key = (line.variant, line.mu_dem, round(float(D), 6))
        if key not in self.by_key:
            try:
                scene = get_model("dem").params(**{**line.kw, "D": float(D), "mu": line.mu_dem})
            except (TypeError, ValueError) as exc:
                where = f"variant {line.variant!r}: " if line.variant else ""
                raise ClogError(where + str(exc).splitlines()[0]) from None
            pid = self.study.point_id("dem", params_dict(scene), line.variant)
            D_ca = (float(D) - self.mapping.D_offset) / self.mapping.D_scale
            self.by_key[key] = RefinePoint(pid, line.variant, line.mu_ca, D_ca, scene, role)
        elif role == "slice" and self.by_key[key].role != "slice":
            self.by_key[key] = dataclasses.replace(self.by_key[key], role="slice")
        return self.by_key[key]

    def of(self, line: Line) -> list[RefinePoint]:
        return [p for (v, m, _), p in self.by_key.items() if (v, m) == (line.variant, line.mu_dem)]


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
        D.append(p.scene.D)
        k.append(kk)
        n.append(nn)
    return dz.Counts.of(D, k, n)


def _initial(lines, points: _Points, table, cfg: StudyConfig) -> dict[int, int]:
    rc = cfg.refine
    targets: dict[int, int] = {}
    if rc.design == "fixed":
        chosen = choose_points(table, sorted({ln.mu_ca for ln in lines}), rc.points)
        for line in lines:
            for row in chosen[np.isclose(chosen["mu_ca"], line.mu_ca)].itertuples():
                p = points.get(line, rc.mapping.D(row.D_ca))
                targets[p.point_id] = rc.min_runs
    else:
        for line in lines:
            for D in dz.initial_points(line.prior_D50):
                targets[points.get(line, D).point_id] = rc.min_runs
    for line in lines:
        for D in rc.slice_D:
            p = points.get(line, D, role="slice")
            targets[p.point_id] = max(targets.get(p.point_id, 0), rc.min_runs)
    return targets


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
        post = dz.posterior(line.prior_D50, counts)
        state = dz.line_state(post, counts)
        if state.bracketed and state.halfwidth <= rc.target_d50:
            done_lines.add((line.variant, line.mu_dem))
            continue
        runs_at = {p.scene.D: targets[p.point_id] for p in pts}
        for D in dz.next_points(post, counts, runs_at, rc.batch, rc.max_runs):
            p = points.get(line, D)
            new[p.point_id] = max(new.get(p.point_id, 0), targets.get(p.point_id, 0) + rc.batch)
    for p in list(points.by_key.values()):
        topped = rc.design == "fixed" or (
            p.role == "slice" and (p.variant, p.scene.mu) in done_lines
        )
        if not topped:
            continue
        k, n_ok = _point_counts(df, p, targets[p.point_id])
        if n_ok and dz.Counts.of([1.0], [k], [n_ok]).settled()[0]:
            continue
        n = next_target(targets[p.point_id], k, n_ok, rc.target_ci, rc.max_runs, rc.batch)
        new[p.point_id] = max(new[p.point_id], n)
    return new


def run_refine(
    path: Path,
    cfg: StudyConfig,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
    stop_at: Callable[[list[RefinePoint]], float] | None = None,
) -> pd.DataFrame:
    """Run (or resume) the refinement of the study at ``path``; return and save its table.

    Writes ``refine.csv`` (one row per DEM point) and ``transition.csv`` (one row per model,
    variant and friction: D50 with its 95 % interval, width, bracketed, runs, CPU seconds);
    ``table.attrs["transition"]`` holds the latter and ``table.attrs["budget_hit"]`` says
    whether the budget (or ``stop_at``) cut the refine short.

    ``stop_at(points)``: given the points that have realizations, with the one about to start,
    the ``time.monotonic()`` after which no realization is started (a deadline of a job that
    has work after the refine, :mod:`clog.pipeline.job`), on top of the budget; asked at each
    round's first realization and whenever a point would get its first;
    ``table.attrs["stopped_by"]`` is ``"budget"`` or ``"deadline"`` when one of them did.
    """
    rc = cfg.refine
    model = get_model("dem")
    t_end = time.monotonic() + rc.budget
    with Study.open(path) as study:
        table = ca_table(study, cfg.silo)
        lines = lines_of(table, cfg)
        calibration = calibrate.load(study)
        if calibration is not None:
            lines = calibrate.calibrated_priors(lines, calibration, study)
        fits = fit_map(table)
        points = _Points(study, rc.mapping)
        targets = _initial(lines, points, table, cfg)
        for variant in {ln.variant for ln in lines}:
            model.warm(next(p.scene for p in points.by_key.values() if p.variant == variant))
        bar = None
        stopped_by = None
        rounds = 0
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
            if tasks:
                cut = []
                by_id = {p.point_id: p for p in pts}
                measured = {pid for pid in done if pid in by_id}

                def timed(ts=tasks, cut=cut, measured=measured, by_id=by_id):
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
            new = _next(lines, points, targets, df, cfg)
            if new == targets:
                break
            targets = new
            rounds += 1
        df = _counts(study, rc.seed)
        pts = list(points.by_key.values())
        result = refine_table(df, pts, targets)
        trans = transition_table(table, fits, lines, points, targets, df, cfg)
        study.set_meta(
            "refine",
            {
                "mapping": rc.mapping.as_dict(),
                "fits": fits.to_dict("records"),
                "points": [
                    {
                        "point_id": p.point_id,
                        "variant": p.variant,
                        "role": p.role,
                        "mu_ca": p.mu_ca,
                        "D_ca": p.D_ca,
                        "D_dem": p.scene.D,
                        "mu_dem": p.scene.mu,
                        "runs": targets.get(p.point_id, 0),
                    }
                    for p in pts
                ],
                "lines": [dataclasses.asdict(ln) for ln in lines],
                "transition": trans.to_dict("records"),
                "rounds": rounds,
                "budget_hit": stopped_by is not None,
                "config": {k: v for k, v in dataclasses.asdict(rc).items() if k != "mapping"},
                "dem": cfg.dem,
                "silo": dataclasses.asdict(cfg.silo),
                "fingerprint": fingerprint("dem"),
            },
        )
    out = Path(path)
    for name, t in (("refine", result), ("transition", trans)):
        write_atomic(
            out / f"{name}.csv", lambda tmp, t=t: t.to_csv(tmp, index=False, float_format="%.6g")
        )
    write_atomic(out / "refine.parquet", lambda tmp: result.to_parquet(tmp, index=False))
    result.attrs["budget_hit"] = stopped_by is not None
    result.attrs["stopped_by"] = stopped_by
    result.attrs["transition"] = trans
    if calibration is not None and calibration.get("ca_fingerprint") == fingerprint("ca"):
        # the DEM results changed: refresh the calibration (from its last values)
        result.attrs["calibration"] = calibrate.calibrate_study(
            path,
            runs=int(calibration.get("runs", calibrate.DEFAULT_RUNS)),
            seed=int(calibration.get("seed", calibrate.DEFAULT_SEED)),
            workers=executor_workers(executor),
            max_evaluations=int(calibration.get("max_evaluations") or 220),
            cv=calibration.get("cv_evaluations") is not None,
            cv_evaluations=int(calibration.get("cv_evaluations") or 80),
            d50_runs=int(calibration.get("d50_runs") or calibrate.D50_RUNS),
        )
        _refresh_calibrated_screen(Path(path), executor)
    return result


def _refresh_calibrated_screen(path: Path, executor) -> None:
    """Rerun the study's calibrated screen (if it has one) with the refreshed calibration."""
    from clog.pipeline.screen import run_screen

    with Study.open(path) as study:
        meta = study.get_meta("screen_calibrated")
    if meta is None:
        return
    spec = ScreenSpec.from_meta(meta)
    spec = dataclasses.replace(spec, ca={**spec.ca, **calibrate.calibrated_ca(path)})
    run_screen(path, spec, executor, kind="screen_calibrated")


def executor_workers(executor) -> int | None:
    """Local threads for CA work beside an executor (its worker count, if it has one)."""
    w = getattr(executor, "workers", None)
    return w if isinstance(w, int) and w > 0 else None


TRANSITION_COLUMNS = (
    "model", "variant", "mu", "D50", "D50_low", "D50_high", "width", "bracketed", "runs", "cpu_s",
)  # fmt: skip


def transition_table(table, fits, lines, points, targets, df, cfg) -> pd.DataFrame:
    """One row per model, variant and friction (DEM friction units for both; the CA's row is
    its logistic fit at the line's CA friction, D50 mapped by the study's mapping)."""
    m = cfg.refine.mapping
    rows = []
    for mu_ca in sorted({ln.mu_ca for ln in lines}):
        f = fits.iloc[int(np.argmin(np.abs(fits["mu"].to_numpy() - mu_ca)))]
        g = table[np.isclose(table["mu"], f["mu"])]
        n = g["n_jammed"] + g["n_flowed"] + g["n_timeout"]
        ca_counts = dz.Counts.of(g["D"], g["n_jammed"], n)
        half = 1.959964 * f["D50_se"] if f["ok"] else math.nan
        rows.append(
            {
                "model": "ca", "variant": "", "mu": m.mu(mu_ca), "D50": m.D(f["D50"]),
                "D50_low": m.D(f["D50"] - half), "D50_high": m.D(f["D50"] + half),
                "width": f["width"] * m.D_scale, "bracketed": ca_counts.bracket()[0],
                "runs": int(g["runs"].sum()), "cpu_s": float(g["cpu_s"].sum()),
            }
        )  # fmt: skip
    for line in lines:
        pts = points.of(line)
        counts = line_counts(df, pts, targets)
        state = dz.line_state(dz.posterior(line.prior_D50, counts), counts)
        ids = {p.point_id: targets.get(p.point_id, 0) for p in pts}
        used = df[df["point_id"].map(ids).fillna(0).to_numpy() > df["r"].to_numpy()]
        rows.append(
            {
                "model": "dem", "variant": line.variant, "mu": line.mu_dem, "D50": state.D50,
                "D50_low": state.D50_low, "D50_high": state.D50_high, "width": state.width,
                "bracketed": state.bracketed, "runs": int(len(used)),
                "cpu_s": float(used["cpu_s"].sum()),
            }
        )  # fmt: skip
    return pd.DataFrame(rows, columns=list(TRANSITION_COLUMNS))


def refine_table(df: pd.DataFrame, points: list[RefinePoint], targets: dict) -> pd.DataFrame:
    rows = []
    for p in sorted(points, key=lambda p: (p.variant, p.scene.mu, p.scene.D)):
        g = df[(df["point_id"] == p.point_id) & (df["r"] < targets.get(p.point_id, 0))]
        s = point_table(g.assign(k=0), ["k"]).iloc[0].to_dict() if len(g) else {}
        s.pop("k", None)
        rows.append(
            {
                "variant": p.variant,
                "role": p.role,
                "mu_ca": p.mu_ca,
                "D_ca": p.D_ca,
                "mu_dem": p.scene.mu,
                "D_dem": p.scene.D,
                **s,
            }
        )
    out = pd.DataFrame(rows)
    if "runs" not in out:
        out["runs"] = 0
    out["runs"] = out["runs"].fillna(0).astype(int)
    return out


def format_table(table: pd.DataFrame, transition: pd.DataFrame | None = None) -> str:
    """A fixed-width text table of a refine result (and of its transition lines)."""
    head = (
        f"{'variant':<14} {'role':<6} {'mu':>5} {'D':>6} {'runs':>5} {'P_jam':>6} {'95% CI':>15}"
        f" {'N_out':>14} {'remain':>7} {'CPU s':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in table.itertuples():
        lead = f"{(r.variant or 'base')[:14]:<14} {r.role:<6} {r.mu_dem:5.2f} {r.D_dem:6.3f}"
        if not getattr(r, "runs", 0):
            lines.append(f"{lead}     0")
            continue
        lines.append(
            f"{lead} {r.runs:5d} {r.p_jam:6.3f} [{r.p_jam_low:5.3f}, {r.p_jam_high:5.3f}]"
            f" {r.n_out_mean:7.1f}±{np.nan_to_num(r.n_out_sem):<6.1f}"
            f" {r.remaining_mean:7.1f} {r.cpu_s:8.1f}"
        )
    if transition is not None and len(transition):
        head = (
            f"{'model':<5} {'variant':<14} {'mu':>5} {'D50':>7} {'95% interval':>17}"
            f" {'width':>6} {'bracketed':>9} {'runs':>6} {'CPU s':>8}"
        )
        lines += ["", "transition (transition.csv)", head, "-" * len(head)]
        for r in transition.itertuples():
            lines.append(
                f"{r.model:<5} {(r.variant or 'base')[:14]:<14} {r.mu:5.2f} {r.D50:7.3f}"
                f" [{r.D50_low:6.3f}, {r.D50_high:6.3f}] {r.width:6.3f}"
                f" {'yes' if r.bracketed else 'no':>9} {r.runs:6d} {r.cpu_s:8.1f}"
            )
    return "\n".join(lines)
