"""The recirculating silo (dem.flow): grains conserved and put back without overlaps or stale
histories, an exact exit record, the taps' schedule and effect, reproducibility, the flow rate."""

import math
from dataclasses import replace

import numpy as np
import pytest

from clog import outcomes
from clog.dem import integrate as ig
from clog.dem import protocol as pr
from clog.dem import run_realization
from clog.dem.flow import (
    REINSERT_BAND,
    REINSERT_CLEAR,
    TAP_SPREAD,
    FlowScene,
    flow_stream,
    reinsert,
    run_flow,
    run_flow_batch,
    tap_kick,
)
from clog.dem.jam import wall_contacts
from clog.dem.scene import Scene
from clog.dem.walls import closest_point, silo_of
from clog.flow import segment
from clog.rng import point_key, realization_seeds

SEEDS = realization_seeds(2024, point_key(test="dem-flow"), 0, 6)
SMALL = dict(n_grains=150, wall_height=25.0, t_settle=8.0)


class Watcher:
    """Observer that checks every chunk: grains conserved, reinserted grains free and clean."""

    def __init__(self):
        self.events = 0
        self.inserted = 0
        self.lagging = 0
        self.system = None

    def __call__(self, ev):
        s, sc = ev.system, ev.scene
        self.system = s
        self.events += 1
        alive = s.alive.astype(bool)
        assert ev.exits == s.n_out  # one recorded exit per kernel exit
        assert not alive[ev.pending].any()
        assert alive.sum() + ev.pending.size == sc.n_grains
        self.lagging += ev.pending.size > 0
        for i in ev.inserted:
            self.inserted += 1
            others = alive.copy()
            others[i] = False
            d = np.hypot(s.x[others] - s.x[i], s.y[others] - s.y[i])
            assert np.all(d >= s.rad[others] + s.rad[i])  # all pairs, no list involved
            for ax, ay, bx, by in s.walls[: s.n_walls]:
                cx, cy = closest_point(s.x[i], s.y[i], ax, ay, bx, by)
                assert math.hypot(s.x[i] - cx, s.y[i] - cy) >= s.rad[i]
            assert sc.wall_height - REINSERT_BAND - 1.0 <= s.y[i] < sc.wall_height - s.rad[i]
            assert s.vx[i] == s.vy[i] == s.w[i] == 0.0
            assert not s.wsx[i * ig.N_WALLS_MAX : (i + 1) * ig.N_WALLS_MAX].any()
        if ev.inserted.size:
            assert s.ctl[ig.C_NEED] == 1  # the list is rebuilt before the next forces


def check_record(r, sc):
    t = r.exit_steps
    assert t.dtype == np.int64 and np.all(np.diff(t) >= 0)
    assert r.n_grains == sc.n_grains and r.dt == sc.dt_eff and r.cpu_s > 0
    assert t.size == 0 or (t[0] > 0 and t[-1] <= r.end_step)
    assert 0 < r.max_overlap_d < 0.1
    av = segment(t, r.end_step, sc.gap_steps)
    ended = int(np.count_nonzero(~av.censored & np.isfinite(av.arrest)))
    if r.outcome == outcomes.FLOWED:
        assert ended == sc.avalanches + 1 and not av.complete[-1]
        assert r.end_step - t[-1] < sc.gap_steps
    else:
        assert r.outcome == outcomes.TIMEOUT
        assert r.end_step == pr.steps_of(sc.t_run, sc.dt_eff) and ended <= sc.avalanches
    return av


def test_recirculation_conserves_grains_and_records_every_exit():
    sc = FlowScene(D=6.0, tap=1.0, t_run=12.0, **SMALL)
    w = Watcher()
    r = run_flow(sc, SEEDS[0], observer=w)
    check_record(r, sc)
    # a wide orifice: ~11 grains/tau, each put back at the end of its chunk
    assert r.outcome == outcomes.TIMEOUT and r.exit_steps.size > 80
    assert w.inserted == r.exit_steps.size == w.system.n_out
    assert w.lagging == 0 and w.events > 500
    s_open = pr.steps_of(sc.t_settle, sc.dt_eff)
    assert r.exit_steps[-1] + s_open == w.system.ctl[ig.C_LASTEXIT] == w.system.tout.max()


def test_exit_step_of_each_grain_is_exact():
    """The kernel's tout against a step-by-step run that watches ctl[C_NOUT] (slow reference)."""
    sc = Scene(D=6.0, n_grains=120, t_settle=6.0)
    a = pr.build_system(sc, SEEDS[1])
    ig.step(a, pr.steps_of(sc.t_settle, sc.dt_eff))
    pr.open_shutter(a, sc)
    b = pr.build_system(sc, SEEDS[1])
    ig.step(b, a.steps)
    pr.open_shutter(b, sc)
    n = 25000
    ig.step(a, n)
    ref = []
    for _ in range(n):
        before = b.n_out
        ig.step(b, 1)
        ref += [b.steps] * (b.n_out - before)
    assert len(ref) > 3 and np.array_equal(a.gr, b.gr)
    left = a.alive == 0
    assert np.array_equal(np.sort(a.tout[left]), np.array(ref, float))
    assert not a.tout[~left].any()


def test_reinsert_clears_wall_history_and_waits_when_there_is_no_room():
    sc = FlowScene(D=4.0, tap=1.0, **SMALL)
    s = pr.build_system(sc, SEEDS[2])
    i = 7
    s.alive[i] = 0
    s.y[i] = -3.0
    s.wsx[i * ig.N_WALLS_MAX : (i + 1) * ig.N_WALLS_MAX] = 0.01  # left while touching walls
    rng = flow_stream(SEEDS[2])
    s.ctl[ig.C_NEED] = 0
    assert reinsert(s, sc, [i], rng).tolist() == [True]
    assert s.alive[i] == 1 and s.ctl[ig.C_NEED] == 1
    assert not s.wsx[i * ig.N_WALLS_MAX : (i + 1) * ig.N_WALLS_MAX].any()
    assert sc.wall_height - REINSERT_CLEAR - 0.5 - REINSERT_BAND <= s.y[i]
    with pytest.raises(ValueError, match="have left"):
        reinsert(s, sc, [i], rng)
    # fill the band with a square lattice of spacing 1: no free point for a grain
    j = 11
    s.alive[j] = 0
    xs, ys = np.meshgrid(np.arange(-15.0, 15.5), sc.wall_height - np.arange(0.0, 4.0))
    k = np.flatnonzero(s.alive)[: xs.size]
    s.x[k], s.y[k] = xs.ravel(), ys.ravel()
    before = rng.copy()
    s.ctl[ig.C_NEED] = 0
    assert reinsert(s, sc, [j], rng).tolist() == [False]
    assert s.alive[j] == 0 and s.ctl[ig.C_NEED] == 0 and not np.array_equal(rng, before)


def test_tap_kick_is_an_upward_jump_with_a_random_part():
    sc = FlowScene(D=4.0, tap=1.0, n_grains=1000)
    s = pr.build_system(sc, SEEDS[3])
    s.alive[::10] = 0
    v0 = np.stack([s.vx, s.vy]).copy()
    rng = flow_stream(SEEDS[3])
    tap_kick(s, 2.0, rng)
    dv = np.stack([s.vx, s.vy]) - v0
    a = s.alive.astype(bool)
    assert not dv[:, ~a].any()
    n = a.sum()
    se = 2.0 * TAP_SPREAD / math.sqrt(n)
    assert abs(dv[0, a].mean()) < 4 * se and abs(dv[1, a].mean() - 2.0) < 4 * se
    for c in (0, 1):
        assert dv[c, a].std() == pytest.approx(2.0 * TAP_SPREAD, rel=0.1)
    again = pr.build_system(sc, SEEDS[3])
    again.alive[::10] = 0
    tap_kick(again, 2.0, flow_stream(SEEDS[3]))
    assert np.array_equal(again.vy, s.vy)


def test_taps_break_clogs_on_their_schedule():
    sc = FlowScene(D=2.5, mu=0.5, sigma=0.0, tap=1.0, avalanches=3, t_run=80.0, **SMALL)
    at_tap = []

    def watch(ev):
        if ev.tapped:
            at_tap.append(ev.system.y[ev.system.alive != 0].min())

    # a run whose first clog comes after two exits or more (the feeble tap's check below
    # compares the exits before it); which runs do changes with the trajectories' round-off
    r = run_flow(sc, SEEDS[5], observer=watch)
    av = check_record(r, sc)
    assert r.outcome == outcomes.FLOWED and len(av) == sc.avalanches + 2
    P, lag = sc.tap_period, pr.steps_of(2.5, sc.dt_eff)  # lag: a grain's fall to the exit
    taps = r.tap_steps
    assert len(at_tap) == taps.size >= sc.avalanches and min(at_tap) >= 0.0
    # before the first exit and in every arrest: the first tap gap (P steps) after the last
    # exit, each next at least P after it; the exit comes within P (+ a fall) of the last tap
    bounds = [(0, r.exit_steps[0]), *zip(av.stop[:-1], av.start[1:], strict=True)]
    n_taps = on_schedule = 0
    for t0, t1 in bounds:
        k = taps[(taps > t0) & (taps < t1)]
        since = np.diff(np.insert(k, 0, t0))
        assert np.all(since >= P)
        on_schedule += np.count_nonzero(since == P)
        n_taps += k.size
        assert k.size * P < t1 - t0 and t1 - (k[-1] if k.size else t0) <= P + lag
    assert n_taps == taps.size  # no tap during an avalanche
    assert on_schedule == taps.size  # here no tap was put off
    # the same run with a feeble tap: identical up to the first tap, then that clog holds
    weak = run_flow(replace(sc, tap=1e-3), SEEDS[5])
    assert weak.outcome == outcomes.TIMEOUT
    before = r.exit_steps[r.exit_steps < taps[0]]
    assert before.size >= 2 and np.array_equal(weak.exit_steps, before)  # its first clog


def test_runs_are_reproducible_and_independent_of_threads():
    sc = FlowScene(D=3.0, sigma=0.3, tap=0.5, avalanches=1, t_run=15.0, **SMALL)
    a = run_flow(sc, SEEDS[4])
    b = run_flow(sc, SEEDS[4].copy())
    check_record(a, sc)
    for f in ("exit_steps", "tap_steps"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert (a.end_step, a.outcome, a.max_overlap_d) == (b.end_step, b.outcome, b.max_overlap_d)
    states = SEEDS[3:6]
    one = run_flow_batch(sc, states, n_threads=1)
    two = run_flow_batch(sc, states, n_threads=2)
    assert np.array_equal(one[1].exit_steps, a.exit_steps)
    for x, y in zip(one, two, strict=True):
        assert np.array_equal(x.exit_steps, y.exit_steps) and x.end_step == y.end_step
    assert not np.array_equal(one[0].exit_steps, one[1].exit_steps)
    assert run_flow_batch(sc, np.empty((0, 4), np.uint64)) == []


def test_flow_rate_grows_with_the_orifice_and_is_of_beverloo_order():
    rates = {}
    for D in (6.0, 8.0):
        sc = FlowScene(D=D, tap=1.0, n_grains=300, wall_height=29.0, t_settle=8.0, t_run=24.0)
        r = run_flow(sc, SEEDS[5])
        check_record(r, sc)
        t = r.exit_steps * r.dt
        t = t[t > 8.0]  # the steady part: the pile's head is kept by the recirculation
        assert segment(r.exit_steps, r.end_step, sc.gap_steps).size.size == 1  # no clog
        assert r.tap_steps.size == 0  # nor a tap at the opening: the first grains are on the way
        rates[D] = (t.size - 1) / (t[-1] - t[0])
        # 2D Beverloo, W = C (D - k)^1.5 grains/tau with C ~ 1, k ~ 1 (generous bounds)
        assert 0.5 < rates[D] / (D - 1.0) ** 1.5 < 2.0
    assert rates[8.0] > 1.2 * rates[6.0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(sigma=0.0, tap=0.0), "a clog would never break"),
        (dict(tap=-1.0), "tap must be"),
        (dict(tap=math.nan), "tap must be"),
        (dict(sigma=-0.1, tap=1.0), "sigma must be"),
        (dict(avalanches=0, tap=1.0), "avalanches must be"),
        (dict(avalanches=2.5, tap=1.0), "avalanches must be"),
        (dict(avalanches=True, tap=1.0), "avalanches must be"),
        (dict(gap=0.0, tap=1.0), "gap must be"),
        (dict(gap=-2.0, tap=1.0), "gap must be"),
        (dict(t_run=0.0, tap=1.0), "t_run must be"),
        (dict(silo="bowl", tap=1.0), "silo must be"),
        (dict(silo="flat", D=4.0, width=6.0, tap=1.0), "width must exceed D"),
        (dict(width=-1.0, tap=1.0), "width must be"),
        (dict(mu_wall=-0.1, tap=1.0), "mu_wall must be"),
    ],
)
def test_bad_flow_scenes_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlowScene(**kwargs)


def test_defaults_and_bad_calls():
    sc = FlowScene(tap=1.0)
    assert (sc.n_grains, sc.avalanches, sc.gap, sc.t_run) == (1000, 100, 2.0, 2000.0)
    assert pr.lattice_sites(sc)[0].size == 1000  # the placement fits below the raised walls
    assert pr.lattice_sites(replace(sc, silo="flat"))[0].size == 1000
    assert sc.tap_period == math.floor(sc.gap / sc.dt_eff) + 1
    with pytest.raises(ValueError, match="FlowScene"):
        run_flow(Scene(), SEEDS[0])
    with pytest.raises(ValueError, match="state must"):
        run_flow(sc, np.zeros(4, np.uint64))
    with pytest.raises(ValueError, match="observer must be callable"):
        run_flow(sc, SEEDS[0], observer=3)
    with pytest.raises(ValueError, match="states must"):
        run_flow_batch(sc, SEEDS[0])
    with pytest.raises(ValueError, match="n_threads"):
        run_flow_batch(sc, SEEDS[:1], n_threads=0)


def test_flat_silo_jams_on_an_arch_resting_on_the_floor():
    """The reference protocol in a flat-bottomed silo: the arch's ends rest on the floor."""
    sc = FlowScene(silo="flat", width=12.0, D=2.0, n_grains=60, wall_height=20.0, t_settle=8.0,
                   t_max=20.0, tap=1.0)  # fmt: skip
    jammed = 0
    for st in SEEDS[:3]:
        r = run_realization(sc, st, snapshot=True)
        assert r.outcome in (outcomes.JAMMED, outcomes.TIMEOUT) and 0 < r.max_overlap_d < 0.05
        snap = r.snapshot
        pos, alive = snap["pos"], snap["alive"]
        assert np.all(np.abs(pos[alive, 0]) < 6.0) and np.all(pos[alive, 1] > -2.0)
        if r.outcome != outcomes.JAMMED:
            continue
        jammed += 1
        tl, tr = wall_contacts(pos, 0.5, alive, supports=silo_of(sc).supports())
        arch = r.arch
        assert tl[arch[0]] and tr[arch[-1]] and pos[arch, 1].max() < 4.0
        assert pos[arch[0], 0] < -1.0 + 0.5 and pos[arch[-1], 0] > 1.0 - 0.5
        on_floor = {int(-1 - j) for i, j in snap["contacts"] if j < 0 and i in (arch[0], arch[-1])}
        assert on_floor & {0, 1}  # wall rows 0 and 1: the floor beside the orifice
    assert jammed >= 2


def test_flat_silo_recirculates_and_flows_at_beverloo_order():
    sc = FlowScene(silo="flat", width=24.0, D=6.0, tap=1.0, n_grains=300, wall_height=34.0,
                   t_settle=8.0, t_run=20.0)  # fmt: skip
    w = Watcher()
    r = run_flow(sc, SEEDS[0], observer=w)
    check_record(r, sc)
    assert w.inserted == r.exit_steps.size and w.lagging == 0
    t = r.exit_steps * r.dt
    t = t[t > 8.0]
    rate = (t.size - 1) / (t[-1] - t[0])
    assert 0.4 < rate / (sc.D - 1.0) ** 1.5 < 2.0
    # the same silo with a wall of its own friction: the default is the grains' mu, bit for bit
    short = dict(t_run=3.0, n_grains=150, wall_height=22.0)
    a = run_flow(replace(sc, **short), SEEDS[1])
    b = run_flow(replace(sc, **short, mu_wall=sc.mu), SEEDS[1])
    c = run_flow(replace(sc, **short, mu_wall=0.1), SEEDS[1])
    assert np.array_equal(a.exit_steps, b.exit_steps) and a.max_overlap_d == b.max_overlap_d
    assert not np.array_equal(a.exit_steps, c.exit_steps)
