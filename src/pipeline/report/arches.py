"""Fig. 8: jammed outlets, the arch and the contact forces: a jammed realization of each model,
re-run exactly from its stored seed, at the same orifice width and friction where both have
one, drawn on the same scale."""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd

from clog.outcomes import JAMMED
from clog.pipeline import figures
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    NO_DEM,
    Section,
    caption,
    fig_ref,
    no_data,
    page_size,
    save_fig,
)
from clog.pipeline.store import Study

VIEW_HALF = 7.0
"""The view reaches this far (d) beyond each orifice end, from 2.5 d below the orifice to
12 d above it: the arch and the grains that press on it."""


def rerun_realization(study: Study, point_id: int, seed: int, r: int, **run_kw):
    """Re-run the stored realization (point, seed, r) exactly, returning (params, result).

    Parameters are rebuilt from the point's stored JSON; the seed state is
    ``realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]``.
    """
    from clog.pipeline.models import get_model
    from clog.rng import realization_seeds, seeding_key

    pts = study.points()
    row = pts[pts["point_id"] == point_id].iloc[0]
    model = row["model"]
    params = get_model(model).params(**json.loads(row["params"]))
    state = realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]
    if model == "dem":
        from clog import dem

        return params, dem.run_realization(params, state, **run_kw)
    from clog import ca

    return params, ca.run_realization(params, state, **run_kw)


def pick_jammed(df: pd.DataFrame, point_ids, D: float | None = None):
    """A jammed realization of ``point_ids``: at the width nearest ``D`` (default: the widest),
    the largest arch, then the first seed and r; None if none jammed."""
    d = df[df["point_id"].isin(list(point_ids)) & (df["outcome"] == JAMMED)]
    if d.empty:
        return None
    key = -d["D"] if D is None else (d["D"] - D).abs()
    d = d.assign(_k=key.to_numpy()).sort_values(["_k", "arch_size", "seed", "r"],
                                                 ascending=[True, False, True, True])  # fmt: skip
    return d.iloc[0]


def _panel(data: ReportData, model: str, row, ax, view) -> dict:
    kw = {"snapshot": True} if model == "dem" else {"record": True}
    t0 = time.thread_time()
    _, res = rerun_realization(data.study, int(row["point_id"]), int(row["seed"]),
                               int(row["r"]), **kw)  # fmt: skip
    cpu_s = time.thread_time() - t0
    where = f"D = {row['D']:g}, mu = {row['mu']:g}, seed {row['seed']}, r {row['r']}"
    if model == "dem":
        from clog.pipeline.show import dem_snap

        snap = dem_snap(res.snapshot)
        arch = np.asarray(res.arch, int)
        figures.grains(snap, arch, ax=ax, title=f"DEM: {where}", xlim=view[0], ylim=view[1])
        n_left, n_arch = int(snap["alive"].sum()), int(arch.size)
    else:
        from clog import ca

        ca.plot_state(res, ax=ax, xlim=view[0], ylim=view[1])
        figures.set_title(ax, f"CA: {where}")
        n_left, n_arch = int(res.remaining), int(res.arch_size)
    return {"where": where, "cpu": f"{cpu_s:.3g}", "same": int(res.n_out) == int(row["n_out"]),
            "n_out": int(row["n_out"]), "left": n_left, "arch": n_arch}  # fmt: skip


def arches(data: ReportData) -> Section:
    title = f"Jammed outlets: the arch and the contact forces ({fig_ref(8)})"
    df = data.realizations
    dem_row = None
    if data.has_dem:
        base = data.dem_base()
        at = base[np.isclose(base["mu"].to_numpy(float), data.rep_mu)]
        dem_row = pick_jammed(df, at["point_id"])
        if dem_row is None:
            dem_row = pick_jammed(df, base["point_id"])
    mu_ca = data.ca_mu(data.rep_mu if dem_row is None else float(dem_row["mu"]))
    ca_at = data.ca[np.isclose(data.ca["mu"].to_numpy(float), mu_ca)]
    ca_row = pick_jammed(df, ca_at["point_id"], None if dem_row is None else float(dem_row["D"]))
    if ca_row is None:
        ca_row = pick_jammed(df, data.ca["point_id"])
    Ds = [float(r["D"]) for r in (ca_row, dem_row) if r is not None]
    half = max(Ds, default=4.0) / 2 + VIEW_HALF
    view = ((-half, half), (-2.5, 12.0))
    fig, axes = figures.plt.subplots(1, 2, figsize=page_size(10, 4.8), constrained_layout=True)
    info = {}
    for ax, model, row in ((axes[0], "ca", ca_row), (axes[1], "dem", dem_row)):
        if row is None:
            no_data(ax, NO_DEM if model == "dem" and not data.has_dem else
                    f"no {model.upper()} realization jammed")  # fmt: skip
            continue
        try:
            info[model] = _panel(data, model, row, ax, view)
        except (TypeError, ValueError) as exc:  # parameters stored by another code version
            no_data(ax, f"{model.upper()}: cannot re-run")
            info[model] = {"error": str(exc).splitlines()[0], "where": ""}
    if all(m in info and "error" not in info[m] for m in ("ca", "dem")):
        figures.shared_limits(*axes)
    path = save_fig(fig, data.out / "arch.png")
    text = caption("arches", info=info, ca_name=data.ca_name, has_dem=data.has_dem,
                   no_dem=NO_DEM, half=f"{VIEW_HALF:g}")  # fmt: skip
    return Section(title, "arch", text, path)
