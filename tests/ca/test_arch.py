import numpy as np
import pytest

import naive
from clog.ca import CAParams, find_arch, geometry_for
from clog.ca.lattice import EMPTY, GRAIN

N0 = 4


@pytest.fixture(scope="module")
def funnel():
    g = geometry_for(CAParams(D=float(N0), mu=0.0), n0=N0)
    return g, naive.funnel_lattice(g.n_rows, g.n_cols, g.k0, N0, closed=False)


def _sites(g, r, idx=None):
    ks = g.row_sites(r)
    ks = ks if idx is None else ks[list(idx)]
    return [(r, int(k)) for k in ks]


def _draw(base, sites):
    lat = base.copy()
    for s in sites:
        assert lat[s] == EMPTY
        lat[s] = GRAIN
    return lat


def _as_set(arch):
    return None if arch is None else {tuple(map(int, s)) for s in arch}


def test_spanning_arch_with_grains_above(funnel):
    g, base = funnel
    arch = _sites(g, 3)  # a full keystone row, wall to wall, with the orifice empty below
    above = _sites(g, 4, [1, 2, 3]) + _sites(g, 5, [2])
    found = find_arch(_draw(base, arch + above), g)
    assert found.shape == (len(arch), 2)
    assert _as_set(found) == set(arch)
    assert list(found[:, 1]) == sorted(found[:, 1])  # ordered wall to wall


def test_arch_in_the_orifice_row(funnel):
    g, base = funnel
    arch = _sites(g, 1)
    assert _as_set(find_arch(_draw(base, arch + _sites(g, 2)), g)) == set(arch)


def test_curved_arch(funnel):
    g, base = funnel
    # row 2 holds only its two wall grains; row 3 bridges between them over a cavity
    legs = _sites(g, 2, [0, 4])
    crown = _sites(g, 3, [1, 2, 3, 4])
    lat = _draw(base, legs + crown + _sites(g, 4))
    assert _as_set(find_arch(lat, g)) == set(legs + crown)


def test_broken_arch_is_not_an_arch(funnel):
    g, base = funnel
    broken = _sites(g, 3, [0, 1, 2, 4, 5])  # one site missing, nothing above the gap
    assert find_arch(_draw(base, broken), g) is None


def test_lone_stuck_grain_is_not_an_arch(funnel):
    g, base = funnel
    assert find_arch(_draw(base, _sites(g, 6, [0])), g) is None
    assert find_arch(_draw(base, _sites(g, 1, [0])), g) is None
    assert find_arch(base, g) is None


def test_find_arch_agrees_with_naive_on_random_states(funnel):
    g, base = funnel
    rng = np.random.default_rng(0)
    funnel_sites = np.argwhere(base[1:] == EMPTY) + [1, 0]
    n_arch = 0
    for _ in range(300):
        density = rng.uniform(0.3, 1.0)
        keep = rng.random(len(funnel_sites)) < density
        lat = _draw(base, [tuple(s) for s in funnel_sites[keep]])
        ref = naive.arch(lat)
        got = find_arch(lat, g)
        assert _as_set(got) == (None if ref is None else set(ref))
        n_arch += ref is not None
    assert 30 < n_arch < 300


def test_find_arch_validates_its_input(funnel):
    g, base = funnel
    with pytest.raises(ValueError, match="^lattice must have shape"):
        find_arch(base[:-1], g)
    with pytest.raises(ValueError, match="^lattice must be uint8"):
        find_arch(base.astype(np.int64), g)
