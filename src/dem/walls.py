"""Finite wall segments: the funnel's two walls and the temporary shutter across the orifice.

A wall is a segment (ax, ay) -> (bx, by), end points included. A grain touches it where its centre
is closer than its radius to the segment's closest point c = a + t (b - a), t clamped to [0, 1]:
on the flat part the normal is the segment's normal, at an end point it points from the end to
the centre. Walls use the grain-pair contact laws with m_eff = m_i (infinite wall mass).
"""

from __future__ import annotations

import math

import numpy as np

from clog._jit import jit

LEFT, RIGHT, SHUTTER = 0, 1, 2
"""Row of each wall in the array returned by :func:`funnel_walls`."""


@jit(inline="always")
def closest_point(px, py, ax, ay, bx, by):
    """Closest point (cx, cy) to (px, py) on the segment a -> b, end points included."""
    ex = bx - ax
    ey = by - ay
    ll = ex * ex + ey * ey
    t = ((px - ax) * ex + (py - ay) * ey) / ll
    if t < 0.0:
        t = 0.0
    elif t > 1.0:
        t = 1.0
    return ax + t * ex, ay + t * ey


def funnel_walls(
    D: float, wall_angle_deg: float, wall_height: float, shutter: bool, lid: bool = False
) -> np.ndarray:
    """Wall segments (n, 4) as rows (ax, ay, bx, by) in d.

    Left and right walls go from (-+D/2, 0) up and outward at ``wall_angle_deg`` to the horizontal,
    to y = wall_height; the shutter, when asked, closes the orifice along y = 0 between their ends;
    the lid, when asked, closes the top along y = wall_height between the wall tops.
    """
    run = wall_height / math.tan(math.radians(wall_angle_deg))
    h = 0.5 * D
    rows = [(-h, 0.0, -h - run, wall_height), (h, 0.0, h + run, wall_height)]
    if shutter:
        rows.append((-h, 0.0, h, 0.0))
    if lid:
        rows.append((-h - run, wall_height, h + run, wall_height))
    return np.array(rows, dtype=np.float64)


def funnel_half_width(D: float, wall_angle_deg: float, y: float) -> float:
    """Half width (d) of the funnel at height y >= 0: D/2 + y / tan(angle)."""
    return 0.5 * D + y / math.tan(math.radians(wall_angle_deg))
