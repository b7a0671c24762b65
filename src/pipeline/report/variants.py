"""Fig. 4: scene variants side by side. The DEM's variants (radius noise, agitation, ...) at
the friction where the refine ran them, against its base scene; the CA at the same friction
beside them (the lattice CA has no grain-size disorder or agitation of its own in a screen)."""

from __future__ import annotations

import numpy as np

from clog.pipeline import figures
from clog.pipeline.report import plots
from clog.pipeline.report.curves import ca_tables, n_grains
from clog.pipeline.report.data import ReportData, representative_mu
from clog.pipeline.report.page import Section, caption, cpu, fig_ref, page_size, save_fig

MARKERS = "s^vD<>p*h"


def variant_friction(data: ReportData) -> float | None:
    """The friction Fig. 4 draws: of the frictions the refine ran its variants at, the one
    nearest the representative friction."""
    d = data.dem
    mus = d.loc[(d["variant"] != "") & (d["runs"] > 0), "mu"] if len(d) else []
    return representative_mu(mus, data.rep_mu or 0.6) if len(mus) else None


def _dem_panel(data: ReportData, mu: float, y: str, ax, N: int):
    d = data.dem[(data.dem["runs"] > 0) & np.isclose(data.dem["mu"].to_numpy(float), mu)]
    for i, (v, g) in enumerate(d.groupby("variant", sort=True)):
        g = g.sort_values("D")
        yv, lo, hi = plots._interval(g, y, None if y == "p_jam" else N)
        ax.errorbar(g["D"], yv, yerr=plots.nonneg(np.vstack([yv - lo, hi - yv])),
                    marker=MARKERS[i % len(MARKERS)], ms=5, capsize=2, lw=1,
                    color="k" if v == "" else f"C{i % 10}", label=v or "base scene")  # fmt: skip
    plots._labels(ax, "D", y, None if y == "p_jam" else N)
    if ax.get_legend_handles_labels()[0]:
        plots.legend(ax, fontsize=7)


def variants(data: ReportData) -> Section:
    title = f"Scene variants side by side ({fig_ref(4)})"
    mu = variant_friction(data)
    if mu is None:
        mu = data.rep_mu if data.rep_mu is not None else 0.6
        return Section(title, "variants", caption("variants", absent=True, mu=f"{mu:g}"))
    N = n_grains(data)
    fig, axes = figures.plt.subplots(2, 2, figsize=page_size(10, 6.8), constrained_layout=True,
                                     sharex=True, squeeze=False)  # fmt: skip
    mu_ca = data.ca_mu(mu)
    for row, y in enumerate(("n_out_mean", "p_jam")):
        y_max = None if y == "p_jam" else N
        plots.model_curves(ca_tables(data), "D", y, {"mu": [mu_ca]}, ax=axes[row, 0],
                           y_max=y_max, title=f"CA at mu = {mu_ca:g} (no variants)")  # fmt: skip
        _dem_panel(data, mu, y, axes[row, 1], N)
        plots.set_title(axes[row, 1], f"DEM at mu = {mu:g}: base scene and variants", fontsize=10)
    path = save_fig(fig, data.out / "variants.png")
    d = data.dem[(data.dem["runs"] > 0) & np.isclose(data.dem["mu"].to_numpy(float), mu)]
    per = [(v or "base scene", int(g["runs"].sum()), cpu(g["cpu_s"].sum()))
           for v, g in d.groupby("variant", sort=True)]  # fmt: skip
    others = sorted({float(m) for m in data.dem.loc[data.dem["variant"] != "", "mu"]} - {mu})
    text = caption("variants", absent=False, mu=f"{mu:g}", mu_ca=f"{mu_ca:g}", per=per,
                   others=", ".join(f"{m:g}" for m in others), N=N,
                   has_base=bool((d["variant"] == "").any()))  # fmt: skip
    return Section(title, "variants", text, path)
