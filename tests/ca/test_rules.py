import numpy as np
import pytest

import naive
from ca import CAParams, geometry_for
from ca.lattice import EMPTY, GRAIN, WALL, build_lattice, fill_lattice, set_exit
from ca.rules import HOLD_SCALE, hold_threshold, sweep
from ca.run import kernel_args, realize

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


@pytest.mark.parametrize(
    "D, mu", [(0.7, 0.5), (1.5, 0.0), (2.5, 0.3), (3.0, 0.1), (4.2, 0.0), (6.0, 1.0)]
)
def test_kernel_realization_matches_naive_bit_for_bit(D, mu):
    p = CAParams(D=D, mu=mu)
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


def test_sweep_matches_naive_step_by_step_with_conservation_and_no_wall_overlap():
    p = CAParams(D=3.4, mu=0.2)
    (n_lo, frac, n_rows, n_cols, k0, N, phi_thr, thr, thr_or, *_rest) = kernel_args(p)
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
            n, exits, moves = sweep(lat, n_cols, pos, held, n, s, thr, thr_or)
            assert (exits, moves) == naive.step(ref_lat, ref_pos, ref_held, ref_rng, thr, thr_or)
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
            n, exits, moves = sweep(lat, g.n_cols, pos, held, n, s, thr, thr)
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
            n, _, _ = sweep(lat, g.n_cols, pos, held, n, s, thr, thr)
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
        n, _, moves = sweep(lat, n_cols, pos, held, 2, s, 0, 0)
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
        sweep(lat, g.n_cols, pos, np.zeros_like(lat), 1, s, 0, 0)
        left += pos[0] == c - g.n_cols - 1
    lo, hi = naive.wilson(int(left), trials)
    assert lo < 0.5 < hi
