"""CA speed benchmark: the default screen against the naive reference step, in one invocation.

Measures, one after the other on the same machine:
  1. the naive pure-Python reference (tests/naive.py: same rules, same draws) -> grain-updates/s;
  2. the compiled kernel on one core over the whole default screen -> grain-updates/s,
     realizations/s;
  3. the default screen: 21 x 21 points (D = 1, 1.25, ..., 6; mu = 0, 0.05, ..., 1) x 200
     realizations = 88,200, one ``ca.run_batch`` call per point on all cores -> wall time,
     realizations/s, against the target of 20 s on 2 cores;
  4. ratios: kernel / naive per core, and the naive screen time (its update count at the naive
     rate) over the measured screen wall time.
A grain update is one visit of one grain in a step (settling included). Seeds come from
``clog.rng.realization_seeds`` per point (generated before the timed loop; their cost is printed
apart). Compilation is excluded by a warm-up run. Shared machines drift: read the ratios.

    python bench/bench_ca.py            # full
    python bench/bench_ca.py --quick    # 1/10 of the realizations per point
    python bench/bench_ca.py --pipeline-only    # (or --kernel-only) one of the two parts

Then the pipeline's own cost, each ``clog screen`` a whole process in a child (measured in the
same invocation; the speed goals beside them):
  5. the default screen (``clog screen``, 441 points x 200 runs): wall time of the process
     (goal <= 5 s on 2 cores) and the time to its first progress line (goal <= 2 s), medians
     of three, each beside the same screen through ``cli.main`` with Python's collector
     settings (the baseline of the script's, ``cli.entry``);
  6. a fine screen at 1 run per point (``--D 1:20:0.01 --mu 0:1:0.01``, 192,001 points; --quick
     ``--D 1:20:0.05``, 38,481): the process's CPU seconds over the CA's own (the sum of the
     table's cpu_s), the overhead (goal <= 25 %), and its peak memory against a screen of a
     fifth of the points (its growth per 1000 points beside the output table's). The overhead
     is also split into the process's fixed part (imports, the kernels' loading, the study's
     creation, the map: whatever the number of points), measured as a one-point screen's
     whole process, and the per-point part, the rest.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _host import host_line  # noqa: E402

import naive  # noqa: E402
from clog.ca import CAParams, run_batch  # noqa: E402
from clog.ca.run import kernel_args, realize_many  # noqa: E402
from clog.outcomes import JAMMED  # noqa: E402
from clog.rng import point_key, realization_seeds  # noqa: E402

D_GRID = np.round(np.arange(1.0, 6.0001, 0.25), 2)
MU_GRID = np.round(np.arange(0.0, 1.0001, 0.05), 2)
TARGET_S = 20.0
DEFAULT_REPEATS = 3
"""Whole-process default screens of each kind, alternating (this machine's noise is 10-20 %)."""
#: The calibrated CA of docs/calibration.md (fitted on the DEM at mu = 0.25 and 0.75).
CALIBRATED = {"p_rough": 0.490, "mu_c": 0.198, "span_width": 0.707, "span_gain": 2.59}


def _kernel(params, states):
    n = len(states)
    kinds = (np.int8, np.int32, np.int64, np.int32, np.int32, np.int64, np.int64)  # + last exit
    out = [np.empty(n, t) for t in kinds]
    realize_many(states, *kernel_args(params), *out)
    return out


def main(quick: bool = False) -> None:
    runs = 20 if quick else 200
    cores = os.cpu_count() or 1
    points = [(float(D), float(mu)) for mu in MU_GRID for D in D_GRID]
    n_real = runs * len(points)

    t0 = time.perf_counter()
    seeds = {pt: realization_seeds(1, point_key(D=pt[0], mu=pt[1]), 0, runs) for pt in points}
    t_seeds = time.perf_counter() - t0

    run_batch(CAParams(D=3.0, mu=0.5), seeds[3.0, 0.5][:4], n_threads=2)  # compile / load cache

    # 1. naive reference
    t0 = time.perf_counter()
    naive_updates = 0
    i = 0
    while time.perf_counter() - t0 < (1.0 if quick else 3.0):
        D, mu = points[(37 * i) % len(points)]
        res = naive.realize(kernel_args(CAParams(D=D, mu=mu)), seeds[D, mu][i % runs])
        naive_updates += res[5]
        i += 1
    naive_rate = naive_updates / (time.perf_counter() - t0)

    # 2. kernel on one core, whole screen
    t0 = time.perf_counter()
    work = 0
    for D, mu in points:
        work += int(_kernel(CAParams(D=D, mu=mu), seeds[D, mu])[5].sum())
    t_one = time.perf_counter() - t0
    kernel_rate = work / t_one

    # 2b. the calibrated CA (span limit on; the fit of docs/calibration.md), same seeds
    t0 = time.perf_counter()
    work_cal = 0
    for D, mu in points:
        work_cal += int(_kernel(CAParams(D=D, mu=mu, **CALIBRATED), seeds[D, mu])[5].sum())
    t_cal = time.perf_counter() - t0

    # 3. the default screen with run_batch per point on all cores
    pjam = {}
    t0 = time.perf_counter()
    for D, mu in points:
        res = run_batch(CAParams(D=D, mu=mu), seeds[D, mu])
        pjam[D, mu] = float(np.mean(res["outcome"] == JAMMED))
    t_screen = time.perf_counter() - t0
    target = TARGET_S * runs / 200 * 2 / cores

    print(f"CA benchmark ({'quick' if quick else 'full'}), {cores} cores, {n_real} realizations")
    print(f"  seeds (clog.rng.realization_seeds, not timed below): {t_seeds:8.2f} s")
    print(f"  naive reference step:        {naive_rate:12.3e} grain-updates/s")
    print(
        f"  kernel, 1 core:              {kernel_rate:12.3e} grain-updates/s, "
        f"{n_real / t_one:10.0f} realizations/s, {t_one / n_real * 1e3:.4f} ms/realization"
    )
    print(
        f"  calibrated CA kernel, 1 core: {t_cal / n_real * 1e3:.4f} ms/realization; RATIO"
        f" calibrated / raw: {t_cal / t_one:.2f} per screen, "
        f"{(t_cal / work_cal) / (t_one / work):.2f} per grain update (the same kernel: the span"
        " limit changes only thresholds; a calibrated run is shorter or longer with its jams)"
    )
    print(
        f"  screen, run_batch, {cores} cores: {t_screen:8.2f} s wall, "
        f"{n_real / t_screen:10.0f} realizations/s, {work / t_screen:.3e} grain-updates/s"
    )
    print(f"  mean grain updates per realization: {work / n_real:.0f}")
    print(f"  ratio kernel / naive (per core):    {kernel_rate / naive_rate:10.0f} x")
    print(
        f"  ratio naive screen / screen (wall): {work / naive_rate / t_screen:10.0f} x "
        f"(naive screen ~ {work / naive_rate:.0f} s)"
    )
    verdict = "PASS" if t_screen <= target else "FAIL"
    print(f"  target: screen <= {target:.1f} s on {cores} cores -> {verdict}")
    d50 = []
    for mu in MU_GRID:
        p = np.array([pjam[float(D), float(mu)] for D in D_GRID])
        k = int(np.argmax(p < 0.5))
        d50.append(
            np.nan if k == 0 else D_GRID[k - 1] + 0.25 * (p[k - 1] - 0.5) / (p[k - 1] - p[k])
        )
    print("  D_50(mu) by interpolation: " + ", ".join(
        f"{mu:g}:{d:.2f}" for mu, d in zip(MU_GRID[::4], d50[::4], strict=True)))  # fmt: skip


CHILD = """
import resource, sys, time
from clog.pipeline.cli import entry, main
run = main if sys.argv[1] == "main" else entry  # main: Python's collector, as a baseline
try:
    run(sys.argv[2:])
except SystemExit:
    pass
ru = resource.getrusage(resource.RUSAGE_SELF)
print("RUSAGE", ru.ru_utime + ru.ru_stime, ru.ru_maxrss)
"""


def screen_process(args: list[str], run: str = "entry") -> dict:
    """One ``clog screen`` in a child process: wall s, seconds to the progress bar's first line,
    CPU s (up to the command's end, not the interpreter's shutdown), peak MiB, and the CA's own
    CPU s (the sum of screen.csv's cpu_s). run: "entry", as the ``clog`` script runs it, or
    "main", :func:`clog.pipeline.cli.main` with Python's collector as it is (the baseline of
    the script's collector settings)."""
    import csv
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "study"
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, run, "screen", "--study", str(out), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        first = None
        for line in proc.stderr:
            if first is None and "[" in line:  # the progress bar's first line
                first = time.perf_counter() - t0
        stdout = proc.stdout.read()
        proc.wait()
        wall = time.perf_counter() - t0
        if proc.returncode:
            raise RuntimeError(f"clog screen {' '.join(args)} failed")
        cpu, rss = next(ln.split()[1:] for ln in stdout.splitlines() if ln.startswith("RUSAGE"))
        with open(out / "screen.csv") as f:
            ca = sum(float(r["cpu_s"]) for r in csv.DictReader(f))
    return {"wall": wall, "first": first or wall, "cpu": float(cpu), "rss": int(rss) / 1024,
            "ca": ca}  # fmt: skip


def pipeline_main(quick: bool) -> None:
    cores = os.cpu_count() or 1
    print(f"screen pipeline, whole processes ({cores} cores):")
    runs = [(screen_process([]), screen_process([], run="main")) for _ in range(DEFAULT_REPEATS)]
    med = {k: float(np.median([r[k] for r, _ in runs])) for k in ("wall", "first", "cpu", "ca")}
    base = {k: float(np.median([b[k] for _, b in runs])) for k in ("wall", "cpu")}
    ratio = np.median([r["wall"] / b["wall"] for r, b in runs])
    walls = ", ".join(f"{r['wall']:.2f}" for r, _ in runs)
    print(
        f"  default screen (441 x 200):  {med['wall']:6.2f} s wall (goal <= 5 s on 2 cores; "
        f"median of {walls}), first progress line after {med['first']:.2f} s (goal <= 2 s), "
        f"{med['cpu']:.1f} CPU s of which the CA {med['ca']:.1f}"
    )
    print(
        f"    with Python's collector settings (cli.main, not the script), each run beside one "
        f"above: {base['wall']:6.2f} s wall, {base['cpu']:.1f} CPU s; RATIO script / that "
        f"{ratio:.2f} wall (median of the pairs)"
    )
    fine = "1:20:0.05" if quick else "1:20:0.01"
    small = "1:20:0.25" if quick else "1:20:0.05"
    big = screen_process(["--D", fine, "--mu", "0:1:0.01", "--runs", "1"])
    little = screen_process(["--D", small, "--mu", "0:1:0.01", "--runs", "1"])
    n_big = len(np.arange(1.0, 20.0001, float(fine.split(":")[2]))) * 101
    n_small = len(np.arange(1.0, 20.0001, float(small.split(":")[2]))) * 101
    over = (big["cpu"] - big["ca"]) / big["ca"]
    print(
        f"  fine screen, 1 run/point ({n_big:,} points): {big['wall']:6.2f} s wall, "
        f"{big['cpu']:.1f} CPU s, CA {big['ca']:.1f} CPU s"
    )
    print(f"  RATIO overhead / CA CPU, 1 run per point: {over:6.2f} (goal <= 0.25)")
    tiny = [screen_process(["--D", "3:3:1", "--mu", "0.5:0.5:1", "--runs", "1"]) for _ in range(3)]
    fixed = float(np.median([t["cpu"] - t["ca"] for t in tiny]))
    per_point = (big["cpu"] - big["ca"] - fixed) / big["ca"]
    print(
        f"  RATIO per-point overhead / CA CPU, 1 run per point: {per_point:6.2f} (the fixed part "
        f"subtracted: a one-point screen's process, {fixed:.2f} CPU s, median of three)"
    )
    per_k = (big["rss"] - little["rss"]) / (n_big - n_small) * 1000
    print(
        f"  peak memory: {big['rss']:.0f} MiB at {n_big:,} points, {little['rss']:.0f} MiB at "
        f"{n_small:,}: {per_k:.2f} MiB per 1000 points (the output table: "
        f"{17 * 8 / 1024:.2f} MiB per 1000)"
    )


if __name__ == "__main__":
    args = sys.argv[1:]
    print(host_line())
    if "--pipeline-only" not in args:
        main(quick="--quick" in args)
    if "--kernel-only" not in args:
        pipeline_main(quick="--quick" in args)
