"""ca.flow: the recirculating CA against its written-out reference, its records and physics."""

import math

import numpy as np
import pytest

import naive
from clog.ca.flow import (
    CAFlowParams,
    _fill_and_settle,
    _flow_steps,
    flow_geometry,
    flow_thresholds,
    run_flow,
    run_flow_batch,
)
from clog.ca.lattice import EMPTY, GRAIN, WALL, orifice_sites
from clog.ca.params import row_hold_probabilities
from clog.ca.rules import hold_threshold, row_thresholds
from clog.flow import segment
from clog.outcomes import Outcome

STATE = np.array([11, 22, 33, 44], dtype=np.uint64)


def settled(p, n0):
    """A settled, opened silo of ``p``: (geometry, thresholds, lat, pos, held, state, n)."""
    g = flow_geometry(p, n0)
    thr, thr_wall = flow_thresholds(p, g.n_rows)
    lat = np.empty(g.n_rows * g.n_cols, np.uint8)
    pos = np.empty(p.n_grains + 1, np.int64)
    held = np.zeros(g.n_rows * g.n_cols, np.uint8)
    s = STATE.copy()
    n = _fill_and_settle(
        s, lat, g.n_rows, g.n_cols, g.k0, n0, g.kl, g.m, p.n_grains,
        hold_threshold(p.fill_fraction), p.settle_steps, pos, held, np.empty(200, np.int64), thr,
        thr_wall,
    )  # fmt: skip
    return g, (thr, thr_wall), lat, pos, held, s, n


@pytest.mark.parametrize(
    ("silo", "width", "sigma", "tap", "mu_wall"),
    [
        ("funnel", 0.0, 0.0, 1.0, None), ("funnel", 0.0, 0.02, 0.0, None),
        ("flat", 12.0, 0.01, 0.5, None), ("funnel", 0.0, 0.01, 1.0, 0.1),
        ("flat", 12.0, 0.0, 1.0, 1.0),
    ],
)  # fmt: skip
def test_kernel_matches_the_written_out_reference(silo, width, sigma, tap, mu_wall):
    p = CAFlowParams(D=3.0, mu=0.5, n_grains=150, silo=silo, width=width, sigma=sigma, tap=tap,
                     gap=8, avalanches=6, max_steps=4000, mu_wall=mu_wall)  # fmt: skip
    g, thr, lat, pos, held, s, n = settled(p, 3)
    top = g.n_rows - 1
    lat2 = lat.reshape(g.n_rows, g.n_cols).copy()
    held2 = held.reshape(g.n_rows, g.n_cols).copy()
    plist = [divmod(int(c), g.n_cols) for c in pos[:n]]
    rng = naive.Xoshiro(s.copy())
    ctl = np.zeros(10, np.int64)
    ctl[1] = n
    exits = np.empty(50_000, np.int64)
    taps = np.empty(5_000, np.int64)
    args = (hold_threshold(sigma), hold_threshold(tap), p.gap, p.max_steps, p.avalanches + 1)
    _flow_steps(s, lat, g.n_cols, top, int(g.kl[top]), int(g.m[top]), pos, held, *thr,
                *args[:3], args[3], args[4], ctl, exits, taps)  # fmt: skip
    want_e, want_t, want_end, want_arrests = naive.flow(
        lat2, plist, held2, rng, *thr, top, int(g.kl[top]), int(g.m[top]), *args
    )
    assert exits[: ctl[7]].tolist() == want_e
    assert taps[: ctl[8]].tolist() == want_t
    assert (ctl[0], ctl[4]) == (want_end, want_arrests)
    assert np.array_equal(lat.reshape(g.n_rows, g.n_cols), lat2)
    assert np.array_equal(s, rng.state())
    assert len(want_e) > 20 and (tap == 0 or len(want_t) > 0)


def test_recirculation_keeps_the_grains_and_the_lattice_consistent():
    p = CAFlowParams(D=4.0, mu=0.3, n_grains=300, avalanches=20, gap=10)
    g, thr, lat, pos, held, s, n = settled(p, 4)
    ctl = np.zeros(10, np.int64)
    ctl[1] = n
    exits = np.empty(20_000, np.int64)
    taps = np.empty(2_000, np.int64)
    top = g.n_rows - 1
    for _ in range(5):  # stop, check, go on
        end = int(ctl[0]) + 300
        _flow_steps(s, lat, g.n_cols, top, int(g.kl[top]), int(g.m[top]), pos, held, *thr, 0,
                    hold_threshold(1.0), 10, end, 10**6, ctl, exits, taps)  # fmt: skip
        k = int(ctl[1])
        assert k + ctl[5] == p.n_grains  # in the silo + waiting for a free top site
        grains = np.flatnonzero(lat == GRAIN)
        assert np.array_equal(np.sort(pos[:k]), grains)
    assert ctl[0] == 1500 and ctl[7] > 100  # it flowed


def test_flat_silo_has_a_floor_and_vertical_walls():
    p = CAFlowParams(D=3.0, mu=0.5, n_grains=200, silo="flat", width=12.0)
    g = flow_geometry(p, 3)
    assert g.m[1] == 3 and set(g.m[2:].tolist()) == {11, 12}  # width 12 d, rows of both parities
    lat = settled(p, 3)[2].reshape(g.n_rows, g.n_cols)
    row1 = np.flatnonzero((lat[1] == EMPTY) | (lat[1] == GRAIN))
    assert row1.tolist() == [g.k0, g.k0 + 2, g.k0 + 4]  # the orifice, in a floor of walls
    for r in range(2, g.n_rows):  # every row spans the silo between two walls
        sites = np.flatnonzero((lat[r] == EMPTY) | (lat[r] == GRAIN))
        assert sites.size == g.m[r] and np.all(np.diff(sites) == 2)
        assert lat[r, sites[0] - 2] == WALL and lat[r, sites[-1] + 2] == WALL
        centre = (sites[0] + sites[-1]) / 2
        assert centre == g.k0 + 2  # centred on the orifice (its middle site, n0 = 3)


def test_a_run_records_its_avalanches_and_is_reproducible():
    p = CAFlowParams(D=3.5, mu=0.5, n_grains=400, avalanches=30)
    a = run_flow(p, STATE)
    assert a.outcome == Outcome.FLOWED and a.dt == 1.0 and a.n_grains == 400
    av = segment(a.exit_steps, a.end_step, p.gap)
    assert len(av) == p.avalanches + 2  # the first, K kept, and the one cut by the end
    assert av.complete[:-1].all() and not av.complete[-1] and not av.censored.any()
    assert np.all(av.arrest[:-1] > p.gap)
    b = run_flow(p, STATE, chunk=64)  # the buffers fill many times over
    assert np.array_equal(a.exit_steps, b.exit_steps)
    assert np.array_equal(a.tap_steps, b.tap_steps) and a.end_step == b.end_step
    states = np.array([STATE, STATE + 1, STATE + 2], dtype=np.uint64)
    one = run_flow_batch(p, states, n_threads=1)
    two = run_flow_batch(p, states, n_threads=2)
    for x, y in zip(one, two, strict=True):
        assert np.array_equal(x.exit_steps, y.exit_steps)


def test_taps_come_every_gap_steps_of_a_clog():
    p = CAFlowParams(D=3.0, mu=0.6, n_grains=300, avalanches=40, gap=15, tap=0.5)
    rec = run_flow(p, STATE)
    t, taps = rec.exit_steps, rec.tap_steps
    assert taps.size >= 40
    last = t[np.searchsorted(t, taps, side="left") - 1]  # the last exit before each tap
    quiet = taps - last
    assert np.all(quiet > p.gap) and np.all((quiet - 1) % p.gap == 0)
    # with sigma = 0 nothing else breaks a held arch: every clog saw a tap
    av = segment(t, rec.end_step, p.gap)
    ends = av.stop[:-1]
    n_taps = np.searchsorted(taps, av.start[1:]) - np.searchsorted(taps, ends)
    assert np.mean(n_taps >= 1) > 0.9


def test_a_timeout_when_the_clogs_outlast_the_run():
    p = CAFlowParams(D=0.8, mu=0.5, n_grains=100, avalanches=5, max_steps=500)  # holds for ever
    rec = run_flow(p, STATE)
    assert rec.outcome == Outcome.TIMEOUT and rec.end_step == 500 and rec.exit_steps.size == 0
    assert rec.tap_steps.size == math.ceil((500 - p.gap) / p.gap)


def mean_ci(x):
    x = np.asarray(x, float)
    half = 1.96 * x.std(ddof=1) / math.sqrt(x.size)
    return x.mean() - half, x.mean() + half


def test_mean_avalanche_grows_with_D_and_agitation_shortens_clogs():
    sizes = {}
    for D in (3.0, 4.0):
        rec = run_flow(CAFlowParams(D=D, mu=0.5, avalanches=300), STATE)
        av = segment(rec.exit_steps, rec.end_step, 20)
        sizes[D] = mean_ci(av.size[1:-1])
    assert sizes[3.0][1] < sizes[4.0][0]  # disjoint 95 % intervals
    arrests = {}
    for sigma in (0.002, 0.02):
        p = CAFlowParams(D=3.0, mu=0.5, n_grains=400, avalanches=150, tap=0.0, sigma=sigma)
        rec = run_flow(p, STATE)
        av = segment(rec.exit_steps, rec.end_step, p.gap)
        arrests[sigma] = mean_ci(av.arrest[1:-1])
    assert arrests[0.02][1] < arrests[0.002][0]


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"sigma": -0.1}, "sigma"), ({"tap": 1.5}, "tap"), ({"tap": 0.0}, "never break"),
        ({"avalanches": 0}, "avalanches"), ({"gap": 0}, "gap"), ({"silo": "cone"}, "silo"),
        ({"silo": "flat", "width": 4.0}, "width"), ({"width": 10.0}, "width"),
        ({"sigma": math.nan}, "sigma"), ({"mu_wall": -0.1}, "mu_wall"),
    ],
)  # fmt: skip
def test_bad_parameters_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        CAFlowParams(D=3.0, mu=0.5, **kw)


def test_wall_friction_sets_the_wall_wedges_only():
    p = CAFlowParams(D=3.0, mu=0.5, mu_wall=0.1)
    thr, thr_wall = flow_thresholds(p, 10)
    assert np.array_equal(thr, row_thresholds(row_hold_probabilities(p, 10)))
    assert np.all(thr_wall[2:] < thr[2:])  # a smoother wall holds fewer wedges
    same = flow_thresholds(CAFlowParams(D=3.0, mu=0.5, mu_wall=0.5), 10)
    assert same[0] is same[1]
    # arches rest on the orifice's edges: a slippery wall makes the avalanches longer
    sizes = {}
    for mw in (None, 0.05):
        rec = run_flow(CAFlowParams(D=3.0, mu=0.5, avalanches=300, mu_wall=mw), STATE)
        av = segment(rec.exit_steps, rec.end_step, 20)
        x = av.size[1:-1]
        sizes[mw] = (x.mean(), 1.96 * x.std(ddof=1) / math.sqrt(x.size))
    assert sizes[0.05][0] - sizes[0.05][1] > sizes[None][0] + sizes[None][1]


def test_orifice_registry_is_drawn_per_run():
    p = CAFlowParams(D=3.5, mu=0.5, n_grains=100, avalanches=1, max_steps=1)
    assert orifice_sites(3.5) == (3, 4, 0.5)
    assert run_flow(p, STATE).end_step == 1
