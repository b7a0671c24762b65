"""Figures of a study. Each plot function takes ``ax=None`` (a new figure when absent) and returns
the axes; :func:`save` writes a figure atomically.

Intervals are 95 %: Wilson score intervals for P_jam, mean +- 1.96 s.e.m. for means. "Seed study
Fig. N" is figure N of the study this toolkit reproduces: Huisman and Mejía, "Clogging in Granular
Flow through a Bottleneck" (2025). A figure draws no more than the data hold: a fitted curve only
where the fit is usable (:func:`usable_logistic`), a line's parameter errors only where there are
degrees of freedom left to estimate them; no interval of a grain count is drawn outside [0, N].

This module holds the maps and the curves of point summaries, and re-exports the rest, so that
every figure is importable from here: the comparisons of the two models
(:mod:`pipeline.comparison_figures`), the pictures of a silo, its states and the workflow
(:mod:`pipeline.scene_figures`), and the shared helpers (:mod:`pipeline.figure_style`: axes,
saving, titles wrapped to their axes, legends whose swatches can be seen).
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
from clog.pipeline.stats import Z95, logistic

if TYPE_CHECKING:  # the frames come from the callers (a screen's map needs no pandas)
    import pandas as pd


def usable_logistic(fit) -> bool:
    """Whether a :func:`pipeline.stats.fit_transition` result may be drawn as a curve.

    Usable: the fit's ``ok`` flag, a finite positive D50 standard error, and a finite width whose
    standard error is smaller than the width itself. A transition too sharp for the logistic
    (P_jam jumps between two grid widths) drives the width to 0 with an error many times larger
    (e.g. w = 0.027 +- 14): that curve is a step the data do not resolve, and is not drawn.
    """
    if not fit:
        return False

    def num(key):
        try:
            return float(fit.get(key, np.nan))
        except (TypeError, ValueError):
            return np.nan

    d50, d50_se, w, w_se = num("D50"), num("D50_se"), num("width"), num("width_se")
    return bool(
        fit.get("ok", False)
        and np.isfinite(d50)
        and np.isfinite(d50_se)
        and d50_se > 0
        and np.isfinite(w)
        and w > 0
        and np.isfinite(w_se)
        and w_se < w
    )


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
        legend(ax, h, lab, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=8)
    set_xlabel(ax, "orifice width D [grain diameters]")
    set_ylabel(ax, r"friction coefficient $\mu$")
    set_title(ax, title or r"DEM: fitted $P_\mathrm{jam}(D, \mu)$")
    return ax


BAND_ALPHA = 0.3
"""Opacity of the DEM map's white D50 band."""


def posterior_curve(ax, row, D_range, color="C0", label=None):
    """A friction's transition line ``row`` (D50, D50_low, D50_high, width: a posterior's median
    and 95 % interval) on P_jam-against-D axes: the logistic with the median D50 and width over
    ``D_range``, and the D50 interval as a horizontal bar at P = 0.5. Returns the axes."""
    d50, lo, hi, w = (float(row[k]) for k in ("D50", "D50_low", "D50_high", "width"))
    if np.isfinite(d50) and np.isfinite(w) and w > 0:
        grid = np.linspace(D_range[0], D_range[1], 200)
        ax.plot(grid, logistic(grid, d50, w), color=color, lw=1, label=label)
    if np.isfinite(d50):
        ax.errorbar(
            [d50], [0.5], xerr=nonneg(np.array([[d50 - lo], [hi - d50]])), fmt="|", ms=9,
            capsize=3, color=color,
        )  # fmt: skip
    return ax


# -- curves of point summaries ---------------------------------------------------------------
def pick(values, k: int = 4) -> list[float]:
    """Up to ``k`` values spread evenly over the sorted unique ``values`` (ends included)."""
    u = np.unique(np.asarray(values, dtype=float))
    u = u[np.isfinite(u)]
    if u.size <= k:
        return u.tolist()
    idx = np.unique(np.round(np.linspace(0, u.size - 1, k)).astype(int))
    return u[idx].tolist()


def _select(table: pd.DataFrame, col: str, value: float) -> pd.DataFrame:
    return table[np.isclose(table[col].to_numpy(float), value, rtol=0, atol=1e-9)]


COUNTS = ("n_out_mean", "remaining_mean")
"""The grain-count means: between 0 and the silo's N grains, and so are their drawn intervals."""


def _n_max(sub: pd.DataFrame, n_grains=None):
    """The silo's grains per row of ``sub``: ``n_grains`` if given, else the table's
    ``n_grains`` column if it has one, else None (no upper bound known)."""
    if n_grains is not None:
        n = np.broadcast_to(np.asarray(n_grains, float), (len(sub),))
    elif "n_grains" in sub:
        n = sub["n_grains"].to_numpy(float)
    else:
        return None
    return np.where(np.isfinite(n), n, np.inf)  # a row without N: no upper bound


def _interval(sub: pd.DataFrame, y: str, n_grains=None):
    """Lower and upper ends of the 95 % interval of column ``y`` of a point table.

    ``p_jam`` uses its Wilson interval (``p_jam_low``, ``p_jam_high``); a mean ``q_mean`` uses
    ``q_mean +- 1.96 q_sem`` (normal approximation). For the grain counts (:data:`COUNTS`:
    ``n_out``, ``remaining``), whose mean lies in [0, N], the interval is cut to [0, N]: N is
    ``n_grains`` (a number, or one per row) or the table's ``n_grains`` column; without either
    only the lower end is cut, at 0.
    """
    v = sub[y].to_numpy(float)
    if y == "p_jam":
        return sub["p_jam_low"].to_numpy(float), sub["p_jam_high"].to_numpy(float)
    sem = sub[y.removesuffix("_mean") + "_sem"].to_numpy(float)
    lo, hi = v - Z95 * sem, v + Z95 * sem
    if y in COUNTS:
        lo = np.maximum(lo, 0.0)
        n = _n_max(sub, n_grains)
        if n is not None:
            lo, hi = np.minimum(lo, n), np.clip(hi, 0.0, n)
    return lo, hi


def _count_limits(ax, table: pd.DataFrame, y: str, n_grains=None) -> None:
    """The y axis of a grain-count curve over its physical range: [0, 1.02 N] for N_out,
    [-0.02 N, 1.02 N] for the remaining grains (whose mean is 0 wherever every run emptied the
    silo), N the largest of :func:`_n_max`. Nothing is changed when N is not known."""
    n = _n_max(table, n_grains) if y in COUNTS else None
    if n is None or not np.isfinite(n).any():
        return
    top = float(np.max(n[np.isfinite(n)]))
    ax.set_ylim(0.0 if y == "n_out_mean" else -0.02 * top, 1.02 * top)


def curves(
    table: pd.DataFrame,
    x: str,
    y: str,
    by: str,
    values=None,
    ax=None,
    label_fmt: str = "{by} = {v:g}",
    linestyle: str = "-",
    color_offset: int = 0,
    n_grains=None,
):
    """One error-bar curve of ``y`` against ``x`` per value of ``by`` (95 % intervals).

    ``table`` is a point table (:func:`pipeline.stats.point_table`); ``values`` selects the
    values of ``by`` to draw (default: up to four spread over the range), each labelled with
    ``label_fmt`` rounded to :data:`figure_style.SIGNIFICANT` significant digits. For a grain
    count (N_out, the remaining grains) ``n_grains`` (or the table's ``n_grains`` column) is the
    silo's N: the intervals are cut to [0, N] and the y axis spans it (:func:`_count_limits`).
    Returns the axes.
    """
    ax = new_axes(ax)
    values = pick(table[by]) if values is None else [float(v) for v in values]
    for i, v in enumerate(values):
        sub = _select(table, by, v).sort_values(x)
        sub = sub[np.isfinite(sub[y].to_numpy(float))]
        if sub.empty:
            continue
        yv = sub[y].to_numpy(float)
        lo, hi = _interval(sub, y, n_grains)
        err = np.vstack([yv - lo, hi - yv])
        ax.errorbar(
            sub[x].to_numpy(float),
            yv,
            yerr=nonneg(err),
            fmt=MARKERS[i % len(MARKERS)],
            linestyle=linestyle,
            ms=4,
            capsize=2,
            color=f"C{(i + color_offset) % 10}",
            label=label_fmt.format(by=_SYMBOL.get(by, by), v=float(short(v))),
        )
    _count_limits(ax, table, y, n_grains)
    set_xlabel(ax, _LABEL[x])
    set_ylabel(ax, _LABEL.get(y, y))
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    return ax


_SYMBOL = {"mu": r"$\mu$", "D": "D", "variant": "variant"}
_LABEL = {
    "D": "orifice width D [grain diameters]",
    "mu": r"friction coefficient $\mu$",
    "p_jam": r"$P_\mathrm{jam}$ (95 % Wilson interval)",
    "n_out_mean": r"mean grains out $\langle N_\mathrm{out} \rangle$ (95 % CI)",
}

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


def pjam_vs_D(table, mus=None, ax=None, fits=None, title=None):
    """P_jam against D at fixed mu with Wilson intervals (seed study Fig. 3).

    ``fits`` optionally maps mu -> a fit (:func:`pipeline.stats.fit_transition` result, or a row
    of ``pipeline.report.transition_fits``). Its logistic ``1 / (1 + exp((D - D50)/w))`` is drawn
    as a thin line of the same colour only where :func:`usable_logistic` holds. A fit whose
    ``method`` is "interpolated" instead marks its D50 (where the measured P_jam falls through
    0.5) with an "x" at P = 0.5 and its band ``D50_low .. D50_high`` as a horizontal bar.
    """
    ax = curves(table, "D", "p_jam", "mu", mus, ax=ax, linestyle="none")
    mus = pick(table["mu"]) if mus is None else [float(m) for m in mus]
    if fits:
        Ds = table["D"].to_numpy(float)
        grid = np.linspace(Ds.min(), Ds.max(), 200)
        for i, m in enumerate(mus):
            f = _fit_at(fits, m)
            if f is None:
                continue
            if usable_logistic(f):
                ax.plot(grid, logistic(grid, f["D50"], f["width"]), color=f"C{i % 10}", lw=1)
            elif f.get("method") == "interpolated" and np.isfinite(float(f["D50"])):
                d50 = float(f["D50"])
                lo, hi = float(f.get("D50_low", d50)), float(f.get("D50_high", d50))
                ax.errorbar(
                    [d50],
                    [0.5],
                    xerr=nonneg(np.array([[d50 - lo], [hi - d50]])),
                    fmt="x",
                    ms=7,
                    capsize=3,
                    color=f"C{i % 10}",
                )
    ax.set_ylim(-0.03, 1.03)
    set_title(ax, title or r"$P_\mathrm{jam}$ against D")
    return ax


def _fit_at(fits, m):
    for k, f in fits.items():
        if abs(float(k) - m) < 1e-9:
            return f
    return None


def pjam_vs_mu(table, Ds=None, ax=None, title=None):
    """P_jam against mu for several D with Wilson intervals (seed study Fig. 6)."""
    ax = curves(table, "mu", "p_jam", "D", Ds, ax=ax)
    ax.set_ylim(-0.03, 1.03)
    set_title(ax, title or r"$P_\mathrm{jam}$ against $\mu$")
    return ax


def nout_vs_D(table, mus=None, ax=None, title=None, n_grains=None):
    """Mean grains out against D at fixed mu, 95 % intervals cut to [0, N] for a silo of
    ``n_grains`` N (or the table's ``n_grains`` column), the y axis [0, 1.02 N] (seed study
    Fig. 2)."""
    ax = curves(table, "D", "n_out_mean", "mu", mus, ax=ax, n_grains=n_grains)
    set_title(ax, title or r"$\langle N_\mathrm{out} \rangle$ against D")
    return ax


def nout_vs_mu(table, Ds=None, ax=None, title=None, n_grains=None):
    """Mean grains out against mu for several D, 95 % intervals cut to [0, N] for a silo of
    ``n_grains`` N (or the table's ``n_grains`` column), the y axis [0, 1.02 N] (seed study
    Fig. 5)."""
    ax = curves(table, "mu", "n_out_mean", "D", Ds, ax=ax, n_grains=n_grains)
    set_title(ax, title or r"$\langle N_\mathrm{out} \rangle$ against $\mu$")
    return ax


def remaining_vs_mu(
    table, Ds=None, ax=None, title=None, *, model: str, t_remaining=None, n_grains=None
):
    """Mean remaining grains against mu for several D (seed study Fig. 7), 95 % intervals cut
    to [0, N] for a silo of ``n_grains`` N (or the table's ``n_grains`` column).

    The y label is the model's own observable (:func:`remaining_definition`): for the CA the
    grains left when its run ends, for the DEM the grains inside at ``t_remaining`` tau of
    discharge. The two are different quantities: draw them on separate axes.
    """
    ax = curves(table, "mu", "remaining_mean", "D", Ds, ax=ax, n_grains=n_grains)
    name = {"ca": "CA", "dem": "DEM"}[model]
    set_ylabel(ax, f"{name}: mean {remaining_definition(model, t_remaining)} (95 % CI)")
    set_title(ax, title or rf"{name}: remaining grains against $\mu$")
    return ax


def variants_vs_D(table, mu: float, y: str = "n_out_mean", ax=None, title=None, n_grains=None):
    """``y`` against D at friction ``mu``, one curve per scene variant (seed study Fig. 4).

    ``table`` is a point table with a ``variant`` column; the base scene ('') is labelled "base".
    A grain count's intervals are cut to [0, N] as in :func:`curves` (``n_grains``, or the
    table's ``n_grains`` column, which may differ between variants).
    """
    ax = new_axes(ax)
    sub = _select(table, "mu", mu)
    for i, (name, g) in enumerate(sorted(sub.groupby("variant"), key=lambda t: t[0])):
        g = g.sort_values("D")
        yv = g[y].to_numpy(float)
        lo, hi = _interval(g, y, n_grains)
        err = np.vstack([yv - lo, hi - yv])
        ax.errorbar(
            g["D"].to_numpy(float),
            yv,
            yerr=nonneg(err),
            fmt=MARKERS[i % len(MARKERS)] + "-",
            ms=4,
            capsize=2,
            color=f"C{i % 10}",
            label=(name or "base").replace("$", r"\$"),
        )
    _count_limits(ax, sub, y, n_grains)
    set_xlabel(ax, _LABEL["D"])
    set_ylabel(ax, _LABEL.get(y, y))
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    set_title(ax, title or rf"scene variants at $\mu$ = {short(mu)}")
    return ax


# -- re-exported: every figure is importable from clog.pipeline.figures -------------------------
from clog.pipeline.comparison_figures import (  # noqa: E402
    CAL_TWO_POINTS,
    d50_calibration,
    d50_difference,
    error_vs_cpu,
    pjam_difference,
    pjam_models_vs_D,
    pjam_residuals,
)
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
    "CAL_TWO_POINTS", "FORCE_LW_MAX", "HALF_LINE_MIN_RUNS", "LONE_HALF_WIDTH", "MARKERS",
    "MAX_HALF_LABELS", "REMAINING_DEFINITION", "WORKFLOW", "cell_edges", "curves",
    "d50_calibration", "d50_difference", "dem_map", "error_vs_cpu", "fixed_axes", "force_key",
    "force_key_values", "force_segments", "force_width", "grains", "grid_of", "legend", "new_axes",
    "nonneg", "nout_vs_D", "nout_vs_mu", "pick", "pjam_difference", "pjam_heatmap",
    "pjam_models_vs_D", "pjam_residuals", "pjam_vs_D", "pjam_vs_mu", "plt", "posterior_curve",
    "remaining_definition", "remaining_vs_mu", "round_floats", "save", "set_title", "set_xlabel",
    "set_ylabel", "shared_limits", "short", "silo_scene", "transition_surface", "usable_logistic",
    "variants_vs_D", "workflow",
]  # fmt: skip
