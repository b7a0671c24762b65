"""What the report draws, read once from the study: its stages' current results and the tables
the sections share. Nothing here is estimated: the D50s are the rows of ``transition.csv``, the
points' statistics those of the screens' and the refine's results.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd

from clog.pipeline import transition as tr
from clog.pipeline.points import points_table
from clog.pipeline.results import AvalancheResult
from clog.pipeline.store import Study
from clog.pipeline.study_results import StudyResults, load, transition_table

REPRESENTATIVE_MU = 0.6
"""The seed study's representative friction: Figs. 2, 3 and 8 are drawn at it (or the nearest
friction the study has)."""


def representative_mu(mus, target: float = REPRESENTATIVE_MU) -> float | None:
    """The value of ``mus`` nearest ``target`` (the lower of two equally near); None if empty."""
    u = np.unique(np.asarray(list(mus), dtype=float))
    u = u[np.isfinite(u)]
    if u.size == 0:
        return None
    return float(u[int(np.argmin(np.abs(u - target)))])


@dataclasses.dataclass(frozen=True)
class ReportData:
    """A study as the report reads it.

    ``results``: the current stage results (:class:`StudyResults`); ``transition``: the rows
    of ``transition.csv``; ``raw`` and ``cal``: the raw and the calibrated CA screens' point
    tables (with ``point_id``; None where the study has no current one); ``dem``: the refine's
    DEM points (its result's table: base scene and variants; empty without a refine);
    ``curves``: the refine lines' P_jam(D) posteriors; ``realizations``: every stored
    realization; ``points``: every stored point's statistics
    (:func:`clog.pipeline.points.points_table`); ``rep_mu``: the friction Figs. 2, 3 and 8
    draw; ``slices``: the widths Figs. 5-7 draw; ``scene``: the DEM's base scene (at D 4,
    mu 0.5) where the study has a refine."""

    path: Path
    out: Path
    study: Study
    results: StudyResults
    transition: pd.DataFrame
    raw: pd.DataFrame | None
    cal: pd.DataFrame | None
    dem: pd.DataFrame
    curves: pd.DataFrame
    realizations: pd.DataFrame
    points: pd.DataFrame
    rep_mu: float | None
    slices: tuple[float, ...]
    scene: object | None
    avalanches: tuple = ()

    @property
    def has_dem(self) -> bool:
        return len(self.dem) > 0 and int(self.dem["runs"].sum()) > 0

    @property
    def ca(self) -> pd.DataFrame | None:
        """The CA the report draws as *the* CA: the calibrated one where the study has a
        current calibrated screen, else the raw one."""
        return self.cal if self.cal is not None else self.raw

    @property
    def ca_name(self) -> str:
        return "calibrated CA" if self.cal is not None else "raw CA (uncalibrated)"

    def dem_base(self) -> pd.DataFrame:
        """The DEM points of the base scene (no variant) that have realizations."""
        d = self.dem
        return d[(d["variant"] == "") & (d["runs"] > 0)] if len(d) else d

    def rows(self, model: str, variant: str = "") -> pd.DataFrame:
        """The ``transition.csv`` rows of ``model`` ("ca_raw", "ca_calibrated", "dem")."""
        t = self.transition
        return t[(t["model"] == model) & (t["variant"] == variant)].sort_values("mu")

    def row(self, model: str, mu: float, variant: str = "") -> dict | None:
        """The ``transition.csv`` row of ``model`` at friction ``mu``, if any."""
        t = self.rows(model, variant)
        hit = t[np.isclose(t["mu"].to_numpy(float), float(mu), rtol=0, atol=1e-9)]
        return hit.iloc[0].to_dict() if len(hit) else None

    def ca_mu(self, mu: float) -> float | None:
        """The CA grid's friction nearest ``mu``."""
        ca = self.ca
        return representative_mu(ca["mu"], mu) if ca is not None else None

    def dem_mus(self) -> list[float]:
        return sorted({float(m) for m in self.dem_base()["mu"]})


def _frame(columns) -> pd.DataFrame | None:
    return None if columns is None else pd.DataFrame(dict(columns))


def load_data(path: Path, out: Path, study: Study) -> ReportData:
    """The :class:`ReportData` of the open ``study`` at ``path``, for a report in ``out``."""
    results = load(study)
    raw = _frame(results.screen.table) if results.screen is not None else None
    cal = _frame(results.calibrated.table) if results.calibrated is not None else None
    ref = results.refine
    dem = ref.points if ref is not None else pd.DataFrame(
        columns=["variant", "role", "mu", "D", "point_id", "runs", "n_unstable"]
    )  # fmt: skip
    curves = ref.curves if ref is not None else pd.DataFrame(
        columns=["variant", "mu", "D", "p_jam", "p_jam_low", "p_jam_high", "slice"]
    )  # fmt: skip
    df = study.realizations()
    base = dem[(dem["variant"] == "") & (dem["runs"] > 0)] if len(dem) else dem
    if len(base):
        rep = representative_mu(base["mu"])
    else:
        ca = cal if cal is not None else raw
        rep = representative_mu(ca["mu"]) if ca is not None else None
    slices = tuple(float(d) for d in (ref.config.get("slice_D", ()) if ref is not None else ()))
    scene = None
    if ref is not None:
        from clog.pipeline.models import get_model

        try:
            scene = get_model("dem").params(D=4.0, mu=0.5, **{**ref.dem, **_silo_dem(ref.silo)})
        except (TypeError, ValueError):
            scene = None
    av = tuple(r for r in (study.result(n, AvalancheResult) for n in study.result_names()
                           if n.startswith("avalanche")) if r is not None)  # fmt: skip
    return ReportData(
        path=path, out=out, study=study, results=results,
        transition=transition_table(results), raw=raw, cal=cal, dem=dem, curves=curves,
        realizations=df, points=points_table(df, study.points()) if len(df) else pd.DataFrame(),
        rep_mu=rep, slices=slices, scene=scene, avalanches=av,
    )  # fmt: skip


def _silo_dem(silo: dict) -> dict:
    return {k: silo[k] for k in ("n_grains", "wall_angle_deg", "wall_height") if k in silo}


def finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


MODEL_LABELS = tr.MODEL_NAMES
