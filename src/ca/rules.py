"""The CA update: gravity moves, friction-like holding of wedged grains, surface rolls.

One step is a random-sequential sweep over the compact list of grains in the silo: grains are
visited in a uniformly random order (an inside-out Fisher-Yates shuffle of the grain list done
while visiting), so the update order has no left/right or top/bottom preference. A visited grain
at site s, with lower-left a, lower-right b, left neighbour L and right neighbour R:

1. Gravity. If neither a nor b is empty, the grain rests (on grains or the wall) and stays,
   unless it rolls (rule 4). Otherwise it may move to an empty lower site; if both are empty it
   picks one with a fair coin. A grain that moves into the exit row (below the orifice) leaves
   the silo.
2. Wedging. A grain that could move is *wedged* when it is pressed between supports on both sides
   so that it can stand without anything under it:
     - both a and b empty, and L and R both occupied (grain or wall): it hangs between its
       lateral neighbours (the keystone of an arch);
     - only b empty, a is the wall, and R occupied: it is jammed between the inclined wall and the
       neighbour on the side it would move to (mirror: only a empty, b the wall, L occupied).
   A grain that rests on a single lower contact (a grain or the wall) with nothing pressing from
   the other side is not wedged: the contact is inclined 60 degrees, steeper than the friction
   angle arctan(mu) < 60 degrees for every mu <= tan 60 = 1.73, so it slides or rolls on.
3. Holding. A wedged grain in row r holds its place with probability ``p_hold(mu) g(S_r)``
   (:func:`ca.params.row_hold_probabilities`: the friction law times the span factor of the row's
   continuum width S_r; g = 1 unless the span limit is on); a grain wedged against a wall (one
   of its supports is a wall) with the law at the wall's friction, its own threshold row
   (``thr_wall``; the screen's walls have the grains' mu, so there it is ``thr_row``). The
   draw is made once per wedged
   configuration: a grain that holds sets a ``held`` flag on its site and stays, without new
   draws, for as long as the configuration lasts. The flag clears at once when a lateral
   neighbour (left or right) leaves its site, since the wedge has lost a support, and when the
   grain is visited resting on a grain below; a later wedging draws afresh. A held keystone row
   is therefore permanent, as a real arch is, while a grain that slips out of a row releases its
   neighbours, so a row becomes an arch only if all its grains hold together.
   A grain wedged in the orifice row of a sub-grain orifice (D < 1) always holds.
4. Surface roll. A resting grain (a and b occupied) whose left neighbour L is empty and whose
   L has an empty lower-left site (the site left of a) stands on the edge of a step of a
   60 degree slope: it rolls over a into L (mirror: over b into R when R and the site right of b
   are empty); if both sides are free, a fair coin picks the side. From L it falls on by gravity.
   Why: on a free surface of slope theta a grain sits in a pocket of two supporting grains
   tilted by about theta (the lattice keeps every pocket horizontal, but the surface slope is
   what the unresolved disorder tilts them to). A disc in a pocket of two touching equal discs
   tilted by theta has its centre above the downhill contact, and no static equilibrium, once
   theta > 30 degrees; it then rolls over the downhill grain. Rolling over a contact involves no
   slip, so Coulomb friction does not resist it: the rule is the same for every mu and never
   holds. On the lattice the steepest surface step is 60 degrees (L empty over an empty site),
   the next one 30 degrees (L empty, the site below L occupied): rolling from the former and
   not from the latter makes 30 degrees the steepest stable surface (every row of a free slope
   overhangs the one below by 1.5 sites or more), within the 20-35 degrees of real
   cohesionless grains, instead of the lattice's 60 degrees. The roll is deterministic (like a
   non-wedged fall): a grain without a stable position moves, so a step that moves nothing
   still leaves a state that no later step changes. Rolls are not taken by grains that have an
   empty site below (those fall or are wedged), never enter walls (L and R must be empty), and
   move within a row, so grains leave only by falling.

Random draws. Each visit consumes exactly one xoshiro256** output x: the high 32 bits pick the
next grain (Lemire's multiply-shift), bit 0 is the left/right coin (of a fall or of a roll;
a visit does at most one), bits 1..31 the holding draw
(held when (x & 0xFFFFFFFF) >> 1 < p_hold * 2**31). The NumPy reference in tests/naive.py
consumes the same draws in the same order and must give the same lattice bit for bit.
"""

from __future__ import annotations

import numpy as np

from clog._jit import jit
from clog.ca.lattice import EMPTY, GRAIN, WALL
from clog.rng import xoshiro_step

HOLD_SCALE = 2**31


def hold_threshold(p: float) -> int:
    """Integer threshold on a 31-bit uniform giving probability p (p = 1 gives 2**31: always)."""
    return int(min(max(p, 0.0), 1.0) * HOLD_SCALE)


def row_thresholds(p_rows) -> np.ndarray:
    """int64 thresholds of :func:`hold_threshold` for an array of per-row probabilities."""
    return np.array([hold_threshold(float(p)) for p in p_rows], dtype=np.int64)


@jit
def sweep(lat, n_cols, pos, held, n, s, thr_row, thr_wall):
    """One random-sequential step over the grains ``pos[:n]`` (flat indices into ``lat``).

    ``held`` (uint8, one per lattice cell) carries the holding flags; ``s`` is the xoshiro
    state; ``thr_row[r]`` is the holding threshold of a wedged grain in lattice row r (row 1 is
    the orifice row; see :func:`ca.params.row_hold_probabilities`), ``thr_wall[r]`` that of a
    grain wedged against a wall (the same array unless the wall's friction differs). Grains
    that leave are removed from the list in place. Returns (n, exits, moves).
    """
    exits = 0
    moves = 0
    s0, s1, s2, s3 = s[0], s[1], s[2], s[3]  # in registers: the stores to lat may alias s
    u = np.uint64  # every index unsigned: no negative-index wraparound code
    i = n - 1
    while i >= 0:
        x, s0, s1, s2, s3 = xoshiro_step(s0, s1, s2, s3)
        j = ((x >> u(32)) * u(i + 1)) >> u(32)
        p = pos[j]
        pos[j] = pos[u(i)]
        pos[u(i)] = p
        i -= 1
        a = p - n_cols - 1
        b = a + 2
        fa = lat[u(a)] == EMPTY
        fb = lat[u(b)] == EMPTY
        if not (fa or fb):
            held[u(p)] = 0
            # surface roll: resting on a and b, on the edge of a step steeper than 30 degrees;
            # & and not `and`: four loads and one well-predicted branch (no roll) instead of
            # a branch on each first load (the same lattices, 9 % less time)
            fl = (lat[u(p - 2)] == EMPTY) & (lat[u(a - 2)] == EMPTY)
            fr = (lat[u(p + 2)] == EMPTY) & (lat[u(b + 2)] == EMPTY)
            if not (fl or fr):
                continue
            if fl and fr:
                dest = p - 2 if (x & u(1)) == u(0) else p + 2
            elif fl:
                dest = p - 2
            else:
                dest = p + 2
            held[u(p - 2)] = 0
            held[u(p + 2)] = 0
            lat[u(p)] = EMPTY
            lat[u(dest)] = GRAIN
            pos[u(i + 1)] = dest
            moves += 1
            continue
        if fa and fb:
            wedged = lat[u(p - 2)] != EMPTY and lat[u(p + 2)] != EMPTY
        elif fb:
            wedged = lat[u(a)] == WALL and lat[u(p + 2)] != EMPTY
        else:
            wedged = lat[u(b)] == WALL and lat[u(p - 2)] != EMPTY
        if wedged:
            if held[u(p)] != 0:
                continue
            on_wall = not (fa and fb) or lat[u(p - 2)] == WALL or lat[u(p + 2)] == WALL
            row = u(p) // u(n_cols)
            thr = thr_wall[row] if on_wall else thr_row[row]
            if np.int64((x & u(0xFFFFFFFF)) >> u(1)) < thr:
                held[u(p)] = 1
                continue
        if fa and fb:
            dest = a if (x & u(1)) == u(0) else b
        elif fa:
            dest = a
        else:
            dest = b
        held[u(p)] = 0
        held[u(p - 2)] = 0
        held[u(p + 2)] = 0
        lat[u(p)] = EMPTY
        moves += 1
        if dest < n_cols:
            exits += 1
            n -= 1
            pos[u(i + 1)] = pos[u(n)]
        else:
            lat[u(dest)] = GRAIN
            pos[u(i + 1)] = dest
    s[0], s[1], s[2], s[3] = s0, s1, s2, s3
    return n, exits, moves
