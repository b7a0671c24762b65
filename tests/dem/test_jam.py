"""Jam criterion on constructed states: spanning arches, broken arches, lone grains, flow."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clog.dem.jam import (
    arch_is_stable,
    classify_window,
    contact_pairs,
    find_spanning_arch,
    same_arch,
    wall_contacts,
)

TAN = math.tan(math.radians(60.0))
SIN = math.sin(math.radians(60.0))
COS = math.cos(math.radians(60.0))


def hex_pile(D: float, k0: int, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of touching unit discs in the 60-degree funnel, each row wall to wall.

    Row r holds k0 + r discs at spacing 1 (d); hexagonal stacking fits the 60-degree walls
    exactly, so every end disc touches its wall (distance 0.5) and every neighbour pair has
    gap 0. Returns (pos, row) with row[i] the row of grain i.
    """
    pos, row = [], []
    for r in range(rows):
        k = k0 + r
        y = ((k - 1) / 2 - D / 2 + 0.5 / SIN) * TAN
        assert y > 0
        for c in range(k):
            pos.append((c - (k - 1) / 2, y))
            row.append(r)
    return np.array(pos), np.array(row)


def shuffled(pos, row, seed=0):
    perm = np.random.default_rng(seed).permutation(len(pos))
    return pos[perm], row[perm]


def left_to_right(pos, mask):
    idx = np.nonzero(mask)[0]
    return idx[np.argsort(pos[idx, 0])]


D0 = 3.2


def test_single_row_is_an_arch_ordered_left_to_right():
    pos, row = shuffled(*hex_pile(D0, 4, 1))
    arch = find_spanning_arch(pos, 0.5, None, D=D0)
    assert arch.dtype == np.int64
    np.testing.assert_array_equal(arch, left_to_right(pos, row == 0))
    tl, tr = wall_contacts(pos, 0.5, None, D=D0)
    assert tl[arch[0]] and not tr[arch[0]] and tr[arch[-1]] and not tl[arch[-1]]
    assert tl.sum() == 1 and tr.sum() == 1


@pytest.mark.parametrize("k0", [3, 5])
def test_pile_reports_the_bottom_row_not_the_network_above(k0):
    D = {3: 2.3, 5: 4.1}[k0]
    pos, row = shuffled(*hex_pile(D, k0, 6), seed=k0)
    arch = find_spanning_arch(pos, np.full(len(pos), 0.5), None, D=D)
    np.testing.assert_array_equal(arch, left_to_right(pos, row == 0))
    assert len(arch) == k0


def polydisperse_row(radii, y=1.0):
    """Touching discs of the given radii in a row at height y, end discs on the walls; (pos, D)."""
    radii = np.asarray(radii, float)
    span = np.sum(radii[1:] + radii[:-1])
    D = span + (radii[0] + radii[-1]) / SIN - 2 * y / TAN
    x0 = -D / 2 - y / TAN + radii[0] / SIN
    x = x0 + np.concatenate([[0.0], np.cumsum(radii[1:] + radii[:-1])])
    return np.c_[x, np.full(len(radii), y)], D


def test_polydisperse_row_is_an_arch_and_a_shrunk_grain_breaks_it():
    radii = np.array([0.4, 0.6, 0.45, 0.55])
    pos, D = polydisperse_row(radii)
    np.testing.assert_array_equal(find_spanning_arch(pos, radii, None, D=D), [0, 1, 2, 3])
    small = radii.copy()
    small[2] -= 0.01  # opens two gaps of 0.01 d
    assert find_spanning_arch(pos, small, None, D=D).size == 0
    with pytest.raises(ValueError, match="radius must be"):
        find_spanning_arch(pos, -radii, None, D=D)


def test_removed_grain_breaks_the_arch():
    pos, row = shuffled(*hex_pile(D0, 4, 1))
    order = left_to_right(pos, row == 0)
    alive = np.ones(len(pos), bool)
    alive[order[1]] = False
    assert find_spanning_arch(pos, 0.5, alive, D=D0).size == 0


def test_gap_above_tol_breaks_the_arch_and_a_wider_tol_restores_it():
    pos, row = hex_pile(D0, 4, 1)
    pos = pos.copy()
    pos[2:, 0] += 2e-3  # gap 2e-3 d between the 2nd and 3rd grain, right grain overlaps its wall
    assert find_spanning_arch(pos, 0.5, None, D=D0, tol=1e-3).size == 0
    np.testing.assert_array_equal(find_spanning_arch(pos, 0.5, None, D=D0, tol=5e-3), [0, 1, 2, 3])


def test_arch_dips_through_the_lowest_grains_of_a_broken_row():
    pos, row = shuffled(*hex_pile(D0, 4, 4), seed=3)
    r0 = left_to_right(pos, row == 0)
    r1 = left_to_right(pos, row == 1)
    alive = np.ones(len(pos), bool)
    alive[r0[1]] = False  # the lower boundary now runs over the hole through row 1
    np.testing.assert_array_equal(
        find_spanning_arch(pos, 0.5, alive, D=D0), [r0[0], r1[1], r1[2], r0[2], r0[3]]
    )


def test_grain_left_under_a_higher_chain_means_no_blocking_arch():
    pos, row = hex_pile(D0, 4, 5)
    keep = row >= 2
    y = 0.5
    lone = [-D0 / 2 - y / TAN + 0.5 / SIN, y]  # resting on the left wall under the pile
    pos = np.vstack([pos[keep], [lone]])
    alive = np.ones(len(pos), bool)
    assert find_spanning_arch(pos, 0.5, alive, D=D0).size == 0
    alive[-1] = False  # once it has left, row 2 blocks
    np.testing.assert_array_equal(find_spanning_arch(pos, 0.5, alive, D=D0), np.arange(6))


def test_spur_hanging_off_the_arch_is_cut_and_counts_as_under_it():
    pos, row = hex_pile(D0, 4, 2)
    spur = pos[1] - [0.0, 1.0]  # touches grain 1 from below only
    pos = np.vstack([pos, [spur]])
    assert find_spanning_arch(pos, 0.5, None, D=D0).size == 0
    alive = np.ones(len(pos), bool)
    alive[-1] = False
    np.testing.assert_array_equal(find_spanning_arch(pos, 0.5, alive, D=D0), [0, 1, 2, 3])


def test_spanning_network_above_a_flowing_clear_orifice_is_not_an_arch():
    pos, row = hex_pile(D0, 4, 8)
    keep = row >= 4
    falling = np.array([[0.0, 2.0], [0.3, 0.5], [-0.2, -1.0]])  # separated, no contacts
    pos = np.vstack([pos[keep], falling])
    assert len(contact_pairs(falling, 0.5)[0]) == 0
    assert find_spanning_arch(pos, 0.5, None, D=D0).size == 0
    # the network itself does span: without the grains under it, it is returned
    assert find_spanning_arch(pos[: keep.sum()], 0.5, None, D=D0).size == 4 + 4


def test_lone_grain_resting_on_a_wall_is_not_an_arch():
    D = 3.0
    y = 1.0
    x = -D / 2 - y / TAN + 0.5 / SIN  # centre 0.5 d from the left wall, at height 1
    pos = np.array([[x, y]])
    tl, tr = wall_contacts(pos, 0.5, None, D=D)
    assert tl[0] and not tr[0]
    assert find_spanning_arch(pos, 0.5, None, D=D).size == 0
    ok, arch = classify_window(pos, pos, np.zeros((1, 2)), 0.5, None, 0, 1, D=D)
    assert not ok and arch.size == 0


def test_single_grain_wedged_in_a_narrow_orifice_blocks_alone():
    D = 0.8
    y = (0.5 - (D / 2) * SIN) / COS  # perpendicular distance 0.5 to both walls
    pile = np.array([[0.0, y], [0.0, y + 1.0], [0.5, y + 1.0 + SIN]])
    arch = find_spanning_arch(pile, 0.5, None, D=D)
    np.testing.assert_array_equal(arch, [0])
    tl, tr = wall_contacts(pile, 0.5, None, D=D)
    assert tl[0] and tr[0] and not tl[1:].any() and not tr[1:].any()
    # the same grain in a wide orifice touches nothing
    assert find_spanning_arch(pile, 0.5, None, D=2.0).size == 0


def test_wall_contacts_include_end_points():
    D = 2.0
    h = 10.0
    top = (-D / 2 - h / TAN, h)
    pos = np.array(
        [
            [-D / 2 + 0.3, -0.3],  # below the orifice line, 0.42 d from the left end point
            [-D / 2 + 0.4, -0.4],  # 0.57 d from it: no contact
            [top[0] - 0.3, top[1] + 0.3],  # 0.42 d beyond the top end of the left wall
            [D / 2 - 0.3, -0.3],
        ]
    )
    tl, tr = wall_contacts(pos, 0.5, None, D=D, wall_height=h)
    np.testing.assert_array_equal(tl, [True, False, True, False])
    np.testing.assert_array_equal(tr, [False, False, False, True])


def naive_wall(pos, radius, D, angle, h, tol):
    th = math.radians(angle)
    out = []
    for sign in (-1.0, 1.0):
        a = np.array([sign * D / 2, 0.0])
        b = np.array([sign * (D / 2 + h / math.tan(th)), h])
        e = b - a
        s = np.clip(((pos - a) @ e) / (e @ e), 0.0, 1.0)
        dist = np.linalg.norm(pos - (a + s[:, None] * e), axis=1)
        out.append(dist - radius <= tol)
    return out


def naive_pairs(pos, radius, alive, tol):
    n = len(pos)
    out = set()
    for i in range(n):
        for j in range(i + 1, n):
            if alive[i] and alive[j]:
                if np.hypot(*(pos[i] - pos[j])) - radius[i] - radius[j] <= tol:
                    out.add((i, j))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_contact_pairs_and_wall_contacts_match_naive_references(seed):
    rng = np.random.default_rng(seed)
    n = 250
    pos = rng.uniform(-6.0, 6.0, size=(n, 2)) + np.array([0.0, 6.0])
    pos[0] = (300.0, -50.0)  # a far stray grain must not blow up the cell grid
    radius = rng.uniform(0.3, 0.6, size=n)
    alive = rng.uniform(size=n) < 0.9
    for tol in (0.0, 1e-3, 0.05):
        pi, pj = contact_pairs(pos, radius, alive, tol)
        assert np.all(pi < pj)
        got = set(zip(pi.tolist(), pj.tolist(), strict=True))
        assert len(got) == len(pi)
        ref = naive_pairs(pos, radius, alive, tol)
        assert len(ref) > 100
        assert got == ref
        tl, tr = wall_contacts(pos, radius, alive, D=2.5, wall_height=8.0, tol=tol)
        rl, rr = naive_wall(pos, radius, 2.5, 60.0, 8.0, tol)
        np.testing.assert_array_equal(tl, rl & alive)
        np.testing.assert_array_equal(tr, rr & alive)


def test_stability_and_window_classification():
    pos, row = shuffled(*hex_pile(D0, 4, 5), seed=7)
    n = len(pos)
    bottom = left_to_right(pos, row == 0)
    rng = np.random.default_rng(5)
    quiet = rng.normal(scale=1e-3, size=(n, 2))
    flowing = quiet + np.array([0.0, -1.0])
    assert arch_is_stable(quiet, bottom)
    assert not arch_is_stable(flowing, bottom)
    assert not arch_is_stable(quiet, np.empty(0, np.int64))
    ok, arch = classify_window(pos, pos, quiet, 0.5, None, 0, n, D=D0)
    assert ok
    np.testing.assert_array_equal(arch, bottom)
    assert not classify_window(pos, pos, flowing, 0.5, None, 0, n, D=D0)[0]
    assert not classify_window(pos, pos, quiet, 0.5, None, 1, n, D=D0)[0]
    assert not classify_window(pos, pos, quiet, 0.5, None, 0, 0, D=D0)[0]
    # the arch at the window's start was another one: not "still present"
    start = pos.copy()
    start[bottom[1], 1] -= 0.3
    assert not classify_window(start, pos, quiet, 0.5, None, 0, n, D=D0)[0]
    assert same_arch(bottom, bottom[::-1]) and not same_arch(bottom, bottom[:-1])
    assert not same_arch(bottom, np.empty(0, np.int64))


def test_max_height_restricts_the_search():
    pos, row = hex_pile(D0, 4, 3)
    alive = row != 0
    top_of_row1 = pos[row == 1, 1][0]
    assert find_spanning_arch(pos, 0.5, alive, D=D0, max_height=top_of_row1 + 0.1).size == 5
    assert find_spanning_arch(pos, 0.5, alive, D=D0, max_height=top_of_row1 - 0.1).size == 0


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"D": -1.0}, "D must be"),
        ({"wall_angle_deg": 95.0}, "wall_angle_deg"),
        ({"tol": -1e-3}, "tol must be"),
        ({"max_height": float("nan")}, "max_height"),
    ],
)
def test_invalid_input_names_the_field(kwargs, field):
    pos, _ = hex_pile(D0, 4, 1)
    args = {"D": D0} | kwargs
    with pytest.raises(ValueError, match=field):
        find_spanning_arch(pos, 0.5, None, **args)


def test_empty_and_all_dead_states_have_no_arch():
    pos, _ = hex_pile(D0, 4, 2)
    assert find_spanning_arch(pos, 0.5, np.zeros(len(pos), bool), D=D0).size == 0
    assert find_spanning_arch(np.empty((0, 2)), 0.5, None, D=D0).size == 0
    pi, pj = contact_pairs(np.empty((0, 2)), 0.5)
    assert pi.size == 0 and pj.size == 0


def test_invalid_state_shapes():
    with pytest.raises(ValueError, match="pos must be"):
        contact_pairs(np.zeros((3, 3)), 0.5)
    with pytest.raises(ValueError, match="radius must be"):
        contact_pairs(np.zeros((3, 2)), np.ones(2))
    with pytest.raises(ValueError, match="alive must be"):
        contact_pairs(np.zeros((3, 2)), 0.5, np.ones(2, bool))


@pytest.mark.validate
def test_jammed_dem_realizations_end_on_a_wall_to_wall_chain_at_the_outlet():
    from clog.dem import Scene, run_realization
    from clog.outcomes import JAMMED
    from clog.rng import realization_seeds

    D = 2.0
    scene = Scene(D=D, mu=0.5)
    n_jammed = 0
    for st in realization_seeds(11, (2,), 0, 4):
        res = run_realization(scene, st, snapshot=True)
        if res.outcome != JAMMED:
            continue
        n_jammed += 1
        snap = res.snapshot
        pos, rad, alive = snap["pos"], snap["radius"], snap["alive"]
        arch = res.arch
        np.testing.assert_array_equal(find_spanning_arch(pos, rad, alive, D=D), arch)
        gaps = np.hypot(*(pos[arch[1:]] - pos[arch[:-1]]).T) - rad[arch[1:]] - rad[arch[:-1]]
        assert np.all(gaps <= 1e-3)
        tl, tr = wall_contacts(pos, rad, alive, D=D)
        assert tl[arch[0]] and tr[arch[-1]]
        assert pos[arch, 1].max() < 3.0  # at the outlet, not up in the pile
    assert n_jammed >= 3  # D = 2 d: narrow orifice, jams within the first windows


def flat_arch(D: float = 1.6) -> tuple[np.ndarray, np.ndarray]:
    """A flat floor's arch: L on the floor left of the orifice, two grains 60 degrees up and
    across, R on the floor on the right (all gaps 0), two floor grains in a row left of L and
    a pile above; returns (pos, supports) with the floor segments from the orifice edges."""
    h = math.sqrt(3.0) / 2.0
    arch = [(-1.0, 0.5), (-0.5, 0.5 + h), (0.5, 0.5 + h), (1.0, 0.5)]
    row = [(-3.0, 0.5), (-2.0, 0.5), (2.0, 0.5), (3.0, 0.5)]
    above = [(0.0, 0.5 + 2 * h), (-1.0, 0.5 + 2 * h), (1.0, 0.5 + 2 * h)]
    supports = np.array([[-D / 2, 0.0, -6.0, 0.0], [D / 2, 0.0, 6.0, 0.0]])
    return np.array(arch + row + above), supports


def test_flat_floor_arch_rests_on_the_floor_beside_the_orifice():
    pos, sup = flat_arch()
    arch = find_spanning_arch(pos, 0.5, None, supports=sup)
    assert arch.tolist() == [0, 1, 2, 3]  # the floor rows beside it are not part of it
    tl, tr = wall_contacts(pos, 0.5, None, supports=sup)
    assert np.flatnonzero(tl).tolist() == [0, 4, 5] and np.flatnonzero(tr).tolist() == [3, 6, 7]
    # a grain under the arch, in the orifice: the arch does not block
    below = np.vstack([pos, [(0.0, 0.2)]])
    assert find_spanning_arch(below, 0.5, None, supports=sup).size == 0
    # a broken arch (one grain lifted away) spans nothing
    broken = pos.copy()
    broken[2] += (0.0, 0.05)
    assert find_spanning_arch(broken, 0.5, None, supports=sup).size == 0
    vel = np.zeros_like(pos)
    jammed, a = classify_window(pos, pos, vel, 0.5, None, 0, len(pos), D=1.6, supports=sup)
    assert jammed and a.tolist() == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="supports must be"):
        find_spanning_arch(pos, 0.5, None, supports=sup[:1])


def inclined_arch(D: float, angles) -> np.ndarray:
    """Centres of a symmetric arch of touching unit discs: from a disc touching the left wall,
    one diameter at each angle of ``angles`` (radians above the horizontal), then the mirror
    image, the two halves meeting side by side over the orifice's centre."""
    s = float(np.sum(np.cos(angles)))
    t = (-D / 2 + 0.5 * SIN + 0.5 + s) / COS  # where along the left wall the first disc sits
    x, y = -D / 2 - t * COS + 0.5 * SIN, t * SIN + 0.5 * COS
    half = [(x, y)]
    for a in angles:
        x, y = x + math.cos(a), y + math.sin(a)
        half.append((x, y))
    half = np.array(half)
    return np.vstack([half, (half * [-1.0, 1.0])[::-1]])


def test_arches_of_inclined_contacts_are_found_whatever_the_rounding():
    """Each step of the arch walk leaves a grain for its neighbour and must not turn straight
    back. The way back is found by index: a test of the angle to it (the cross product b x b)
    is 0 only in unfused arithmetic, and the kernels fuse a * b + c where the CPU can
    (clog._jit); with inclined contacts, b x b is one product's rounding error, and walks turned
    back at random. Forty arches of random inclined steps, each found whole, left to right."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        D = rng.uniform(2.5, 4.0)
        angles = np.sort(rng.uniform(0.05, 0.9, size=int(rng.integers(2, 5))))[::-1]
        pos = inclined_arch(D, angles)
        perm = rng.permutation(len(pos))
        arch = find_spanning_arch(pos[perm], 0.5, None, D=D)
        np.testing.assert_array_equal(perm[arch], np.arange(len(pos)))
