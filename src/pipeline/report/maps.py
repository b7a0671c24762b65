"""The maps: each CA's P_jam(D, mu) with the D50(mu) lines of ``transition.csv`` over it, and
the DEM's fitted P_jam(D, mu) beside the CA's on one range and one colour scale."""

from __future__ import annotations

import numpy as np
import pandas as pd

from clog.pipeline import figures
from clog.pipeline import transition as tr
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    NO_DEM,
    Section,
    caption,
    cpu,
    mus_text,
    no_data,
    panels,
    save_fig,
    table,
    write_csv,
)

LINE_NAMES = {"ca_raw": "raw CA D50", "ca_calibrated": "calibrated CA D50", "dem": "DEM D50"}


def _lines(data: ReportData, models) -> dict:
    out = {}
    for m in models:
        t = data.rows(m)
        t = t[np.isfinite(t["D50"].to_numpy(float))]
        if len(t):
            out[LINE_NAMES[m]] = t[["mu", "D50", "D50_low", "D50_high"]]
    return out


def transition_maps(data: ReportData) -> Section:
    maps = [(k, t) for k, t in (("ca_calibrated", data.cal), ("ca_raw", data.raw))
            if t is not None]  # fmt: skip
    fig, axes = panels(len(maps), height=3.9, width=4.8 * len(maps))
    for ax, (model, t) in zip(axes, maps, strict=True):
        name = tr.MODEL_NAMES[model]
        figures.pjam_heatmap(
            t,
            ax=ax,
            d50=_lines(data, [model, "dem"]),
            title=f"{name}: P_jam(D, mu), {int(t['runs'].sum())} realizations",
        )
    path = save_fig(fig, data.out / "transition.png")
    drawn = data.transition[data.transition["variant"] == ""]
    csv = write_csv(data.out / "d50_lines.csv", drawn)
    text = caption(
        "maps", calibrated=data.cal is not None, has_dem=data.has_dem, no_dem=NO_DEM,
        runs={tr.MODEL_NAMES[m]: (int(t["runs"].sum()), cpu(t["cpu_s"].sum())) for m, t in maps},
        dem_mus=mus_text(data.dem_mus()),
    )  # fmt: skip
    return Section("The transition line D50(mu) on the CA maps", "transition", text, path,
                   [table("", None, csv)])  # fmt: skip


def _step(values, default: float) -> float:
    u = np.unique(np.asarray(values, float))
    return float(np.median(np.diff(u))) if u.size > 1 else default


def dem_map(data: ReportData) -> Section:
    """The DEM's fitted P_jam(D, mu) beside the CA's map, on one range and colour scale."""
    title = "DEM map: the DEM's fitted P_jam(D, mu) beside the CA's"
    if not data.has_dem:
        return Section(title, "dem_map", [f"DEM: {NO_DEM}: run clog refine."])
    ca, dem = data.ca, data.dem_base()
    lines = data.rows("dem")
    xs = np.concatenate(
        [
            ca["D"].to_numpy(float),
            dem["D"].to_numpy(float),
            lines["D50_low"].to_numpy(float),
            lines["D50_high"].to_numpy(float),
        ]
    )
    ys = np.concatenate([ca["mu"].to_numpy(float), dem["mu"].to_numpy(float)])
    pad_x, pad_y = 0.5 * _step(ca["D"], 0.25), 0.5 * _step(ca["mu"], 0.05)
    D_range = (float(np.nanmin(xs) - pad_x), float(np.nanmax(xs) + pad_x))
    mu_range = (float(np.nanmin(ys) - pad_y), float(np.nanmax(ys) + pad_y))
    fig, axes = panels(2, height=3.9, width=10.0)
    figures.pjam_heatmap(ca, ax=axes[0], title=f"{data.ca_name}: P_jam(D, mu)")
    points = dem.assign(p_jam=dem["p_jam"].astype(float))
    if len(lines):
        figures.dem_map(lines, points, D_range, mu_range, ax=axes[1],
                        title="DEM: fitted P_jam(D, mu) and its measured points")  # fmt: skip
    else:
        no_data(axes[1], "no DEM line yet")
    for ax in axes:
        ax.set_xlim(*D_range)
        ax.set_ylim(*mu_range)
    path = save_fig(fig, data.out / "dem_map.png")
    csv = write_csv(data.out / "dem_map.csv", lines)
    text = caption("dem_map", ca_name=data.ca_name, n_lines=len(lines),
                   mus=mus_text(lines["mu"]), lo=f"{lines['mu'].min():g}",
                   hi=f"{lines['mu'].max():g}", points=len(dem), runs=int(dem["runs"].sum()),
                   cpu=cpu(dem["cpu_s"].sum()))  # fmt: skip
    return Section(title, "dem_map", text, path, [table("", pd.DataFrame(), csv)])
