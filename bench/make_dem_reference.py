"""Make the DEM reference data of the CA calibration: tests/data/dem_reference.csv (+ .json).

Runs the DEM on the reference scene (docs/reference-scene.md) at a fixed set of (mu, D) points
around the DEM's own transition at mu = 0, 0.25, 0.5, 0.75 and 1 (D on a grid of d/8; mu = 0 is
far sharper and gets a grid of d/16), ``--runs`` realizations each, seeds from
``clog.rng.seeds("dem", scene, seed, 0, runs)``. One CSV row per realization; the JSON beside it
holds the provenance (clog version, DEM fingerprint, seed, command, date, CPU seconds). The data
feed bench/bench_calibration.py and the validate test of the calibration, which would otherwise
have to spend about an hour of DEM CPU time on every run.

    python bench/make_dem_reference.py [--runs 40] [--seed 2026] [--threads 2]

Resumes: points already in the CSV (with the same seed and fingerprint) are skipped.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

import clog
from clog import dem
from clog.fingerprint import fingerprint
from clog.outcomes import Outcome
from clog.rng import seeds

OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "dem_reference.csv"


def points() -> list[tuple[float, float]]:
    """(mu, D) of the reference data: the DEM's transition +- about 0.5 d at each friction."""
    grid = {
        0.25: np.arange(2.625, 3.51, 1 / 8),
        0.75: np.arange(3.375, 4.26, 1 / 8),
        0.5: np.arange(3.125, 4.01, 1 / 8),
        1.0: np.arange(3.25, 4.126, 1 / 8),
        0.0: np.arange(1.8125, 2.07, 1 / 16),
    }
    return [(mu, float(D)) for mu, Ds in grid.items() for D in Ds]


def _commit() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, check=True)  # fmt: skip
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    fp = fingerprint("dem")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if a.out.exists():
        old = pd.read_csv(a.out)
        old = old[(old["seed"] == a.seed) & (old["fingerprint"] == fp)]
        done = {(round(m, 6), round(d, 6)) for m, d in zip(old["mu"], old["D"], strict=True)}
        old.to_csv(a.out, index=False)
    for mu, D in points():
        if (round(mu, 6), round(D, 6)) in done:
            continue
        scene = dem.Scene(D=D, mu=mu)
        st = seeds("dem", scene, seed=a.seed, start=0, stop=a.runs)
        t0 = time.perf_counter()
        res = dem.run_batch(scene, st, n_threads=a.threads)
        rows = pd.DataFrame(
            {
                "mu": mu,
                "D": D,
                "run": np.arange(a.runs),
                "outcome": [Outcome(int(o)).name for o in res["outcome"]],
                "n_out": res["n_out"],
                "t_jam_tau": res["t_jam_tau"],
                "cpu_s": res["cpu_s"],
                "seed": a.seed,
                "fingerprint": fp,
            }
        )
        rows.to_csv(a.out, mode="a", header=not a.out.exists(), index=False)
        pj = float((res["outcome"] == Outcome.JAMMED).mean())
        print(
            f"mu {mu:4.2f} D {D:6.4f}: P_jam {pj:.3f}  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    data = pd.read_csv(a.out)
    meta = {
        "what": "DEM realizations of the reference scene (docs/reference-scene.md), one per row",
        "clog_version": clog.__version__,
        "dem_fingerprint": fp,
        "seed": a.seed,
        "runs_per_point": a.runs,
        "points": len(data.groupby(["mu", "D"])),
        "realizations": len(data),
        "cpu_s": float(data["cpu_s"].sum()),
        "command": f"python bench/make_dem_reference.py --runs {a.runs} --seed {a.seed}",
        "date": dt.date.today().isoformat(),
        "git_commit": _commit(),
        "machine": f"{platform.machine()}, {platform.python_version()}",
    }
    a.out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(meta, indent=2))


if __name__ == "__main__":
    main()
