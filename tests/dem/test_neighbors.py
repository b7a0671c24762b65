"""Verlet/cell-list forces against the naive all-pairs reference (tests/naive_dem.py)."""

import dataclasses

import numpy as np
import pytest

import naive_dem
from clog.dem import integrate as ig


def packing(seed, n_side=9, radius_noise=0.0):
    """A jittered triangular packing in a box of 4 walls: many contacts, some gaps."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for r in range(n_side):
        for c in range(n_side):
            xs.append(0.985 * (c + 0.5 * (r % 2)))
            ys.append(0.985 * 0.866 * r)
    x = np.array(xs) + rng.uniform(-0.02, 0.02, len(xs))
    y = np.array(ys) + rng.uniform(-0.02, 0.02, len(xs))
    rad = 0.5 * (1 + radius_noise * rng.uniform(-1, 1, x.size))
    x *= 1 + 0.5 * radius_noise
    y *= 1 + 0.5 * radius_noise
    mass = (rad / 0.5) ** 2
    vx, vy = rng.normal(0, 0.5, (2, x.size))
    w = rng.normal(0, 2.0, x.size)
    lo, hi = -0.6, n_side * 0.87 * (1 + 0.5 * radius_noise)
    n_side = n_side * (1 + 0.5 * radius_noise)
    top = hi + 1
    box = np.array(
        [[lo, lo, n_side, lo], [n_side, lo, n_side, top], [n_side, top, lo, top], [lo, top, lo, lo]]
    )
    return x, y, vx, vy, w, rad, mass, box


P = ig.Params(k_n=2e5, gamma_n=50.0, k_t=2e5 * 2 / 7, gamma_t=25.0, mu=0.5, g=1.0, dt=1e-4,
              skin=0.01)  # fmt: skip


def both(seed, radius_noise=0.0, rotation=True, **kw):
    x, y, vx, vy, w, rad, mass, box = packing(seed, radius_noise=radius_noise)
    s = ig.make_system(x, y, vx, vy, rad, mass, box, P, w=w, rotation=rotation, **kw)
    ig.init(s)
    nv = naive_dem.NaiveState(x.copy(), y.copy(), vx.copy(), vy.copy(), w.copy() if rotation
                              else np.zeros_like(w), rad, mass, box)  # fmt: skip
    naive_dem.init(nv, P, rotation)
    return s, nv


def compare(s, nv, tol, rotation=True):
    for a, b in ((s.x, nv.x), (s.y, nv.y), (s.vx, nv.vx), (s.vy, nv.vy), (s.w, nv.w)):
        np.testing.assert_allclose(a, b, rtol=0, atol=tol)
    scale = np.max(np.abs(nv.fx)) + 1.0
    np.testing.assert_allclose(s.fx, nv.fx, rtol=0, atol=tol * scale)
    np.testing.assert_allclose(s.fy, nv.fy, rtol=0, atol=tol * scale)
    if rotation:
        np.testing.assert_allclose(s.tq, nv.tq, rtol=0, atol=tol * scale)
    else:
        assert not s.tq.any() and not s.w.any()


@pytest.mark.parametrize("seed", [0, 1])
def test_initial_forces_match_all_pairs(seed):
    s, nv = both(seed)
    assert 100 < s.counts[ig.K_PAIRS]
    assert np.count_nonzero(nv.fx) > 50
    compare(s, nv, 1e-12)


@pytest.mark.parametrize(("radius_noise", "rotation"), [(0.0, True), (0.1, True), (0.0, False)])
def test_trajectories_and_shear_history_match_all_pairs(radius_noise, rotation):
    s, nv = both(7, radius_noise=radius_noise, rotation=rotation)
    assert s.poly == (radius_noise > 0)
    for _ in range(250):
        naive_dem.step(nv, P, rotation)
    assert ig.step(s, 250) == 0
    assert s.ctl[ig.C_REBUILDS] >= 3  # history crossed list rebuilds
    compare(s, nv, 1e-9, rotation)
    hist = s.pair_history()
    assert len(hist) > (20 if radius_noise else 50)
    assert set(hist) == {k for k, v in nv.shear.items() if v != 0}
    for key, sh in hist.items():
        assert sh == pytest.approx(nv.shear[key], rel=0, abs=1e-12)
    walls = s.wall_history()
    assert len(walls) > 3
    assert set(walls) == {k for k, v in nv.wshear.items() if v != 0}
    for key, sh in walls.items():
        assert sh == pytest.approx(nv.wshear[key], rel=0, abs=1e-12)


def test_overflow_reallocates_and_redoes_the_step_exactly():
    big, _ = both(3)
    small, _ = both(3, pair_capacity=8, cell_capacity=2)
    assert small.regrows >= 2  # both the cell and the pair arrays grew
    ig.step(big, 300)
    ig.step(small, 300)
    assert np.array_equal(big.gr, small.gr)
    # an overflow in the middle of a run resumes the same step
    tight, _ = both(3)
    for name in ("nbj", "nnbj", "nbi", "nnbi", "psx", "nsx"):
        setattr(tight, name, getattr(tight, name)[: tight.counts[ig.K_PAIRS]].copy())
    ig.step(tight, 300)
    assert tight.regrows >= 1
    assert np.array_equal(big.gr, tight.gr)


def test_a_frictionless_system_keeps_its_spins_and_runs_without_them():
    """Without friction there is no torque: the spins stay as given, and the kernel that does
    not integrate them gives the naive reference's spinning trajectory (and energy)."""
    from clog.dem.validation import system_energy

    p0 = ig.Params(k_n=2e5, gamma_n=50.0, k_t=0.0, gamma_t=0.0, mu=0.0, g=1.0, dt=1e-4, skin=0.01)
    x, y, vx, vy, w, rad, mass, box = packing(7)
    s = ig.make_system(x, y, vx, vy, rad, mass, box, p0, w=w, rotation=True)
    assert s.flags[:2] == (False, False)  # the kernel without friction and without spins
    ig.init(s)
    nv = naive_dem.NaiveState(x.copy(), y.copy(), vx.copy(), vy.copy(), w.copy(), rad, mass, box)
    naive_dem.init(nv, p0, True)
    e0 = system_energy(s)
    for _ in range(250):
        naive_dem.step(nv, p0, True)
    assert ig.step(s, 250) == 0
    assert np.array_equal(s.w, w) and np.array_equal(nv.w, w)  # no torque, ever
    compare(s, nv, 1e-9)
    spin_e = 0.25 * float(np.sum(mass * rad**2 * w**2))
    assert spin_e > 1.0 and system_energy(s) < e0  # the spins' energy is counted; dampers lose
    assert system_energy(s) > spin_e
    spun = ig.make_system(x, y, vx, vy, rad, mass, box, p0, w=w, rotation=True)
    spun.rotation = True  # the kernel that integrates the (torque-free) spins: the same bits
    ig.init(spun)
    assert ig.step(spun, 250) == 0
    assert np.array_equal(spun.gr[:5], s.gr[:5])  # x, y, vx, vy, w


def test_grains_leaving_in_any_index_order_match_all_pairs():
    """Grains fall through the exit line in an order unrelated to their indices (the first and
    the last grain leave early, after some steps alive): the live grains follow the all-pairs
    reference, which removes a grain as the kernel does, and the dead ones, on both sides of
    and among the live, stay where they left, at rest and without force."""
    x, y, _, _, w, rad, mass, box = packing(11, n_side=6)
    rng = np.random.default_rng(5)
    # two grains of the third row from the bottom become the first and the last: the two rows
    # below it start under the exit line, and the rows above outlast it
    third = np.argsort(y)[[2 * 6, 2 * 6 + 1]]
    rest = rng.permutation(np.setdiff1d(np.arange(x.size), third))
    order = np.concatenate([third[:1], rest, third[1:]])
    x, y, w, rad, mass = x[order], y[order], w[order], rad[order], mass[order]
    vx = rng.normal(0.0, 1.0, x.size)
    vy = -10.0 - 10.0 * rng.random(x.size)  # a fast fall, grains overtaking each other
    p = dataclasses.replace(P, y_exit=1.2)
    walls = box[[1, 3]]  # the side walls
    s = ig.make_system(x, y, vx, vy, rad, mass, walls, p, w=w)
    ig.init(s)
    nv = naive_dem.NaiveState(x.copy(), y.copy(), vx.copy(), vy.copy(), w.copy(), rad, mass, walls)
    naive_dem.init(nv, p)
    inside = outside = False
    dead = np.zeros(x.size, bool)
    left_at = s.gr.copy()
    for _ in range(8):
        for _ in range(50):
            naive_dem.step(nv, p)
        assert ig.step(s, 50) == 0
        assert np.array_equal(s.alive.astype(bool), nv.live())
        compare(s, nv, 1e-9)
        np.testing.assert_array_equal(s.gr[:, dead], left_at[:, dead])  # untouched since
        for a in (s.vx, s.vy, s.w, s.fx, s.fy, s.tq):
            assert not a[s.alive == 0].any()
        dead = s.alive == 0
        left_at = s.gr.copy()
        live = np.flatnonzero(s.alive)
        inside |= live[-1] - live[0] + 1 > live.size  # dead grains among the live
        outside |= live[0] > 0 and live[-1] < x.size - 1  # and on both sides of them
    assert inside and outside
    assert x.size // 3 < s.n_out < x.size


def test_wall_contacts_on_the_straight_part_and_at_the_ends_match_all_pairs():
    """The force loop takes a wall's straight part by the wall's frame and its end points by
    the closest point; the reference takes the closest point everywhere. Grains touching a
    funnel wall's straight part (sliding along it), its lower end from below, its top end from
    beyond, and its straight part moving over the end, so that the step's midpoint (which
    advances the shear) lies past the end, follow the reference to round-off."""
    from clog.dem.walls import funnel_walls, wall_frames

    walls = funnel_walls(4.0, 60.0, 10.0, shutter=False)
    (tx, ty, length), (ux, uy, _) = wall_frames(walls)
    left, right = walls
    n_left, n_right = np.array([-ty, tx]), np.array([-uy, ux])
    t_left, t_right = np.array([tx, ty]), np.array([ux, uy])
    centres = [
        left[:2] + 3.0 * t_left - 0.499 * n_left,  # on the straight part
        left[:2] + np.array([0.3, -0.39]),  # below the lower end
        right[:2] - 8e-5 * t_right + 0.499 * n_right,  # at the end, then on it (below)
        left[2:] + 0.3 * t_left - 0.3 * n_left,  # beyond the top end
    ]
    # the third sticks to its wall, moving along it and into it: after its first step it is on
    # the straight part and its midpoint still past the end, where the midpoint's normal is
    # turned by about 6e-5, which changes the shear's rate by the normal speed times that
    vel = [-1.0 * t_left, np.array([0.5, 0.2]), 1.0 * t_right - 0.5 * n_right,
           np.array([0.3, -0.2])]  # fmt: skip
    x, y = np.array(centres).T
    vx, vy = np.array(vel).T
    w = np.array([2.0, -1.0, 0.5, 0.0])
    rad, mass = np.full(4, 0.5), np.ones(4)
    # the cases as stated: s along each wall from its first end, and the midpoint's s
    along = [(np.array(c) - a) @ t for c, a, t in zip(
        centres, [left[:2], left[:2], right[:2], left[:2]], [t_left, t_left, t_right, t_left],
        strict=True)]  # fmt: skip
    assert 0 < along[0] < length and along[1] < 0 and along[3] > length
    assert 0 < along[2] + P.dt * (vel[2] @ t_right) < 0.5 * P.dt * (vel[2] @ t_right)
    s = ig.make_system(x, y, vx, vy, rad, mass, walls, P, w=w)
    ig.init(s)
    nv = naive_dem.NaiveState(x.copy(), y.copy(), vx.copy(), vy.copy(), w.copy(), rad, mass, walls)
    naive_dem.init(nv, P)
    assert s.counts[ig.K_PAIRS] == 0 and s.counts[ig.K_WALL] == 4
    assert np.all(np.hypot(nv.fx, nv.fy) > 10.0)  # every grain is in contact
    compare(s, nv, 1e-12)
    for _ in range(20):  # within the contacts (t_c = 50 steps): the shear histories
        naive_dem.step(nv, P)
    assert ig.step(s, 20) == 0
    compare(s, nv, 1e-10)
    hist = s.wall_history()
    assert len(hist) == 4
    assert set(hist) == {k for k, v in nv.wshear.items() if v != 0}
    for key, sh in hist.items():
        assert sh == pytest.approx(nv.wshear[key], rel=0, abs=1e-12)
    for _ in range(80):  # the rebounds
        naive_dem.step(nv, P)
    assert ig.step(s, 80) == 0
    compare(s, nv, 1e-9)
