"""Where a settled DEM step goes: the pair loop's cost per pair, in the host's cycles.

On a pile of the reference scene (docs/reference-scene.md: D = 4, 200 grains) settled for 20 tau
with the shutter closed, one invocation measures:
  1. the clock: a chain of dependent 64-bit integer products, each followed by an exclusive or
     with a shift of its input (3 + 1 cycles on x86-64 cores since Haswell and Zen; the shift
     runs beside the product, and the xor keeps LLVM from regrouping the products), timed in a
     compiled loop, so that the times below read as cycles;
  2. the force kernel's pair loop (``dem.forces.accumulate_forces``, the wall contacts left
     out), called 20,000 times on the settled pile with the shear frozen (``dt_shear = 0``, the
     kernel's initial call: each call sees the same contacts and histories): ns and cycles per
     listed pair and per touching pair; then the same kernel with its wall contacts, whose
     difference is the wall loop's time (ns per listed wall contact);
  3. the whole step on the same pile (``dem.integrate.step``, 1 tau): the pair loop's share
     and the wall loop's;
  4. the same for the frictionless pile (mu = 0), whose kernel has no tangential law.

Instructions per cycle follow from a pair's instruction count in the kernel's assembly (the
docs quote 114 for a touching pair that sticks). Best of five for each time; read the cycles
beside the host line.

    python bench/bench_pair_loop.py
"""

from __future__ import annotations

import time

import numba
import numpy as np
from _host import host_line

from clog._jit import JIT_OPTIONS
from clog.dem import integrate as ig
from clog.dem import protocol as pr
from clog.dem.forces import accumulate_forces
from clog.dem.scene import Scene
from clog.rng import realization_seeds

CALLS = 20_000
CHAIN_CYCLES = 4
"""A 64-bit product's latency (3) and an xor's (1)."""


@numba.njit(cache=True)
def _imul_chain(n, y):
    x = np.uint64(1)
    for _ in range(n):
        x = (x * y) ^ (x >> np.uint64(7))
    return x


def clock_ghz(n: int = 300_000_000) -> float:
    """The core's clock as a dependent chain of integer products sees it (GHz)."""
    _imul_chain(10, np.uint64(3))
    best = min(_timed(lambda: _imul_chain(n, np.uint64(0x9E3779B97F4A7C15))) for _ in range(3))
    return CHAIN_CYCLES * n / best / 1e9


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _pair_loops_of(friction: bool, rotation: bool):
    """A compiled driver of ``calls`` pair loops, the kernel's flags constants in it (as
    ``integrate._advance`` compiles them: a closure's values are compile-time constants)."""

    @numba.njit(**{**JIT_OPTIONS, "cache": False})  # the kernel's flags: it is inlined here
    def loops(calls, x, y, vx, vy, w, vxp, vyp, wp, fx, fy, tq, rad, mass, alive, nbi, nbj, psx,
              own, wl_i, wl_w, wsx, walls, wfr, par, counts, obs, with_walls):  # fmt: skip
        c = counts.copy()
        if not with_walls:
            c[1] = 0  # no wall contacts: the pair loop alone
        st = 0
        for _ in range(calls):
            st |= accumulate_forces(
                x, y, vx, vy, w, vxp, vyp, wp, fx, fy, tq, rad, mass, alive, nbi, nbj, psx, own,
                wl_i, wl_w, wsx, walls, wfr, par, 0.0, c, obs, friction, rotation, False,
            )  # fmt: skip
        return st

    return loops


def settled(mu: float, seed: int = 1) -> ig.System:
    """The reference pile at friction mu after the protocol's 20 tau of settling."""
    scene = Scene(D=4.0, mu=mu, dt=1e-4)
    s = pr.build_system(scene, realization_seeds(seed, (0,), 0, 1)[0])
    ig.init(s)
    ig.step(s, pr.steps_of(scene.t_settle, scene.dt_eff))
    return s


def measure(mu: float, ghz: float) -> dict:
    s = settled(mu)
    n_pairs = int(s.counts[0])
    i, j = s.pairs()
    touching = int((np.hypot(s.x[i] - s.x[j], s.y[i] - s.y[j]) < s.rad[i] + s.rad[j]).sum())
    args = (s.x, s.y, s.vx, s.vy, s.w, s.vxp, s.vyp, s.wp, s.fx.copy(), s.fy.copy(), s.tq.copy(),
            s.rad, s.mass, s.alive, s.nbi, s.nbj, s.psx.copy(), s.own.copy(), s.wl_i, s.wl_w,
            s.wsx.copy(), s.walls, s.wfr, s.par, s.counts, s.obs.copy())  # fmt: skip
    loops = _pair_loops_of(s.friction, s.rotation)
    loops(1, *args, False)
    loop = min(_timed(lambda: loops(CALLS, *args, False)) for _ in range(5)) / CALLS
    both = min(_timed(lambda: loops(CALLS, *args, True)) for _ in range(5)) / CALLS
    steps = 10_000
    step = min(_timed(lambda: ig.step(s, steps)) for _ in range(5)) / steps
    return {"pairs": n_pairs, "touching": touching, "loop_ns": loop * 1e9, "step_ns": step * 1e9,
            "walls": int(s.counts[1]), "wall_ns": (both - loop) * 1e9, "ghz": ghz}  # fmt: skip


def main() -> None:
    print(host_line())
    ghz = clock_ghz()
    print(f"clock: {ghz:.2f} GHz (a chain of dependent product-xors, {CHAIN_CYCLES} cycles each)")
    for mu in (0.5, 0.0):
        m = measure(mu, ghz)
        per_listed = m["loop_ns"] / m["pairs"]
        print(
            f"mu = {mu}: {m['pairs']} listed pairs, {m['touching']} touching; pair loop "
            f"{m['loop_ns']:.0f} ns a call: {per_listed:.2f} ns = {per_listed * ghz:.1f} cycles a "
            f"listed pair, {m['loop_ns'] * ghz / m['touching']:.1f} cycles a touching pair"
        )
        print(
            f"  wall loop {m['wall_ns']:.0f} ns a call, {m['walls']} listed wall contacts: "
            f"{m['wall_ns'] / max(m['walls'], 1):.1f} ns = "
            f"{m['wall_ns'] * ghz / max(m['walls'], 1):.0f} cycles a contact"
        )
        print(
            f"  whole step {m['step_ns']:.0f} ns ({m['step_ns'] / 200:.1f} ns a grain): "
            f"RATIO pair loop / step {m['loop_ns'] / m['step_ns']:.2f}, "
            f"wall loop / step {m['wall_ns'] / m['step_ns']:.2f}"
        )


if __name__ == "__main__":
    main()
