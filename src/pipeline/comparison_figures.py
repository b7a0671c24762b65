"""Figures of how well the CA predicts the DEM: the P_jam and D50 differences per point and
friction, the D50 calibration line, the error against run time, and both models' P_jam against D
with the residuals at the DEM points. Each takes ``ax=None`` and returns the axes; importable
from :mod:`pipeline.figures` too.

Intervals are 95 % unless a label says otherwise (the D50 differences and the calibration points
are +- 1 s.e., as their labels say).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from clog.pipeline.figure_style import (
    MARKERS,
    legend,
    new_axes,
    nonneg,
    set_title,
    set_xlabel,
    set_ylabel,
    short,
)

if TYPE_CHECKING:
    import pandas as pd


def pjam_difference(diff: pd.DataFrame, ax=None, title=None):
    """P_jam(DEM) - P_jam(CA at the mapped point) per DEM point, with its 95 % interval.

    ``diff`` has columns D, mu, dp, dp_low, dp_high (see ``pipeline.report.pjam_comparison``);
    one curve per DEM mu against the DEM's D.
    """
    ax = new_axes(ax)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ok = diff[np.isfinite(diff["dp"].to_numpy(float))]
    for i, (m, g) in enumerate(ok.groupby("mu", sort=True)):
        g = g.sort_values("D")
        dp = g["dp"].to_numpy(float)
        err = np.vstack([dp - g["dp_low"].to_numpy(float), g["dp_high"].to_numpy(float) - dp])
        ax.errorbar(
            g["D"].to_numpy(float),
            dp,
            yerr=nonneg(err),
            fmt=MARKERS[i % len(MARKERS)],
            ms=4,
            capsize=2,
            color=f"C{i % 10}",
            label=rf"$\mu$ = {short(m)}",
        )
    ax.set_ylim(-1.05, 1.05)
    set_xlabel(ax, "DEM orifice width D [grain diameters]")
    set_ylabel(ax, r"$P_\mathrm{jam}^\mathrm{DEM} - P_\mathrm{jam}^\mathrm{CA}$ (95 % interval)")
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    set_title(ax, title or r"DEM minus CA: $P_\mathrm{jam}$ per point")
    return ax


def d50_difference(d50: pd.DataFrame, ax=None, title=None):
    """D50(DEM) - D50(CA mapped to DEM units) against the DEM's friction, +- 1 s.e.

    ``d50`` has columns mu, dD50, dD50_se (see ``pipeline.report.d50_comparison``).
    """
    ax = new_axes(ax)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ok = d50[np.isfinite(d50["dD50"].to_numpy(float))].sort_values("mu")
    ax.errorbar(
        ok["mu"].to_numpy(float),
        ok["dD50"].to_numpy(float),
        yerr=nonneg(ok["dD50_se"].to_numpy(float)),
        fmt="o",
        ms=5,
        capsize=2,
        color="C2",
    )
    set_xlabel(ax, r"DEM friction $\mu$")
    set_ylabel(ax, r"$D_{50}^\mathrm{DEM} - (a D_{50}^\mathrm{CA} + b)$ [d] ($\pm$ 1 s.e.)")
    set_title(ax, title or r"DEM minus mapped CA: $D_{50}$ per friction")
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
    ax = new_axes(ax)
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
    set_xlabel(ax, r"CA $D_{50}$ at the matching $\mu$ [CA grain diameters]")
    set_ylabel(ax, r"DEM $D_{50}$ [grain diameters]")
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    set_title(ax, title or r"$D_{50}$ line: DEM against CA (a check of the mapping)")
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


def pjam_models_vs_D(dem: pd.DataFrame, curves: dict | None = None, ax=None, title=None):
    """P_jam against D at one friction: the DEM's points and the CA's curves.

    ``dem`` has columns D, p_jam, p_jam_low, p_jam_high (95 % Wilson): markers with error bars.
    ``curves`` maps a label to a DataFrame with columns D, p_jam and optionally p_jam_low,
    p_jam_high (a CA's measured P_jam at its grid widths, e.g. a screen's rows at this friction):
    a line through its points (a dot at each) and its interval as a band. Returns the axes.
    """
    ax = new_axes(ax)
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
        ax.errorbar(d["D"].to_numpy(float), p, yerr=nonneg(err), fmt="s", ms=5, capsize=2,
                    color="k", label="DEM (95 % Wilson)", zorder=3)  # fmt: skip
    ax.set_ylim(-0.03, 1.03)
    set_xlabel(ax, "orifice width D [grain diameters]")
    set_ylabel(ax, r"$P_\mathrm{jam}$")
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    set_title(ax, title or r"$P_\mathrm{jam}$ against D")
    return ax


def pjam_residuals(residuals: dict, ax=None, title=None, band=None):
    """P_DEM - P_CA at the DEM points, one marker set per CA (e.g. raw and calibrated).

    ``residuals`` maps a label to a DataFrame with columns D, dp and optionally dp_low, dp_high
    (its 95 % interval, e.g. Newcombe's; ``pipeline.report.pjam_comparison``). Points of the
    different labels are offset slightly in D so that their bars do not overlap. ``band``
    (optional) is drawn as a grey band +- band about 0. Returns the axes.
    """
    ax = new_axes(ax)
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
            yerr = nonneg(np.vstack([dp - r["dp_low"].to_numpy(float),
                                      r["dp_high"].to_numpy(float) - dp]))  # fmt: skip
        ax.errorbar(x, dp, yerr=yerr, fmt=MARKERS[i % len(MARKERS)], ms=4, capsize=2,
                    color=f"C{(i + 1) % 10}", label=label)  # fmt: skip
    ax.set_ylim(-1.05, 1.05)
    set_xlabel(ax, "DEM orifice width D [grain diameters]")
    set_ylabel(ax, r"$P_\mathrm{jam}^\mathrm{DEM} - P_\mathrm{jam}^\mathrm{CA}$")
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    set_title(ax, title or r"residuals at the DEM points")
    return ax
