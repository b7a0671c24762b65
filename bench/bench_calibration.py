"""The calibrated CA against the DEM on held-out frictions, raw CA beside it (docs/calibration.md).

Reads the DEM reference data (tests/data/dem_reference.csv: the reference scene, 40 runs per
point, made by bench/make_dem_reference.py; provenance in the .json beside it), calibrates the
CA on the frictions of ``--train`` only (default mu = 0.25 and 0.75) and predicts those of
``--test`` (default 0, 0.5 and 1): each one's D50 and its per-point P_jam. Prints, per held-out
friction, the raw and the calibrated CA's D50 error (CA - DEM, in d) and the share of held-out
DEM points with P_jam in (0.05, 0.95) that each CA predicts within 0.15, then the goals:

  * |D50 error| <= 0.25 d at every held-out friction (calibrated CA);
  * P_jam within 0.15 at >= 80 % of the held-out points inside (0.05, 0.95) (pooled).

and the CPU seconds of the calibration against those of the DEM data it was fitted to.

    python bench/bench_calibration.py [--train 0.25,0.75] [--test 0,0.5,1] [--runs 300]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from clog.pipeline import calibrate as cb
from clog.pipeline.crossval import predict_held_out

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "dem_reference.csv"


def _floats(s: str) -> list[float]:
    return [float(v) for v in s.split(",") if v.strip()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--train", default="0.25,0.75")
    ap.add_argument("--test", default="0,0.5,1")
    ap.add_argument("--runs", type=int, default=cb.DEFAULT_RUNS, help="CA runs per point")
    ap.add_argument("--evaluations", type=int, default=220)
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    real = pd.read_csv(a.data)
    meta = json.loads(a.data.with_suffix(".json").read_text())
    counts = cb.dem_counts(real)
    train = counts[np.isin(counts["mu"], _floats(a.train))]
    test = counts[np.isin(counts["mu"], _floats(a.test))]
    dem_cpu = float(real.loc[np.isin(real["mu"], _floats(a.train)), "cpu_s"].sum())
    print(
        f"DEM reference data: {meta['realizations']} realizations at {meta['points']} points"
        f" ({meta['command']}, clog {meta['clog_version']}, {meta['date']})"
    )
    print(
        f"calibrate on mu = {a.train} ({len(train)} points, {int(train['n'].sum())} DEM runs,"
        f" {dem_cpu:.0f} DEM CPU s); predict mu = {a.test} ({len(test)} points)"
    )
    t0 = time.perf_counter()
    cal, table, _ = predict_held_out(
        train, test, runs=a.runs, workers=a.workers, max_evaluations=a.evaluations
    )
    wall = time.perf_counter() - t0
    print(
        f"\nfit: {cal.evaluations} likelihood evaluations, -log L {cal.nll_start:.1f} ->"
        f" {cal.nll:.1f}, {cal.cpu_s:.0f} CPU s of this process ({wall:.0f} s wall)"
    )
    print(cal.table().to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(
        "\nheld-out friction  D50 DEM   raw CA (err)     calibrated (err)   inside"
        "  within 0.15 raw / cal"
    )
    for r in table.itertuples():
        pred = (f"{r.D50_cal:5.2f} ({r.err_D50_cal:+5.2f})" if r.predictable else
                "not predictable")  # fmt: skip
        print(
            f"  mu = {r.mu:4.2f}       {r.D50_dem:6.3f}   {r.D50_raw:5.2f} ({r.err_D50_raw:+5.2f})"
            f"    {pred:<15}      {r.points_inside:3d}"
            f"     {r.within_015_raw:4.0%} / {r.within_015_cal:4.0%}"
        )
        if r.note:
            print(f"      {r.note}")
    inside = table["points_inside"].to_numpy()
    pooled = {
        k: float((table[f"within_015_{k}"].fillna(0) * inside).sum() / max(inside.sum(), 1))
        for k in ("raw", "cal")
    }
    pred = table[table["predictable"]]
    worst = {k: float(pred[f"err_D50_{k}"].abs().max()) for k in ("raw", "cal")}
    print(
        f"\nworst |D50 error|: raw {worst['raw']:.2f} d, calibrated {worst['cal']:.2f} d"
        f" (goal <= 0.25): {'met' if worst['cal'] <= 0.25 else 'NOT met'}"
    )
    print(
        f"P_jam within 0.15 at the {int(inside.sum())} held-out points inside (0.05, 0.95):"
        f" raw {pooled['raw']:.0%}, calibrated {pooled['cal']:.0%} (goal >= 80 %):"
        f" {'met' if pooled['cal'] >= 0.8 else 'NOT met'}"
    )
    print(f"calibration CPU / DEM CPU of its data: {cal.cpu_s / dem_cpu:.3f}")


if __name__ == "__main__":
    main()
