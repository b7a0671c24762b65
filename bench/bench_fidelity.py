"""Fidelity of the DEM against LAMMPS on the reference scene (docs/reference-scene.md).

Both codes run the same points with the same protocol (settle 20 tau behind the shutter, open,
discharge in 5 tau windows to 100 tau) and the same jam test (clog.dem.jam.classify_window; on
LAMMPS's side applied to the window dumps of bench/lammps/fidelity.in, whose count-only test
stops the run), and are reduced to the same per-run record (clog.dem.fidelity). Per point it
prints P_jam of both with Wilson 95 % intervals, the mean N_out, the discharge rate while
170 -> 50 grains remain, and whether the intervals overlap; then the pooled likelihood-ratio
test of equal P_jam over all points.

    python bench/bench_fidelity.py                           # default points, 40 runs each
    python bench/bench_fidelity.py --points 3.25:0.5,3.75:0.75 --runs 100
    python bench/bench_fidelity.py --lammps-data tests/data/fidelity_lammps.csv   # stored LAMMPS
    python bench/bench_fidelity.py --write-lammps tests/data/fidelity_lammps.csv  # (re)make it
    python bench/bench_fidelity.py --lammps-walls region     # LAMMPS region walls (no wall ends)

LAMMPS runs single-threaded (OMP_NUM_THREADS=1), --procs of them at a time; ours run on --procs
threads. LAMMPS seeds are drawn from numpy.random.SeedSequence((root, D, mu key), run).
"""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import click
import numpy as np

from clog.dem import fidelity as fd
from clog.dem.jam import classify_window
from clog.rng import point_key, realization_seeds

HERE = Path(__file__).resolve().parent
LAMMPS_INPUT = HERE / "lammps" / "fidelity.in"

DEFAULT_POINTS = (
    "2.75:0.25,3.0:0.25,3.25:0.25,3.0:0.5,3.25:0.5,3.5:0.5,3.75:0.5,3.5:0.75,3.75:0.75,4.0:0.75"
)
"""(D, mu) near the DEM's transition at mu = 0.25, 0.5, 0.75."""

LAMMPS_ROOT = 7
"""Root seed of the LAMMPS realizations."""

WINDOW_TAU = 5.0
"""The jam test's window (tau), ``win`` of bench/lammps/fidelity.in (dt = 1e-4 there)."""

RECORD_KEYS = ("code", "walls", "D", "mu", "run", "seed", "outcome", "count_outcome",
               "slide_outcome", "windows", "n_out", "rate", "arch_size", "end_contacts",
               "settled_y", "cpu_s", "wall_s")  # fmt: skip
"""Columns of a stored record (clog.dem.fidelity's record, plus the code, LAMMPS's wall model,
the windows run; cpu_s: our CPU seconds, wall_s: LAMMPS's wall-clock seconds)."""


def parse_points(text: str) -> list[tuple[float, float]]:
    """'D:mu,D:mu,...' -> [(D, mu), ...]."""
    out = []
    for item in text.split(","):
        d, m = item.split(":")
        out.append((float(d), float(m)))
    return out


def lammps_seed(D: float, mu: float, run: int, root: int = LAMMPS_ROOT) -> int:
    """A LAMMPS seed (1 .. 9e8) for realization ``run`` of (D, mu), from SeedSequence."""
    st = realization_seeds(root, point_key(code="lammps", D=float(D), mu=float(mu)), run, run + 1)
    return int(st[0, 0] % np.uint64(899_999_999)) + 1


def lammps_version() -> str:
    lmp = shutil.which("lmp")
    if lmp is None:
        return ""
    out = subprocess.run([lmp, "-h"], capture_output=True, text=True).stdout
    m = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.+)", out)
    return m.group(1).strip() if m else "unknown"


def _read_dump(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ids, pos (n, 2), vel (n, 2) of a write_dump 'id x y vx vy' file."""
    lines = path.read_text().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
    rows = [ln.split() for ln in lines[i + 1 :] if ln.strip()]
    a = np.array(rows, dtype=float).reshape(-1, 5)
    return a[:, 0].astype(np.int64), a[:, 1:3], a[:, 3:5]


def _thermo_rows(log: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, nin, nlow) of the discharge's thermo rows (step v_nin v_nlow), duplicates
    dropped."""
    body = log.split("PHASE discharge", 1)[1]
    seen: dict[int, tuple[int, int]] = {}
    for ln in body.splitlines():
        f = ln.split()
        if len(f) == 3 and all(x.lstrip("-").isdigit() for x in f):
            seen[int(f[0])] = (int(f[1]), int(f[2]))
    steps = np.array(sorted(seen))
    return steps, np.array([seen[s][0] for s in steps]), np.array([seen[s][1] for s in steps])


def _window_state(tmp: Path, k: int, n_grains: int):
    """Positions, velocities and the alive mask (ids present) of the dump win_<k>.txt."""
    ids, p, v = _read_dump(tmp / f"win_{k}.txt")
    pos, vel = np.zeros((n_grains, 2)), np.zeros((n_grains, 2))
    alive = np.zeros(n_grains, dtype=bool)
    pos[ids - 1], vel[ids - 1], alive[ids - 1] = p, v, True
    return pos, vel, alive


def run_lammps(D: float, mu: float, run: int, walls: str = "prism", n_grains: int = 200) -> dict:
    """One LAMMPS realization of bench/lammps/fidelity.in, reduced to a record.

    Every window that passes the count-only test (no exit, no grain below y = 0 in it, grains
    left) is put to clog.dem.jam.classify_window on its start and end dumps (ids alive at the
    end), in order, as our protocol does at every window: the first that passes is the jam
    (its n_out). LAMMPS stops after two count-only windows in a row; a stop whose windows both
    fail the arch test is a 'leftover' (counted as not jammed; our protocol would go on).
    """
    lmp = shutil.which("lmp")
    if lmp is None:
        raise RuntimeError("lmp is not installed")
    seed = lammps_seed(D, mu, run)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    c0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [lmp, "-in", str(LAMMPS_INPUT), "-log", "log.lammps", "-screen", "none"]
        for k, v in {"D": D, "mu": mu, "seed": seed, "walls": walls}.items():
            cmd += ["-var", k, str(v)]
        subprocess.run(cmd, check=True, cwd=tmp, env=env, stdout=subprocess.DEVNULL)
        log = (Path(tmp) / "log.lammps").read_text()
        m = re.search(r"^RESULT (\w+) (\d+)", log, re.M)
        if m is None:
            raise RuntimeError(f"LAMMPS run D={D} mu={mu} seed={seed} printed no RESULT")
        kind, k = m.group(1), int(m.group(2))
        steps, nin, nlow = _thermo_rows(log)
        _, p0, _ = _read_dump(Path(tmp) / "win_0.txt")
        outcome, arch_size, ends = {"flowed": "flowed", "timeout": "timeout"}.get(kind), 0, 0
        n_win = round(WINDOW_TAU / 1e-4)
        at = {int(st): i for i, st in enumerate(steps)}
        n_end = None
        for j in range(1, k + 1):
            a, b = at[(j - 1) * n_win], at[j * n_win]
            if nin[b] == 0 or nin[a] - nin[b] + nlow[b] != 0:
                continue
            pos_start, _, _ = _window_state(Path(tmp), j - 1, n_grains)
            pos, vel, alive = _window_state(Path(tmp), j, n_grains)
            jammed, arch = classify_window(
                pos_start, pos, vel, 0.5, alive, 0, int(alive.sum()), D=D
            )
            if jammed:
                outcome, k, n_end = "jammed", j, int(nin[b])
                arch_size = int(arch.size)
                ends = fd.end_contacts(pos, arch, D)
                break
        if outcome is None:
            outcome = "leftover"
        if n_end is not None:  # the records stop at the jam, as ours
            keep = steps <= k * n_win
            steps, nin = steps[keep], nin[keep]
    t = (steps - steps[0]) * 1e-4
    n_out = n_grains - int(nin[-1])
    sub = fd.EXIT_EVERY // 100
    ts, ns = t[::sub], nin[::sub]
    return {
        "code": "lammps", "walls": walls, "D": D, "mu": mu, "run": run, "seed": seed,
        "outcome": outcome, "count_outcome": fd.count_only(ts, ns),
        "slide_outcome": fd.count_only(ts, ns, aligned=False), "windows": k, "n_out": n_out,
        "rate": fd.rate_between(ts, ns),
        "arch_size": arch_size, "end_contacts": ends, "settled_y": float(p0[:, 1].mean()),
        "wall_s": time.perf_counter() - c0,
    }  # fmt: skip


def lammps_point(D, mu, runs, walls, procs, start=0) -> list[dict]:
    with ThreadPoolExecutor(max_workers=procs) as ex:
        return list(ex.map(lambda r: run_lammps(D, mu, r, walls), range(start, start + runs)))


def provenance(walls: str, points: str, runs: int) -> dict:
    """Where stored LAMMPS records come from: code, input, seeds, jam test, date, command."""
    return {
        "code": f"LAMMPS ({lammps_version()}), Debian package 'lammps', lmp binary",
        "input": "bench/lammps/fidelity.in",
        "walls": walls,
        "variables": f"-var D <D> -var mu <mu> -var seed <seed> -var walls {walls}",
        "seeds": f"column seed = bench_fidelity.lammps_seed(D, mu, run), root {LAMMPS_ROOT}: "
        "SeedSequence((root, *point_key(code='lammps', D, mu)), spawn_key=(run,)) "
        "state[0] % 899999999 + 1",
        "jam_test": "count-only stop in LAMMPS, confirmed by clog.dem.jam.classify_window on "
        "the window's dumps; 'leftover' = a stop without a stable blocking arch",
        "rate": "grains/tau while 170 -> 50 grains remain, samples every 500 steps",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": " ".join(["python bench/bench_fidelity.py", *sys.argv[1:]]),
        "points": points,
        "runs": runs,
    }


def write_records(path: Path, records: list[dict], provenance: dict) -> None:
    """Records as CSV (RECORD_KEYS) and the provenance beside it (same name, .json)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=RECORD_KEYS, extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    path.with_suffix(".json").write_text(json.dumps(provenance, indent=1) + "\n")


def read_records(path: Path) -> list[dict]:
    """Records of a stored CSV (numbers parsed)."""
    out = []
    with open(path) as f:
        for r in csv.DictReader(f):
            for k in ("D", "mu", "rate", "settled_y", "cpu_s", "wall_s"):
                r[k] = float(r[k]) if r.get(k) else math.nan
            for k in ("run", "n_out", "arch_size", "end_contacts", "windows"):
                r[k] = int(r[k]) if r.get(k) else 0
            out.append(r)
    return out


def _fmt_p(s: dict) -> str:
    return f"{s['p']:.2f} [{s['low']:.2f},{s['high']:.2f}] ({s['k']}/{s['n']})"


def report(points, ours: dict, lam: dict, label: str) -> tuple[float, bool]:
    """Print the comparison table; returns (pooled p, all intervals overlap)."""
    print(f"{'D':>5} {'mu':>5} | {'P_jam ours':>24} {'P_jam ' + label:>24} ovl | "
          f"{'N_out ours':>11} {'N_out ' + label:>11} | {'rate ours':>11} {'rate ' + label:>11}"
          f" | ends/jam ours {label}")  # fmt: skip
    pairs, sums, all_ovl = [], [], True
    for D, mu in points:
        a = fd.point_summary(ours[(D, mu)])
        b = fd.point_summary(lam[(D, mu)])
        sums.append((a, b))
        ovl = fd.intervals_overlap(a, b)
        all_ovl &= ovl
        pairs.append((a["k"], a["n"], b["k"], b["n"]))
        left = sum(r["outcome"] == "leftover" for r in lam[(D, mu)])
        print(f"{D:5.2f} {mu:5.2f} | {_fmt_p(a):>24} {_fmt_p(b):>24} {'yes' if ovl else 'NO':>3} |"
              f" {a['n_out']:6.1f}+-{a['n_out_se']:3.0f} {b['n_out']:6.1f}+-{b['n_out_se']:3.0f} |"
              f" {a['rate']:5.2f}+-{a['rate_se']:.2f} {b['rate']:5.2f}+-{b['rate_se']:.2f} |"
              f" {a['end_contacts']:.2f} {b['end_contacts']:.2f}"
              + (f"  ({left} leftover)" if left else ""))  # fmt: skip
    g, df, p = fd.pooled_lr_test(pairs)
    ka = sum(x[0] for x in pairs) / max(1, sum(x[1] for x in pairs))
    kb = sum(x[2] for x in pairs) / max(1, sum(x[3] for x in pairs))
    diff = np.mean([x[0] / x[1] - x[2] / x[3] for x in pairs if x[1] and x[3]])
    print(f"pooled likelihood-ratio test: G = {g:.2f}, df = {df}, p = {p:.3f}; "
          f"P_jam ours - {label} averaged over points = {diff:+.3f} "
          f"(all runs: {ka:.3f} vs {kb:.3f}); intervals overlap at every point: "
          f"{'yes' if all_ovl else 'NO'}")  # fmt: skip
    x, rdf, rp, rd, rse = fd.rate_test(sums)
    print(
        f"discharge rate (170 -> 50 left): sum of z^2 = {x:.2f}, df = {rdf}, p = {rp:.3f}; "
        f"ours - {label} = {rd:+.3f} +- {rse:.3f} grains/tau (inverse-variance mean)"
    )
    return p, all_ovl


@click.command()
@click.option("--points", default=DEFAULT_POINTS, show_default=True, help="D:mu,D:mu,...")
@click.option("--runs", default=40, show_default=True, help="realizations per point and code")
@click.option("--procs", default=2, show_default=True, help="LAMMPS processes / our threads")
@click.option(
    "--lammps-walls",
    type=click.Choice(["prism", "region"]),
    default="prism",
    show_default=True,
    help="LAMMPS wall model (bench/lammps/fidelity.in)",
)
@click.option(
    "--lammps-data",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="stored LAMMPS records (CSV) instead of running LAMMPS",
)
@click.option(
    "--write-lammps",
    type=click.Path(path_type=Path),
    default=None,
    help="store the LAMMPS records run here (CSV + .json provenance)",
)
@click.option(
    "--ours-data",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="stored records of ours (bench/fidelity_candidates.py's CSV: its reference"
    " variant) instead of running them",
)
@click.option(
    "--write-ours", type=click.Path(path_type=Path), default=None, help="store our records run here"
)
@click.option("--no-ours", is_flag=True, help="run LAMMPS only (with --write-lammps)")
def main(points, runs, procs, lammps_walls, lammps_data, write_lammps, ours_data, write_ours,
         no_ours):  # fmt: skip
    pts = parse_points(points)
    t0 = time.perf_counter()
    lam: dict = {}
    label = "LAMMPS"
    if lammps_data is not None:
        recs = read_records(lammps_data)
        for D, mu in pts:
            lam[(D, mu)] = [r for r in recs if r["D"] == D and r["mu"] == mu][:runs]
        label = "stored"
        lammps_walls = f"{recs[0]['walls']} (stored: {lammps_data})" if recs else "none stored"
    elif shutil.which("lmp") is None:
        print("lmp is not installed: give --lammps-data (e.g. tests/data/fidelity_lammps.csv)")
        sys.exit(2)
    else:
        allrec = []
        for D, mu in pts:
            lam[(D, mu)] = lammps_point(D, mu, runs, lammps_walls, procs)
            allrec += lam[(D, mu)]
            s = fd.point_summary(lam[(D, mu)])
            print(f"LAMMPS D={D:g} mu={mu:g}: {_fmt_p(s)} ({time.perf_counter() - t0:.0f} s)",
                  flush=True)  # fmt: skip
            if write_lammps is not None:  # after every point, so that a long run keeps its part
                write_records(write_lammps, allrec, provenance(lammps_walls, points, runs))
                print(f"wrote {write_lammps}")
    if no_ours:
        return
    ours: dict = {}
    if ours_data is not None:
        recs = read_records(ours_data)
        recs = [r for r in recs if r.get("variant", "reference") == "reference"]
        for D, mu in pts:
            ours[(D, mu)] = [r for r in recs if r["D"] == D and r["mu"] == mu][:runs]
    else:
        allrec = []
        for D, mu in pts:
            ours[(D, mu)] = fd.our_point(D, mu, runs, n_threads=procs)
            for r in ours[(D, mu)]:
                r.update(code="ours", walls="segments", windows=0)
            allrec += ours[(D, mu)]
            print(f"ours D={D:g} mu={mu:g}: {_fmt_p(fd.point_summary(ours[(D, mu)]))} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
        if write_ours is not None:
            write_records(write_ours, allrec, {"code": "clog DEM", "runs": runs,
                                               "command": " ".join(sys.argv)})  # fmt: skip
    print(
        f"\nreference scene, {runs} runs per point and code; LAMMPS walls: {lammps_walls}; "
        f"{time.perf_counter() - t0:.0f} s"
    )
    report(pts, ours, lam, label)


if __name__ == "__main__":
    main()
