"""Error against run time: each model's P_jam error against the CPU seconds it cost, the CAs'
total error with their bias against the DEM, and what one answer costs in each model
(:mod:`clog.pipeline.costs`)."""

from __future__ import annotations

import math

import pandas as pd

from clog.pipeline import compare, costs, figures
from clog.pipeline.report.data import ReportData
from clog.pipeline.report.page import (
    Section,
    caption,
    cpu,
    num,
    percent,
    pm,
    table,
    write_csv,
)

NAMES = {"raw": "raw CA", "cal": "calibrated CA"}


def biases(data: ReportData) -> dict:
    """Each CA's bias against the DEM: its held-out mean |P_CA - P_DEM| inside the open band
    (the calibration's cross-validation), "raw" and "cal"; NaN where unknown."""
    cal = data.results.calibration
    cv = cal.cv if cal is not None else None
    return {
        "raw": compare.cv_bias(cv, "raw"),
        "cal": compare.cv_bias(cv, "cal") if data.cal is not None else math.nan,
    }


def curves(data: ReportData, bias: dict) -> dict:
    """The error-against-CPU curves: per current CA screen its best-measured point, with the
    total error where its bias is known; the DEM's three best-measured base points (bias 0)."""
    df = data.realizations
    out = {}
    for key, t in (("raw", data.raw), ("cal", data.cal)):
        if t is None:
            continue
        sub = df[df["point_id"].isin(t["point_id"])]
        for label, c in costs.convergence(sub, 1, NAMES[key]).items():
            if math.isfinite(bias[key]):
                c = c.assign(bias=bias[key], total=compare.total_error(c["halfwidth"], bias[key]))
            out[label] = c
    if data.has_dem:
        sub = df[df["point_id"].isin(data.dem_base()["point_id"])]
        for label, c in costs.convergence(sub, 3, "DEM").items():
            out[label] = c.assign(bias=0.0, total=c["halfwidth"])
    return out


def cost(data: ReportData) -> Section:
    df, out = data.realizations, data.out
    bias = biases(data)
    conv = curves(data, bias)
    ax = figures.error_vs_cpu(conv)
    path = out / "error_vs_cpu.png"
    figures.save(ax, path)
    table_ = costs.cost_table(df)
    n_star = costs.runs_for_halfwidth()
    disp = pd.DataFrame({
        "model": table_["model"].map(costs.MODEL_NAMES),
        "points": table_["points"], "realizations": table_["realizations"],
        "CPU s": table_["cpu_s"].map(cpu),
        "CPU s per realization ± 1 s.e.m.": [pm(*v) for v in zip(
            table_["cpu_per_run"], table_["cpu_per_run_sem"], strict=True)],
        f"CPU s for one point at ±{costs.TARGET_HALFWIDTH} ({n_star} runs) ± 1 s.e.m.": [
            pm(*v) for v in zip(table_["cpu_for_target"], table_["cpu_for_target_sem"],
                                strict=True)],
        "CPU share at 0.05 < P_jam < 0.95": table_["cpu_share_open"].map(percent),
    })  # fmt: skip
    known = {NAMES[k]: b for k, b in bias.items() if math.isfinite(b)}
    cheaper = {}
    if "dem_over_ca" in table_ and known:
        for name, (runs, ratio) in costs.cheaper_at_equal_error(table_, known).items():
            if name != "dem":
                cheaper[name] = (
                    "never" if math.isinf(runs) else int(runs),
                    f"{ratio:.3g}" if math.isfinite(ratio) else "",
                )
    ratio = None
    if "dem_over_ca" in table_:
        ratio = pm(table_["dem_over_ca"].iloc[0], table_["dem_over_ca_se"].iloc[0])
    conv_all = (
        pd.concat([c.assign(curve=k) for k, c in conv.items()], ignore_index=True)
        if conv
        else pd.DataFrame(columns=["curve", "n", "cpu_s", "halfwidth"])
    )
    text = caption(
        "cost", n_star=n_star, target=costs.TARGET_HALFWIDTH,
        bias={NAMES[k]: num(b) for k, b in bias.items() if math.isfinite(b)},
        cheaper=cheaper, ratio=ratio, has_dem=data.has_dem,
        calibrated=data.cal is not None,
    )  # fmt: skip
    tables = [table("Run time (cost.csv; CPU s per realization ± 1 s.e.m.)", disp,
                    write_csv(out / "cost.csv", table_), "cost"),
              table("", None, write_csv(out / "convergence.csv", conv_all))]  # fmt: skip
    return Section("Error against run time", "cost", text, path, tables)
