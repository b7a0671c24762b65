"""Figs. 2 and 3: mean grains out and P_jam against D at the representative friction, the CA
(calibrated, with the raw CA faded) beside the DEM (its measured points and its line's
posterior), on one D axis."""

from __future__ import annotations

from clog.pipeline.report import plots
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    NO_DEM,
    Section,
    caption,
    ci,
    fig_ref,
    no_data,
    panels,
    save_fig,
)


def n_grains(data: ReportData) -> int:
    """The silo's grain count (the most grains that can leave)."""
    ca = data.ca
    if ca is not None and "n_grains" in ca and len(ca):
        return int(ca["n_grains"].iloc[0])
    return int(data.results.refine.silo.get("n_grains", 200))


def ca_tables(data: ReportData) -> dict:
    """The CA tables a figure draws, the calibrated (the CA) first, then the raw (faded)."""
    out = {}
    if data.cal is not None:
        out["ca_calibrated"] = data.cal
    if data.raw is not None:
        out["ca_raw"] = data.raw
    return out


def _d_range(data: ReportData):
    lo, hi = float(data.ca["D"].min()), float(data.ca["D"].max())
    d = data.dem_base()
    if len(d):
        lo, hi = min(lo, float(d["D"].min())), max(hi, float(d["D"].max()))
    return lo - 0.1, hi + 0.1


def _vs_D(data: ReportData, name: str, y: str):
    """The two panels of a figure against D at the representative friction."""
    fig, axes = panels(2, height=3.8, sharex=True, sharey=True)
    N = n_grains(data)
    y_max = None if y == "p_jam" else N
    mu_ca = data.ca_mu(data.rep_mu)
    plots.model_curves(ca_tables(data), "D", y, {"mu": [mu_ca]}, ax=axes[0], y_max=y_max,
                       title=f"CA at mu = {mu_ca:g}")  # fmt: skip
    rows = {}
    if y == "p_jam":
        for model in ("ca_calibrated", "ca_raw"):
            rows[model] = data.row(model, mu_ca)
            plots.d50_marker(axes[0], rows[model], model)
    if data.has_dem:
        curves = data.curves[data.curves["variant"] == ""] if y == "p_jam" else None
        plots.dem_points(data.dem_base(), "D", y, {"mu": [data.rep_mu]}, ax=axes[1],
                         y_max=y_max, curves=curves)  # fmt: skip
        if y == "p_jam":
            rows["dem"] = data.row("dem", data.rep_mu)
            plots.d50_marker(axes[1], rows["dem"], "dem")
        plots.set_title(axes[1], f"DEM at mu = {data.rep_mu:g}", fontsize=10)
        if axes[1].get_legend_handles_labels()[0]:
            plots.legend(axes[1], fontsize=7)
    else:
        no_data(axes[1])
        plots.set_title(axes[1], "DEM")
    if axes[0].get_legend_handles_labels()[0]:
        plots.legend(axes[0], fontsize=7)
    axes[0].set_xlim(*_d_range(data))
    path = save_fig(fig, data.out / f"{name}.png")
    return path, mu_ca, rows, N


def _rep_text(data: ReportData, mu_ca: float) -> dict:
    return {"rep": f"{data.rep_mu:g}", "mu_ca": f"{mu_ca:g}", "has_dem": data.has_dem,
            "same": abs(mu_ca - data.rep_mu) < 1e-9, "ca_name": data.ca_name,
            "calibrated": data.cal is not None, "no_dem": NO_DEM}  # fmt: skip


def _runs(data: ReportData, mu_ca: float) -> dict:
    d = data.dem_base()
    d = d[abs(d["mu"] - data.rep_mu) < 1e-9] if len(d) else d
    ca = data.ca[abs(data.ca["mu"] - mu_ca) < 1e-9]
    return {"dem_runs": int(d["runs"].sum()) if len(d) else 0,
            "dem_points": len(d), "ca_runs": int(ca["runs"].sum())}  # fmt: skip


def nout_vs_D(data: ReportData) -> Section:
    path, mu_ca, _, N = _vs_D(data, "nout_vs_D", "n_out_mean")
    text = caption("nout_vs_D", N=N, **_rep_text(data, mu_ca), **_runs(data, mu_ca))
    return Section(f"Mean grains out against D ({fig_ref(2)})", "nout_vs_D", text, path)


def pjam_vs_D(data: ReportData) -> Section:
    path, mu_ca, rows, _ = _vs_D(data, "pjam_vs_D", "p_jam")
    d50 = {k: ci(r["D50"], r["D50_low"], r["D50_high"]) for k, r in rows.items() if r}
    text = caption("pjam_vs_D", d50=d50, **_rep_text(data, mu_ca), **_runs(data, mu_ca))
    return Section(f"P_jam against D at fixed friction ({fig_ref(3)})", "pjam_vs_D", text, path)
