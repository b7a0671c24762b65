"""Verlet half-list with a skin, built from a cell list, with fixed capacities and overflow flags.

Pairs (i, j > i) of alive grains closer than R_i + R_j + skin are kept in a CSR list (``start``,
``nbj``); grains within R_i + skin of a wall are kept in a wall list. The lists stay valid while no
grain has moved more than skin / 2 since the build (Allen & Tildesley, Computer Simulation of
Liquids, 1987, sec. 5.3). A rebuild carries each pair's tangential history over from the previous
list. Capacities are fixed: a list that would not fit returns an overflow code and leaves the
previous list untouched, so the caller can grow the arrays and redo the step exactly.
"""

from __future__ import annotations

import numpy as np

from clog._jit import jit
from clog.dem.walls import closest_point

OK, PAIR_OVERFLOW, CELL_OVERFLOW, NOT_FINITE, OUTSIDE, OVER_TOP = 0, 1, 2, 3, 4, 6
"""Return codes of :func:`rebuild`."""


@jit(inline="always")
def _outside(x, y, geo):
    """Whether (x, y) lies outside the silo; geo = (enabled, a, b, wall_height), the silo's
    inner half width at height y being a + b y (funnel: a = D/2, b = cot(angle); flat-bottomed:
    a = width/2, b = 0; dem.walls.Silo.geo).

    Outside: beyond a side wall's line below the wall top (it crossed the wall), higher than
    twice the wall top, or below the orifice farther out than the silo's top width.
    """
    if geo[0] == 0.0:
        return False
    if y > 2.0 * geo[3]:
        return True
    if 0.0 <= y <= geo[3]:
        return abs(x) > geo[1] + y * geo[2]
    if y < 0.0:
        return abs(x) > geo[1] + geo[3] * geo[2]
    return False


@jit
def rebuild(
    x, y, rad, alive, skin, rmax, walls, n_walls, geo,
    start, nbj, nbi, psx, nstart, nnbj, nnbi, nsx, head, nxt, wl_i, wl_w, xref, yref, counts,
    friction,
):  # fmt: skip
    """Rebuild the pair and wall lists at the current positions.

    Old list: (start, nbj, psx) with counts[0] pairs, nbi[k] the first grain of pair k (the
    force loop's flat index); scratch: (nstart, nnbj, nnbi, nsx).
    On success the new list (with carried-over shear history) is copied into the old arrays,
    counts[0] / counts[1] hold the pair / wall-contact counts, xref/yref the reference positions.
    counts[2] receives the capacity a failed build needed. Returns OK or an error code.
    """
    n = x.size
    xmin = np.inf
    xmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    for i in range(n):
        if alive[i]:
            xi = x[i]
            yi = y[i]
            if not (np.isfinite(xi) and np.isfinite(yi)):
                counts[3] = i
                return NOT_FINITE
            if _outside(xi, yi, geo):
                counts[3] = i
                return OVER_TOP if yi > geo[3] else OUTSIDE
            xmin = min(xmin, xi)
            xmax = max(xmax, xi)
            ymin = min(ymin, yi)
            ymax = max(ymax, yi)
    cs = 2.0 * rmax + skin
    if xmin > xmax:
        ncx = 1
        ncy = 1
        xmin = 0.0
        ymin = 0.0
    else:
        ncx = int((xmax - xmin) / cs) + 1
        ncy = int((ymax - ymin) / cs) + 1
    if ncx * ncy > head.size:
        counts[2] = ncx * ncy
        return CELL_OVERFLOW
    head[: ncx * ncy] = -1
    inv = 1.0 / cs
    for i in range(n - 1, -1, -1):
        if alive[i]:
            c = int((x[i] - xmin) * inv) + ncx * int((y[i] - ymin) * inv)
            nxt[i] = head[c]
            head[c] = i
    cap = nnbj.size
    k = 0
    for i in range(n):
        nstart[i] = k
        if not alive[i]:
            continue
        xi = x[i]
        yi = y[i]
        ri = rad[i]
        cx = int((xi - xmin) * inv)
        cy = int((yi - ymin) * inv)
        o0 = start[i]
        o1 = start[i + 1]
        for ly in range(max(cy - 1, 0), min(cy + 2, ncy)):
            for lx in range(max(cx - 1, 0), min(cx + 2, ncx)):
                j = head[lx + ncx * ly]
                while j >= 0:
                    if j > i:
                        dx = xi - x[j]
                        dy = yi - y[j]
                        rc = ri + rad[j] + skin
                        if dx * dx + dy * dy < rc * rc:
                            if k < cap:
                                nnbj[k] = j
                                nnbi[k] = i
                                if friction:
                                    sx = 0.0
                                    for o in range(o0, o1):
                                        if nbj[o] == j:
                                            sx = psx[o]
                                            break
                                    nsx[k] = sx
                            k += 1
                    j = nxt[j]
    nstart[n] = k
    if k > cap:
        counts[2] = k
        return PAIR_OVERFLOW
    start[:] = nstart
    nbj[:k] = nnbj[:k]
    nbi[:k] = nnbi[:k]
    if friction:
        psx[:k] = nsx[:k]
    counts[0] = k
    m = 0
    for i in range(n):
        if not alive[i]:
            continue
        rc = rad[i] + skin
        for w in range(n_walls):
            cx, cy = closest_point(x[i], y[i], walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3])
            dx = x[i] - cx
            dy = y[i] - cy
            if dx * dx + dy * dy < rc * rc:
                wl_i[m] = i
                wl_w[m] = w
                m += 1
    counts[1] = m
    for i in range(n):
        xref[i] = x[i]
        yref[i] = y[i]
    return OK
