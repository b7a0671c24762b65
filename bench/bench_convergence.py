"""The cost of the DEM convergence ladder (dem.validation, run by pipeline.convergence), rung
by rung.

For one scene point, each rung of the time-step ladder (dt = t_c/10 .. t_c/200 at k_n = 2e5) and
of the stiffness ladder (k_n = 2e4, 2e5, 2e6 at fixed restitution, dt = t_c/50) runs the same
--runs realizations (same seeds), single thread, plus its damping-free energy check run; the
table gives the CPU seconds per realization, the time steps, the ns per particle-step, and the
ratio to the reference rung (t_c/50, k_n = 2e5) measured in the same invocation, then the
predicted cost of a whole ladder of R realizations per rung. Compilation is excluded
(warm-up). Absolute times on a shared machine drift: read the ratios.

    python bench/bench_convergence.py                 # D=3, mu=0.5, 3 runs per rung
    python bench/bench_convergence.py --runs 5 --D 4
"""

from __future__ import annotations

import time
from dataclasses import replace

import click
import numpy as np

from clog.dem import Scene
from clog.dem.validation import (
    DT_FRACTIONS,
    K_NS,
    convergence_rungs,
    energy_check,
    realization_record,
)
from clog.pipeline.sweep import seeding_key
from clog.rng import realization_seeds


@click.command()
@click.option("--D", "D", type=float, default=3.0, show_default=True)
@click.option("--mu", type=float, default=0.5, show_default=True)
@click.option("--runs", type=int, default=3, show_default=True, help="realizations per rung")
@click.option("--ladder-runs", type=int, default=40, show_default=True,
              help="realizations per rung for the predicted ladder cost")  # fmt: skip
@click.option("--seed", type=int, default=1, show_default=True)
def main(D: float, mu: float, runs: int, ladder_runs: int, seed: int) -> None:
    rungs = convergence_rungs(D, mu, DT_FRACTIONS, K_NS)
    base = Scene(D=D, mu=mu)
    states = realization_seeds(seed, seeding_key("dem", base), 0, runs)
    warm = Scene(D=D, mu=mu, n_grains=20, t_settle=0.01, t_max=0.01, jam_window=0.01)
    realization_record(warm, states[0])
    energy_check(warm, states[0], t_run=0.01, samples=1)
    cost = {}
    for sc in dict.fromkeys(r.scene for r in rungs):
        recs = [realization_record(sc, st) for st in states]
        c0 = time.thread_time()
        energy_check(sc, states[0])
        cost[sc] = dict(
            cpu=float(np.mean([r["cpu_s"] for r in recs])),
            steps=float(np.mean([r["n_steps"] for r in recs])),
            energy=time.thread_time() - c0,
        )
    reference = replace(base, dt=base.t_c / 50)
    ref = cost[reference if reference in cost else rungs[0].scene]["cpu"]
    print(f"DEM convergence ladder at D={D:g}, mu={mu:g}: {runs} realizations per rung, 1 thread")
    print(f"{'ladder':>7} {'k_n':>8} {'t_c/dt':>7} {'dt [tau]':>10} {'steps':>9} "
          f"{'cpu s/real':>11} {'ns/p-step':>10} {'ratio':>7} {'energy s':>9}")  # fmt: skip
    total = 0.0
    for r in rungs:
        c = cost[r.scene]
        nps = 1e9 * c["cpu"] / (c["steps"] * r.scene.n_grains)
        print(
            f"{r.ladder:>7} {r.k_n:>8.0e} {r.dt_fraction:>7g} {r.scene.dt_eff:>10.3e} "
            f"{c['steps']:>9.0f} {c['cpu']:>11.3f} {nps:>10.1f} {c['cpu'] / ref:>7.2f} "
            f"{c['energy']:>9.3f}"
        )
    for c in cost.values():
        total += ladder_runs * c["cpu"] + c["energy"]
    print(
        f"\nwhole ladder ({len(cost)} distinct rungs x {ladder_runs} realizations + energy "
        f"checks): ~{total:.0f} CPU s = {total / ref:.0f} reference realizations"
    )


if __name__ == "__main__":
    main()
