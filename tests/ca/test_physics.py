"""Physics trends of the CA with statistics (fixed seeds, Wilson 95% intervals)."""

import numpy as np
import pytest

import naive
from clog.ca import CAParams, run_batch
from clog.outcomes import JAMMED

RUNS = 1000
POINTS = [
    (0.5, 0.0), (0.9, 1.0),                                   # sub-grain orifice
    (25.0, 0.0), (25.0, 1.0),                                 # very wide orifice
    (1.0, 0.0), (1.25, 0.0), (1.5, 0.0), (2.0, 0.0),          # frictionless, sub-site steps
    (2.0, 0.1), (6.0, 0.1), (2.0, 0.5), (6.0, 0.5), (2.0, 1.0), (6.0, 1.0),  # D_50 in [2, 6]
    (3.25, 0.1), (3.25, 0.5), (4.75, 0.5), (4.75, 1.0),       # D_50 brackets
]  # fmt: skip


@pytest.fixture(scope="module")
def pjam():
    """(D, mu) -> (jammed, runs, Wilson interval)."""
    out = {}
    for i, (D, mu) in enumerate(POINTS):
        states = np.random.default_rng(1000 + i).integers(1, 2**63, (RUNS, 4), dtype=np.uint64)
        res = run_batch(CAParams(D=D, mu=mu), states, n_threads=2)
        k = int((res["outcome"] == JAMMED).sum())
        out[D, mu] = (k, RUNS, naive.wilson(k, RUNS))
    return out


def _below(pj, a, b):
    """P_jam(a) < P_jam(b) with non-overlapping intervals."""
    return pj[a][2][1] < pj[b][2][0]


def test_sub_grain_orifice_always_jams(pjam):
    for point in [(0.5, 0.0), (0.9, 1.0)]:
        k, n, (lo, _) = pjam[point]
        assert k == n and lo > 0.99


def test_very_wide_orifice_never_jams(pjam):
    for point in [(25.0, 0.0), (25.0, 1.0)]:
        k, _, (_, hi) = pjam[point]
        assert k == 0 and hi < 0.01


def test_frictionless_grains_clog_at_small_D(pjam):
    assert pjam[1.0, 0.0][2][0] > 0.95
    assert pjam[1.25, 0.0][2][0] > 0.5
    assert pjam[2.0, 0.0][2][1] < 0.6  # ... and D_50(mu = 0) lies below 2


def test_pjam_varies_in_steps_finer_than_a_site(pjam):
    assert _below(pjam, (1.25, 0.0), (1.0, 0.0))
    assert _below(pjam, (1.5, 0.0), (1.25, 0.0))
    assert _below(pjam, (2.0, 0.0), (1.5, 0.0))


@pytest.mark.parametrize("mu", [0.1, 0.5, 1.0])
def test_d50_lies_between_2_and_6(pjam, mu):
    assert pjam[2.0, mu][2][0] > 0.5
    assert pjam[6.0, mu][2][1] < 0.5


def test_pjam_falls_with_D(pjam):
    assert _below(pjam, (6.0, 0.1), (3.25, 0.1))
    assert _below(pjam, (4.75, 0.5), (3.25, 0.5))
    assert _below(pjam, (6.0, 1.0), (4.75, 1.0))


def test_pjam_rises_with_mu(pjam):
    assert _below(pjam, (3.25, 0.1), (3.25, 0.5))
    assert _below(pjam, (4.75, 0.5), (4.75, 1.0))
    assert _below(pjam, (2.0, 0.0), (2.0, 0.1))


def test_d50_increases_with_mu(pjam):
    # D_50(0.1) < 3.25 < D_50(0.5) < 4.75 < D_50(1): each bracket separates from 1/2
    assert pjam[3.25, 0.1][2][1] < 0.5 < pjam[3.25, 0.5][2][0]
    assert pjam[4.75, 0.5][2][1] < 0.5 < pjam[4.75, 1.0][2][0]
    assert pjam[2.0, 0.0][2][1] < 0.5 < pjam[2.0, 0.1][2][0]


def test_arches_come_from_the_holding_rule_alone():
    # with wedges that never hold no arch can stand, however narrow the orifice (D >= 1);
    # a sub-grain orifice still blocks, by geometry
    states = np.random.default_rng(77).integers(1, 2**63, (200, 4), dtype=np.uint64)
    for D, expect in [(1.0, 0), (2.0, 0), (0.8, 200)]:
        res = run_batch(CAParams(D=D, mu=0.7, p_geo=0.0, p_rough=0.0), states)
        assert int((res["outcome"] == JAMMED).sum()) == expect


def test_span_limit_makes_the_transition_sharp_and_not_linear_between_integers():
    """The raw CA's P_jam(D) is linear between integers (registry mixing) and its transition
    wide; with the span limit on, frictionless grains jam below span_max0 and flow above it,
    within a tenth of a grain diameter. At mu = 0 the limit is a hard step by construction
    (g = 1 for spans below span_max0, 0 above: clog.ca.params), so this checks that the rule
    is applied where it is set, not that the CA finds the transition itself: span_max0 =
    1.94 is placed between the DEM's P_jam = 1 at D = 1.875 and 0 at D = 2, so the agreement
    with the DEM is put in, not predicted."""
    kw = {"span_width": 0.2, "span_max0": 1.94, "span_gain": 2.0, "p_geo": 0.5, "p_rough": 0.65}

    def pj(D, mu, **k):
        states = np.random.default_rng(int(D * 1000)).integers(1, 2**63, (400, 4), dtype=np.uint64)
        res = run_batch(CAParams(D=D, mu=mu, **k), states, n_threads=2)
        jam = int((res["outcome"] == JAMMED).sum())
        return naive.wilson(jam, 400)

    assert pj(1.89, 0.0, **kw)[0] > 0.95 and pj(1.99, 0.0, **kw)[1] < 0.05
    raw_lo, raw_hi = pj(1.89, 0.0), pj(1.99, 0.0)
    assert raw_lo[1] < 0.95 and raw_hi[0] > 0.05  # the raw CA cannot do it
