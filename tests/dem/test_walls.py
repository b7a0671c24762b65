"""Silo geometry (dem.walls.Silo): one description for the walls, the outside check, the arch's
supports and the inner width, funnel and flat-bottomed."""

import math

import numpy as np
import pytest

from clog.dem.neighbors import _outside
from clog.dem.scene import Scene
from clog.dem.walls import FLAT, FUNNEL, Silo, closest_point, funnel_walls, silo_of

FLAT_SILO = Silo(kind=FLAT, D=3.0, wall_angle_deg=60.0, wall_height=20.0, width=12.0, lid=True)


def test_a_scene_is_the_reference_funnel():
    sc = Scene()
    silo = silo_of(sc)
    assert silo.kind == FUNNEL and not silo.flat
    for shutter in (True, False):
        assert np.array_equal(silo.walls(shutter), funnel_walls(4.0, 60.0, 40.0, shutter, True))
    assert np.array_equal(silo.supports(), funnel_walls(4.0, 60.0, 40.0, False)[:2])
    cot = 1.0 / math.tan(math.radians(60.0))
    assert silo.geo() == (1.0, 2.0, cot, 40.0)  # the values build_system always passed
    assert silo.half_width(10.0) == pytest.approx(2.0 + 10.0 * cot)


def test_flat_silo_walls_floor_beside_the_orifice_and_vertical_sides():
    w = FLAT_SILO.walls(shutter=True)
    assert w.shape == (6, 4)
    floor_l, floor_r, side_l, side_r, shutter, lid = w
    assert floor_l.tolist() == [-1.5, 0.0, -6.0, 0.0]  # from the orifice edge outward
    assert floor_r.tolist() == [1.5, 0.0, 6.0, 0.0]
    assert side_l.tolist() == [-6.0, 0.0, -6.0, 20.0] and side_r.tolist() == [6.0, 0.0, 6.0, 20.0]
    assert shutter.tolist() == [-1.5, 0.0, 1.5, 0.0] and lid.tolist() == [-6.0, 20.0, 6.0, 20.0]
    assert FLAT_SILO.walls(shutter=False).shape == (5, 4)
    assert np.array_equal(FLAT_SILO.supports(), w[:2])
    assert FLAT_SILO.half_width(0.0) == FLAT_SILO.half_width(19.0) == 6.0
    a, b, c = FLAT_SILO.shape()
    assert (a, b, c) == (6.0, 0.0, 1.0)


@pytest.mark.parametrize("silo", [silo_of(Scene()), FLAT_SILO], ids=["funnel", "flat"])
def test_a_disc_that_clears_the_side_walls_by_shape_touches_no_wall(silo):
    a, b, c = silo.shape()
    rng = np.random.default_rng(3)
    for y in rng.uniform(1.0, silo.wall_height - 1.0, 50):
        x = a + b * y - c * 0.5  # the outermost admissible centre of a disc of radius 0.5
        for ax, ay, bx, by in silo.walls(shutter=False)[: (4 if silo.flat else 2)]:
            cx, cy = closest_point(x, y, ax, ay, bx, by)
            assert math.hypot(x - cx, y - cy) >= 0.5 - 1e-12
        assert not _outside(x, y, np.array(silo.geo()))


def test_flat_outside_check_bounds_the_box():
    geo = np.array(FLAT_SILO.geo())
    inside = [(0.0, 10.0), (5.9, 0.5), (-5.9, 19.5), (0.0, -1.0), (0.0, 39.0)]
    outside = [(6.1, 10.0), (-6.1, 0.5), (0.0, 41.0), (6.5, -1.0)]
    assert not any(_outside(x, y, geo) for x, y in inside)
    assert all(_outside(x, y, geo) for x, y in outside)
