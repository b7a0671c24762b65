"""The Brownian noise's two laws at one noisy point: what each gives and what each costs.

Runs the reference protocol at one (D, mu, sigma) point with Gaussian impulses (the default) and
with uniform impulses of the same mean and variance (``Scene(noise_law="uniform")``, LAMMPS's
fix langevin law), in alternating chunks of realizations so that the machine's drift falls on
both alike, and prints for each law P_jam with its Wilson 95 % interval, the mean number of
grains out and of grains out before a jam (with their standard errors), the discharge rate and
the CPU seconds per realization; then the tests of equality (two proportions, Welch's t) and the
ratio of the costs, measured in this invocation. The laws use their own streams (another point,
another key), so the two samples are independent.

    python bench/bench_noise_law.py                       # D=3.5, mu=0.5, sigma=0.05, 120 each
    python bench/bench_noise_law.py --runs 300 --D 4
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import click
import numpy as np
from scipy import stats

from clog import outcomes
from clog.dem import Scene, run_batch
from clog.pipeline.stats import wilson
from clog.rng import seeds

LAWS = ("gaussian", "uniform")


def _mean_se(v) -> str:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return "n/a"
    return f"{v.mean():.2f} +/- {v.std(ddof=1) / math.sqrt(v.size):.2f} (n={v.size})"


@click.command()
@click.option("--D", "D", type=float, default=3.5, show_default=True)
@click.option("--mu", type=float, default=0.5, show_default=True)
@click.option("--sigma", type=float, default=0.05, show_default=True)
@click.option("--runs", type=int, default=120, show_default=True, help="realizations per law")
@click.option("--chunk", type=int, default=10, show_default=True,
              help="realizations per law between alternations")  # fmt: skip
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--threads", type=int, default=None, help="threads [all cores]")
def main(D, mu, sigma, runs, chunk, seed, threads):
    scenes = {law: Scene(D=D, mu=mu, sigma=sigma, noise_law=law) for law in LAWS}
    warm = replace(scenes["gaussian"], n_grains=20, t_settle=0.01, t_max=0.01, jam_window=0.01)
    for law in LAWS:
        run_batch(replace(warm, noise_law=law), seeds("dem", warm, seed, 0, 1), n_threads=1)
    res: dict[str, list[dict]] = {law: [] for law in LAWS}
    wall = dict.fromkeys(LAWS, 0.0)
    t_start = time.perf_counter()
    for a in range(0, runs, chunk):
        b = min(runs, a + chunk)
        for law in LAWS:
            t0 = time.perf_counter()
            res[law].append(run_batch(scenes[law], seeds("dem", scenes[law], seed, a, b), threads))
            wall[law] += time.perf_counter() - t0
        print(f"  {b}/{runs} per law, {time.perf_counter() - t_start:.0f} s", flush=True)
    cat = {law: {k: np.concatenate([r[k] for r in res[law]]) for k in res[law][0]} for law in LAWS}
    print(f"\nD={D:g}, mu={mu:g}, sigma={sigma:g}, {runs} realizations per law, seed {seed}")
    print(f"{'':28s}" + "".join(f"{law:>34s}" for law in LAWS))
    jams = {}
    for law in LAWS:
        out = cat[law]["outcome"]
        jams[law] = (int(np.sum(out == outcomes.JAMMED)), int(out.size))
    rows = {
        "P_jam [Wilson 95 %]": {
            law: f"{k / n:.3f} [{wilson(k, n)[0]:.3f}, {wilson(k, n)[1]:.3f}]"
            for law, (k, n) in jams.items()
        },
        "outcomes J/F/T/U": {
            law: str(np.bincount(cat[law]["outcome"], minlength=4).tolist()) for law in LAWS
        },
        "grains out": {law: _mean_se(cat[law]["n_out"]) for law in LAWS},
        "grains out before a jam": {
            law: _mean_se(cat[law]["n_out"][cat[law]["outcome"] == outcomes.JAMMED]) for law in LAWS
        },
        "discharge rate (1/tau)": {law: _mean_se(cat[law]["flow_rate_per_tau"]) for law in LAWS},
        "CPU s per realization": {
            law: f"{np.mean(cat[law]['cpu_s']):.3f} (wall {wall[law]:.0f} s)" for law in LAWS
        },
    }
    for name, cells in rows.items():
        print(f"{name:28s}" + "".join(f"{cells[law]:>34s}" for law in LAWS))
    (k1, n1), (k2, n2) = jams["gaussian"], jams["uniform"]
    pooled = (k1 + k2) / (n1 + n2)
    se = math.sqrt(max(pooled * (1 - pooled) * (1 / n1 + 1 / n2), 1e-300))
    z = (k1 / n1 - k2 / n2) / se
    print(f"P_jam equal (two proportions): z = {z:.2f}, p = {2 * stats.norm.sf(abs(z)):.3f}")
    for col in ("n_out", "flow_rate_per_tau"):
        g = cat["gaussian"][col][np.isfinite(cat["gaussian"][col])]
        u = cat["uniform"][col][np.isfinite(cat["uniform"][col])]
        t = stats.ttest_ind(g, u, equal_var=False)
        print(f"{col} equal (Welch): t = {t.statistic:.2f}, p = {t.pvalue:.3f}")
    ratio = np.mean(cat["uniform"]["cpu_s"]) / np.mean(cat["gaussian"]["cpu_s"])
    print(f"RATIO CPU s per realization, uniform / gaussian: {ratio:.2f}")


if __name__ == "__main__":
    main()
