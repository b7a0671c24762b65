"""Candidate causes of a P_jam difference between our DEM and LAMMPS, measured with our DEM.

At each point (default: D = 3.25, mu = 0.5 and D = 3.75, mu = 0.75) it runs our DEM on the
reference scene and on variants, a few hundred realizations each, and prints P_jam with Wilson
intervals and the difference to the reference scene with a likelihood-ratio p-value. From the
same runs, without new ones, it re-analyses:

* the jam test's window alignment: P_jam under the count-only test with the protocol's aligned
  5 tau windows and with a sliding 5 tau window (clog.dem.fidelity.count_only), from the grains
  inside sampled every 0.05 tau;
* the wall ends: the fraction of jams whose arch rests on a wall's end point (an arch LAMMPS
  region walls, which have no contact at the end, cannot hold);
* the placement: the mean grain height after settling.

Variant ``lammps-dampers``: the dampers see v(t + dt/2), as LAMMPS ``nve/sphere`` (ours: the
predicted full-step velocity; dem.integrate.Params.damper_predict). Its runs start from the
reference runs' own states, so the two are paired: the difference is counted on the discordant
pairs (b: only the reference jams, c: only the variant jams), diff = (c - b) / n with the paired
standard error sqrt(b + c - (c - b)^2 / n) / n, and McNemar's exact test (binomial on b + c).

Variant ``mass2/3``: LAMMPS's ``set density 1.2732395`` on discs gives m = 2/3 (the sphere
volume), not 1; with the same k_n, gamma_n, g that system is exactly ours at m = 1 with
k_n = 3e5 (accelerations per unit mass are the same: k_n delta / m, gamma_n (m_eff / m) v_n, g;
k_t = 2/7 k_n, gamma_t = gamma_n / 2 and the Coulomb cap scale alike), at LAMMPS's dt = 1e-4.

    python bench/fidelity_candidates.py --runs 150 --write /tmp/candidates.csv
"""

from __future__ import annotations

import csv
import math
import time

import click
from scipy import stats

from clog.dem import fidelity as fd

VARIANTS = {
    "reference": {},
    "dt=1e-4": {"dt": 1e-4},
    "mass2/3": {"k_n": 3e5, "dt": 1e-4},
    "lammps-dampers": {"damper_predict": False},
}
"""Scene overrides of each variant (see the module doc)."""


@click.command()
@click.option("--points", default="3.25:0.5,3.75:0.75", show_default=True)
@click.option("--runs", default=150, show_default=True)
@click.option("--variants", default="reference,mass2/3", show_default=True)
@click.option("--threads", default=2, show_default=True)
@click.option("--write", type=click.Path(), default=None, help="per-run records (CSV)")
def main(points, runs, variants, threads, write):
    t0 = time.perf_counter()
    recs = []
    for item in points.split(","):
        D, mu = (float(v) for v in item.split(":"))
        base = None
        for name in variants.split(","):
            rr = fd.our_point(D, mu, runs, n_threads=threads, **VARIANTS[name])
            for r in rr:
                r["variant"] = name
            recs += rr
            s = fd.point_summary(rr)
            al = sum(r["count_outcome"] == "jammed" for r in rr) / len(rr)
            sl = sum(r["slide_outcome"] == "jammed" for r in rr) / len(rr)
            jams = [r for r in rr if r["outcome"] == "jammed"]
            on_end = sum(r["end_contacts"] > 0 for r in jams) / max(1, len(jams))
            sy = sum(r["settled_y"] for r in rr) / len(rr)
            line = (f"D={D:g} mu={mu:g} {name:10s} P_jam {s['p']:.3f} [{s['low']:.3f},"
                    f"{s['high']:.3f}] ({s['k']}/{s['n']}); count-only aligned {al:.3f}, "
                    f"sliding {sl:.3f}; jams on a wall end {on_end:.2f}; settled <y> {sy:.3f}; "
                    f"N_out {s['n_out']:.1f}; rate {s['rate']:.3f}+-{s['rate_se']:.3f}"
                    )  # fmt: skip
            if base is None:
                base, base_rr = s, rr
            elif VARIANTS[name].get("damper_predict") is False:  # paired with the reference
                ja = [a["outcome"] == "jammed" for a in base_rr]
                jv = [v["outcome"] == "jammed" for v in rr]
                b = sum(x and not y for x, y in zip(ja, jv, strict=True))
                c = sum(y and not x for x, y in zip(ja, jv, strict=True))
                n = len(rr)
                se = math.sqrt(max(b + c - (c - b) ** 2 / n, 0.0)) / n
                p = stats.binomtest(min(b, c), b + c, 0.5).pvalue if b + c else 1.0
                line += (f"; paired minus reference {(c - b) / n:+.3f} +- {se:.3f} "
                         f"(discordant {b} / {c}, McNemar p = {p:.3f})")  # fmt: skip
            else:
                g, df, p = fd.pooled_lr_test([(base["k"], base["n"], s["k"], s["n"])])
                line += f"; minus reference {s['p'] - base['p']:+.3f} (LR p = {p:.3f})"
            print(line + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
            if write:
                with open(write, "w", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=list(recs[0]))
                    w.writeheader()
                    w.writerows(recs)


if __name__ == "__main__":
    main()
