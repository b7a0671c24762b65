"""How the calibrated CA's D50 follows its span limit S_max(mu): the D50 of a study's calibrated
CA at each friction, beside S_max(mu) = span_max0 + span_gain F(mu) and the D50 of the same CA
with the span limit switched off (span_width = 0), all by the estimator of transition.csv.

    python bench/bench_span_limit.py demo            # a study with a calibration (clog run)

It reads the study's calibration.csv (the fitted values, as clog calibrate wrote them) and the
grain count of its screen.csv.

It prints, per friction: S_max(mu), the calibrated D50 with its interval, D50 - S_max, and the
D50 without the span limit. Where D50 sits a fixed distance below S_max at every friction, the
span limit sets the transition, and a friction held out of the calibration mostly tests how
well the fitted F(mu) interpolates S_max between the frictions it was fitted to.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from clog.pipeline.crossval import ca_d50, span_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", help="a study with a calibration")
    ap.add_argument("--mu", default="0.25,0.5,0.6,0.75,1", help="frictions")
    ap.add_argument("--runs", type=int, default=400, help="CA realizations per width")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    study = Path(a.study)
    if not (study / "calibration.csv").is_file():
        raise SystemExit(f"{study}: no calibration.csv (run clog calibrate)")
    table = pd.read_csv(study / "calibration.csv")
    values = {r.parameter: float(r.value) for r in table.itertuples()}
    base = {"n_grains": int(pd.read_csv(study / "screen.csv")["n_grains"].iloc[0])}
    print(f"the calibrated CA of {study}/calibration.csv ({base['n_grains']} grains): {values}")
    mus = [float(m) for m in a.mu.split(",")]
    t0 = time.perf_counter()
    span = span_table(values, base, mus, runs=a.runs, workers=a.workers)
    print(f"{'mu':>5} {'S_max':>6} {'D50 [95 %]':>22} {'D50 - S_max':>11}"
          f" {'D50 without the span limit [95 %]':>34}")  # fmt: skip
    gaps = []
    for r in span.itertuples():
        on = ca_d50(values, r.mu, base, runs=a.runs, workers=a.workers)
        gaps.append(on.D50 - r.S_max)
        print(f"{r.mu:5.2f} {r.S_max:6.3f} {on.D50:7.3f} [{on.D50_low:6.3f}, {on.D50_high:6.3f}]"
              f" {on.D50 - r.S_max:+11.3f} {r.D50_free:12.3f} [{r.D50_free_low:6.3f},"
              f" {r.D50_free_high:6.3f}]")  # fmt: skip
    g = np.asarray(gaps)
    print(f"D50 - S_max: mean {g.mean():+.3f} d, spread {np.ptp(g):.3f} d over the frictions;"
          f" {time.perf_counter() - t0:.0f} s wall")  # fmt: skip


if __name__ == "__main__":
    main()
