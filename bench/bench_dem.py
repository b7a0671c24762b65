"""DEM speed benchmark on the reference scene (docs/reference-scene.md) against LAMMPS.

One invocation measures, one after the other on the same machine:
  1. our settling phase (200 grains, 20 tau, shutter closed), single thread -> particle-steps/s;
  2. the frictionless noiseless scene (mu = 0, sigma = 0) against the full one (ratio);
  3. realizations per second of a batch on all cores;
  4. LAMMPS single-core (OMP_NUM_THREADS=1, no mpirun) on bench/lammps/reference.in, and the
     ratio ours / LAMMPS for the settling phase (and the discharge phase);
  5. the noisy scene (sigma = 0.05) against the noiseless one (its cost ratio), with Gaussian
     impulses (the default) and with the uniform law (noise_law="uniform"), and the cost of
     one Brownian deviate against the plain ziggurat loop it must equal; the ratios of 2
     and 5 are medians over the seeds of runs made right beside the reference scene's run of
     the same seed (a noisy pile is another pile: the cost of noise varies with the seed);
  6. CPU seconds per realization of the full protocol, and with the early end of settling
     (settle_ke, an option) against it;
and prints a table, with the speed goals beside the ratios.
Particle-steps per second = time steps x grains / wall time of the loop.
Compilation is excluded by a warm-up run. Absolute times on shared machines drift: read ratios.

    python bench/bench_dem.py            # full: 20 tau settle, LAMMPS with 10 tau discharge
    python bench/bench_dem.py --quick    # short: 2 tau settle, 1 tau discharge
    python bench/bench_dem.py --lammps-only
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import click
import numpy as np
from _host import host_line

from clog.rng import realization_seeds

LAMMPS_INPUT = Path(__file__).resolve().parent / "lammps" / "reference.in"


@dataclass(frozen=True)
class LammpsTiming:
    """One LAMMPS run of bench/lammps/reference.in: loop times (s) and grain-steps per phase."""

    version: str
    settle_steps: int
    settle_grains: int
    settle_loop_s: float
    discharge_steps: int
    discharge_grain_steps: float
    discharge_loop_s: float
    settle_cpu_share: float = 1.0
    discharge_cpu_share: float = 1.0

    @property
    def settle_rate(self) -> float:
        """Particle-steps per second of the settling phase = steps x grains / loop time."""
        return self.settle_steps * self.settle_grains / self.settle_loop_s

    @property
    def discharge_rate(self) -> float:
        """Particle-steps per second of the discharge phase (grain count integrated over steps)."""
        return self.discharge_grain_steps / self.discharge_loop_s

    @property
    def settle_cpu_rate(self) -> float:
        """Settling particle-steps per CPU second (loop time x LAMMPS's own '% CPU use')."""
        return self.settle_rate / self.settle_cpu_share

    @property
    def discharge_cpu_rate(self) -> float:
        """Discharge particle-steps per CPU second."""
        return self.discharge_rate / self.discharge_cpu_share


def _parse_lammps_screen(text: str) -> LammpsTiming:
    version = re.search(r"LAMMPS \((.+?)\)", text)
    loops = re.findall(
        r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms", text
    )
    cpu = [float(c) / 100.0 for c in re.findall(r"([0-9.]+)% CPU use", text)]
    if len(cpu) < 2:
        cpu = [1.0, 1.0]
    settle = re.search(r"PHASE settle N (\d+) steps (\d+)", text)
    if settle is None or len(loops) < 2:
        raise RuntimeError("LAMMPS output lacks the two 'Loop time' lines; see the screen file")
    # discharge thermo rows: step time nin ke, between the 'v_nin' header and the second loop line
    block = text.split("v_nin", 1)[1].split("Loop time", 1)[0]
    rows = [ln.split() for ln in block.strip().splitlines()[1:]]
    steps = np.array([float(r[0]) for r in rows if len(r) == 4])
    nin = np.array([float(r[2]) for r in rows if len(r) == 4])
    grain_steps = float(np.sum(0.5 * (nin[1:] + nin[:-1]) * np.diff(steps)))
    return LammpsTiming(
        version=version.group(1) if version else "unknown",
        settle_steps=int(loops[0][1]),
        settle_grains=int(settle.group(1)),
        settle_loop_s=float(loops[0][0]),
        discharge_steps=int(loops[1][1]),
        discharge_grain_steps=grain_steps,
        discharge_loop_s=float(loops[1][0]),
        settle_cpu_share=cpu[0],
        discharge_cpu_share=cpu[1],
    )


def run_lammps(D: float, mu: float, seed: int, settle: float, tmax: float) -> LammpsTiming:
    """Run the reference scene in LAMMPS single-core (OMP_NUM_THREADS=1, no mpirun) and parse it."""
    lmp = shutil.which("lmp")
    if lmp is None:
        raise RuntimeError("lmp is not installed")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        screen = Path(tmp) / "screen.txt"
        cmd = [lmp, "-in", str(LAMMPS_INPUT), "-log", "none", "-screen", str(screen)]
        for k, v in {"D": D, "mu": mu, "seed": seed, "settle": settle, "tmax": tmax}.items():
            cmd += ["-var", k, str(v)]
        subprocess.run(cmd, check=True, cwd=tmp, env=env, stdout=subprocess.DEVNULL)
        return _parse_lammps_screen(screen.read_text())


# ---------------------------------------------------------------- our engine


def _scene(D: float, mu: float, sigma: float, settle: float, tmax: float):
    from clog.dem import Scene

    return Scene(D=D, mu=mu, sigma=sigma, t_settle=settle, t_max=tmax, dt=DT)


EARLY_STOPS: dict[str, int] = {}
"""Settling runs that stopped before t_settle (a blow-up or a grain out of the silo), by scene
(:func:`_stops_key`)."""


def _stops_key(scene) -> str:
    """The key of a scene's variant in EARLY_STOPS: what the benchmark's variants change."""
    return repr((scene.mu, scene.sigma, scene.noise_law))


def _clocks():
    return time.perf_counter(), time.thread_time()


def our_settle_rates(scene, seeds: np.ndarray) -> list[tuple[float, float]]:
    """(wall, CPU) particle-steps/s of the settling phase for each seed, after a warm-up.

    Times the compiled time loop alone, as dem.run.settle_only does (placement and list
    building excluded), on the wall clock and on this thread's CPU clock. A run that stops
    early (status != 0) is timed over the steps it did and counted in EARLY_STOPS.
    """
    from clog.dem import integrate as ig
    from clog.dem.run import build_system, settle_only

    settle_only(replace(scene, t_settle=0.01), seeds[0])  # compile or load the kernel variant
    expected = int(round(scene.t_settle / scene.dt_eff))
    key = _stops_key(scene)
    rates = []
    for st in seeds:
        s = build_system(scene, st)
        w0, c0 = _clocks()
        ig.step(s, expected)
        w1, c1 = _clocks()
        n_steps = s.steps
        if n_steps < expected:
            EARLY_STOPS[key] = EARLY_STOPS.get(key, 0) + 1
        ps = n_steps * scene.n_grains
        rates.append((ps / (w1 - w0), ps / max(c1 - c0, 1e-9)))
    return rates


def our_discharge_rate(scene, seed: np.ndarray, tmax: float, chunk: int = 1000):
    """(wall, CPU) particle-steps/s of the discharge: settle, open (dem.protocol.open_shutter),
    time chunks of a fixed tmax (past a jam too, as LAMMPS runs).

    The grain count is integrated over the steps (trapezoid per chunk), as for LAMMPS.
    """
    from clog.dem import integrate as ig
    from clog.dem.protocol import build_system, open_shutter

    s = build_system(scene, seed)
    if ig.step(s, int(round(scene.t_settle / scene.dt_eff))):
        raise RuntimeError("our settling phase blew up")
    open_shutter(s, scene)  # the protocol's opening: the shutter goes, the lid stays
    n_total = int(round(tmax / scene.dt_eff))
    grain_steps = 0.0
    wall = cpu = 0.0
    done = 0
    while done < n_total:
        k = min(chunk, n_total - done)
        n0 = int(s.alive.sum())
        w0, c0 = _clocks()
        st = ig.step(s, k)
        w1, c1 = _clocks()
        wall += w1 - w0
        cpu += c1 - c0
        grain_steps += 0.5 * (n0 + int(s.alive.sum())) * k
        done += k
        if st:
            raise RuntimeError("our discharge blew up")
    return grain_steps / wall, grain_steps / max(cpu, 1e-9)


def our_batch_rate(
    scene, seeds: np.ndarray, n_threads: int | None, settle_ke: float | None = None
) -> tuple[float, dict]:
    """Realizations per second of run_batch (full protocol) on n_threads (None: all cores)."""
    from clog.dem import run_batch

    run_batch(replace(scene, t_settle=0.01, t_max=0.01), seeds[:1], n_threads=1)  # warm-up
    t0 = time.perf_counter()
    out = run_batch(scene, seeds, n_threads=n_threads, settle_ke=settle_ke)
    return len(seeds) / (time.perf_counter() - t0), out


def profile_settle(scene, seed: np.ndarray, chunks: int = 10) -> list[tuple[float, float, int]]:
    """Settling rate per chunk: (t in tau, particle-steps/s, listed pairs)."""
    from clog.dem import integrate as ig
    from clog.dem.run import build_system

    s = build_system(scene, seed)
    ig.kernel_for(s)
    n = int(round(scene.t_settle / scene.dt_eff)) // chunks
    rows = []
    for _ in range(chunks):
        t0 = time.perf_counter()
        ig.step(s, n)
        dt = time.perf_counter() - t0
        rows.append((s.time, n * scene.n_grains / dt, int(s.counts[ig.K_PAIRS])))
    return rows


# ---------------------------------------------------------------- main

DT = 1e-4
"""Time step of both codes (tau), as in the reference scene and bench/lammps/reference.in."""


def deviate_costs(n_calls: int, repeats: int) -> tuple[list[float], list[float], list[float]]:
    """ns per Brownian deviate: (ours, the plain ziggurat, the uniform law), ``repeats`` runs of
    each alternating.

    Ours is ``dem.forces.add_brownian_forces`` (200 alive grains, two deviates each per call);
    the baseline is the same loop drawing with ``clog.rng.ziggurat_normal4`` (the stream it
    must equal bit for bit, tests/dem/test_forces.py), compiled in this invocation; the uniform
    law is ``dem.forces.add_uniform_forces``.
    """
    from clog._jit import jit
    from clog.dem.forces import add_brownian_forces, add_uniform_forces
    from clog.rng import ziggurat_normal4

    @jit
    def plain(fx, fy, alive, amp, rng):
        s0, s1, s2, s3 = rng[0], rng[1], rng[2], rng[3]
        for i in range(fx.size):
            if alive[i]:
                z, s0, s1, s2, s3 = ziggurat_normal4(s0, s1, s2, s3)
                fx[i] += amp * z
                z, s0, s1, s2, s3 = ziggurat_normal4(s0, s1, s2, s3)
                fy[i] += amp * z
        rng[0], rng[1], rng[2], rng[3] = s0, s1, s2, s3

    @jit
    def ours_loop(fx, fy, alive, amp, rng, n):
        for _ in range(n):
            add_brownian_forces(fx, fy, alive, amp, rng)

    @jit
    def plain_loop(fx, fy, alive, amp, rng, n):
        for _ in range(n):
            plain(fx, fy, alive, amp, rng)

    @jit
    def uniform_loop(fx, fy, alive, amp, rng, n):
        for _ in range(n):
            add_uniform_forces(fx, fy, alive, amp, rng)

    n = 200
    alive = np.ones(n, dtype=np.uint8)
    out: tuple[list[float], list[float], list[float]] = ([], [], [])
    for rep in range(repeats + 1):
        for k, loop in enumerate((ours_loop, plain_loop, uniform_loop)):
            fx, fy = np.zeros(n), np.zeros(n)
            rng = np.array([1, 2, 3, 4], dtype=np.uint64)
            calls = 10 if rep == 0 else n_calls  # the first round compiles
            t0 = time.perf_counter()
            loop(fx, fy, alive, 5.0, rng, calls)
            if rep:
                out[k].append((time.perf_counter() - t0) / (2 * n * calls) * 1e9)
    return out


def _spread(v, what: str) -> str:
    return f"{what}; {min(v):.3g}..{max(v):.3g}" if len(v) > 1 else what


def _fmt(x: float) -> str:
    return f"{x:.3e}" if np.isfinite(x) else "n/a"


@click.command()
@click.option("--quick", is_flag=True, help="short phases (2 tau settle, 1 tau discharge)")
@click.option("--lammps-only", is_flag=True, help="time LAMMPS alone")
@click.option("--no-lammps", is_flag=True, help="skip LAMMPS")
@click.option("--profile", is_flag=True, help="print our settling rate per tenth of the phase")
@click.option("--D", "D", default=4.0, show_default=True, help="orifice width (d)")
@click.option("--mu", default=0.5, show_default=True, help="friction coefficient")
@click.option("--sigma", default=0.05, show_default=True, help="noise strength of the noisy row")
@click.option("--seed", default=12345, show_default=True)
@click.option("--repeats", default=3, show_default=True, help="timed settling runs per scene")
@click.option(
    "--variant-seeds",
    default=7,
    show_default=True,
    help="seeds of the frictionless and noisy ratios (each pile is another pile)",
)
def main(quick, lammps_only, no_lammps, profile, D, mu, sigma, seed, repeats, variant_seeds):
    settle, tmax = (2.0, 1.0) if quick else (20.0, 10.0)
    repeats = max(1, repeats)
    have_lmp = not no_lammps and shutil.which("lmp") is not None
    rows: list[tuple[str, str, str]] = []
    n_var = max(1, variant_seeds)
    seeds = realization_seeds(seed, (0,), 0, max(repeats, n_var))
    ref = _scene(D, mu, 0.0, settle, tmax)
    if not lammps_only:
        our_settle_rates(replace(ref, t_settle=0.01), seeds[:1])  # warm-up: compile / load
    # interleaved, one LAMMPS run then ours, so that both see the same machine load
    lam, o_set, o_dis = [], [], []
    for r in range(repeats):
        if have_lmp:
            lam.append(run_lammps(D, mu, seed + r, settle, tmax))
        if not lammps_only:
            o_set.append(our_settle_rates(ref, seeds[r : r + 1])[0])
            o_dis.append(our_discharge_rate(ref, seeds[r], tmax))
    note = f"median of {repeats}, 1 core"
    if have_lmp:
        ls = [t.settle_rate for t in lam]
        ld = [t.discharge_rate for t in lam]
        lsc = [t.settle_cpu_rate for t in lam]
        ldc = [t.discharge_cpu_rate for t in lam]
        rows.append((f"LAMMPS {lam[0].version}: settle", _fmt(np.median(ls)), _spread(ls, note)))
        rows.append(("LAMMPS: discharge", _fmt(np.median(ld)), _spread(ld, note)))
    elif not no_lammps:
        rows.append(("LAMMPS", "n/a", "lmp not installed"))
    if not lammps_only:
        osw = [r[0] for r in o_set]
        odw = [r[0] for r in o_dis]
        ref_rate = float(np.median(osw))
        stops = EARLY_STOPS.get(_stops_key(ref), 0)
        extra = f"; {stops} of {repeats} stopped early" if stops else ""
        rows.append(
            (f"ours: settle, mu={mu:g} sigma=0", _fmt(ref_rate), _spread(osw, note) + extra)
        )
        rows.append(("ours: discharge", _fmt(np.median(odw)), _spread(odw, note)))
        if have_lmp:
            for label, a_, b_ in (
                ("RATIO ours / LAMMPS, settle, wall clock", osw, ls),
                ("RATIO ours / LAMMPS, discharge, wall clock", odw, ld),
                ("RATIO ours / LAMMPS, settle, CPU time", [r[1] for r in o_set], lsc),
                ("RATIO ours / LAMMPS, discharge, CPU time", [r[1] for r in o_dis], ldc),
            ):
                ratio = np.array(a_) / np.array(b_)
                goal = _spread(ratio, "x") + "; goal >= 10 (8 at the least)"
                rows.append((label, f"{np.median(ratio):.2f}", goal))
        variants = {
            "ours: settle, mu=0 sigma=0 (frictionless, noiseless)": replace(ref, mu=0.0),
            f"ours: settle, mu={mu:g} sigma={sigma:g} (noise on)": replace(ref, sigma=sigma),
            f"ours: settle, mu={mu:g} sigma={sigma:g} noise_law=uniform": replace(
                ref, sigma=sigma, noise_law="uniform"
            ),
        }
        goals = ["rate ratio; goal >= 2"] + ["rate ratio; goal >= 0.8 (cost <= 1.25x)"] * 2
        # each variant beside the reference scene, seed by seed (the same seed, one after the
        # other): the ratio of two runs a second apart, not of runs a minute apart
        for sc in variants.values():
            our_settle_rates(replace(sc, t_settle=0.01), seeds[:1])  # compile / load
        paired = {name: ([], []) for name in variants}
        for r in range(n_var):
            for name, sc in variants.items():
                base = our_settle_rates(ref, seeds[r : r + 1])[0][0]
                paired[name][0].append(our_settle_rates(sc, seeds[r : r + 1])[0][0])
                paired[name][1].append(paired[name][0][-1] / base)
        for (name, sc), goal in zip(variants.items(), goals, strict=True):
            rv, ratios = paired[name]
            stops = EARLY_STOPS.get(_stops_key(sc), 0)
            extra = f"; {stops} of {len(rv)} stopped early" if stops else ""
            vnote = f"median of {n_var}, 1 core"
            rows.append((name, _fmt(np.median(rv)), _spread(rv, vnote) + extra))
            ratio = float(np.median(ratios))
            rows.append(
                (f"  RATIO to mu={mu:g} sigma=0", f"{ratio:.2f}",
                 _spread(ratios, f"{goal}; median of {n_var} seeds, each run beside it"))
            )  # fmt: skip
            if sc.sigma > 0:
                rows.append(("  RATIO cost, noise on / off", f"{1 / ratio:.2f}", "goal <= 1.25"))
            if sc.sigma > 0 and sc.noise_law == "gaussian":
                ours_ns, plain_ns, uni_ns = deviate_costs(20_000 if quick else 100_000, 5)
                rows.append(
                    ("  Brownian deviate, ns each", f"{np.median(ours_ns):.3g}",
                     _spread(ours_ns, f"dem.forces, median of {len(ours_ns)}")
                     + "; the plain ziggurat "
                     f"{np.median(plain_ns):.3g} ns, RATIO "
                     f"{np.median(np.array(ours_ns) / np.array(plain_ns)):.2f}")
                )  # fmt: skip
                rows.append(
                    ("  uniform deviate, ns each", f"{np.median(uni_ns):.3g}",
                     _spread(uni_ns, f"dem.forces, median of {len(uni_ns)}") + "; RATIO to "
                     f"the Gaussian {np.median(np.array(uni_ns) / np.array(ours_ns)):.2f}")
                )  # fmt: skip
        n_real = 4 if quick else 2 * (os.cpu_count() or 1)
        full = replace(ref, t_settle=settle, t_max=5.0 if quick else 100.0)
        bseeds = realization_seeds(seed, (1,), 0, n_real)
        r1, _ = our_batch_rate(full, bseeds, 1)
        rn, out = our_batch_rate(full, bseeds, None)
        outc = np.bincount(out["outcome"], minlength=4)
        what = f"{n_real} realizations, t_max={full.t_max:g} tau, realizations/s"
        rows.append(("ours: batch, 1 thread", f"{r1:.3g}", what))
        rows.append((f"ours: batch, {os.cpu_count()} threads", f"{rn:.3g}", what))
        rows.append(("  threads speed-up", f"{rn / r1:.2f}", f"outcomes J/F/T/U {outc.tolist()}"))
        cpu = float(np.median(out["cpu_s"]))
        rows.append(
            ("ours: CPU s per realization", f"{cpu:.3g}",
             f"median of {n_real}, the reference protocol (goal: half the baseline's "
             "1.5-2.1 s, docs/benchmarks.md)")
        )  # fmt: skip
        from clog.dem.protocol import SETTLE_KE_SUGGESTED

        _, early = our_batch_rate(full, bseeds, None, settle_ke=SETTLE_KE_SUGGESTED)
        cpu_e = float(np.median(early["cpu_s"]))
        oute = np.bincount(early["outcome"], minlength=4)
        rows.append(
            (f"ours: CPU s, settle_ke={SETTLE_KE_SUGGESTED:g} (option)", f"{cpu_e:.3g}",
             f"RATIO to the reference protocol {cpu_e / cpu:.2f}; outcomes J/F/T/U "
             f"{oute.tolist()}")
        )  # fmt: skip
        if profile:
            for t, rate, npairs in profile_settle(ref, seeds[0]):
                rows.append((f"  profile t={t:5.1f} tau", _fmt(rate), f"{npairs} listed pairs"))
    w = max(len(r[0]) for r in rows)
    print(host_line())
    print(f"reference scene, D={D:g}, mu={mu:g}, 200 grains, dt={DT:g}, settle {settle:g} tau")
    print(f"{'quantity':<{w}}  {'value':>10}  note (particle-steps/s unless said)")
    for name, val, note in rows:
        print(f"{name:<{w}}  {val:>10}  {note}")


if __name__ == "__main__":
    main()
