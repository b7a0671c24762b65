"""``clog refine``: adaptive DEM runs in the CA map's transition band.

Allocation is in deterministic rounds. Every point starts with ``min_runs`` realizations; after
each round, a point whose Wilson 95 % half-width h (computed from realizations ``r < n``) still
exceeds the target gets ``n' = min(max_runs, max(n + 4, min(2 n, ceil(n (h / target)^2))))``.
Because each round's decision depends only on stored realizations with known indices, an
interrupted refine that is rerun replays the same rounds and ends with the same table as one
that never stopped. Only the wall-clock budget can cut a refine short; rerunning continues it.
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
from clog.pipeline.config import Silo, StudyConfig
from clog.pipeline.errors import ClogError
from clog.pipeline.identity import check_comparable
from clog.pipeline.models import get_model, params_dict
from clog.pipeline.screen import ScreenSpec
from clog.pipeline.stats import from_sums, point_table, wilson
from clog.pipeline.store import Study, write_atomic
from clog.pipeline.sweep import Task, execute
from clog.pipeline.transition import choose_points, fit_map


@dataclasses.dataclass(frozen=True)
class RefinePoint:
    point_id: int
    variant: str
    mu_ca: float
    D_ca: float
    scene: object


def next_target(n: int, k: int, n_ok: int, target: float, max_runs: int) -> int:
    """Realizations a point should have after the next round (see module docstring)."""
    lo, hi = wilson(k, n_ok)
    h = (hi - lo) / 2
    if h <= target or n >= max_runs:
        return n
    need = math.ceil(n * (h / target) ** 2)
    return min(max_runs, max(n + 4, min(2 * n, need)))


def ca_table(study: Study, silo: Silo | None = None) -> pd.DataFrame:
    """The CA map the refine starts from: the study's latest screen, its own points only.

    Its realizations are those of this code (this physics fingerprint) at exactly the screen's
    parameters, never pooled with other screens of the study. With ``silo``, a screen whose
    shared physics differs from it is refused (:func:`identity.check_comparable`).
    """
    meta = study.get_meta("screen")
    if meta is None:
        raise ClogError(f"study {str(study.path)!r} has no CA screen; run clog screen first")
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


def plan_points(study: Study, cfg: StudyConfig) -> tuple[list[RefinePoint], pd.DataFrame]:
    table = ca_table(study, cfg.silo)
    chosen = choose_points(table, cfg.refine.mu, cfg.refine.points)
    model = get_model("dem")
    mapping = cfg.refine.mapping
    out = []
    for variant in [None, *cfg.variants]:
        name = variant.name if variant else ""
        for row in chosen.itertuples():
            kw = {**cfg.dem_params(variant), "D": mapping.D(row.D_ca), "mu": mapping.mu(row.mu_ca)}
            try:
                scene = model.params(**kw)
            except (TypeError, ValueError) as exc:
                where = f"variant {name!r}: " if name else ""
                raise ClogError(where + str(exc).splitlines()[0]) from None
            pid = study.point_id("dem", params_dict(scene), name)
            out.append(RefinePoint(pid, name, float(row.mu_ca), float(row.D_ca), scene))
    return out, table


def _counts(study: Study, seed: int) -> pd.DataFrame:
    df = study.realizations("dem")
    return df[df["seed"] == seed]


def run_refine(
    path: Path,
    cfg: StudyConfig,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
) -> pd.DataFrame:
    """Run (or resume) the refinement of the study at ``path``; return and save its table."""
    rc = cfg.refine
    model = get_model("dem")
    t_end = time.monotonic() + rc.budget
    with Study.open(path) as study:
        points, table = plan_points(study, cfg)
        fits = fit_map(table)
        study.set_meta(
            "refine",
            {
                "mapping": rc.mapping.as_dict(),
                "fits": fits.to_dict("records"),
                "points": [
                    {
                        "point_id": p.point_id,
                        "variant": p.variant,
                        "mu_ca": p.mu_ca,
                        "D_ca": p.D_ca,
                        "D_dem": p.scene.D,
                        "mu_dem": p.scene.mu,
                    }
                    for p in points
                ],
                "config": {k: v for k, v in dataclasses.asdict(rc).items() if k != "mapping"},
                "dem": cfg.dem,
                "silo": dataclasses.asdict(cfg.silo),
                "fingerprint": fingerprint("dem"),
            },
        )
        for variant in {p.variant for p in points}:
            model.warm(next(p.scene for p in points if p.variant == variant))
        targets = {p.point_id: rc.min_runs for p in points}
        bar = None
        budget_hit = False
        while True:
            df = _counts(study, rc.seed)
            done = {pid: set(g["r"]) for pid, g in df.groupby("point_id")}
            tasks = [
                Task(model, p.point_id, p.scene, rc.seed, (r,))
                for p in points
                for r in range(targets[p.point_id])
                if r not in done.get(p.point_id, ())
            ]
            total = sum(targets.values())
            if progress is not None:
                if bar is None:
                    bar = progress(total, total - len(tasks))
                else:
                    bar.total = total
            if tasks:

                cut = []

                def timed(ts=tasks, cut=cut):
                    for t in ts:
                        if time.monotonic() >= t_end:
                            cut.append(t)
                            return
                        yield t

                execute(study, timed(), executor, bar)
                if cut:  # the budget ran out before this round's last task was started
                    budget_hit = True
                    break
                continue
            new = {}
            for p in points:
                g = df[(df["point_id"] == p.point_id) & (df["r"] < targets[p.point_id])]
                oc = g["outcome"].to_numpy()
                ok = oc != UNSTABLE
                new[p.point_id] = next_target(
                    targets[p.point_id],
                    int((oc == JAMMED).sum()),
                    int(ok.sum()),
                    rc.target_ci,
                    rc.max_runs,
                )
            if new == targets:
                break
            targets = new
        result = refine_table(study, points, targets, rc.seed)
    result.attrs["budget_hit"] = budget_hit
    write_atomic(
        Path(path) / "refine.csv", lambda tmp: result.to_csv(tmp, index=False, float_format="%.6g")
    )
    write_atomic(Path(path) / "refine.parquet", lambda tmp: result.to_parquet(tmp, index=False))
    return result


def refine_table(study: Study, points: list[RefinePoint], targets: dict, seed: int) -> pd.DataFrame:
    df = _counts(study, seed)
    rows = []
    for p in points:
        g = df[(df["point_id"] == p.point_id) & (df["r"] < targets[p.point_id])]
        s = point_table(g.assign(k=0), ["k"]).iloc[0].to_dict() if len(g) else {}
        s.pop("k", None)
        rows.append(
            {
                "variant": p.variant,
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


def format_table(table: pd.DataFrame) -> str:
    """A fixed-width text table of a refine result."""
    head = (
        f"{'variant':<14} {'mu':>5} {'D':>6} {'runs':>5} {'P_jam':>6} {'95% CI':>15}"
        f" {'N_out':>14} {'remain':>7} {'CPU s':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in table.itertuples():
        if not getattr(r, "runs", 0):
            lines.append(f"{r.variant or 'base':<14} {r.mu_dem:5.2f} {r.D_dem:6.2f}     0")
            continue
        lines.append(
            f"{(r.variant or 'base')[:14]:<14} {r.mu_dem:5.2f} {r.D_dem:6.2f} {r.runs:5d}"
            f" {r.p_jam:6.3f} [{r.p_jam_low:5.3f}, {r.p_jam_high:5.3f}]"
            f" {r.n_out_mean:7.1f}±{np.nan_to_num(r.n_out_sem):<6.1f}"
            f" {r.remaining_mean:7.1f} {r.cpu_s:8.1f}"
        )
    return "\n".join(lines)
