"""Arch detection on a CA lattice state.

The cavity under an arch is the set of empty sites from which a grain could fall, by lattice
moves (lower-left, lower-right) through empty sites only, into the exit row: it is found by a
flood fill upward from the open exit cells, each empty site admitting its upper-left and
upper-right neighbours. The *frontier* grains are the grains directly above the cavity (a lower
neighbour in the cavity): they are the grains that would fall next.

A blocking arch exists when the cavity is capped: it stays below the highest grain, so every
grain still in the silo sits above the frontier. The cavity is then bounded by the two walls and
the frontier, which is a chain of grains from wall to wall (on the triangular lattice a set of
empty sites is enclosed only by a 6-connected chain of occupied sites); that chain is the arch.
If the cavity reaches above every grain there is a free path past the grains (a broken arch, a
grain stuck alone on a wall) and no arch.

During flow the frontier grains are in motion, so an arch is meaningful only once the orifice
has been quiet for a while: :mod:`ca.run` calls this after ``jam_window`` steps without a grain
leaving.
"""

from __future__ import annotations

import numpy as np

from clog._jit import jit
from clog.ca.lattice import EMPTY, GRAIN, Geometry

_CAVITY = np.uint8(4)
_FRONT = np.uint8(5)


@jit
def arch_sites(lat, n_rows, n_cols, stack, out):
    """Flood-fill the cavity of the flat lattice ``lat``; write the arch's flat indices into
    ``out`` and return their count, or 0 when no arch caps the cavity. ``stack`` needs
    n_rows * n_cols entries. ``lat`` is restored before returning."""
    top = 0
    for k in range(n_cols):
        if lat[k] == EMPTY:
            lat[k] = _CAVITY
            stack[top] = k
            top += 1
    n_cav = top
    n_front = 0
    cav_row = 0
    head = 0
    while head < top:
        c = stack[head]
        head += 1
        r = c // n_cols
        if r > cav_row:
            cav_row = r
        if r + 1 >= n_rows:
            continue
        for u in (c + n_cols - 1, c + n_cols + 1):
            v = lat[u]
            if v == EMPTY:
                lat[u] = _CAVITY
                stack[top] = u
                top += 1
            elif v == GRAIN:
                lat[u] = _FRONT
                out[n_front] = u
                n_front += 1
    n_cav = top
    for q in range(n_cav):
        lat[stack[q]] = EMPTY
    for q in range(n_front):
        lat[out[q]] = GRAIN
    if n_front == 0:
        return 0
    grain_row = 0
    for c in range(lat.size - 1, -1, -1):
        if lat[c] == GRAIN:
            grain_row = c // n_cols
            break
    if cav_row >= grain_row:
        return 0
    return n_front


def find_arch(lattice: np.ndarray, geometry: Geometry) -> np.ndarray | None:
    """The grains of the blocking arch spanning the orifice, as a (k, 2) int array of
    (row, column) lattice sites sorted by column, or None when no arch blocks the orifice.

    ``lattice`` is a (n_rows, n_cols) uint8 state (row 0 the exit row, see :mod:`ca.lattice`)
    with the orifice open; ``geometry`` its :class:`ca.lattice.Geometry`.
    """
    lattice = np.asarray(lattice)
    if lattice.ndim != 2 or lattice.shape != (geometry.n_rows, geometry.n_cols):
        raise ValueError(
            f"lattice must have shape {(geometry.n_rows, geometry.n_cols)}, got {lattice.shape}"
        )
    if lattice.dtype != np.uint8:
        raise ValueError(f"lattice must be uint8, got {lattice.dtype}")
    flat = np.ascontiguousarray(lattice).ravel().copy()
    stack = np.empty(flat.size, dtype=np.int64)
    out = np.empty(flat.size, dtype=np.int64)
    k = arch_sites(flat, geometry.n_rows, geometry.n_cols, stack, out)
    if k == 0:
        return None
    rows, cols = np.divmod(out[:k], geometry.n_cols)
    order = np.lexsort((rows, cols))
    return np.stack([rows[order], cols[order]], axis=1).astype(np.int64)
