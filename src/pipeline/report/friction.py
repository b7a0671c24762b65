"""Figs. 5-7: mean grains out, P_jam and grains remaining against friction at fixed widths, the
CA (calibrated, the raw CA faded) beside the DEM: its measured slice points and, for P_jam, each
friction's line posterior from all that friction's runs (with its band)."""

from __future__ import annotations

import numpy as np

from clog.pipeline import figures
from clog.pipeline.report import plots
from clog.pipeline.report.curves import ca_tables, n_grains
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    NO_DEM,
    Section,
    caption,
    fig_ref,
    mus_text,
    no_data,
    panels,
    save_fig,
)

DEFAULT_WIDTHS = (3.0, 3.5, 4.0)
"""The widths drawn where the refine has no slices: the seed study's."""


def widths(data: ReportData) -> tuple[list[float], list[float]]:
    """(DEM widths, CA widths): the refine's slice widths (or :data:`DEFAULT_WIDTHS`), and the
    CA grid's widths nearest them."""
    dem = list(data.slices) or list(DEFAULT_WIDTHS)
    ca_D = np.unique(data.ca["D"].to_numpy(float))
    ca = sorted({float(ca_D[np.argmin(np.abs(ca_D - d))]) for d in dem})
    return dem, ca


def _vs_mu(data: ReportData, name: str, y: str):
    dem_D, ca_D = widths(data)
    fig, axes = panels(2, height=3.8, sharex=True, sharey=True)
    N = n_grains(data)
    y_max = None if y == "p_jam" else N
    plots.model_curves(ca_tables(data), "mu", y, {"D": ca_D}, ax=axes[0], y_max=y_max,
                       title="CA, D = " + mus_text(ca_D))  # fmt: skip
    if data.has_dem:
        curves = data.curves[data.curves["variant"] == ""] if y == "p_jam" else None
        plots.dem_points(data.dem_base(), "mu", y, {"D": dem_D}, ax=axes[1], y_max=y_max,
                         curves=curves)  # fmt: skip
        plots.set_title(axes[1], "DEM, D = " + mus_text(dem_D), fontsize=10)
    else:
        no_data(axes[1])
        plots.set_title(axes[1], "DEM")
    if y == "remaining_mean":
        t_rem = getattr(data.scene, "t_remaining", None)
        for ax, model in zip(axes, ("ca", "dem"), strict=True):
            plots.set_title(ax, f"{ax.get_title()}: {figures.remaining_definition(model, t_rem)}",
                            fontsize=9)  # fmt: skip
    path = save_fig(fig, data.out / f"{name}.png")
    measured = {}
    if data.has_dem:
        d = data.dem_base()
        for D in dem_D:
            g = d[np.isclose(d["D"].to_numpy(float), D)]
            measured[f"{D:g}"] = (len(g), int(g["runs"].min()) if len(g) else 0)
    return path, {"dem_D": mus_text(dem_D), "ca_D": mus_text(ca_D), "N": N,
                  "has_dem": data.has_dem, "calibrated": data.cal is not None,
                  "slices": bool(data.slices), "no_dem": NO_DEM, "measured": measured,
                  "dem_mus": mus_text(data.dem_mus())}  # fmt: skip


def nout_vs_mu(data: ReportData) -> Section:
    path, ctx = _vs_mu(data, "nout_vs_mu", "n_out_mean")
    title = f"Mean grains out against friction at fixed D ({fig_ref(5)})"
    return Section(title, "nout_vs_mu", caption("vs_mu", what="nout", **ctx), path)


def pjam_vs_mu(data: ReportData) -> Section:
    path, ctx = _vs_mu(data, "pjam_vs_mu", "p_jam")
    title = f"P_jam against friction at fixed D ({fig_ref(6)})"
    return Section(title, "pjam_vs_mu", caption("vs_mu", what="pjam", **ctx), path)


def remaining_vs_mu(data: ReportData) -> Section:
    path, ctx = _vs_mu(data, "remaining_vs_mu", "remaining_mean")
    t_rem = getattr(data.scene, "t_remaining", None)
    ctx.update(ca_def=figures.remaining_definition("ca"),
               dem_def=figures.remaining_definition("dem", t_rem))  # fmt: skip
    title = f"Grains remaining against friction ({fig_ref(7)})"
    return Section(title, "remaining_vs_mu", caption("vs_mu", what="remaining", **ctx), path)
