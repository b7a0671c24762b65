"""Jam criterion: contact graph, the spanning arch at the outlet, and its stability over a window.

The seed study ("Clogging in Granular Flow through a Bottleneck", Huisman and Mejía, 2025;
section III.E) calls a discharge jammed when (a) no grain crosses the orifice for
a window Delta t_jam and (b) a mechanically stable arch spans the opening: a chain of grains in
contact from one funnel wall to the other, found in the contact graph and still present over the
window (To, Lai & Pak, PRL 86, 71 (2001) for arches in 2D hoppers; Zuriguel et al., PRE 71,
051303 (2005) for the outlet arch). A lone grain resting on a wall is not a jam.

Geometry (units of the grain diameter d): the funnel walls are finite segments from (-D/2, 0)
up-left and from (+D/2, 0) up-right, at ``wall_angle_deg`` to the horizontal, up to
y = ``wall_height``. Grains are discs of radius R_i. In a flat-bottomed silo the arch rests on
the floor beside the orifice: pass ``supports``, the floor segments from (-D/2, 0) to the left
side wall and from (+D/2, 0) to the right one (dem.walls.Silo.supports); "lowest" below then
means nearest the orifice along the floor.

* Contact: grains i, j touch when the gap |x_i - x_j| - (R_i + R_j) <= tol; grain i touches a
  wall when its distance to the segment (end points included) minus R_i <= tol. The default
  tol = 1e-3 d: a loaded contact of the Silbert law overlaps by delta = F / k_n, about
  (1..50) m g / (2e5 m g / d) = 5e-6 .. 2.5e-4 d, so it is inside tol with room for elastic
  jitter, while 1e-3 d is a thousand times narrower than any gap a grain could pass through.
* Lowest arch: the lower boundary of the spanning part of the contact graph, i.e. the boundary
  of the exit-side face of this planar (coin) graph. Start at the grain whose contact point on
  the left wall is lowest among the clusters that also touch the right wall, and walk with the
  outlet on the right: at each grain take the contact (or the right wall) first
  counter-clockwise from the way back; loops and dead-end spurs (grains hanging off the arch)
  are cut from the chain, and a return to the left wall restarts the chain there. This is the
  spanning chain closest to the orifice: no other spanning chain passes below it. The whole
  pile's network also spans the funnel higher up; the walk never leaves its bottom face.
* Blocking: the chain, closed by its two wall contact points, is a polyline; the arch blocks the
  orifice only if no other live grain has its centre below that polyline (every grain under
  the arch has left). A spanning network above grains that are still on their way out is not a
  blocking arch. Grains that hang in the chain (touched only from above) are a geometric arch
  but not a mechanical one: they fall, so the speed test and the crossing count reject them.
* Stable: every arch grain moves slower than ``max_speed`` (default 0.05 sqrt(g d), twenty times
  below the outlet flow speed ~ sqrt(g D) and far above the residual elastic jitter of a settled
  arch, which the damping gamma_n = 50 sqrt(g/d) kills within 0.1 tau), and the same grain set
  forms the arch at the start and the end of the window.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from clog._jit import jit
from clog.dem.walls import closest_point

DEFAULT_TOL = 1e-3
"""Contact tolerance on the gap, in units of d."""

DEFAULT_MAX_SPEED = 0.05
"""Speed below which an arch grain counts as at rest, in units of sqrt(g d)."""

_EMPTY = np.empty(0, dtype=np.int64)


# ---------------------------------------------------------------- validation helpers


def _as_state(pos, radius, alive) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"pos must be an (n, 2) array of grain centres, got shape {pos.shape}")
    n = pos.shape[0]
    if not np.all(np.isfinite(pos)):
        raise ValueError("pos must be finite")
    r = np.asarray(radius, dtype=np.float64)
    if r.ndim == 0:
        r = np.full(n, float(r))
    r = np.ascontiguousarray(r)
    if r.shape != (n,):
        raise ValueError(f"radius must be a scalar or an ({n},) array, got shape {r.shape}")
    if not np.all(np.isfinite(r) & (r > 0)):
        raise ValueError("radius must be positive and finite")
    if alive is None:
        a = np.ones(n, dtype=np.bool_)
    else:
        a = np.ascontiguousarray(alive, dtype=np.bool_)
        if a.shape != (n,):
            raise ValueError(f"alive must be an ({n},) bool array, got shape {a.shape}")
    return pos, r, a


def _positive(name: str, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _nonnegative(name: str, value) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
    return v


def _angle(value) -> float:
    v = float(value)
    if not (math.isfinite(v) and 0 < v < 90):
        raise ValueError(f"wall_angle_deg must lie strictly between 0 and 90, got {value!r}")
    return v


def _walls(D, wall_angle_deg, wall_height, supports=None) -> np.ndarray:
    """Wall end points [[axL, ayL, bxL, byL], [axR, ayR, bxR, byR]] (d): the funnel's, or the
    ``supports`` given (dem.walls.Silo.supports), each from its orifice end."""
    if supports is not None:
        s = np.ascontiguousarray(supports, dtype=np.float64)
        if s.shape != (2, 4) or not np.all(np.isfinite(s)):
            raise ValueError(f"supports must be a finite (2, 4) array of segments, got {s.shape}")
        return s
    D = _positive("D", D)
    th = math.radians(_angle(wall_angle_deg))
    h = _positive("wall_height", wall_height)
    run = h / math.tan(th)
    return np.array(
        [[-0.5 * D, 0.0, -0.5 * D - run, h], [0.5 * D, 0.0, 0.5 * D + run, h]], dtype=np.float64
    )


# ---------------------------------------------------------------- kernels


@jit
def _wall_touch(pos, radius, alive, walls, tol):
    n = pos.shape[0]
    left = np.zeros(n, dtype=np.bool_)
    right = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if not alive[i]:
            continue
        for w in range(2):
            cx, cy = closest_point(
                pos[i, 0], pos[i, 1], walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3]
            )
            dx = pos[i, 0] - cx
            dy = pos[i, 1] - cy
            if math.sqrt(dx * dx + dy * dy) - radius[i] <= tol:
                if w == 0:
                    left[i] = True
                else:
                    right[i] = True
    return left, right


@jit
def _contact_pairs(pos, radius, alive, tol):
    """Cell list over the live grains; pairs (i < j) with gap <= tol, unsorted."""
    n = pos.shape[0]
    idx = np.empty(n, dtype=np.int64)
    m = 0
    rmax = 0.0
    xmin = np.inf
    ymin = np.inf
    xmax = -np.inf
    ymax = -np.inf
    for i in range(n):
        if alive[i]:
            idx[m] = i
            m += 1
            rmax = max(rmax, radius[i])
            xmin = min(xmin, pos[i, 0])
            xmax = max(xmax, pos[i, 0])
            ymin = min(ymin, pos[i, 1])
            ymax = max(ymax, pos[i, 1])
    if m < 2:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    h = 2.0 * rmax + tol
    while True:
        ncx = int((xmax - xmin) / h) + 1
        ncy = int((ymax - ymin) / h) + 1
        if ncx * ncy <= max(64, 4 * m):
            break
        h *= 2.0
    ncell = ncx * ncy
    cell = np.empty(m, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    for k in range(m):
        i = idx[k]
        cx = min(int((pos[i, 0] - xmin) / h), ncx - 1)
        cy = min(int((pos[i, 1] - ymin) / h), ncy - 1)
        cell[k] = cy * ncx + cx
        start[cell[k] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for k in range(m):
        order[fill[cell[k]]] = idx[k]
        fill[cell[k]] += 1
    cap = 8 * m
    pi = np.empty(cap, dtype=np.int64)
    pj = np.empty(cap, dtype=np.int64)
    npair = 0
    for cy in range(ncy):
        for cx in range(ncx):
            c = cy * ncx + cx
            for a in range(start[c], start[c + 1]):
                i = order[a]
                for dy in range(-1, 2):
                    oy = cy + dy
                    if oy < 0 or oy >= ncy:
                        continue
                    for dx in range(-1, 2):
                        ox = cx + dx
                        if ox < 0 or ox >= ncx:
                            continue
                        c2 = oy * ncx + ox
                        for b in range(start[c2], start[c2 + 1]):
                            j = order[b]
                            if j <= i:
                                continue
                            ddx = pos[j, 0] - pos[i, 0]
                            ddy = pos[j, 1] - pos[i, 1]
                            gap = math.sqrt(ddx * ddx + ddy * ddy) - radius[i] - radius[j]
                            if gap <= tol:
                                if npair == cap:
                                    cap *= 2
                                    ni = np.empty(cap, dtype=np.int64)
                                    nj = np.empty(cap, dtype=np.int64)
                                    ni[:npair] = pi[:npair]
                                    nj[:npair] = pj[:npair]
                                    pi = ni
                                    pj = nj
                                pi[npair] = i
                                pj[npair] = j
                                npair += 1
    return pi[:npair].copy(), pj[:npair].copy()


@jit
def _polyline_y(xs, ys, k, x):
    """Height of the polyline (xs[:k], ys[:k]), x increasing or not, at x clamped into range."""
    lo = min(xs[0], xs[k - 1])
    hi = max(xs[0], xs[k - 1])
    if x <= lo:
        return ys[0] if xs[0] <= xs[k - 1] else ys[k - 1]
    if x >= hi:
        return ys[k - 1] if xs[0] <= xs[k - 1] else ys[0]
    best = np.inf
    for s in range(k - 1):
        x0 = xs[s]
        x1 = xs[s + 1]
        if (x0 <= x <= x1) or (x1 <= x <= x0):
            if x1 == x0:
                yv = min(ys[s], ys[s + 1])
            else:
                yv = ys[s] + (ys[s + 1] - ys[s]) * (x - x0) / (x1 - x0)
            best = min(best, yv)
    return best


@jit(inline="always")
def _ccw_angle(bx, by, vx, vy):
    """Counter-clockwise angle from direction b to direction v, in (0, 2 pi]."""
    a = math.atan2(bx * vy - by * vx, bx * vx + by * vy)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a


@jit
def _arch_graph(pos, radius, alive, walls, tol, max_height):
    """The live grains at or below max_height, which of them touch the left and the right
    wall, and their contact pairs."""
    n = pos.shape[0]
    use = alive.copy()
    for i in range(n):
        if use[i] and pos[i, 1] > max_height:
            use[i] = False
    left, right = _wall_touch(pos, radius, use, walls, tol)
    pi, pj = _contact_pairs(pos, radius, use, tol)
    return left, right, pi, pj


def _spanning_arch(pos, radius, alive, walls, tol, max_height) -> np.ndarray:
    """The lowest blocking arch (module doc): a cluster of the contact graph spans when it
    touches both walls (scipy.sparse.csgraph.connected_components), the walk starts on its
    lowest left-wall grain."""
    n = pos.shape[0]
    left, right, pi, pj = _arch_graph(pos, radius, alive, walls, tol, max_height)
    if not (left.any() and right.any()):
        return np.empty(0, dtype=np.int64)
    graph = coo_matrix((np.ones(pi.size, dtype=np.int8), (pi, pj)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    spans = np.zeros(n_comp, dtype=np.bool_)
    spans[label[right]] = True
    return _arch_walk(pos, alive, walls, left, right, left & spans[label], pi, pj)


@jit
def _arch_walk(pos, alive, walls, left, right, candidate, pi, pj):
    """Walk from the candidate (left-wall grain of a spanning cluster) whose left-wall contact
    point is lowest (on a level wall, a floor: nearest its orifice end); returns the chain or
    an empty array."""
    n = pos.shape[0]
    npair = pi.size
    # CSR adjacency
    deg = np.zeros(n + 1, dtype=np.int64)
    for p in range(npair):
        deg[pi[p] + 1] += 1
        deg[pj[p] + 1] += 1
    for i in range(n):
        deg[i + 1] += deg[i]
    nbr = np.empty(2 * npair, dtype=np.int64)
    fill = deg[:-1].copy()
    for p in range(npair):
        nbr[fill[pi[p]]] = pj[p]
        fill[pi[p]] += 1
        nbr[fill[pj[p]]] = pi[p]
        fill[pj[p]] += 1
    start = -1
    ybest = np.inf
    level = walls[0, 1] == walls[0, 3]  # a floor: nearest the orifice, not lowest
    for i in range(n):
        if candidate[i]:
            qx, qy = closest_point(
                pos[i, 0], pos[i, 1], walls[0, 0], walls[0, 1], walls[0, 2], walls[0, 3]
            )
            key = abs(qx - walls[0, 0]) if level else qy
            if key < ybest:
                ybest = key
                start = i
    if start < 0:
        return np.empty(0, dtype=np.int64)
    # walk the boundary of the exit-side face: keep the outlet on the right, at each grain take
    # the contact (or wall) first counter-clockwise from the way back; cut loops and spurs
    chain = np.empty(n, dtype=np.int64)
    where = np.full(n, -1, dtype=np.int64)
    k = 1
    chain[0] = start
    where[start] = 0
    c = start
    qx, qy = closest_point(pos[c, 0], pos[c, 1], walls[0, 0], walls[0, 1], walls[0, 2], walls[0, 3])
    bx = qx - pos[c, 0]
    by = qy - pos[c, 1]
    back = -1  # the grain the walk came from (none: it came from the wall)
    done = False
    for _ in range(4 * (npair + n) + 4):
        best = 7.0
        nxt = -3
        if right[c]:
            qx, qy = closest_point(
                pos[c, 0], pos[c, 1], walls[1, 0], walls[1, 1], walls[1, 2], walls[1, 3]
            )
            a = _ccw_angle(bx, by, qx - pos[c, 0], qy - pos[c, 1])
            if a < best:
                best = a
                nxt = -2
        if left[c] and c != chain[0]:
            qx, qy = closest_point(
                pos[c, 0], pos[c, 1], walls[0, 0], walls[0, 1], walls[0, 2], walls[0, 3]
            )
            a = _ccw_angle(bx, by, qx - pos[c, 0], qy - pos[c, 1])
            if a < best:
                best = a
                nxt = -1
        for q in range(deg[c], deg[c + 1]):
            j = nbr[q]
            if j == back:  # the way back, exactly 2 pi (not a cross product's rounding)
                a = 2.0 * math.pi
            else:
                a = _ccw_angle(bx, by, pos[j, 0] - pos[c, 0], pos[j, 1] - pos[c, 1])
            if a < best:
                best = a
                nxt = j
        if nxt == -2:
            done = True
            break
        if nxt == -3:
            break
        if nxt == -1:
            # back on the left wall: the arch starts here, what hung below is not part of it
            for s in range(k):
                where[chain[s]] = -1
            chain[0] = c
            where[c] = 0
            k = 1
            bx = qx - pos[c, 0]
            by = qy - pos[c, 1]
            back = -1
            continue
        bx = pos[c, 0] - pos[nxt, 0]
        by = pos[c, 1] - pos[nxt, 1]
        back = c
        if where[nxt] >= 0:
            for s in range(where[nxt] + 1, k):
                where[chain[s]] = -1
            k = where[nxt] + 1
        else:
            chain[k] = nxt
            where[nxt] = k
            k += 1
        c = nxt
    if not done:
        return np.empty(0, dtype=np.int64)
    chain = chain[:k].copy()
    # blocking: no other live grain below the polyline wall - centres - wall
    px = np.empty(k + 2)
    py = np.empty(k + 2)
    first = chain[0]
    last = chain[k - 1]
    px[0], py[0] = closest_point(
        pos[first, 0], pos[first, 1], walls[0, 0], walls[0, 1], walls[0, 2], walls[0, 3]
    )
    for s in range(k):
        px[s + 1] = pos[chain[s], 0]
        py[s + 1] = pos[chain[s], 1]
    px[k + 1], py[k + 1] = closest_point(
        pos[last, 0], pos[last, 1], walls[1, 0], walls[1, 1], walls[1, 2], walls[1, 3]
    )
    inchain = np.zeros(n, dtype=np.bool_)
    for s in range(k):
        inchain[chain[s]] = True
    for i in range(n):
        if alive[i] and not inchain[i]:
            if pos[i, 1] < _polyline_y(px, py, k + 2, pos[i, 0]):
                return np.empty(0, dtype=np.int64)
    return chain


@jit
def _max_speed(vel, idx):
    vmax = 0.0
    for s in range(idx.size):
        i = idx[s]
        v = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
        if not v <= vmax:
            vmax = v
    return vmax


# ---------------------------------------------------------------- public API


def contact_pairs(
    pos, radius, alive=None, tol: float = DEFAULT_TOL
) -> tuple[np.ndarray, np.ndarray]:
    """Grain-grain contacts: pairs (i, j), i < j, both alive, gap |x_i - x_j| - R_i - R_j <= tol.

    pos: (n, 2) centres (d); radius: scalar or (n,) (d); alive: (n,) bool or None (all);
    tol: gap tolerance (d). Cell list of side 2 max R + tol, O(N). Returns two int64 arrays,
    sorted by (i, j).
    """
    pos, r, a = _as_state(pos, radius, alive)
    tol = _nonnegative("tol", tol)
    pi, pj = _contact_pairs(pos, r, a, tol)
    o = np.lexsort((pj, pi))
    return pi[o], pj[o]


def wall_contacts(
    pos,
    radius,
    alive=None,
    D: float = 4.0,
    wall_angle_deg: float = 60.0,
    wall_height: float = 40.0,
    tol: float = DEFAULT_TOL,
    supports=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Which live grains touch the left and the right funnel wall (or ``supports``).

    Grain i touches a wall when dist(x_i, segment) - R_i <= tol, the segment running from
    (-D/2, 0) (left) or (+D/2, 0) (right) outwards at wall_angle_deg to the horizontal up to
    y = wall_height, end points included; ``supports`` (2, 4), if given, are the two walls
    instead (a flat-bottomed silo's floor on each side: dem.walls.Silo.supports). Units of d.
    Returns (touch_left, touch_right), bool (n,).
    """
    pos, r, a = _as_state(pos, radius, alive)
    walls = _walls(D, wall_angle_deg, wall_height, supports)
    return _wall_touch(pos, r, a, walls, _nonnegative("tol", tol))


def find_spanning_arch(
    pos,
    radius,
    alive=None,
    D: float = 4.0,
    wall_angle_deg: float = 60.0,
    wall_height: float = 40.0,
    tol: float = DEFAULT_TOL,
    max_height: float | None = None,
    supports=None,
) -> np.ndarray:
    """The blocking arch at the outlet: grain indices (int64), from the left wall to the right.

    A chain of live grains in contact (gap <= tol, d) from a grain touching the left wall to a
    grain touching the right wall (one grain touching both when it blocks alone, e.g. D < 1).
    Of all spanning chains, the lowest: the exit-side boundary of the contact graph, traced
    from the lowest left-wall grain of a cluster that touches both walls (see the module doc).
    It must block the orifice: no other live grain may have its centre below the polyline
    (left wall contact, the chain's centres, right wall contact), so a network spanning the
    funnel above grains still on their way out is not returned. Grains above max_height (d)
    are ignored. ``supports`` (2, 4): the two walls the arch rests on instead of the funnel's
    (a flat-bottomed silo's floor beside the orifice, each segment from its orifice end; the
    walk then starts at the left floor grain nearest the orifice). Returns an empty array when
    there is no blocking arch.
    """
    pos, r, a = _as_state(pos, radius, alive)
    walls = _walls(D, wall_angle_deg, wall_height, supports)
    tol = _nonnegative("tol", tol)
    if max_height is None:
        mh = np.inf
    else:
        mh = float(max_height)
        if math.isnan(mh):
            raise ValueError(f"max_height must be a number or None, got {max_height!r}")
    return _spanning_arch(pos, r, a, walls, tol, mh)


def arch_is_stable(vel, arch, max_speed: float = DEFAULT_MAX_SPEED) -> bool:
    """True when the arch is non-empty and every arch grain moves slower than max_speed.

    vel: (n, 2) velocities (sqrt(g d)); arch: int64 indices; max_speed in sqrt(g d)
    (default 0.05: twenty times below the outlet flow speed ~ sqrt(g D)).
    """
    vel = np.ascontiguousarray(vel, dtype=np.float64)
    if vel.ndim != 2 or vel.shape[1] != 2:
        raise ValueError(f"vel must be an (n, 2) array, got shape {vel.shape}")
    idx = _as_indices(arch, vel.shape[0])
    ms = _positive("max_speed", max_speed)
    if idx.size == 0:
        return False
    return bool(_max_speed(vel, idx) < ms)


def same_arch(a, b) -> bool:
    """True when a and b are non-empty and hold the same set of grains ("still present")."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    if a.size == 0 or b.size == 0:
        return False
    return bool(np.array_equal(np.unique(a), np.unique(b)))


def _as_indices(arch, n: int) -> np.ndarray:
    idx = np.ascontiguousarray(arch, dtype=np.int64)
    if idx.ndim != 1:
        raise ValueError(f"arch must be a 1-D index array, got shape {idx.shape}")
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"arch indices must lie in [0, {n}), got {idx.min()}..{idx.max()}")
    return idx


def classify_window(
    pos_start,
    pos_end,
    vel_end,
    radius,
    alive,
    n_crossed: int,
    n_inside: int,
    D: float,
    wall_angle_deg: float = 60.0,
    wall_height: float = 40.0,
    tol: float = DEFAULT_TOL,
    max_speed: float = DEFAULT_MAX_SPEED,
    max_height: float | None = None,
    supports=None,
) -> tuple[bool, np.ndarray]:
    """Jam test of one window (5 tau in the reference protocol): returns (jammed, arch).

    Jammed when grains remain (n_inside > 0), none crossed the orifice during the window
    (n_crossed == 0), a blocking arch spans the outlet at the window's end (find_spanning_arch
    on pos_end), the same grains form it at the window's start (pos_start, same alive mask:
    grains alive at the end), and they are at rest (arch_is_stable on vel_end). arch is the end
    arch (int64, left to right), empty when not jammed. Units: d, sqrt(g d). ``supports``: as
    :func:`find_spanning_arch` (a flat-bottomed silo).
    """
    n_crossed = int(n_crossed)
    n_inside = int(n_inside)
    if n_crossed < 0:
        raise ValueError(f"n_crossed must be a non-negative integer, got {n_crossed}")
    if n_inside < 0:
        raise ValueError(f"n_inside must be a non-negative integer, got {n_inside}")
    pos_end, r, a = _as_state(pos_end, radius, alive)
    pos_start, _, _ = _as_state(pos_start, r, a)
    if pos_start.shape != pos_end.shape:
        raise ValueError(f"pos_start must have shape {pos_end.shape}, got {pos_start.shape}")
    vel_end = np.ascontiguousarray(vel_end, dtype=np.float64)
    if vel_end.shape != pos_end.shape:
        raise ValueError(f"vel_end must have shape {pos_end.shape}, got {vel_end.shape}")
    kw = dict(D=D, wall_angle_deg=wall_angle_deg, wall_height=wall_height, tol=tol)
    kw["max_height"] = max_height
    kw["supports"] = supports
    if n_inside == 0 or n_crossed > 0:
        _walls(D, wall_angle_deg, wall_height, supports)
        return False, _EMPTY.copy()
    arch = find_spanning_arch(pos_end, r, a, **kw)
    if arch.size == 0:
        return False, arch
    if not arch_is_stable(vel_end, arch, max_speed):
        return False, _EMPTY.copy()
    if not same_arch(find_spanning_arch(pos_start, r, a, **kw), arch):
        return False, _EMPTY.copy()
    return True, arch
