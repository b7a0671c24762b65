"""How well each CA predicts the DEM, at the same (D, mu): P_jam at every DEM point and D50 at
every DEM friction, for the calibrated CA and the raw CA (:mod:`clog.pipeline.compare`)."""

from __future__ import annotations

import math

import numpy as np

from clog.pipeline import compare, figures
from clog.pipeline.report import plots
from clog.pipeline.report.curves import ca_tables
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    NO_DEM,
    Section,
    caption,
    num,
    page_size,
    pm,
    save_fig,
    table,
    write_csv,
)

COLUMNS = 3
"""Panels per row of the per-friction figure."""
TITLE = "How well the calibrated and the raw CA predict the DEM"


def comparisons(data: ReportData) -> dict:
    """Each current CA's :func:`clog.pipeline.compare.pjam_comparison` at the DEM's base
    points."""
    dem = data.dem_base()
    return {name: compare.pjam_comparison(t, dem) for name, t in ca_tables(data).items()}


def _per_friction(data: ReportData):
    mus = data.dem_mus()
    rows = math.ceil(len(mus) / COLUMNS)
    fig, axes = figures.plt.subplots(
        rows,
        COLUMNS,
        figsize=page_size(10, 2.9 * rows + 0.4),
        constrained_layout=True,
        squeeze=False,
        sharey=True,
    )
    curves = data.curves[data.curves["variant"] == ""]
    for ax, mu in zip(axes.ravel(), mus, strict=False):
        mu_ca = data.ca_mu(mu)
        plots.model_curves(ca_tables(data), "D", "p_jam", {"mu": [mu_ca]}, ax=ax)
        plots.dem_points(data.dem_base(), "D", "p_jam", {"mu": [mu]}, ax=ax, curves=curves)
        d = data.dem_base()
        d = d[np.isclose(d["mu"].to_numpy(float), mu)]
        ax.set_xlim(float(d["D"].min()) - 0.5, float(d["D"].max()) + 0.5)
        plots.set_title(ax, f"mu = {mu:g} (CA: {mu_ca:g})", fontsize=10)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    for ax in axes.ravel()[len(mus) :]:
        ax.axis("off")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    names = [lab.split(",")[0] for lab in labels]
    keep = {n: h for n, h in zip(names, handles, strict=True)}
    plots.legend(axes.ravel()[0], list(keep.values()), list(keep), fontsize=7, loc="lower left")
    return save_fig(fig, data.out / "comparison.png")


def comparison(data: ReportData) -> Section:
    if not data.has_dem:
        return Section(TITLE, "ca_vs_dem", [f"{NO_DEM}: run clog refine."])
    comps = comparisons(data)
    path = _per_friction(data)
    fig, axes = figures.plt.subplots(1, 1, figsize=page_size(7.2, 3.8), constrained_layout=True,
                                     squeeze=False)  # fmt: skip
    plots.residuals(comps, ax=axes[0, 0])
    res_path = save_fig(fig, data.out / "residuals.png")
    tables = []
    diffs = {}
    for name, c in comps.items():
        tables.append(table("", None, write_csv(data.out / f"pjam_comparison_{name}.csv", c)))
        diffs[name] = compare.d50_differences(data.transition, name)
    if diffs:
        first = next(iter(diffs.values()))
        disp = {"mu": first["mu"].map("{:g}".format), "DEM D50": first["D50_dem"].map(num)}
        for name, d in diffs.items():
            label = plots.STYLE[name]["label"]
            disp[f"{label} D50"] = d["D50_ca"].map(num)
            disp[f"{label} - DEM ± 95 %"] = [
                pm(a, b) for a, b in zip(d["dD50"], d["dD50_half"], strict=True)
            ]
        import pandas as pd

        both = pd.concat([d.assign(model=k) for k, d in diffs.items()], ignore_index=True)
        tables.insert(
            0,
            table(
                "D50 per DEM friction, CA - DEM (transition.csv)",
                pd.DataFrame(disp),
                write_csv(data.out / "d50_differences.csv", both),
                "d50-differences",
            ),
        )
    rms = {plots.STYLE[k]["label"]: num(compare.rms_inside(c)) for k, c in comps.items()}
    inside = {plots.STYLE[k]["label"]: int(compare.inside_open(c["p_dem"]).sum())
              for k, c in comps.items()}  # fmt: skip
    text = caption("comparison", rms=rms, inside=inside, calibrated=data.cal is not None,
                   mus=", ".join(f"{m:g}" for m in data.dem_mus()))  # fmt: skip
    more = [(caption("residuals")[0], res_path)]
    return Section(TITLE, "ca_vs_dem", text, path, tables, more)
