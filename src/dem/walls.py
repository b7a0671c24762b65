"""Finite wall segments: the silo's walls and the temporary shutter across the orifice.

Two silos share one description (:class:`Silo`, from a scene by :func:`silo_of`), which gives
the force code its walls, the outside-the-silo check its bounds, the jam code the two walls an
arch rests on, and the placement and the recirculation the silo's inner width:

* ``funnel`` (the reference scene): two walls from (-+D/2, 0) up and outward at wall_angle_deg
  to y = wall_height;
* ``flat``: a flat-bottomed silo (Zuriguel et al., PRE 71, 051303, 2005; Janda et al., EPL 84,
  44002, 2008): a floor along y = 0 from the vertical side walls at x = -+width/2 to the
  orifice edges at x = -+D/2, the side walls up to y = wall_height.

A wall is a segment (ax, ay) -> (bx, by), end points included. A grain touches it where its centre
is closer than its radius to the segment's closest point c = a + t (b - a), t clamped to [0, 1]:
on the flat part the normal is the segment's normal, at an end point it points from the end to
the centre. Walls use the grain-pair contact laws with m_eff = m_i (infinite wall mass).

On the straight part the closest point is the foot of the perpendicular, so the force loop
takes each wall's frame (:func:`wall_frames`: the unit tangent t = (b - a) / L and the length
L): with p - a = s t + h n, n = (-t_y, t_x), a centre with 0 <= s <= L is at distance |h| along
the normal sign(h) n, without a square root or a division.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


def wall_frames(walls: np.ndarray) -> np.ndarray:
    """Each wall's frame, rows (t_x, t_y, L) for the rows (ax, ay, bx, by) of ``walls``: the
    unit tangent t = (b - a) / L and the length L = |b - a| (d). A row of zero length (a point,
    or an unused row) gets t = 0 and L = -1: no straight part, every centre is off it."""
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    ex = walls[:, 2] - walls[:, 0]
    ey = walls[:, 3] - walls[:, 1]
    length = np.hypot(ex, ey)
    frames = np.zeros((walls.shape[0], 3))
    line = length > 0.0
    frames[line, 0] = ex[line] / length[line]
    frames[line, 1] = ey[line] / length[line]
    frames[:, 2] = np.where(line, length, -1.0)
    return frames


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


FUNNEL, FLAT = "funnel", "flat"
"""The silo kinds."""


@dataclass(frozen=True)
class Silo:
    """One silo geometry (d): kind (FUNNEL or FLAT), orifice width D, funnel wall angle
    wall_angle_deg (funnel only), wall top wall_height, inner width (flat only), lid.

    Wall rows (:meth:`walls`), in order: funnel: left, right, [shutter], [lid]; flat:
    floor left, floor right, left side, right side, [shutter], [lid]. Rows 0 and 1 are always
    the two walls an arch across the orifice rests on (:meth:`supports`), each from its
    orifice end (a) outward.
    """

    kind: str
    D: float
    wall_angle_deg: float
    wall_height: float
    width: float
    lid: bool

    @property
    def flat(self) -> bool:
        return self.kind == FLAT

    def walls(self, shutter: bool) -> np.ndarray:
        """Wall segments (n, 4), rows (ax, ay, bx, by) in d (class doc)."""
        if not self.flat:
            return funnel_walls(self.D, self.wall_angle_deg, self.wall_height, shutter, self.lid)
        h, w, top = 0.5 * self.D, 0.5 * self.width, self.wall_height
        rows = [(-h, 0.0, -w, 0.0), (h, 0.0, w, 0.0), (-w, 0.0, -w, top), (w, 0.0, w, top)]
        if shutter:
            rows.append((-h, 0.0, h, 0.0))
        if self.lid:
            rows.append((-w, top, w, top))
        return np.array(rows, dtype=np.float64)

    def supports(self) -> np.ndarray:
        """The two walls (2, 4) an arch across the orifice rests on: left, right."""
        return self.walls(False)[:2].copy()

    def shape(self) -> tuple[float, float, float]:
        """(a, b, c): the inner half width at height y >= 0 is a + b y (d), and a disc of radius
        R at x clears the side walls when |x| <= a + b y - c R. Funnel: a = D/2,
        b = cot(angle), c = 1 / sin(angle) (its distance to a wall line is
        (a + b y - |x|) sin(angle)); flat: a = width/2, b = 0, c = 1."""
        if self.flat:
            return 0.5 * self.width, 0.0, 1.0
        th = math.radians(self.wall_angle_deg)
        return 0.5 * self.D, 1.0 / math.tan(th), 1.0 / math.sin(th)

    def half_width(self, y: float) -> float:
        """Inner half width (d) at height y >= 0 (funnel: :func:`funnel_half_width`)."""
        if self.flat:
            return 0.5 * self.width
        return funnel_half_width(self.D, self.wall_angle_deg, y)

    def geo(self) -> tuple[float, float, float, float]:
        """The outside-the-silo check's (enabled, a, b, wall_height) of dem.neighbors: outside
        is |x| > a + b y below the wall top, |x| > a + b wall_height below the floor, or
        y > 2 wall_height."""
        a, b, _ = self.shape()
        return (1.0, a, b, self.wall_height)


def silo_of(scene) -> Silo:
    """The :class:`Silo` of a scene: a dem.Scene is the funnel; a dem.flow.FlowScene has the
    ``silo`` and ``width`` fields (the flat silo is a FlowScene option so that Scene's fields,
    the seeding key of every stored DEM point, stay as they are)."""
    return Silo(
        kind=getattr(scene, "silo", FUNNEL),
        D=float(scene.D),
        wall_angle_deg=float(scene.wall_angle_deg),
        wall_height=float(scene.wall_height),
        width=float(getattr(scene, "width", math.nan)),
        lid=bool(scene.lid),
    )
