"""The summary a reader sees first: D50(mu) of the DEM, the calibrated CA and the raw CA
straight from ``transition.csv``, whether the calibration converged, how many runs the
thinnest DEM points have, and each friction's D50 half-width against the DEM CPU seconds it
cost, round by round."""

from __future__ import annotations

import math

import pandas as pd

from clog.pipeline.report import plots
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    Section,
    caption,
    ci,
    cpu,
    mus_text,
    num,
    panels,
    save_fig,
    table,
    write_csv,
)

THIN_RUNS = 10
"""A DEM point with fewer classified realizations than this is *thin*."""


def d50_table(data: ReportData) -> pd.DataFrame:
    """One row per friction of the DEM's base lines (without a DEM: of the CA's rows): each
    model's D50 with its 95 % interval, the DEM's runs and CPU s and whether its target was
    met, all of them values of ``transition.csv``."""
    dem = data.rows("dem")
    mus = dem["mu"].to_numpy(float) if len(dem) else data.rows(
        "ca_calibrated" if data.cal is not None else "ca_raw")["mu"].to_numpy(float)  # fmt: skip
    rows = []
    for mu in mus:
        r = {"mu": f"{mu:g}"}
        for model, name in (("dem", "DEM"), ("ca_calibrated", "calibrated CA"),
                            ("ca_raw", "raw CA")):  # fmt: skip
            x = data.row(model, mu)
            r[f"{name} D50 [95 %]"] = ci(x["D50"], x["D50_low"], x["D50_high"]) if x else "-"
        x = data.row("dem", mu)
        if x is not None:
            r["DEM runs"] = int(x["runs"])
            r["DEM CPU s"] = cpu(x["cpu_s"])
            r["DEM bracketed"] = "yes" if x["bracketed"] else "no"
            r["DEM target met"] = "yes" if x["target_met"] is True else "no"
        rows.append(r)
    return pd.DataFrame(rows)


def thinnest(data: ReportData) -> dict:
    """The DEM base points' fewest classified realizations, and how many have fewer than
    :data:`THIN_RUNS` of the points that have any."""
    d = data.dem_base()
    if d.empty:
        return {"points": 0, "min": 0, "thin": 0}
    n = (d["runs"] - d["n_unstable"].fillna(0)).to_numpy(int)
    return {"points": int(n.size), "min": int(n.min()), "thin": int((n < THIN_RUNS).sum())}


def summary(data: ReportData) -> Section:
    res = data.results
    out = data.out
    cal = res.calibration
    ref = res.refine
    target = float(ref.config.get("target_d50", math.nan)) if ref is not None else math.nan
    dem_rows = data.rows("dem")
    open_mus = [float(m) for m, met in zip(dem_rows["mu"], dem_rows["target_met"], strict=True)
                if met is not True]  # fmt: skip
    fig, axes = panels(2, height=3.7)
    plots.d50_vs_mu(data.transition, ax=axes[0])
    if ref is not None and len(ref.history):
        plots.refine_progress(ref.history, target, ax=axes[1])
    else:
        from clog.pipeline.report.page import no_data

        no_data(axes[1], "no DEM refine yet:\nrun clog refine")
    path = save_fig(fig, out / "summary.png")
    d50 = d50_table(data)
    csv = write_csv(out / "transition.csv", data.transition)
    hist_csv = write_csv(out / "refine_history.csv", ref.history) if ref is not None else None
    cv = cal.cv if cal is not None else None
    cv_rms, cv_n = math.nan, 0
    if cv is not None and len(cv):
        from clog.pipeline.crossval import cv_summary

        s = cv_summary(cv)
        cv_rms, cv_n = s["rms_cal"], s["n"]
    text = caption(
        "summary",
        has_dem=data.has_dem, dem_mus=mus_text(data.dem_mus()),
        calibrated=data.cal is not None, calibration=cal is not None,
        converged=bool(cal.fit.converged) if cal is not None else False,
        evaluations=cal.fit.evaluations if cal is not None else 0,
        max_evaluations=cal.fit.max_evaluations if cal is not None else 0,
        fitted_runs=cal.fit.n_realizations if cal is not None else 0,
        cv_rms=num(cv_rms), has_cv=math.isfinite(cv_rms), cv_n=cv_n,
        dem_note=res.calibration_dem_note(),
        notes=[v for k, v in sorted(res.notes.items())],
        thin=thinnest(data), thin_runs=THIN_RUNS,
        stopped_by=ref.stopped_by if ref is not None else "", rounds=ref.rounds if ref else 0,
        target=f"{target:g}", open_mus=mus_text(open_mus), n_open=len(open_mus),
    )  # fmt: skip
    tables = [table("D50 against friction (transition.csv)", d50, csv, "summary-d50")]
    if hist_csv is not None:
        tables.append(table("", None, hist_csv))
    return Section("Summary", "summary", text, path, tables)
