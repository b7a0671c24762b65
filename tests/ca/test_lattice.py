import math

import numpy as np
import pytest

import naive
from clog.ca import CAParams, geometry_for, run_realization
from clog.ca.lattice import EMPTY, GRAIN, WALL, build_lattice, fill_lattice, orifice_sites


@pytest.mark.parametrize("n0", [1, 2, 3, 6])
@pytest.mark.parametrize("closed", [True, False])
def test_funnel_matches_its_continuum_description(n0, closed):
    g = geometry_for(CAParams(D=float(n0), mu=0.0), n0=n0)
    lat = np.empty(g.n_rows * g.n_cols, dtype=np.uint8)
    build_lattice(lat, g.n_rows, g.n_cols, g.k0, n0, closed)
    ref = naive.funnel_lattice(g.n_rows, g.n_cols, g.k0, n0, closed)
    assert np.array_equal(lat.reshape(ref.shape), ref)
    assert (ref[0] == EMPTY).sum() == (0 if closed else n0 + 1)


def test_walls_are_at_60_degrees_and_orifice_has_n0_sites():
    g = geometry_for(CAParams(D=4.0, mu=0.0), n0=4)
    lat = naive.funnel_lattice(g.n_rows, g.n_cols, g.k0, 4, closed=False)
    assert (lat[1] == EMPTY).sum() == 4
    lefts = []
    for r in range(1, g.n_rows):
        ks = np.flatnonzero(lat[r] == EMPTY)
        assert ks.size == 4 + r - 1
        assert np.array_equal(ks, g.row_sites(r))
        x, y = g.xy(r, ks[[0, -1]])
        assert x[0] == pytest.approx(-x[1])
        lefts.append((float(x[0]), float(y[0])))
    (x0, y0), (x1, y1) = lefts[0], lefts[-1]
    assert math.degrees(math.atan2(y1 - y0, x0 - x1)) == pytest.approx(60.0)


def test_orifice_registry_has_mean_D():
    assert orifice_sites(0.4) == (1, 1, 0.0)
    assert orifice_sites(2.0) == (2, 3, 0.0)
    lo, hi, f = orifice_sites(2.3)
    assert (lo, hi) == (2, 3) and f == pytest.approx(0.3)
    rng = np.random.default_rng(11)
    states = rng.integers(1, 2**63, size=(2000, 4), dtype=np.uint64)
    p = CAParams(D=2.3, mu=0.0, max_steps=1)
    n0 = np.array([run_realization(p, s).geometry.n0 for s in states])
    assert set(np.unique(n0)) == {2, 3}
    lo_ci, hi_ci = naive.wilson(int((n0 == 3).sum()), n0.size)
    assert lo_ci < 0.3 < hi_ci


def test_fill_places_n_grains_on_funnel_sites_without_bias():
    g = geometry_for(CAParams(D=3.0, mu=0.0), n0=3)
    n_cells = g.n_rows * g.n_cols
    lat = np.empty(n_cells, dtype=np.uint8)
    pos = np.empty(200, dtype=np.int64)
    buf = np.empty(g.n_cols, dtype=np.int64)
    xs = []
    rng = np.random.default_rng(3)
    for _ in range(200):
        build_lattice(lat, g.n_rows, g.n_cols, g.k0, 3, True)
        s = rng.integers(1, 2**63, size=4, dtype=np.uint64)
        ref_lat = naive.funnel_lattice(g.n_rows, g.n_cols, g.k0, 3, closed=True)
        ref_pos = naive.fill(ref_lat, g.k0, 3, 200, int(0.8 * 2**31), naive.Xoshiro(s))
        n = fill_lattice(lat, g.n_rows, g.n_cols, g.k0, 3, 200, int(0.8 * 2**31), s, pos, buf)
        assert n == 200
        assert np.array_equal(lat.reshape(ref_lat.shape), ref_lat)
        assert sorted(pos[:n].tolist()) == sorted(r * g.n_cols + k for r, k in ref_pos)
        r, k = np.nonzero(ref_lat == GRAIN)
        xs.append(g.xy(r, k)[0].mean())
    assert not (ref_lat == WALL)[tuple(np.array(ref_pos).T)].any()
    xs = np.array(xs)
    assert abs(xs.mean()) < 4 * xs.std() / np.sqrt(xs.size)
