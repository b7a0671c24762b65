"""The tables: the DEM's points inline, every point of the study in ``points.csv`` (the CA's
hundreds of rows linked, not inline), and ``transition.csv``."""

from __future__ import annotations

import numpy as np
import pandas as pd

from clog.pipeline.points import varying_parameters
from clog.pipeline.report.curves import n_grains
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import Section, caption, ci, cpu, num, table, write_csv
from clog.pipeline.stats import Z95


def bounded(mean, sem, N: int) -> str:
    """``mean [lo, hi]``: the mean with its 95 % interval mean -+ 1.96 s.e.m. clipped to
    [0, N]."""
    m, s = float(mean), float(sem)
    if not np.isfinite(m):
        return "n/a"
    h = Z95 * s if np.isfinite(s) else 0.0
    return f"{m:.1f} [{max(0.0, m - h):.1f}, {min(float(N), m + h):.1f}]"


def display_points(t: pd.DataFrame, N: int) -> pd.DataFrame:
    """A point table for the page: variant, role, D, mu, the outcomes, P_jam with its Wilson
    interval, mean N_out and remaining grains with their 95 % intervals inside [0, N], CPU s."""
    cols = {"variant": t["variant"].replace("", "base")}
    if "role" in t:
        cols["role"] = t["role"]
    cols.update({
        "D": t["D"].map("{:g}".format), "mu": t["mu"].map("{:g}".format), "runs": t["runs"],
        "jammed / flowed / timeout / unstable": [
            f"{a:.0f} / {b:.0f} / {c:.0f} / {d:.0f}" for a, b, c, d in zip(
                t["n_jammed"], t["n_flowed"], t["n_timeout"], t["n_unstable"], strict=True)],
        "P_jam [95 % Wilson]": [ci(p, lo, hi) for p, lo, hi in zip(
            t["p_jam"], t["p_jam_low"], t["p_jam_high"], strict=True)],
        f"mean N_out [95 %, in 0..{N}]": [bounded(v, s, N) for v, s in zip(
            t["n_out_mean"], t["n_out_sem"], strict=True)],
        f"mean remaining [95 %, in 0..{N}]": [bounded(v, s, N) for v, s in zip(
            t["remaining_mean"], t["remaining_sem"], strict=True)],
        "CPU s": t["cpu_s"].map(cpu),
    })  # fmt: skip
    return pd.DataFrame(cols)


def display_transition(t: pd.DataFrame) -> pd.DataFrame:
    from clog.pipeline import transition as tr

    return pd.DataFrame({
        "model": t["model"].map(lambda m: tr.MODEL_NAMES.get(m, m)),
        "variant": t["variant"].replace("", "base"), "mu": t["mu"].map("{:g}".format),
        "D50 [95 %]": [ci(v, lo, hi) for v, lo, hi in zip(t["D50"], t["D50_low"], t["D50_high"],
                                                          strict=True)],
        "width": t["width"].map(num), "bracketed": t["bracketed"].map({True: "yes", False: "no"}),
        "target met": t["target_met"].map({True: "yes", False: "no"}).fillna(""),
        "widths (window)": [f"{p} ({num(a, 'g')}..{num(b, 'g')})" for p, a, b in zip(
            t["points"], t["window_low"], t["window_high"], strict=True)],
        "runs": t["runs"], "CPU s": t["cpu_s"].map(cpu),
    })  # fmt: skip


def tables(data: ReportData) -> Section:
    out = data.out
    pts = data.points
    csv_frame = pts.copy()
    for m in ("ca", "dem"):
        vary = varying_parameters(pts, m)
        for c in vary.columns:
            if c == "fingerprint":
                continue
            if c not in csv_frame:
                csv_frame[c] = pd.Series(dtype=object)
            csv_frame.loc[vary.index, c] = vary[c]
    points_csv = write_csv(out / "points.csv", csv_frame)
    N = n_grains(data)
    result = []
    result.append(table("Transition lines (transition.csv): one row per model, variant and"
                        " friction; D50 with its 95 % interval", display_transition(
                            data.transition), write_csv(out / "transition.csv", data.transition),
                        "transition-lines"))  # fmt: skip
    if data.has_dem:
        dem = data.dem[data.dem["runs"] > 0]
        result.append(table("DEM points of the refine (refine.csv)", display_points(dem, N),
                            write_csv(out / "refine.csv", dem), "points-dem"))  # fmt: skip
    n_ca = int((pts["model"] == "ca").sum()) if len(pts) else 0
    result.append(table(f"Every point of the study, {len(pts)} rows ({n_ca} CA): linked, not"
                        " shown", pts, points_csv, "points", inline=False))  # fmt: skip
    text = caption("tables", n=len(pts), n_ca=n_ca)
    return Section("Tables", "tables", text, None, result)
