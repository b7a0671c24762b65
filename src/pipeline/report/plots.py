"""The report's own figures. Each takes ``ax=None`` (a new figure when absent) and returns the
axes; they draw results, they compute nothing."""

from __future__ import annotations

import numpy as np
import pandas as pd

from clog.pipeline import figures
from clog.pipeline.figure_style import legend, nonneg, set_title

__all__ = ["legend", "set_title"]  # the sections draw their titles and legends with these

STYLE = {
    "dem": {"color": "k", "marker": "s", "label": "DEM"},
    "ca_calibrated": {"color": "C0", "marker": "o", "label": "calibrated CA"},
    "ca_raw": {"color": "C1", "marker": "^", "label": "raw CA", "alpha": 0.45},
}
"""How each model is drawn: the DEM in black squares, the calibrated CA in blue, the raw CA in
faded orange (the calibrated CA is *the* CA where the study has one)."""


def _axes(ax, figsize=(6.0, 4.3)):
    if ax is None:
        _, ax = figures.plt.subplots(figsize=figsize, constrained_layout=True)
    return ax


def d50_vs_mu(transition: pd.DataFrame, ax=None, title: str | None = None):
    """D50 against mu of every model of ``transition.csv`` (base scene), with its 95 %
    interval: the DEM's as points with bars, each CA's as a line with a band; the raw CA faded.
    """
    ax = _axes(ax)
    t = transition[transition["variant"] == ""]
    for model in ("ca_raw", "ca_calibrated", "dem"):
        g = t[(t["model"] == model) & np.isfinite(t["D50"].to_numpy(float))].sort_values("mu")
        if g.empty:
            continue
        st = STYLE[model]
        mu, d = g["mu"].to_numpy(float), g["D50"].to_numpy(float)
        lo, hi = g["D50_low"].to_numpy(float), g["D50_high"].to_numpy(float)
        if model == "dem":
            ax.errorbar(mu, d, yerr=nonneg(np.vstack([d - lo, hi - d])), fmt="s", color="k",
                        ms=6, capsize=3, label="DEM", zorder=5)  # fmt: skip
        else:
            alpha = st.get("alpha", 1.0)
            ax.fill_between(mu, lo, hi, color=st["color"], alpha=0.18 * alpha, lw=0)
            ax.plot(mu, d, "-", marker=st["marker"], ms=3, color=st["color"], alpha=alpha,
                    label=st["label"])  # fmt: skip
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"$D_{50}$ [grain diameters]")
    set_title(ax, title or r"$D_{50}(\mu)$ with 95 % intervals (transition.csv)", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=8)
    return ax


def refine_progress(history: pd.DataFrame, target: float | None = None, ax=None,
                    title: str | None = None):  # fmt: skip
    """Each DEM line's D50 95 % half-width against the DEM CPU seconds it had cost, round by
    round (the refine's history), on log axes, with the refine's target."""
    ax = _axes(ax)
    h = history[history["variant"] == ""]
    for i, (mu, g) in enumerate(h.groupby("mu", sort=True)):
        g = g.sort_values("round")
        ok = np.isfinite(g["halfwidth"].to_numpy(float)) & (g["cpu_s"].to_numpy(float) > 0)
        if ok.any():
            ax.plot(g["cpu_s"][ok], g["halfwidth"][ok], "-o", ms=3, color=f"C{i % 10}",
                    label=rf"$\mu$ = {mu:g}")  # fmt: skip
    if target is not None:
        ax.axhline(target, color="0.3", ls=":", lw=1, label=f"target ±{target:g} d")
    if ax.has_data():
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel("DEM CPU s spent on the line")
    ax.set_ylabel(r"$D_{50}$ 95 % half-width [d]")
    set_title(ax, title or "the answer's error against its run time, round by round",
                 fontsize=10)  # fmt: skip
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=7, ncol=2)
    return ax


def model_curves(tables: dict, x: str, y: str, at: dict, ax=None, y_max: float | None = None,
                 title: str | None = None):  # fmt: skip
    """``y`` against ``x`` of each CA table in ``tables`` (name -> point table, name a key of
    :data:`STYLE`) at the fixed values ``at`` (column -> value, e.g. {"mu": 0.6}), with 95 %
    intervals (Wilson for P_jam, 1.96 s.e.m. for means, clipped to [0, ``y_max``]); the raw CA
    faded. One curve per value of ``at``'s list values."""
    ax = _axes(ax)
    ((col, values),) = at.items()
    for name, t in tables.items():
        if t is None:
            continue
        st = STYLE[name]
        for j, v in enumerate(values):
            g = t[np.isclose(t[col].to_numpy(float), v, rtol=0, atol=1e-9)].sort_values(x)
            if g.empty:
                continue
            yv, lo, hi = _interval(g, y, y_max)
            color = f"C{j % 10}" if len(values) > 1 else st["color"]
            alpha = st.get("alpha", 1.0)
            ax.fill_between(g[x], lo, hi, color=color, alpha=0.15 * alpha, lw=0)
            ls = "--" if name == "ca_raw" else "-"
            lab = f"{st['label']}, {_sym(col)} = {v:g}"
            ax.plot(g[x], yv, ls, marker=st["marker"], ms=3, color=color, alpha=alpha,
                    label=lab)  # fmt: skip
    _labels(ax, x, y, y_max)
    if title:
        set_title(ax, title, fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=7)
    return ax


def _sym(col: str) -> str:
    return r"$\mu$" if col == "mu" else col


def _interval(g: pd.DataFrame, y: str, y_max: float | None):
    v = g[y].to_numpy(float)
    if y == "p_jam":
        return v, g["p_jam_low"].to_numpy(float), g["p_jam_high"].to_numpy(float)
    base = y[: -len("_mean")] if y.endswith("_mean") else y
    sem = g[f"{base}_sem"].to_numpy(float) if f"{base}_sem" in g else np.zeros_like(v)
    half = 1.959963984540054 * np.nan_to_num(sem)
    # a grain count lies in [0, y_max]: its interval is cut at 0 even where y_max is not known
    return v, np.clip(v - half, 0, y_max), np.clip(v + half, 0, y_max)


AXIS = {
    "D": "orifice width D [grain diameters]",
    "mu": r"friction coefficient $\mu$",
    "p_jam": r"$P_\mathrm{jam}$ (95 % interval)",
    "n_out_mean": r"mean grains out $N_\mathrm{out}$ (95 %)",
    "remaining_mean": "mean grains remaining (95 %)",
}


def _labels(ax, x: str, y: str, y_max: float | None):
    ax.set_xlabel(AXIS.get(x, x))
    ax.set_ylabel(AXIS.get(y, y))
    if y == "p_jam":
        ax.set_ylim(-0.03, 1.03)
    elif y_max is not None:  # a margin each side: a mean of 0 or N is not drawn on the spine
        ax.set_ylim(-0.03 * y_max, 1.03 * y_max)


def dem_points(dem: pd.DataFrame, x: str, y: str, at: dict, ax=None, y_max=None,
               curves: pd.DataFrame | None = None, label: str = "DEM"):  # fmt: skip
    """The DEM's measured points (``dem``: the refine's point table) of ``y`` against ``x`` at
    the values ``at``, with 95 % intervals; with ``curves`` (the refine's line posteriors) and
    ``y`` = "p_jam", each value's posterior median and 95 % band beside them."""
    ax = _axes(ax)
    ((col, values),) = at.items()
    for j, v in enumerate(values):
        color = f"C{j % 10}" if len(values) > 1 else "k"
        g = dem[np.isclose(dem[col].to_numpy(float), v, rtol=0, atol=1e-9) & (dem["runs"] > 0)]
        g = g.sort_values(x)
        if curves is not None and y == "p_jam" and len(curves):
            c = curves[np.isclose(curves[col].to_numpy(float), v, rtol=0, atol=1e-9)]
            if col == "D":
                c = c[c["slice"].astype(bool)] if "slice" in c else c
            c = c.sort_values(x)
            if len(c):
                ax.fill_between(c[x], c["p_jam_low"], c["p_jam_high"], color=color, alpha=0.15,
                                lw=0)  # fmt: skip
                ax.plot(c[x], c["p_jam"], "-", color=color, lw=1.2,
                        label=f"{label} posterior, {_sym(col)} = {v:g}")  # fmt: skip
        if g.empty:
            continue
        yv, lo, hi = _interval(g, y, y_max)
        ax.errorbar(g[x], yv, yerr=nonneg(np.vstack([yv - lo, hi - yv])), fmt="s", ms=5,
                    color=color, capsize=2, lw=0.8, ls="none" if curves is not None else "-",
                    label=f"{label} measured, {_sym(col)} = {v:g}")  # fmt: skip
    _labels(ax, x, y, y_max)
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=7)
    return ax


def d50_marker(ax, row: dict | None, model: str, y: float = 0.5):
    """A model's D50 (a ``transition.csv`` row) as a bar of its 95 % interval at P = ``y``."""
    if row is None or not np.isfinite(float(row["D50"])):
        return ax
    st = STYLE[model]
    d, lo, hi = float(row["D50"]), float(row["D50_low"]), float(row["D50_high"])
    ax.errorbar([d], [y], xerr=nonneg(np.array([[d - lo], [hi - d]])), fmt="|", ms=14, mew=2,
                color=st["color"], alpha=st.get("alpha", 1.0), capsize=4, zorder=6,
                label=f"{st['label']} D50 = {d:.3f} [{lo:.3f}, {hi:.3f}]")  # fmt: skip
    return ax


def residuals(comps: dict, ax=None, title: str | None = None):
    """DEM - CA P_jam at the DEM's points against D, with Newcombe's 95 % interval, for each
    CA in ``comps`` (name -> :func:`clog.pipeline.compare.pjam_comparison` table, name a key
    of :data:`STYLE`); the CAs offset slightly in D so both can be seen."""
    ax = _axes(ax)
    ax.axhline(0, color="0.5", lw=0.8)
    for i, (name, c) in enumerate(comps.items()):
        if c is None or c.empty:
            continue
        st = STYLE[name]
        d = c["dp"].to_numpy(float)
        err = nonneg(np.vstack([d - c["dp_low"].to_numpy(float), c["dp_high"].to_numpy(float) - d]))
        ax.errorbar(c["D"].to_numpy(float) + 0.02 * (i - 0.5), d, yerr=err, fmt=st["marker"],
                    ms=4, capsize=2, lw=0.8, color=st["color"], alpha=st.get("alpha", 1.0),
                    label=f"DEM - {st['label']}")  # fmt: skip
    ax.set_xlabel(AXIS["D"])
    ax.set_ylabel(r"$P_\mathrm{DEM} - P_\mathrm{CA}$ (95 % Newcombe)")
    ax.set_ylim(-1.05, 1.05)
    set_title(ax, title or "residuals at the DEM's points", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        legend(ax, fontsize=7)
    return ax
