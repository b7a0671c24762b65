"""Our DEM against stored LAMMPS records of the reference scene (tests/data/fidelity_lammps.csv).

The LAMMPS records were made once by bench/bench_fidelity.py (command, LAMMPS version, input
file, seeds and date in tests/data/fidelity_lammps.json); this test needs no LAMMPS. It runs our
DEM at a few of the stored points with fixed seeds (clog.dem.fidelity.our_point, root
ROOT_SEED, realizations 0 .. RUNS-1, so it is deterministic) and requires, at every point, that
the Wilson 95 % intervals of P_jam overlap and the mean discharge rate (170 -> 50 grains left)
agrees at three sigma (Welch's t test, p >= 0.0027: a point that mostly jams has 3-5 flowing
runs, too few to take a rate's standard error as known), and over all points that the pooled
likelihood-ratio test of equal P_jam gives p > 0.05. A physics change that moves P_jam or the
rate fails it.
"""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from clog.dem import fidelity as fd

DATA = Path(__file__).resolve().parents[1] / "data" / "fidelity_lammps.csv"

POINTS = [(3.25, 0.5), (3.75, 0.75), (3.0, 0.25), (3.5, 0.5)]
"""The points this test runs our DEM at, at the three frictions (both points of the old excess
among them)."""

STORED = [(2.75, 0.25), (3.0, 0.25), (3.25, 0.25), (3.0, 0.5), (3.25, 0.5), (3.5, 0.5),
          (3.75, 0.5), (3.5, 0.75), (3.75, 0.75), (4.0, 0.75)]  # fmt: skip
"""The stored LAMMPS points: bench/bench_fidelity.py's default points."""

RUNS = 24
"""Our realizations per point (4 x 24 runs: about 3.5 CPU minutes, 2 minutes on 2 cores)."""


def lammps_records() -> dict:
    out: dict = {}
    with open(DATA) as f:
        for r in csv.DictReader(f):
            r["n_out"] = int(r["n_out"])
            r["rate"] = float(r["rate"])
            out.setdefault((float(r["D"]), float(r["mu"])), []).append(r)
    return out


def test_stored_lammps_data_has_its_provenance():
    prov = json.loads(DATA.with_suffix(".json").read_text())
    for key in ("code", "input", "seeds", "date", "command"):
        assert prov[key]
    assert "LAMMPS" in prov["code"] and prov["walls"] == "prism"
    recs = lammps_records()
    assert sorted(recs) == sorted(STORED)
    for p in STORED:
        assert len(recs[p]) >= 30
        seeds = [r["seed"] for r in recs[p]]
        assert len(set(seeds)) == len(seeds)
        # every count-only stop was confirmed by the arch test (none left over)
        assert {r["outcome"] for r in recs[p]} <= {"jammed", "flowed", "timeout"}


def test_rate_welch_reads_few_runs_against_student():
    a = {"rate": 3.538, "rate_se": 0.093, "rate_n": 3}
    b = {"rate": 2.87, "rate_se": 0.12, "rate_n": 5}
    t, df, p = fd.rate_welch(a, b)
    # by hand: t = 0.668 / hypot(0.093, 0.12) = 4.40 (4.4 "standard errors"), and the
    # Welch-Satterthwaite df = (va + vb)^2 / (va^2 / 2 + vb^2 / 4) = 5.95
    assert t == pytest.approx(0.668 / math.hypot(0.093, 0.12))
    assert df == pytest.approx(5.953, abs=1e-3)
    assert p == pytest.approx(2 * stats.t.sf(t, df), rel=1e-9)  # Student's tail, not the normal's
    sd = [(v["rate"], v["rate_se"] * math.sqrt(v["rate_n"]), v["rate_n"]) for v in (a, b)]
    ref = stats.ttest_ind_from_stats(*sd[0], *sd[1], equal_var=False)  # scipy's Welch test
    assert (t, p) == (pytest.approx(ref.statistic, rel=1e-12), pytest.approx(ref.pvalue, rel=1e-9))
    assert 0.004 < p < 0.006 and fd.THREE_SIGMA == pytest.approx(0.0026998, rel=1e-4)
    assert p > fd.THREE_SIGMA > 2 * stats.norm.sf(t)  # the normal tail would call it significant
    # many runs: Student's tail tends to the normal one
    big = {"rate": 3.2, "rate_se": 0.01, "rate_n": 4000}
    t, df, p = fd.rate_welch(big, {**big, "rate": 3.15})
    assert p == pytest.approx(2 * stats.norm.sf(abs(t)), rel=0.02)
    assert all(math.isnan(v) for v in fd.rate_welch(a, {**b, "rate_n": 1}))


def test_pooled_lr_test_and_rate_between():
    # equal fractions: G = 0; very different ones: p tiny
    assert fd.pooled_lr_test([(5, 10, 10, 20)])[0] == pytest.approx(0.0, abs=1e-12)
    assert fd.pooled_lr_test([(0, 50, 50, 50)])[2] < 1e-10
    g, df, p = fd.pooled_lr_test([(3, 10, 7, 10), (2, 10, 2, 10)])
    assert df == 2 and 0 < p < 1
    t = np.arange(0.0, 10.5, 0.05)
    nin = np.maximum(0, 200 - np.floor(20 * t)).astype(int)  # 20 grains/tau
    assert fd.rate_between(t, nin) == pytest.approx(20.0, rel=0.02)
    assert math.isnan(fd.rate_between(t[:50], nin[:50]))
    assert fd.count_only(t, nin) == "flowed"
    # rates: z = 2 at one point, 0 at another, a point without rates skipped
    a = {"rate": 4.2, "rate_se": 0.06, "rate_n": 10}
    b = {"rate": 4.0, "rate_se": 0.08, "rate_n": 10}
    none = {"rate": math.nan, "rate_se": math.nan, "rate_n": 0}
    x, df, p, d, se = fd.rate_test([(a, b), (b, b), (a, none)])
    assert df == 2 and x == pytest.approx(4.0) and p == pytest.approx(math.exp(-2.0))
    w1, w2 = 1 / (0.06**2 + 0.08**2), 1 / (2 * 0.08**2)
    assert d == pytest.approx(0.2 * w1 / (w1 + w2)) and se == pytest.approx((w1 + w2) ** -0.5)
    stall = np.where(t < 3, 200 - np.floor(20 * t), 140).astype(int)
    assert fd.count_only(t, stall) == "jammed"


@pytest.mark.validate
def test_dem_agrees_with_lammps_on_the_reference_scene():
    lam = lammps_records()
    pairs, lines, bad = [], [], []
    for D, mu in POINTS:
        ours = fd.our_point(D, mu, RUNS, n_threads=2)
        a, b = fd.point_summary(ours), fd.point_summary(lam[(D, mu)])
        assert a["unstable"] == 0
        pairs.append((a["k"], a["n"], b["k"], b["n"]))
        lines.append(f"D={D} mu={mu}: ours {a['k']}/{a['n']} [{a['low']:.2f},{a['high']:.2f}]"
                     f" LAMMPS {b['k']}/{b['n']} [{b['low']:.2f},{b['high']:.2f}],"
                     f" rate {a['rate']:.2f}+-{a['rate_se']:.2f} vs"
                     f" {b['rate']:.2f}+-{b['rate_se']:.2f}")  # fmt: skip
        if not fd.intervals_overlap(a, b):
            bad.append(f"D={D} mu={mu}: P_jam intervals do not overlap")
        if a["rate_n"] >= 3 and b["rate_n"] >= 3:
            t, df, p = fd.rate_welch(a, b)
            if p < fd.THREE_SIGMA:
                bad.append(f"D={D} mu={mu}: rate differs: Welch t = {t:.1f} on {df:.1f} df, "
                           f"p = {p:.4f}")  # fmt: skip
    g, df, p = fd.pooled_lr_test(pairs)
    if p <= 0.05:
        bad.append(f"pooled likelihood-ratio test: G={g:.2f}, df={df}, p={p:.3f}")
    assert not bad, "\n".join(bad + lines)
