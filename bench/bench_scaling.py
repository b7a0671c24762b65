"""How the DEM's cost grows with the number of grains N and with the simulated time.

One invocation measures, one after the other, single thread, compilation excluded (warm-up):
  1. the per-step cost of the settling phase (dem.run.settle_only: grains dropped from the
     lattice onto the shutter, t_settle tau) for N = 200, 800, 3200, 5000;
  2. the CPU seconds of one whole realization (settle 20 tau, discharge up to --t-max) for
     N = 200, 800, 3200 (D = 4, mu = 0.5);
  3. the cost of stepping a settled pile (N = 200, after 20 tau) for t = 2.5, 5, 10, 20 tau;
and prints, for each, the ratio to the first row (N = 200, or the shortest time) and the
exponent of the fitted growth cost ~ x^b (least squares on log cost against log x). Linear
growth is b = 1. Larger N needs a taller silo: the wall height is the reference 40 d up to
N = 200, else the lowest multiple of 5 d whose lattice holds N (dem.run.lattice_sites).
Absolute times on a shared machine drift; read the ratios and exponents.

    python bench/bench_scaling.py            # full (~2 min)
    python bench/bench_scaling.py --quick    # shorter settling and discharge
"""

from __future__ import annotations

import time

import click
import numpy as np

from clog.dem import Scene, run_realization, settle_only
from clog.dem import integrate as ig
from clog.dem.run import build_system, lattice_sites
from clog.rng import point_key, realization_seeds


def wall_height_for(n: int) -> float:
    """The reference wall height (40 d) if N fits under it, else the lowest multiple of 5 d."""
    h = 40.0
    while True:
        try:
            lattice_sites(Scene(n_grains=n, wall_height=h))
            return h
        except ValueError:
            h += 5.0


def fit_exponent(x, y) -> float:
    """Least-squares slope b of log y = a + b log x."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def _table(title, xname, xs, rows, unit):
    print(f"\n{title}")
    print(f"  {xname:>8} {'wall':>6} {'steps':>9} {unit:>14} {'ns/particle-step':>17} {'ratio':>7}")
    base = rows[0]["cost"]
    for x, r in zip(xs, rows, strict=True):
        nps = 1e9 * r["seconds"] / max(1, r["particle_steps"])
        print(
            f"  {x:>8g} {r['wall']:>6g} {r['steps']:>9d} {r['cost']:>14.4g} {nps:>17.1f}"
            f" {r['cost'] / base:>7.2f}"
        )
    b = fit_exponent(xs, [r["cost"] for r in rows])
    print(f"  fitted exponent: cost ~ {xname}^{b:.3f}")
    return b


@click.command()
@click.option("--quick", is_flag=True, help="short settling (2 tau) and discharge (2 tau)")
@click.option("--t-settle", type=float, default=10.0, show_default=True, help="tau, part 1")
@click.option("--t-max", type=float, default=10.0, show_default=True, help="discharge, part 2")
@click.option("--seed", type=int, default=1, show_default=True)
def main(quick: bool, t_settle: float, t_max: float, seed: int) -> None:
    if quick:
        t_settle, t_max = 2.0, 2.0
    state = realization_seeds(seed, point_key(bench="scaling"), 0, 1)[0]
    settle_only(Scene(n_grains=20, t_settle=0.01), state)  # compile / load the kernels
    run_realization(Scene(n_grains=20, t_settle=0.01, t_max=0.01, jam_window=0.01), state)

    ns = [200, 800, 3200, 5000]
    rows = []
    for n in ns:
        sc = Scene(n_grains=n, wall_height=wall_height_for(n), t_settle=t_settle)
        steps, sec = settle_only(sc, state)
        rows.append(
            dict(wall=sc.wall_height, steps=steps, seconds=sec, particle_steps=steps * n,
                 cost=1e6 * sec / steps)
        )  # fmt: skip
    b_step = _table(
        f"1. per-step cost of settling ({t_settle:g} tau, shutter closed), single thread",
        "N", ns, rows, "us/step",
    )  # fmt: skip

    ns2 = [200, 800, 3200]
    rows2 = []
    for n in ns2:
        sc = Scene(D=4.0, mu=0.5, n_grains=n, wall_height=wall_height_for(n), t_max=t_max,
                   t_remaining=min(20.0, t_max))  # fmt: skip
        if quick:
            sc = Scene(D=4.0, mu=0.5, n_grains=n, wall_height=sc.wall_height, t_settle=2.0,
                       t_max=t_max, jam_window=1.0, t_remaining=t_max)  # fmt: skip
        r = run_realization(sc, state)
        ps = r.n_steps * n  # upper bound: grains that left are not stepped
        rows2.append(dict(wall=sc.wall_height, steps=r.n_steps, seconds=r.cpu_s,
                          particle_steps=ps, cost=r.cpu_s))  # fmt: skip
    b_real = _table(
        f"2. CPU seconds of one realization (settle {sc.t_settle:g} tau, discharge <= "
        f"{t_max:g} tau, D=4, mu=0.5)",
        "N", ns2, rows2, "cpu s",
    )  # fmt: skip

    ts = [2.5, 5.0, 10.0, 20.0] if not quick else [0.5, 1.0, 2.0]
    t_pile = 20.0 if not quick else 5.0
    sc = Scene()
    s = build_system(sc, state)
    ig.step(s, int(round(t_pile / sc.dt_eff)))  # a settled pile behind the shutter (untimed)
    rows3 = []
    for t in ts:
        n = int(round(t / sc.dt_eff))
        t0 = time.perf_counter()
        ig.step(s, n)
        sec = time.perf_counter() - t0
        rows3.append(dict(wall=40.0, steps=n, seconds=sec, particle_steps=n * 200, cost=sec))
    b_time = _table(
        f"3. stepping the settled pile (after {t_pile:g} tau) for t more tau, N = 200",
        "t [tau]", ts, rows3, "s",
    )  # fmt: skip
    print(
        f"\nsummary: per-step cost ~ N^{b_step:.2f} (N = {ns[0]}..{ns[-1]}), realization ~ "
        f"N^{b_real:.2f}, settling ~ t^{b_time:.2f}; ratio N={ns[-1]}/N={ns[0]} per step: "
        f"{rows[-1]['cost'] / rows[0]['cost']:.1f} (linear: {ns[-1] / ns[0]:.0f})"
    )


if __name__ == "__main__":
    main()
