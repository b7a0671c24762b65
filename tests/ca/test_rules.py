import numpy as np
import pytest

import naive
from clog.ca import CAParams, geometry_for
from clog.ca.lattice import EMPTY, GRAIN, WALL, build_lattice, fill_lattice, set_exit
from clog.ca.rules import HOLD_SCALE, hold_threshold, sweep
from clog.ca.run import kernel_args, realize

MUS = np.linspace(0.0, 1.0, 21)


def _buffers(g, n):
    n_cells = g.n_rows * g.n_cols
    return (
        np.empty(n_cells, np.uint8),
        np.empty(n, np.int64),
        np.zeros(n_cells, np.uint8),
    )


def _empty_funnel(n0, D=None, closed=False):
    g = geometry_for(CAParams(D=float(D or n0), mu=0.0), n0=n0)
    lat = np.empty(g.n_rows * g.n_cols, np.uint8)
    build_lattice(lat, g.n_rows, g.n_cols, g.k0, n0, closed)
    return g, lat


def _rows(thr):
    """The same holding threshold in every lattice row (up to 200 rows)."""
    return np.full(200, thr, np.int64)


SPAN = {"span_width": 0.15, "span_max0": 1.9, "span_gain": 2.0, "mu_shape": 2.0, "mu_c": 0.2}


@pytest.mark.parametrize(
    "D, mu, extra",
    [(0.7, 0.5, {}), (1.5, 0.0, {}), (2.5, 0.3, {}), (3.0, 0.1, {}), (4.2, 0.0, {}),
     (6.0, 1.0, {}), (1.9, 0.0, SPAN), (3.6, 0.5, SPAN), (4.1, 1.0, SPAN)],
)  # fmt: skip
def test_kernel_realization_matches_naive_bit_for_bit(D, mu, extra):
    p = CAParams(D=D, mu=mu, **extra)
    args = kernel_args(p)
    g = geometry_for(p)
    n_cells = g.n_rows * g.n_cols
    rng = np.random.default_rng(int(D * 100 + mu * 10))
    for _ in range(3):
        s = rng.integers(1, 2**63, size=4, dtype=np.uint64)
        ref = naive.realize(args, s)
        lat, pos, held = _buffers(g, p.n_grains)
        got = realize(
            s.copy(), *args, lat, pos, held, np.empty(g.n_cols, np.int64),
            np.empty(n_cells, np.int64), np.empty(n_cells, np.int64),
            np.empty((1, n_cells), np.uint8), np.empty(1, np.int64), False,
        )  # fmt: skip
        assert tuple(int(v) for v in got[:7]) == ref[:7]
        assert np.array_equal(lat, ref[7].ravel())
        assert int(got[8]) == ref[8]  # the last exit's step


def test_sweep_matches_naive_step_by_step_with_conservation_and_no_wall_overlap():
    p = CAParams(D=3.4, mu=0.2)
    (n_lo, frac, n_rows, n_cols, k0, N, phi_thr, thr_row, *_rest) = kernel_args(p)
    g = geometry_for(p, n0=3)
    rng = np.random.default_rng(7)
    for _ in range(4):
        s = rng.integers(1, 2**63, size=4, dtype=np.uint64)
        lat, pos, held = _buffers(g, N)
        build_lattice(lat, n_rows, n_cols, k0, 3, True)
        walls = lat == WALL
        n = fill_lattice(lat, n_rows, n_cols, k0, 3, N, phi_thr, s, pos, np.empty(n_cols, np.int64))
        ref_lat = lat.reshape(n_rows, n_cols).copy()
        ref_pos = [divmod(int(c), n_cols) for c in pos[:n]]
        ref_held = np.zeros((n_rows, n_cols), np.uint8)
        ref_rng = naive.Xoshiro(s)
        n_out = 0
        for t in range(400):
            if t == 30:
                set_exit(lat, n_cols, k0, 3, False)
                ref_lat[0] = lat[:n_cols]
            n, exits, moves = sweep(lat, n_cols, pos, held, n, s, thr_row, thr_row)
            assert (exits, moves) == naive.step(ref_lat, ref_pos, ref_held, ref_rng, thr_row)
            n_out += exits
            assert np.array_equal(lat, ref_lat.ravel())
            assert [divmod(int(c), n_cols) for c in pos[:n]] == ref_pos
            assert np.array_equal(held, ref_held.ravel())
            assert np.array_equal(s, ref_rng.state())
            assert n + n_out == N
            assert (lat == GRAIN).sum() == n
            assert not (walls & (lat == GRAIN)).any()
            assert np.array_equal(np.sort(pos[:n]), np.flatnonzero(lat == GRAIN))
            if n == 0:
                break


@pytest.mark.parametrize("side", ["left", "right"])
def test_lone_grain_on_the_wall_slides_to_the_orifice_for_every_mu(side):
    g, template = _empty_funnel(3)
    start_row = 15
    ks = g.row_sites(start_row)
    k = ks[0] if side == "left" else ks[-1]
    thresholds = [hold_threshold(CAParams(D=3.0, mu=float(m)).p_hold) for m in MUS]
    thresholds.append(HOLD_SCALE)  # grains that hold whenever wedged: still slide
    for thr in thresholds:
        lat = template.copy()
        c = start_row * g.n_cols + k
        lat[c] = GRAIN
        pos = np.array([c], np.int64)
        held = np.zeros_like(lat)
        s = np.array([1, 2, 3, 4], np.uint64)
        n = 1
        for t in range(1, start_row + 1):
            n, exits, moves = sweep(lat, g.n_cols, pos, held, n, s, _rows(thr), _rows(thr))
            assert moves == 1
            if t < start_row:
                r, kk = divmod(int(pos[0]), g.n_cols)
                assert r == start_row - t
                edge = g.row_sites(r)[0 if side == "left" else -1]
                assert kk == edge  # stays against the wall all the way down
        assert n == 0 and exits == 1


def test_friction_holds_only_wedged_grains():
    g, template = _empty_funnel(3)
    r = 6
    row = r * g.n_cols + g.row_sites(r)
    for thr, survives in [(HOLD_SCALE, True), (0, False)]:
        lat = template.copy()
        lat[row] = GRAIN
        pos = row.astype(np.int64).copy()
        held = np.zeros_like(lat)
        s = np.array([5, 6, 7, 8], np.uint64)
        n = pos.size
        for _ in range(40):
            n, _, _ = sweep(lat, g.n_cols, pos, held, n, s, _rows(thr), _rows(thr))
        # a keystone row spanning wall to wall stands when wedges hold; otherwise it drains
        assert n == (row.size if survives else 0)
        if survives:
            assert np.all(lat[row] == GRAIN) and held[row].all() and held.sum() == row.size


def test_update_order_and_coin_have_no_left_right_bias():
    # two wedged grains (UL and UR) compete for one empty site V: who gets it is set by the
    # random visiting order only
    n_cols = 7
    base = np.full(3 * n_cols, WALL, np.uint8)
    v, a, b = 1 * n_cols + 3, 2 * n_cols + 2, 2 * n_cols + 4
    rng = np.random.default_rng(2024)
    from_left = 0
    trials = 3000
    for _ in range(trials):
        lat = base.copy()
        lat[v] = EMPTY
        lat[a] = lat[b] = GRAIN
        pos = np.array([a, b], np.int64)
        held = np.zeros_like(lat)
        s = rng.integers(1, 2**63, size=4, dtype=np.uint64)
        n, _, moves = sweep(lat, n_cols, pos, held, 2, s, _rows(0), _rows(0))
        assert moves == 1 and lat[v] == GRAIN
        from_left += lat[a] == EMPTY
    lo, hi = naive.wilson(int(from_left), trials)
    assert lo < 0.5 < hi
    # a lone grain with both lower sites free: the coin
    g, template = _empty_funnel(5)
    c = 10 * g.n_cols + g.row_sites(10)[5]
    left = 0
    for _ in range(trials):
        lat = template.copy()
        lat[c] = GRAIN
        pos = np.array([c], np.int64)
        s = rng.integers(1, 2**63, size=4, dtype=np.uint64)
        sweep(lat, g.n_cols, pos, np.zeros_like(lat), 1, s, _rows(0), _rows(0))
        left += pos[0] == c - g.n_cols - 1
    lo, hi = naive.wilson(int(left), trials)
    assert lo < 0.5 < hi


def _closed_funnel(n0, n_grains=200):
    g = geometry_for(CAParams(D=float(n0), mu=0.0, n_grains=n_grains), n0=n0)
    lat = np.empty(g.n_rows * g.n_cols, np.uint8)
    build_lattice(lat, g.n_rows, g.n_cols, g.k0, n0, True)
    return g, lat


def _site(g, r, m):
    return r * g.n_cols + int(g.row_sites(r)[m])


@pytest.mark.parametrize("side", ["left", "right"])
def test_grain_on_a_60_degree_step_rolls_down_it_and_on_a_30_degree_step_stays(side):
    # row-2 site m rests on row-1 sites m - 1 and m (closed shutter below row 1)
    g, base = _closed_funnel(7)
    mirror = (lambda m: m) if side == "left" else (lambda m: 6 - m)
    floor = [mirror(m) for m in (2, 3, 4)]
    top = _site(g, 2, mirror(3) + (0 if side == "left" else 1))
    lat = base.copy()
    for m in floor:
        lat[_site(g, 1, m)] = GRAIN
    lat[top] = GRAIN
    pos = np.array([_site(g, 1, m) for m in floor] + [top], np.int64)
    held = np.zeros_like(lat)
    s = np.array([3, 1, 4, 1], np.uint64)
    # the top grain stands on the edge of a 60 degree step on one side only: it rolls over its
    # support into the empty lateral site, then falls to the foot of the step
    n, _, moves = sweep(lat, g.n_cols, pos, held, 4, s, _rows(HOLD_SCALE), _rows(HOLD_SCALE))
    lateral = top - 2 if side == "left" else top + 2
    assert moves == 1 and lat[top] == EMPTY and lat[lateral] == GRAIN
    n, _, moves = sweep(lat, g.n_cols, pos, held, n, s, _rows(HOLD_SCALE), _rows(HOLD_SCALE))
    foot = _site(g, 1, mirror(1))
    assert moves == 1 and lat[foot] == GRAIN and (lat == GRAIN).sum() == 4
    # now a flat row of four: its ends are 30 degree steps and nothing moves, whatever mu
    for _ in range(5):
        n, _, moves = sweep(lat, g.n_cols, pos, held, n, s, _rows(0), _rows(0))
        assert moves == 0
    # a grain on the middle of a 4-grain row sits between two 30 degree steps: it stays
    lat = base.copy()
    for m in (2, 3, 4, 5):
        lat[_site(g, 1, m)] = GRAIN
    lat[_site(g, 2, 4)] = GRAIN
    pos = np.array([_site(g, 1, m) for m in (2, 3, 4, 5)] + [_site(g, 2, 4)], np.int64)
    before = lat.copy()
    n, _, moves = sweep(lat, g.n_cols, pos, held, 5, s, _rows(0), _rows(0))
    assert moves == 0 and np.array_equal(lat, before)


def test_roll_side_is_a_fair_coin_and_grains_never_roll_into_walls():
    g, base = _closed_funnel(7)
    top = _site(g, 2, 4)  # on row-1 sites 3 and 4, both lateral steps free
    rng = np.random.default_rng(99)
    left = 0
    trials = 3000
    for _ in range(trials):
        lat = base.copy()
        lat[_site(g, 1, 3)] = lat[_site(g, 1, 4)] = lat[top] = GRAIN
        pos = np.array([_site(g, 1, 3), _site(g, 1, 4), top], np.int64)
        s = rng.integers(1, 2**63, size=4, dtype=np.uint64)
        _, _, moves = sweep(lat, g.n_cols, pos, np.zeros_like(lat), 3, s, _rows(0), _rows(0))
        assert moves == 1
        left += lat[top - 2] == GRAIN
    lo, hi = naive.wilson(int(left), trials)
    assert lo < 0.5 < hi
    # a grain against the wall on a row with an empty second site below: it rolls away from the
    # wall, never into it
    lat = base.copy()
    wall_grain = _site(g, 2, 0)  # rests on the wall and on row-1 site 0
    lat[_site(g, 1, 0)] = lat[wall_grain] = GRAIN
    pos = np.array([_site(g, 1, 0), wall_grain], np.int64)
    walls = lat == WALL
    state = np.array([7, 7, 7, 7], np.uint64)
    sweep(lat, g.n_cols, pos, np.zeros_like(lat), 2, state, _rows(0), _rows(0))
    assert lat[wall_grain + 2] == GRAIN and lat[wall_grain] == EMPTY
    assert not (walls & (lat == GRAIN)).any()


def _surface_angle(lat2d, g):
    """Angle [deg] of the free surface: least-squares slope of the highest grain of each
    column against |x| from the heap's axis (x of the highest grain)."""
    rows, cols = np.nonzero(lat2d == GRAIN)
    x, y = g.xy(rows, cols)
    xs = np.unique(x)
    h = np.array([y[x == v].max() for v in xs])
    axis = xs[np.argmax(h)]
    slope = np.polyfit(np.abs(xs - axis), h, 1)[0]
    return float(np.degrees(np.arctan(-slope)))


def test_heap_poured_on_the_closed_orifice_has_a_slope_near_30_not_60_degrees():
    # grains poured one by one from a point high above the middle of a wide closed orifice
    n0, n_pour = 30, 90
    g, lat = _closed_funnel(n0, n_grains=400)
    source_row = g.n_rows - 2
    source = _site(g, source_row, (n0 + source_row - 1) // 2)
    pos = np.empty(n_pour, np.int64)
    held = np.zeros_like(lat)
    s = np.array([11, 22, 33, 44], np.uint64)
    thr = hold_threshold(CAParams(D=30.0, mu=1.0).p_hold)
    n = 0
    for _ in range(20000):
        if n < n_pour and lat[source] == EMPTY:
            lat[source] = GRAIN
            pos[n] = source
            n += 1
        n, _, moves = sweep(lat, g.n_cols, pos, held, n, s, _rows(thr), _rows(thr))
        if n == n_pour and moves == 0:
            break
    assert n == n_pour and moves == 0 and (lat == GRAIN).sum() == n_pour
    lat2d = lat.reshape(g.n_rows, g.n_cols)
    angle = _surface_angle(lat2d, g)
    # the lattice's own 60 degree pile would be 13 rows high; the heap relaxes to the
    # stability angle of a disc on a pocket of two discs, 30 degrees, and not steeper
    top = np.nonzero((lat2d == GRAIN).any(axis=1))[0].max()
    assert 20.0 < angle < 32.0 and top <= 8
    # every row overhangs the row below by at least 1.5 sites at both ends (<= 30 degrees)
    for r in range(2, top + 1):
        ks, kb = np.nonzero(lat2d[r] == GRAIN)[0], np.nonzero(lat2d[r - 1] == GRAIN)[0]
        if len(ks):
            assert kb.min() <= ks.min() - 3 and kb.max() >= ks.max() + 3
