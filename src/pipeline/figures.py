"""Figures of a study. Each plot function takes ``ax=None`` (a new figure when absent) and returns
the axes; :func:`save` writes a figure atomically.

Intervals are 95 %: Wilson score intervals for P_jam, mean +- 1.96 s.e.m. for means. "Seed study
Fig. N" is figure N of the study this toolkit reproduces: Huisman and Mejía, "Clogging in Granular
Flow through a Bottleneck" (2025). A figure draws no more than the data hold: a fitted curve only
where the fit is usable (:func:`usable_logistic`), a line's parameter errors only where there are
degrees of freedom left to estimate them.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

from typing import TYPE_CHECKING  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from clog.pipeline.stats import Z95, logistic  # noqa: E402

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


def fixed_axes(figsize=(6.4, 4.8)):
    """Axes of a new figure with fixed margins, room for a colour bar at the right: half the
    drawing time of a constrained layout (0.1 s of a small screen's 5 s), for the one-map
    figures of the screens."""
    fig, ax = plt.subplots(figsize=figsize)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.11, top=0.93)
    return ax


def _axes(ax, figsize=(6.4, 4.8)):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return ax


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
    ax = _axes(ax)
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
            xerr = _nonneg(np.vstack([x - lo, hi - x])[:, ok])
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
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("orifice width D [grain diameters]")
    ax.set_ylabel(r"friction coefficient $\mu$")
    ax.set_title(title or r"$P_\mathrm{jam}(D, \mu)$")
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


def save(ax, path) -> None:
    """Save the figure of ``ax`` atomically and close it."""
    from clog.pipeline.store import write_atomic

    fig = ax.figure
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=130))
    plt.close(fig)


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

    ax = _axes(ax)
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
        ax.fill_betweenx(mu, lo, hi, color="w", alpha=0.3, lw=0, label=r"$D_{50}$ 95 % interval")
        ax.plot(np.interp(mu, ln["mu"], ln["D50"]), mu, "w-", lw=1.5, label="P = 0.5")
    if len(ln):
        x = ln["D50"].to_numpy(float)
        ax.errorbar(
            x,
            ln["mu"].to_numpy(float),
            xerr=_nonneg(np.vstack([x - xs[0], xs[1] - x])),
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
    if ax.get_legend_handles_labels()[0]:  # below the axes: the map fills them
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=7)
    ax.set_xlabel("orifice width D [grain diameters]")
    ax.set_ylabel(r"friction coefficient $\mu$")
    ax.set_title(title or r"DEM: fitted $P_\mathrm{jam}(D, \mu)$")
    return ax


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
            [d50], [0.5], xerr=_nonneg(np.array([[d50 - lo], [hi - d50]])), fmt="|", ms=9,
            capsize=3, color=color,
        )  # fmt: skip
    return ax


# -- curves of point summaries ---------------------------------------------------------------
MARKERS = "osD^v<>p*h"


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


def _interval(sub: pd.DataFrame, y: str):
    """Lower and upper ends of the 95 % interval of column ``y`` of a point table.

    ``p_jam`` uses its Wilson interval (``p_jam_low``, ``p_jam_high``); a mean ``q_mean`` uses
    ``q_mean +- 1.96 q_sem`` (normal approximation), its lower end cut at 0 for the grain counts
    (``n_out``, ``remaining``), whose mean cannot be negative.
    """
    v = sub[y].to_numpy(float)
    if y == "p_jam":
        return sub["p_jam_low"].to_numpy(float), sub["p_jam_high"].to_numpy(float)
    sem = sub[y.removesuffix("_mean") + "_sem"].to_numpy(float)
    lo = v - Z95 * sem
    if y in ("n_out_mean", "remaining_mean"):
        lo = np.maximum(lo, 0.0)
    return lo, v + Z95 * sem


def _nonneg(err):
    """Error-bar lengths with NaN as 0 and rounding below 0 (Wilson ends at 0 or 1) clipped."""
    return np.clip(np.where(np.isfinite(err), err, 0.0), 0.0, None)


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
):
    """One error-bar curve of ``y`` against ``x`` per value of ``by`` (95 % intervals).

    ``table`` is a point table (:func:`pipeline.stats.point_table`); ``values`` selects the
    values of ``by`` to draw (default: up to four spread over the range). Returns the axes.
    """
    ax = _axes(ax)
    values = pick(table[by]) if values is None else [float(v) for v in values]
    for i, v in enumerate(values):
        sub = _select(table, by, v).sort_values(x)
        sub = sub[np.isfinite(sub[y].to_numpy(float))]
        if sub.empty:
            continue
        yv = sub[y].to_numpy(float)
        lo, hi = _interval(sub, y)
        err = np.vstack([yv - lo, hi - yv])
        ax.errorbar(
            sub[x].to_numpy(float),
            yv,
            yerr=_nonneg(err),
            fmt=MARKERS[i % len(MARKERS)],
            linestyle=linestyle,
            ms=4,
            capsize=2,
            color=f"C{(i + color_offset) % 10}",
            label=label_fmt.format(by=_SYMBOL.get(by, by), v=v),
        )
    ax.set_xlabel(_LABEL[x])
    ax.set_ylabel(_LABEL.get(y, y))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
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
        return REMAINING_DEFINITION["dem"].format(t=float(t_remaining))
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
                    xerr=_nonneg(np.array([[d50 - lo], [hi - d50]])),
                    fmt="x",
                    ms=7,
                    capsize=3,
                    color=f"C{i % 10}",
                )
    ax.set_ylim(-0.03, 1.03)
    ax.set_title(title or r"$P_\mathrm{jam}$ against D")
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
    ax.set_title(title or r"$P_\mathrm{jam}$ against $\mu$")
    return ax


def nout_vs_D(table, mus=None, ax=None, title=None):
    """Mean grains out against D at fixed mu, 95 % intervals (seed study Fig. 2)."""
    ax = curves(table, "D", "n_out_mean", "mu", mus, ax=ax)
    ax.set_title(title or r"$\langle N_\mathrm{out} \rangle$ against D")
    return ax


def nout_vs_mu(table, Ds=None, ax=None, title=None):
    """Mean grains out against mu for several D, 95 % intervals (seed study Fig. 5)."""
    ax = curves(table, "mu", "n_out_mean", "D", Ds, ax=ax)
    ax.set_title(title or r"$\langle N_\mathrm{out} \rangle$ against $\mu$")
    return ax


def remaining_vs_mu(table, Ds=None, ax=None, title=None, *, model: str, t_remaining=None):
    """Mean remaining grains against mu for several D (seed study Fig. 7), 95 % intervals.

    The y label is the model's own observable (:func:`remaining_definition`): for the CA the
    grains left when its run ends, for the DEM the grains inside at ``t_remaining`` tau of
    discharge. The two are different quantities: draw them on separate axes.
    """
    ax = curves(table, "mu", "remaining_mean", "D", Ds, ax=ax)
    name = {"ca": "CA", "dem": "DEM"}[model]
    ax.set_ylabel(f"{name}: mean {remaining_definition(model, t_remaining)} (95 % CI)")
    ax.set_title(title or rf"{name}: remaining grains against $\mu$")
    return ax


def variants_vs_D(table, mu: float, y: str = "n_out_mean", ax=None, title=None):
    """``y`` against D at friction ``mu``, one curve per scene variant (seed study Fig. 4).

    ``table`` is a point table with a ``variant`` column; the base scene ('') is labelled "base".
    """
    ax = _axes(ax)
    sub = _select(table, "mu", mu)
    for i, (name, g) in enumerate(sorted(sub.groupby("variant"), key=lambda t: t[0])):
        g = g.sort_values("D")
        yv = g[y].to_numpy(float)
        lo, hi = _interval(g, y)
        err = np.vstack([yv - lo, hi - yv])
        ax.errorbar(
            g["D"].to_numpy(float),
            yv,
            yerr=_nonneg(err),
            fmt=MARKERS[i % len(MARKERS)] + "-",
            ms=4,
            capsize=2,
            color=f"C{i % 10}",
            label=(name or "base").replace("$", r"\$"),
        )
    ax.set_xlabel(_LABEL["D"])
    ax.set_ylabel(_LABEL.get(y, y))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.set_title(title or rf"scene variants at $\mu$ = {mu:g}")
    return ax


# -- how well the CA predicts the DEM ------------------------------------------------------------
def pjam_difference(diff: pd.DataFrame, ax=None, title=None):
    """P_jam(DEM) - P_jam(CA at the mapped point) per DEM point, with its 95 % interval.

    ``diff`` has columns D, mu, dp, dp_low, dp_high (see ``pipeline.report.pjam_comparison``);
    one curve per DEM mu against the DEM's D.
    """
    ax = _axes(ax)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ok = diff[np.isfinite(diff["dp"].to_numpy(float))]
    for i, (m, g) in enumerate(ok.groupby("mu", sort=True)):
        g = g.sort_values("D")
        dp = g["dp"].to_numpy(float)
        err = np.vstack([dp - g["dp_low"].to_numpy(float), g["dp_high"].to_numpy(float) - dp])
        ax.errorbar(
            g["D"].to_numpy(float),
            dp,
            yerr=_nonneg(err),
            fmt=MARKERS[i % len(MARKERS)],
            ms=4,
            capsize=2,
            color=f"C{i % 10}",
            label=rf"$\mu$ = {m:g}",
        )
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("DEM orifice width D [grain diameters]")
    ax.set_ylabel(r"$P_\mathrm{jam}^\mathrm{DEM} - P_\mathrm{jam}^\mathrm{CA}$ (95 % interval)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.set_title(title or r"DEM minus CA: $P_\mathrm{jam}$ per point")
    return ax


def d50_difference(d50: pd.DataFrame, ax=None, title=None):
    """D50(DEM) - D50(CA mapped to DEM units) against the DEM's friction, +- 1 s.e.

    ``d50`` has columns mu, dD50, dD50_se (see ``pipeline.report.d50_comparison``).
    """
    ax = _axes(ax)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ok = d50[np.isfinite(d50["dD50"].to_numpy(float))].sort_values("mu")
    ax.errorbar(
        ok["mu"].to_numpy(float),
        ok["dD50"].to_numpy(float),
        yerr=_nonneg(ok["dD50_se"].to_numpy(float)),
        fmt="o",
        ms=5,
        capsize=2,
        color="C2",
    )
    ax.set_xlabel(r"DEM friction $\mu$")
    ax.set_ylabel(r"$D_{50}^\mathrm{DEM} - (a D_{50}^\mathrm{CA} + b)$ [d] ($\pm$ 1 s.e.)")
    ax.set_title(title or r"DEM minus mapped CA: $D_{50}$ per friction")
    return ax


CAL_TWO_POINTS = "2 points: no error estimate, nothing to validate the line"


def d50_calibration(cal: pd.DataFrame, fit: dict | None = None, ax=None, title=None):
    """D50 of the DEM against D50 of the CA at matching friction, with the fitted line.

    ``cal`` has columns D50_ca, D50_ca_se, D50_dem, D50_dem_se (one row per DEM mu); ``fit`` the
    slope/intercept of ``pipeline.report.fit_calibration``. The line and its parameter errors
    claim only what the points allow: with three or more points (one degree of freedom or more)
    the line is labelled with slope and intercept +- 1 s.e.; with exactly two it is drawn through
    them, labelled without errors (:data:`CAL_TWO_POINTS`); with fewer, no line is drawn.
    """
    ax = _axes(ax)
    ax.errorbar(
        cal["D50_ca"].to_numpy(float),
        cal["D50_dem"].to_numpy(float),
        xerr=cal["D50_ca_se"].to_numpy(float),
        yerr=cal["D50_dem_se"].to_numpy(float),
        fmt="o",
        ms=5,
        capsize=2,
        color="C0",
        label=r"$D_{50}$ per $\mu$ ($\pm$ 1 s.e.)",
    )
    x = cal["D50_ca"].to_numpy(float)
    y = cal["D50_dem"].to_numpy(float)
    fin = np.isfinite(x) & np.isfinite(y)
    n = int(fit.get("n", fin.sum())) if fit else 0
    n = min(n, int(fin.sum()))
    if fit is not None and n >= 2 and np.isfinite(fit.get("slope", np.nan)):
        span = np.array([x[fin].min(), x[fin].max()])
        pad = max(0.25, 0.1 * np.ptp(span))
        g = np.linspace(span[0] - pad, span[1] + pad, 50)
        ses = (fit.get("slope_se", np.nan), fit.get("intercept_se", np.nan))
        if n >= 3 and all(np.isfinite(ses)):
            label = (
                rf"fit: {fit['slope']:.3g}$\pm${ses[0]:.2g} $D_{{50}}^\mathrm{{CA}}$"
                rf" + {fit['intercept']:.3g}$\pm${ses[1]:.2g}"
            )
        else:
            label = (
                rf"line: {fit['slope']:.3g} $D_{{50}}^\mathrm{{CA}}$ + {fit['intercept']:.3g}"
                f"\n({CAL_TWO_POINTS})"
            )
        ax.plot(g, fit["slope"] * g + fit["intercept"], "C1-", label=label)
    ax.set_xlabel(r"CA $D_{50}$ at the matching $\mu$ [CA grain diameters]")
    ax.set_ylabel(r"DEM $D_{50}$ [grain diameters]")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.set_title(title or r"$D_{50}$ line: DEM against CA (a check of the mapping)")
    return ax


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
    ax = _axes(ax)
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
    ax.set_xlabel("CPU seconds spent at the point (cumulative over realizations)")
    ax.set_ylabel(r"error of $P_\mathrm{jam}$ (solid: 95 % Wilson half-width)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(title or r"error against run time (dotted: $\propto 1/\sqrt{n}$; dashed: total)")
    return ax


def pjam_models_vs_D(dem: pd.DataFrame, curves: dict | None = None, ax=None, title=None):
    """P_jam against D at one friction: the DEM's points and the CA's curves.

    ``dem`` has columns D, p_jam, p_jam_low, p_jam_high (95 % Wilson): markers with error bars.
    ``curves`` maps a label to a DataFrame with columns D, p_jam and optionally p_jam_low,
    p_jam_high (a CA's measured P_jam at its grid widths, e.g. a screen's rows at this friction):
    a line through its points (a dot at each) and its interval as a band. Returns the axes.
    """
    ax = _axes(ax)
    for i, (label, c) in enumerate((curves or {}).items()):
        if c is None or c.empty:
            continue
        c = c.sort_values("D")
        x, y = c["D"].to_numpy(float), c["p_jam"].to_numpy(float)
        color = f"C{(i + 1) % 10}"
        ax.plot(x, y, "-", marker=".", ms=4, color=color, lw=1.2, label=label)
        if {"p_jam_low", "p_jam_high"} <= set(c.columns):
            ax.fill_between(x, c["p_jam_low"].to_numpy(float), c["p_jam_high"].to_numpy(float),
                            color=color, alpha=0.2, lw=0)  # fmt: skip
    if dem is not None and len(dem):
        d = dem.sort_values("D")
        p = d["p_jam"].to_numpy(float)
        err = np.vstack([p - d["p_jam_low"].to_numpy(float), d["p_jam_high"].to_numpy(float) - p])
        ax.errorbar(d["D"].to_numpy(float), p, yerr=_nonneg(err), fmt="s", ms=5, capsize=2,
                    color="k", label="DEM (95 % Wilson)", zorder=3)  # fmt: skip
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("orifice width D [grain diameters]")
    ax.set_ylabel(r"$P_\mathrm{jam}$")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(title or r"$P_\mathrm{jam}$ against D")
    return ax


def pjam_residuals(residuals: dict, ax=None, title=None, band=None):
    """P_DEM - P_CA at the DEM points, one marker set per CA (e.g. raw and calibrated).

    ``residuals`` maps a label to a DataFrame with columns D, dp and optionally dp_low, dp_high
    (its 95 % interval, e.g. Newcombe's; ``pipeline.report.pjam_comparison``). Points of the
    different labels are offset slightly in D so that their bars do not overlap. ``band``
    (optional) is drawn as a grey band +- band about 0. Returns the axes.
    """
    ax = _axes(ax)
    ax.axhline(0.0, color="0.5", lw=0.8)
    if band is not None and np.isfinite(band) and band > 0:
        ax.axhspan(-band, band, color="0.85", lw=0, zorder=0)
    items = [(k, v) for k, v in residuals.items() if v is not None and len(v)]
    Ds = np.concatenate([v["D"].to_numpy(float) for _, v in items]) if items else np.array([])
    step = float(np.median(np.diff(np.unique(Ds)))) if np.unique(Ds).size > 1 else 0.25
    for i, (label, r) in enumerate(items):
        r = r[np.isfinite(r["dp"].to_numpy(float))].sort_values("D")
        dp = r["dp"].to_numpy(float)
        x = r["D"].to_numpy(float) + (i - (len(items) - 1) / 2) * 0.12 * step
        yerr = None
        if {"dp_low", "dp_high"} <= set(r.columns):
            yerr = _nonneg(np.vstack([dp - r["dp_low"].to_numpy(float),
                                      r["dp_high"].to_numpy(float) - dp]))  # fmt: skip
        ax.errorbar(x, dp, yerr=yerr, fmt=MARKERS[i % len(MARKERS)], ms=4, capsize=2,
                    color=f"C{(i + 1) % 10}", label=label)  # fmt: skip
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("DEM orifice width D [grain diameters]")
    ax.set_ylabel(r"$P_\mathrm{jam}^\mathrm{DEM} - P_\mathrm{jam}^\mathrm{CA}$")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(title or r"residuals at the DEM points")
    return ax


# -- pictures of a state -------------------------------------------------------------------------
def grains(snapshot: dict, arch=None, ax=None, forces: bool = True, title=None):
    """Discs, walls, the arch (red) and the normal contact forces of a DEM state (Fig. 8).

    ``snapshot`` holds ``pos`` (N, 2) and ``radius`` (N,) in grain diameters, optionally
    ``alive`` (N,) bool, ``walls`` (K, 4) segments x0, y0, x1, y1, and the contacts as
    ``pairs`` (M, 2) grain indices (``j = -1 - w`` for wall ``w``) with ``fn`` (M,) normal force
    magnitudes [m g]. Forces are drawn as segments between the centres (to the touching point for
    a wall) with width proportional to ``fn``; ``arch`` holds the indices of the arch grains.
    Returns the axes.
    """
    from matplotlib.collections import EllipseCollection, LineCollection

    ax = _axes(ax, figsize=(5.5, 6.4))
    pos = np.asarray(snapshot["pos"], float).reshape(-1, 2)
    rad = np.asarray(snapshot["radius"], float).reshape(-1)
    alive = np.asarray(snapshot.get("alive", np.ones(len(pos), bool)), bool).reshape(-1)
    in_arch = np.zeros(len(pos), bool)
    if arch is not None and len(arch):
        in_arch[np.asarray(arch, int)] = True
    colors = np.where(in_arch[alive][:, None], [[0.85, 0.1, 0.1, 1.0]], [[0.7, 0.75, 0.85, 1.0]])
    d = 2 * rad[alive]
    ax.add_collection(
        EllipseCollection(
            d,
            d,
            np.zeros_like(d),
            units="xy",
            offsets=pos[alive],
            offset_transform=ax.transData,
            facecolors=colors,
            edgecolors="0.3",
            linewidths=0.3,
        )
    )
    walls = np.asarray(snapshot.get("walls", np.zeros((0, 4))), float).reshape(-1, 4)
    if len(walls):
        ax.add_collection(LineCollection(walls.reshape(-1, 2, 2), colors="k", linewidths=2))
    pairs = np.asarray(snapshot.get("pairs", np.zeros((0, 2))), int).reshape(-1, 2)
    fn = np.asarray(snapshot.get("fn", np.zeros(len(pairs))), float).reshape(-1)
    if forces and len(pairs):
        seg, f = force_segments(pos, pairs, fn, walls)
        if len(seg) and np.nanmax(f) > 0:
            lw = 0.3 + 3.5 * np.clip(f, 0, None) / np.nanmax(f)
            ax.add_collection(LineCollection(seg, colors="k", linewidths=lw, alpha=0.8))
    if alive.any():
        lo = pos[alive].min(axis=0) - 1.5
        hi = pos[alive].max(axis=0) + 1.5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(min(lo[1], -2.5), hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    ax.set_title(title or "grains, arch (red) and normal contact forces")
    return ax


def force_segments(pos, pairs, fn, walls):
    """Segments of the contact force network: centre to centre for two grains, centre to the
    nearest point of the wall for ``j = -1 - w``. Returns (segments (M, 2, 2), fn (M,))."""
    pos = np.asarray(pos, float)
    pairs = np.asarray(pairs, int).reshape(-1, 2)
    fn = np.asarray(fn, float).reshape(-1)
    walls = np.asarray(walls, float).reshape(-1, 4)
    i, j = pairs[:, 0], pairs[:, 1]
    grain = j >= 0
    w = -1 - j
    wall = (~grain) & (w < len(walls))
    a = pos[i[grain]]
    b = pos[j[grain]]
    segs = [np.stack([a, b], axis=1)]
    if wall.any():
        p = pos[i[wall]]
        wa, wb = walls[w[wall], :2], walls[w[wall], 2:]
        t = np.clip(np.sum((p - wa) * (wb - wa), axis=1) / np.sum((wb - wa) ** 2, axis=1), 0, 1)
        segs.append(np.stack([p, wa + t[:, None] * (wb - wa)], axis=1))
    return np.concatenate(segs), np.concatenate([fn[grain], fn[wall]])
