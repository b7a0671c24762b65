"""The calibration: the CA's parameters fitted to the DEM (whether the fit converged, their
intervals where the data pin them down), and how well it predicts a friction held out."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from clog.pipeline.compare import dem_points, noise_floor
from clog.pipeline.crossval import cv_summary
from clog.pipeline.figure_style import legend, nonneg, set_title
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    Section,
    caption,
    cell,
    ci,
    cpu,
    mus_text,
    num,
    panels,
    percent,
    save_fig,
    table,
    write_csv,
)

TITLE = "Calibrated CA: the CA fitted to the DEM"


def parameters(data: ReportData) -> pd.DataFrame:
    """Every calibratable CA parameter: its raw value (the screen's), its calibrated value, and
    its 95 % interval, or why it has none."""
    from clog.ca import CAParams

    cal = data.results.calibration
    f = cal.fit
    raw_ca = CAParams(D=3.0, mu=0.5, **cal.base)
    rows = []
    for k, v in f.values.items():
        lo, hi = f.low.get(k, math.nan), f.high.get(k, math.nan)
        if k not in f.free:
            interval = "fixed (not fitted)"
        elif math.isfinite(lo) and math.isfinite(hi):
            interval = f"[{lo:.3g}, {hi:.3g}]" + ("" if f.converged else " (not converged)")
        elif not f.converged:
            interval = "none: the fit did not converge"
        elif k in f.unpinned:
            interval = "none: the data do not pin it down"
        else:
            interval = "none: the information matrix is not positive definite"
        raw = cal.screened.get(k, getattr(raw_ca, k))
        rows.append({"parameter": k, "raw CA": cell(float(raw)),
                     "calibrated": f"{float(v):.4g}", "95 % interval": interval})  # fmt: skip
    return pd.DataFrame(rows)


def cv_display(cv: pd.DataFrame) -> pd.DataFrame:
    def err(a, e):
        return f"{a:.3f} ({e:+.3f})" if math.isfinite(a) else "n/a"

    return pd.DataFrame({
        "held-out mu": cv["mu"].map("{:g}".format),
        "DEM points (inside)": [f"{int(a)} ({int(b)})"
                                for a, b in zip(cv["points"], cv["points_inside"], strict=True)],
        "DEM D50": cv["D50_dem"].map(lambda v: num(v)),
        "raw CA D50 (error)": [err(a, e) for a, e in
                               zip(cv["D50_raw"], cv["err_D50_raw"], strict=True)],
        "held-out fit's predicted D50 [95 %] (error)": [
            f"{a:.3f} [{lo:.3f}, {hi:.3f}] ({e:+.3f})" if math.isfinite(a) else
            ("not predictable" if not ok else "n/a")
            for a, lo, hi, e, ok in zip(cv["D50_cal"], cv["D50_cal_low"], cv["D50_cal_high"],
                                        cv["err_D50_cal"], cv["predictable"], strict=True)],
        "mean |dP| raw": cv["mae_pjam_raw"].map(lambda v: num(v)),
        "mean |dP| calibrated": cv["mae_pjam_cal"].map(lambda v: num(v)),
        "within 0.15 raw": cv["within_015_raw"].map(percent),
        "within 0.15 calibrated": cv["within_015_cal"].map(percent),
    })  # fmt: skip


def _cv_figure(data: ReportData, cv: pd.DataFrame):
    fig, axes = panels(1, height=3.4, width=6.4)
    ax = axes[0]
    mu = cv["mu"].to_numpy(float)
    ax.axhline(0, color="0.5", lw=0.8)
    ax.plot(mu, cv["err_D50_raw"], "^--", color="C1", alpha=0.6, label="raw CA - DEM")
    e = cv["err_D50_cal"].to_numpy(float)
    lo = cv["D50_cal_low"].to_numpy(float) - cv["D50_cal"].to_numpy(float)
    hi = cv["D50_cal_high"].to_numpy(float) - cv["D50_cal"].to_numpy(float)
    ax.errorbar(mu, e, yerr=nonneg(np.vstack([-lo, hi])), fmt="o-", color="C0", capsize=3,
                label="CA fitted without that friction - DEM")  # fmt: skip
    ax.set_xlabel(r"held-out friction $\mu$")
    ax.set_ylabel(r"$D_{50}$ error [grain diameters]")
    set_title(ax, "leave-one-friction-out: D50 error at the held-out friction", fontsize=10)
    legend(ax, fontsize=8)
    return save_fig(fig, data.out / "calibration_cv.png")


def calibration(data: ReportData) -> Section:
    res = data.results
    cal = res.calibration
    if cal is None:
        why = res.notes.get("calibration", "")
        return Section(
            TITLE,
            "calibrated",
            caption(
                "calibration", absent=True, why=why, has_dem=data.has_dem, study=str(data.path)
            ),
        )
    f = cal.fit
    csv = write_csv(data.out / "calibration.csv", f.table())
    tables = [table("Calibrated CA parameters (calibration.csv): maximum likelihood; 95 %"
                    " interval from the observed information, NaN where it is not positive"
                    " definite" + ("" if f.converged else "; NOT CONVERGED"),
                    parameters(data), csv, "calibration")]  # fmt: skip
    ctx = dict(
        absent=False, free=", ".join(f.free), n_points=f.n_points, runs_dem=f.n_realizations,
        mus=mus_text(f.frictions), ca_runs=f.runs, ca_se=f"{0.5 / math.sqrt(f.runs):.3f}",
        seed=f.seed, nll0=f"{f.nll_start:.4g}",
        nll=f"{f.nll:.4g}", evaluations=f.evaluations, max_evaluations=f.max_evaluations,
        converged=f.converged, cpu=cpu(f.cpu_s), dem_note=res.calibration_dem_note(),
        calibrated_screen=data.cal is not None, note=res.notes.get("screen_calibrated", ""),
        study=str(data.path), has_cv=cal.cv is not None and len(cal.cv) > 0,
    )  # fmt: skip
    path = None
    if ctx["has_cv"]:
        cv = cal.cv.sort_values("mu").reset_index(drop=True)
        s = cv_summary(cv)
        floor = noise_floor(dem_points(cal.dem_counts), f.runs)
        ctx.update(cv={k: (num(v) if isinstance(v, float) else v) for k, v in s.items()},
                   unpredictable=", ".join(f"{m:g}" for m in s["not_predictable"]),
                   notes=[n for n in cv["note"] if isinstance(n, str) and n],
                   within_raw=percent(s["within_raw"]), within_cal=percent(s["within_cal"]),
                   floor=num(floor), has_floor=math.isfinite(floor))  # fmt: skip
        cv_csv = write_csv(data.out / "calibration_cv.csv", cv)
        tables.append(table("Leave-one-friction-out cross-validation (calibration_cv.csv): D50 in"
                            " grain diameters, error = CA - DEM; the DEM's and the raw CA's D50"
                            " are their rows of transition.csv, the prediction is the D50 of the"
                            " CA fitted to the other frictions only; |dP| = |P_CA - P_DEM| at the"
                            " held-out DEM points with 0.05 < P_DEM < 0.95 ('inside')",
                            cv_display(cv), cv_csv, "calibration-cv"))  # fmt: skip
        path = _cv_figure(data, cv)
    if cal.span is not None and len(cal.span):
        span = span_display(data, cal.span)
        tables.append(table("How the calibrated CA's D50 follows its span limit S_max(mu)"
                            " (calibration_span.csv): D50 from transition.csv, and the D50 of"
                            " the same CA with the span limit off", span,
                            write_csv(data.out / "calibration_span.csv", cal.span),
                            "calibration-span"))  # fmt: skip
        gaps = [g for g in span_gaps(data, cal.span) if math.isfinite(g)]
        ctx.update(has_span=True, gap_lo=num(min(gaps), "+.2f") if gaps else "n/a",
                   gap_hi=num(max(gaps), "+.2f") if gaps else "n/a")  # fmt: skip
    else:
        ctx.update(has_span=False)
    return Section(TITLE, "calibrated", caption("calibration", **ctx), path, tables)


def span_gaps(data: ReportData, span: pd.DataFrame) -> list[float]:
    """D50 - S_max at each friction of the span table, the D50 the calibrated CA's row of
    transition.csv (NaN where it has none)."""
    out = []
    for r in span.itertuples():
        row = data.row("ca_calibrated", r.mu)
        out.append(float(row["D50"]) - r.S_max if row else math.nan)
    return out


def span_display(data: ReportData, span: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for r, gap in zip(span.itertuples(), span_gaps(data, span), strict=True):
        row = data.row("ca_calibrated", r.mu)
        rows.append({
            "mu": f"{r.mu:g}", "S_max [d]": f"{r.S_max:.3f}",
            "calibrated CA D50 [95 %]": ci(row["D50"], row["D50_low"], row["D50_high"])
            if row else "n/a",
            "D50 - S_max": num(gap, "+.3f"),
            "D50 without the span limit [95 %]": ci(r.D50_free, r.D50_free_low,
                                                     r.D50_free_high),
        })  # fmt: skip
    return pd.DataFrame(rows)
