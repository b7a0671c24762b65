"""The refine's design against the open-loop one, on the reference scene, same DEM budget.

One invocation: the default CA screen, then `clog refine` twice from copies of it with the same
wall-clock budget at three frictions: `--design fixed` (clog 0.1: points spread across the CA's
band 0.1 < P < 0.9, each refined to a Wilson half-width) and `--design adaptive` (the DEM finds
its own transition: a grid posterior over (D50, w) with the CA as prior, points where they shrink
the D50 interval most). Both D50 intervals come from the same estimator (the posterior of
transition.csv), so the difference is the design's alone. Prints, per design and friction, the
D50 with its 95 % interval, whether measured points bracket it, the realizations and CPU
seconds, and the design efficiency (the share of DEM CPU seconds at points whose measured P_jam
lies in (0.05, 0.95)); then the ratio of the mean interval half-widths.

    python bench/bench_refine.py [--budget 4m] [--mu 0.25,0.5,0.75] [--workers 2]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import pandas as pd

import clog


def efficiency(table: pd.DataFrame) -> float:
    """The share of DEM CPU seconds spent at points whose P_jam lies in (0.05, 0.95)."""
    inside = (table["p_jam"] > 0.05) & (table["p_jam"] < 0.95)
    return float(table.loc[inside, "cpu_s"].sum() / table["cpu_s"].sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", default="4m", help="wall-clock budget of each design")
    ap.add_argument("--mu", default="0.25,0.5,0.75")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default=None, help="keep the studies here")
    a = ap.parse_args()
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_refine_"))
    screen = root / "screen"
    if not (screen / "study.sqlite").exists():
        clog.screen(screen, runs=200, seed=1, workers=a.workers)
    results = {}
    for design, kw in (
        ("fixed", dict(points=4, target_ci=0.05, min_runs=12, max_runs=400)),
        ("adaptive", dict(target_d50=0.02, min_runs=4, max_runs=400)),
    ):
        study = root / design
        if not study.exists():
            shutil.copytree(screen, study)
        t0 = time.perf_counter()
        result = clog.refine(study, mu=a.mu, budget=a.budget, design=design, workers=a.workers,
                             **kw)  # fmt: skip
        wall = time.perf_counter() - t0
        results[design] = (result.points, result.transition, wall)
    print(f"reference scene, budget {a.budget} per design, frictions {a.mu}; studies in {root}")
    head = (
        f"{'design':<9} {'mu':>5} {'D50':>7} {'95% interval':>17} {'half':>6} {'bracketed':>9}"
        f" {'runs':>5} {'CPU s':>7}"
    )
    print(head)
    print("-" * len(head))
    for design, (table, dem, wall) in results.items():
        for r in dem.itertuples():
            print(
                f"{design:<9} {r.mu:5.2f} {r.D50:7.3f} [{r.D50_low:6.3f}, {r.D50_high:6.3f}]"
                f" {r.halfwidth:6.3f} {'yes' if r.bracketed else 'no':>9} {r.runs:5d}"
                f" {r.cpu_s:7.1f}"
            )
        print(
            f"{design:<9} mean half-width {dem.halfwidth.mean():.3f} d; efficiency"
            f" {100 * efficiency(table):.0f} % of {table.cpu_s.sum():.0f} DEM CPU s"
            f" ({table.runs.sum()} realizations, {wall:.0f} s wall)"
        )
    f, ad = results["fixed"][1], results["adaptive"][1]
    ratio = f.halfwidth.mean() / ad.halfwidth.mean()
    print(f"ratio: the adaptive design's D50 intervals are {ratio:.2f}x narrower on average")


if __name__ == "__main__":
    main()
