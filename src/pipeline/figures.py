"""Figures of a study. Each plot function takes ``ax=None`` (a new figure when absent) and returns
the axes; :func:`save` writes a figure atomically.

Intervals are 95 %: Wilson score intervals for P_jam, the posterior's quantiles for D50. "Seed
study Fig. N" is figure N of the study this toolkit reproduces: Huisman and Mejía, "Clogging in
Granular Flow through a Bottleneck" (2025). The report's own curves are in
:mod:`clog.pipeline.report.plots`.

This module holds the P_jam maps and the error against run time, and re-exports the rest, so
that every figure is importable from here: the pictures of a silo, its states and the workflow
(:mod:`pipeline.scene_figures`), and the shared helpers
(:mod:`pipeline.figure_style`: axes, saving, titles wrapped to their axes, legends whose
swatches can be seen).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from clog.pipeline.figure_style import (
    MARKERS,
    fixed_axes,
    legend,
    new_axes,
    nonneg,
    plt,
    round_floats,
    save,
    set_title,
    set_xlabel,
    set_ylabel,
    short,
)
from clog.pipeline.stats import logistic

if TYPE_CHECKING:  # the frames come from the callers (a screen's map needs no pandas)
    import pandas as pd


HALF_LINE_MIN_RUNS = 10
"""The P_jam = 0.5 contour of :func:`pjam_heatmap` is drawn when the points' median number of
runs is at least this: below it each estimate is a handful of outcomes and the contour traces
their noise (at one run per point, the edge of every cell that jammed)."""


LONE_HALF_WIDTH = {"D": 0.125, "mu": 0.025}
"""Half the width of the map's cell along an axis that holds one value (half the default
screen's steps); two values or more make their cells meet half-way between the values."""


def cell_edges(centres, lone: float) -> np.ndarray:
    """Cell edges for sorted cell centres c: the midpoints between neighbours, and the end cells
    as wide as their neighbour's half (as pcolormesh's ``shading="nearest"``); one centre gets
    the half-width ``lone`` each side."""
    c = np.asarray(centres, dtype=float)
    if c.size == 1:
        return np.array([c[0] - lone, c[0] + lone])
    half = np.diff(c) / 2
    return np.concatenate([[c[0] - half[0]], c[:-1] + half, [c[-1] + half[-1]]])


def grid_of(D, mu, value) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct D and mu (ascending) and ``z[j, i]``, the mean of the non-NaN ``value`` at
    (mu_j, D_i): NaN where there is none. A width or friction whose points all lack an
    estimate keeps its cells (as ``pivot_table(index="mu", columns="D", dropna=False)``)."""
    D, mu = np.asarray(D, dtype=float), np.asarray(mu, dtype=float)
    value = np.asarray(value, dtype=float)
    Ds, iD = np.unique(D, return_inverse=True)
    mus, imu = np.unique(mu, return_inverse=True)
    cell = imu.reshape(-1) * Ds.size + iD.reshape(-1)
    ok = ~np.isnan(value)
    total = np.bincount(cell[ok], weights=value[ok], minlength=Ds.size * mus.size)
    count = np.bincount(cell[ok], minlength=Ds.size * mus.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(count > 0, total / count, np.nan)
    return Ds, mus, z.reshape(mus.size, Ds.size)


def pjam_heatmap(table, ax=None, title: str | None = None, d50=None):
    """P_jam(D, mu) as a colour map with the P_jam = 0.5 contour (where the table's ``runs``,
    if it has them, are :data:`HALF_LINE_MIN_RUNS` or more at the median point).

    The map is an image (``pcolorfast``: one raster for an evenly spaced grid, a rectilinear
    one otherwise) on the cells of :func:`cell_edges`, not a mesh of quadrilaterals: the
    192,001 cells of a fine screen draw in about 0.4x a mesh's time.

    ``table`` has columns D, mu, p_jam (one row per grid point): a DataFrame or a mapping of
    arrays (:func:`grid_of` lays them out). ``d50`` optionally overlays
    transition lines: a dict ``label -> DataFrame(mu, D50, D50_se)``, or with columns
    ``D50_low`` and ``D50_high`` instead of ``D50_se``: an interval (e.g. a posterior's 95 %
    quantiles), drawn as asymmetric error bars.
    """
    ax = new_axes(ax)
    Ds, mus, z = grid_of(table["D"], table["mu"], table["p_jam"])
    mesh = ax.pcolorfast(
        cell_edges(Ds, LONE_HALF_WIDTH["D"]),
        cell_edges(mus, LONE_HALF_WIDTH["mu"]),
        z,
        cmap="viridis",
        vmin=0,
        vmax=1,
    )
    ax.figure.colorbar(mesh, ax=ax, label=r"$P_\mathrm{jam}$")
    few_runs = "runs" in table and float(np.median(table["runs"])) < HALF_LINE_MIN_RUNS
    if z.shape[0] > 1 and z.shape[1] > 1 and np.nanmin(z) < 0.5 < np.nanmax(z) and not few_runs:
        cs = ax.contour(
            Ds, mus, np.nan_to_num(z, nan=0.5), levels=[0.5], colors="w", linewidths=1.5
        )
        _label_half_line(ax, cs)
    for label, line in (d50 or {}).items():
        x = line["D50"].to_numpy(float)
        ok = np.isfinite(x)
        if "D50_low" in line and "D50_high" in line:
            lo, hi = line["D50_low"].to_numpy(float), line["D50_high"].to_numpy(float)
            xerr = nonneg(np.vstack([x - lo, hi - x])[:, ok])
        else:
            xerr = line["D50_se"].to_numpy(float)[ok]
        ax.errorbar(
            x[ok],
            line["mu"].to_numpy(float)[ok],
            xerr=xerr,
            fmt="o-",
            ms=3,
            capsize=2,
            label=label,
        )
    if d50:
        legend(ax, loc="upper right", fontsize=8)
    set_xlabel(ax, "orifice width D [grain diameters]")
    set_ylabel(ax, r"friction coefficient $\mu$")
    set_title(ax, title or r"$P_\mathrm{jam}(D, \mu)$")
    return ax


MAX_HALF_LABELS = 4
"""Labels on the P_jam = 0.5 contour at most: a noisy map (a fine screen at one run per point)
breaks it into hundreds of pieces, and matplotlib would label each long enough (66 labels, a
third of the map's drawing time, on a 1901 x 101 grid). Then only the longest pieces are."""


def _label_half_line(ax, cs) -> None:
    pieces = [seg for seg in cs.allsegs[0] if len(seg)]
    if len(pieces) <= MAX_HALF_LABELS:
        ax.clabel(cs, fmt={0.5: "0.5"}, fontsize=8)
        return
    longest = sorted(pieces, key=len, reverse=True)[:MAX_HALF_LABELS]
    at = [tuple(seg[len(seg) // 2]) for seg in longest]
    ax.clabel(cs, fmt={0.5: "0.5"}, fontsize=8, manual=at)


def transition_surface(lines: pd.DataFrame, D, mu) -> np.ndarray:
    """P_jam(D, mu) joined from per-friction logistics: ``z[i, j]`` at ``mu[i]``, ``D[j]``.

    ``lines`` has one row per measured friction (columns mu, D50, width); D50 and the width are
    interpolated linearly in mu between them. Outside the measured friction range (and with
    fewer than two frictions) the surface is NaN: it is never extrapolated.
    """
    D, mu = np.asarray(D, float), np.asarray(mu, float)
    z = np.full((mu.size, D.size), np.nan)
    ok = lines[np.isfinite(lines["D50"].to_numpy(float)) & (lines["width"].to_numpy(float) > 0)]
    ok = ok.sort_values("mu")
    if len(ok) < 2:
        return z
    x = ok["mu"].to_numpy(float)
    inside = (mu >= x[0] - 1e-12) & (mu <= x[-1] + 1e-12)
    d50 = np.interp(mu[inside], x, ok["D50"].to_numpy(float))
    w = np.interp(mu[inside], x, ok["width"].to_numpy(float))
    z[inside] = logistic(D[None, :], d50[:, None], w[:, None])
    return z


LEGEND_DROP_PT = 34
"""The DEM map's legend starts this far (points) below its axes: under the ticks' labels and
the axis label, whatever the figure's size."""


def dem_map(
    lines: pd.DataFrame,
    points: pd.DataFrame | None = None,
    D_range=None,
    mu_range=None,
    ax=None,
    title=None,
):
    """The DEM's fitted P_jam(D, mu) (:func:`transition_surface`) as a colour map, the same
    colour scale as :func:`pjam_heatmap`.

    ``lines``: one row per measured friction with mu, D50, D50_low, D50_high (its 95 %
    interval) and width. With two or more frictions: the surface between the lowest and the
    highest friction, its P = 0.5 line D50(mu) (white) and the D50 interval as a band. With
    fewer: only each friction's P = 0.5 point with its interval. ``points`` (columns D, mu,
    p_jam) overlays the measured points as squares coloured by their P_jam. Returns the axes.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch

    ax = new_axes(ax)
    handles = []  # legend proxies: the band's swatch gets a dark edge
    ln = lines.sort_values("mu")
    ln = ln[np.isfinite(ln["D50"].to_numpy(float))]
    xs = [ln["D50_low"].to_numpy(float), ln["D50_high"].to_numpy(float)]
    ys = [ln["mu"].to_numpy(float)]
    if points is not None and len(points):
        xs.append(points["D"].to_numpy(float))
        ys.append(points["mu"].to_numpy(float))
    allx = np.concatenate(xs) if xs else np.array([])
    allx = allx[np.isfinite(allx)]
    if D_range is None:
        D_range = (allx.min() - 0.5, allx.max() + 0.5) if allx.size else (0.0, 1.0)
    if mu_range is None:
        ally = np.concatenate(ys)
        mu_range = (ally.min() - 0.05, ally.max() + 0.05) if ally.size else (0.0, 1.0)
    norm = Normalize(0, 1)
    if len(ln) >= 2:
        mu = np.linspace(ln["mu"].min(), ln["mu"].max(), 120)
        D = np.linspace(D_range[0], D_range[1], 240)
        z = transition_surface(ln, D, mu)
        ax.pcolormesh(D, mu, z, shading="nearest", cmap="viridis", norm=norm)
        lo = np.interp(mu, ln["mu"], ln["D50_low"])
        hi = np.interp(mu, ln["mu"], ln["D50_high"])
        ax.fill_betweenx(mu, lo, hi, color="w", alpha=BAND_ALPHA, lw=0)
        band = Patch(facecolor=(1.0, 1.0, 1.0, BAND_ALPHA), edgecolor="0.15", lw=0.8)
        handles.append((band, r"$D_{50}$ 95 % interval"))
        ax.plot(np.interp(mu, ln["mu"], ln["D50"]), mu, "w-", lw=1.5, label="P = 0.5")
    if len(ln):
        x = ln["D50"].to_numpy(float)
        ax.errorbar(
            x,
            ln["mu"].to_numpy(float),
            xerr=nonneg(np.vstack([x - xs[0], xs[1] - x])),
            fmt="o",
            ms=4 if len(ln) >= 2 else 7,
            capsize=3,
            color="w" if len(ln) >= 2 else "C3",
            mec="k",
            label=r"$D_{50}$ per friction (95 %)",
            zorder=4,
        )
    if points is not None and len(points):
        ax.scatter(
            points["D"].to_numpy(float),
            points["mu"].to_numpy(float),
            c=points["p_jam"].to_numpy(float),
            cmap="viridis",
            norm=norm,
            marker="s",
            s=22,
            edgecolors="k",
            linewidths=0.6,
            label="measured DEM points",
            zorder=3,
        )
    ax.figure.colorbar(ScalarMappable(norm=norm, cmap="viridis"), ax=ax, label=r"$P_\mathrm{jam}$")
    ax.set_xlim(*D_range)
    ax.set_ylim(*mu_range)
    drawn = list(zip(*ax.get_legend_handles_labels(), strict=True))
    if handles or drawn:  # below the axes, on a grey face where a swatch is white
        h, lab = zip(*(handles + drawn), strict=True)
        from matplotlib.transforms import offset_copy

        below = offset_copy(ax.transAxes, fig=ax.figure, y=-LEGEND_DROP_PT, units="points")
        legend(ax, h, lab, loc="upper center", bbox_to_anchor=(0.5, 0.0),
               bbox_transform=below, ncol=2, fontsize=8, borderaxespad=0)  # fmt: skip
    set_xlabel(ax, "orifice width D [grain diameters]")
    set_ylabel(ax, r"friction coefficient $\mu$")
    set_title(ax, title or r"DEM: fitted $P_\mathrm{jam}(D, \mu)$")
    return ax


BAND_ALPHA = 0.3
"""Opacity of the DEM map's white D50 band."""


REMAINING_DEFINITION = {
    "ca": "grains left when the run ends",
    "dem": "grains inside at t = {t:g} tau of discharge",
}
"""What "remaining" means in each model: the CA counts the grains left when its run ends (jam,
empty silo or step cap); the DEM counts the grains inside at the scene's t_remaining after the
shutter opens. Different observables: never drawn on one axis as the same quantity."""


def remaining_definition(model: str, t_remaining: float | None = None) -> str:
    """The model's own definition of its remaining-grains observable (see REMAINING_DEFINITION)."""
    if model == "dem":
        if t_remaining is None or not np.isfinite(float(t_remaining)):
            return "grains inside at the scene's t_remaining of discharge"
        return REMAINING_DEFINITION["dem"].format(t=float(short(t_remaining)))
    if model == "ca":
        return REMAINING_DEFINITION["ca"]
    raise ValueError(f"unknown model {model!r}")


# -- error against run time ----------------------------------------------------------------------
def error_vs_cpu(convergence: dict, ax=None, title=None):
    """Error of P_jam against the CPU seconds spent, per model (log-log).

    ``convergence`` maps a label to a DataFrame with columns cpu_s (cumulative) and halfwidth
    (the 95 % Wilson half-width, the statistical error); a dotted line of slope -1/2 through each
    curve's last point (from its tenth realization on) shows the 1/sqrt(n) fall. A frame with a
    ``total`` column (the total error, e.g. the half-width combined with the model's bias against
    a reference) also draws it, dashed in the curve's colour, with ``bias`` (if given) as a thin
    horizontal line: the floor the total error cannot go below however long the model runs. A
    frame whose bias is 0 (the reference) draws no total: it is the half-width itself.
    """
    ax = new_axes(ax)
    for i, (label, c) in enumerate(convergence.items()):
        cpu = c["cpu_s"].to_numpy(float)
        hw = c["halfwidth"].to_numpy(float)
        ok = (cpu > 0) & np.isfinite(hw) & (hw > 0)
        if not ok.any():
            continue
        color = f"C{i % 10}"
        ax.loglog(cpu[ok], hw[ok], "-", color=color, lw=1.2, label=label)
        x1, y1 = cpu[ok][-1], hw[ok][-1]
        n = c["n"].to_numpy(float)[ok] if "n" in c else np.arange(1, ok.sum() + 1)
        first = int(np.argmax(n >= min(10, n[-1])))  # below ~10 runs Wilson is not 1/sqrt(n)
        g = np.geomspace(cpu[ok][first], x1, 20)
        ax.loglog(g, y1 * np.sqrt(x1 / g), ":", color=color, lw=1)
        bias = c["bias"].to_numpy(float) if "bias" in c else np.array([np.nan])
        if "total" in c and not (bias.size and bias[0] == 0):  # bias 0: total = half-width
            tot = c["total"].to_numpy(float)
            t_ok = ok & np.isfinite(tot)
            if t_ok.any():
                ax.loglog(cpu[t_ok], tot[t_ok], "--", color=color, lw=1.6,
                          label=f"{label}: total")  # fmt: skip
            if bias.size and np.isfinite(bias[0]) and bias[0] > 0:
                ax.hlines(bias[0], cpu[ok][0], cpu[ok][-1], colors=color, lw=0.6)
    set_xlabel(ax, "CPU seconds spent at the point (cumulative over realizations)")
    set_ylabel(ax, r"error of $P_\mathrm{jam}$ (solid: 95 % Wilson half-width)")
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    set_title(ax, title or r"error against run time (dotted: $\propto 1/\sqrt{n}$; dashed: total)")
    return ax


# -- re-exported: every figure is importable from clog.pipeline.figures -------------------------
from clog.pipeline.scene_figures import (  # noqa: E402
    FORCE_LW_MAX,
    WORKFLOW,
    force_key,
    force_key_values,
    force_segments,
    force_width,
    grains,
    shared_limits,
    silo_scene,
    workflow,
)

__all__ = [
    "FORCE_LW_MAX", "HALF_LINE_MIN_RUNS", "LONE_HALF_WIDTH", "MARKERS", "MAX_HALF_LABELS",
    "REMAINING_DEFINITION", "WORKFLOW", "cell_edges", "dem_map", "error_vs_cpu", "fixed_axes",
    "force_key", "force_key_values", "force_segments", "force_width", "grains", "grid_of",
    "legend", "new_axes", "nonneg", "pjam_heatmap", "plt", "remaining_definition", "round_floats",
    "save", "set_title", "set_xlabel", "set_ylabel", "shared_limits", "short", "silo_scene",
    "transition_surface", "workflow",
]  # fmt: skip
