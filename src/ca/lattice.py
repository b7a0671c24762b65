"""Silo geometry on a triangular lattice for a real-valued orifice width D.

Lattice. Sites of a triangular lattice with spacing d (one grain per site), stored in a
"doubled-column" array ``lat[r, k]``: site (r, k) exists where ``k + r + k0 + 1`` is even, its
centre is at ``x = (k - kc) / 2``, ``y = (r - 1) * sqrt(3) / 2`` [d]. With this storage every site
has the same neighbour offsets: left (r, k-2), right (r, k+2), lower-left (r-1, k-1),
lower-right (r-1, k+1), so kernels need no row-parity branch (flat index: -2, +2, -K-1, -K+1).

Rows. r = 0 is the exit row below the orifice (a grain that enters it has left the silo);
r = 1 is the orifice row (grain centres at y = 0); r >= 2 rise up the funnel.

Walls. The lattice directions are 0, 60 and 120 degrees, so the reference scene's walls (60
degrees to the horizontal) are lattice lines: row r holds n0 + r - 1 sites and its outermost
sites touch the walls; the funnel widens by one site (two half-sites, one per side) per row, as
the continuum funnel widens by 2 * (sqrt(3)/2) / tan(60 deg) = 1 d per row height.

Sub-site resolution of D (random registry). The continuum orifice of width D is laid on the
lattice at a uniformly random horizontal offset: the lattice is a coarse-graining with no
preferred registry to the walls. The orifice row then holds n0 sites with
P(n0 = floor(D) + 1) = frac(D), P(n0 = floor(D)) = 1 - frac(D), so E[n0] = D exactly, and every
row above holds n0 + r - 1 sites, E = D + (row height) * 2 / tan(60 deg). Any observable, P_jam
included, is therefore a continuous (piecewise-linear between integers) function of D.
For D < 1 the orifice is narrower than a grain: it has one site, and a grain in it is wedged
between the wall ends and cannot pass (it holds with probability 1, see :mod:`ca.rules`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from clog._jit import jit
from clog.ca.params import WALL_HEIGHT, CAParams
from clog.rng import next_u64

EMPTY = np.uint8(0)
GRAIN = np.uint8(1)
WALL = np.uint8(2)
VOID = np.uint8(3)  # array cell that is not a lattice site (wrong parity); never touched

ROW_HEIGHT = math.sqrt(3.0) / 2.0


def orifice_sites(D: float) -> tuple[int, int, float]:
    """(n_lo, n_hi, P(n_hi)): the two possible orifice site counts for width D and the
    probability of the larger (random registry, see the module docstring)."""
    if D < 1.0:
        return 1, 1, 0.0
    n_lo = math.floor(D)
    return n_lo, n_lo + 1, D - n_lo


@dataclass(frozen=True)
class Geometry:
    """Shape of one realization's lattice.

    n0: sites in the orifice row; n_rows, n_cols: array shape (rows include the exit row 0);
    k0: column of the leftmost orifice site; D: nominal orifice width [d].
    """

    n0: int
    n_rows: int
    n_cols: int
    k0: int
    D: float

    @property
    def kc(self) -> float:
        """Column of the funnel axis (x = 0)."""
        return self.k0 + self.n0 - 1.0

    def is_site(self, r, k):
        return (np.asarray(r) + np.asarray(k) + self.k0 + 1) % 2 == 0

    def row_sites(self, r: int) -> np.ndarray:
        """Columns of the funnel sites of row r >= 1 (left to right)."""
        k_left = self.k0 - (r - 1)
        return k_left + 2 * np.arange(self.n0 + r - 1)

    def xy(self, r, k) -> tuple[np.ndarray, np.ndarray]:
        """Centres [d] of the sites (r, k)."""
        r, k = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(k, dtype=float))
        return (k - self.kc) / 2.0, (r - 1.0) * ROW_HEIGHT

    def wall_lines(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Continuum walls of this lattice funnel (orifice n0 wide at y = 0, 60 degrees), as
        ((x, y) of the left wall, (x, y) of the right wall) from y = 0 to the top row."""
        y = np.array([0.0, (self.n_rows - 1.5) * ROW_HEIGHT])
        x = self.n0 / 2.0 + y / math.tan(math.radians(60.0))
        return (-x, y), (x, y)


def funnel_rows(n_grains: int, fill_fraction: float, n_lo: int) -> int:
    """Funnel rows (above and including the orifice row) needed to hold the initial fill:
    capacity sum_{p < P} (n_lo + p) >= N / fill_fraction + 4 sqrt(N) + one spare row."""
    need = n_grains / fill_fraction + 4.0 * math.sqrt(n_grains)
    p = 1
    while p * n_lo + p * (p - 1) / 2 < need + n_lo + p:
        p += 1
    return p + 1


def geometry_for(params: CAParams, n0: int | None = None) -> Geometry:
    """Array shape shared by both registries of ``params.D`` (sized for the larger n0)."""
    n_lo, n_hi, _ = orifice_sites(params.D)
    rows = funnel_rows(params.n_grains, params.fill_fraction, n_lo)
    if (rows - 1) * ROW_HEIGHT > WALL_HEIGHT:
        raise ValueError(
            f"n_grains must fit in the funnel (walls {WALL_HEIGHT:g} d high), got {params.n_grains}"
        )
    n_rows = rows + 1
    k0 = n_rows
    n_cols = 2 * n_rows + 2 * n_hi - 1
    return Geometry(n0=n_hi if n0 is None else n0, n_rows=n_rows, n_cols=n_cols, k0=k0, D=params.D)


@jit
def funnel_row_sites(n_rows, k0, n0, kl, m):
    """The funnel's rows: row r >= 1 holds ``m[r] = n0 + r - 1`` sites from column
    ``kl[r] = k0 - (r - 1)`` (60 degree walls); row 0 (the exit row) has none."""
    kl[0] = k0
    m[0] = 0
    for r in range(1, n_rows):
        kl[r] = k0 - (r - 1)
        m[r] = n0 + r - 1


@jit
def build_rows(lat, n_rows, n_cols, k0, n0, kl, m, closed):
    """Write an empty silo of rows (``kl[r]``, ``m[r]``: first column and site count of row r)
    into the flat uint8 array ``lat``: walls everywhere, VOID on the wrong parity, EMPTY on the
    silo's sites; the n0 + 1 exit cells under the orifice EMPTY when open, WALL when ``closed``."""
    for r in range(n_rows):
        for k in range(n_cols):
            lat[r * n_cols + k] = WALL if (k + r + k0 + 1) % 2 == 0 else VOID
    for r in range(1, n_rows):
        for q in range(m[r]):
            lat[r * n_cols + kl[r] + 2 * q] = EMPTY
    set_exit(lat, n_cols, k0, n0, closed)


@jit
def build_lattice(lat, n_rows, n_cols, k0, n0, closed):
    """Write the empty funnel into the flat uint8 array ``lat`` (n_rows * n_cols).

    Walls everywhere, VOID on the wrong parity, EMPTY on the funnel sites; the exit cells under
    the orifice are EMPTY when open and WALL when ``closed`` (the shutter).
    """
    kl = np.empty(n_rows, np.int64)
    m = np.empty(n_rows, np.int64)
    funnel_row_sites(n_rows, k0, n0, kl, m)
    build_rows(lat, n_rows, n_cols, k0, n0, kl, m, closed)


@jit
def set_exit(lat, n_cols, k0, n0, closed):
    """Open (EMPTY) or close (WALL) the n0 + 1 exit cells below the orifice row."""
    for m in range(n0 + 1):
        lat[k0 - 1 + 2 * m] = WALL if closed else EMPTY


@jit
def fill_rows(lat, n_rows, n_cols, kl, m, n_grains, phi_thr, s, pos, buf):
    """Random initial fill of a silo of rows (``kl``, ``m`` as in :func:`build_rows`): rows
    bottom up, each row's sites in a random order (inside-out Fisher-Yates, so no left/right
    bias), each occupied when a 31-bit uniform < ``phi_thr`` (fill fraction * 2**31), until
    ``n_grains`` are placed; any shortfall is then filled into the lowest empty sites. Writes
    grain flat indices into ``pos``; returns the count placed. One xoshiro draw per visited
    site: high 32 bits pick the position, low 31 bits the coin.
    """
    placed = 0
    for r in range(1, n_rows):
        if placed == n_grains:
            break
        k_left = kl[r]
        mr = m[r]
        for q in range(mr):
            buf[q] = r * n_cols + k_left + 2 * q
        for i in range(mr - 1, -1, -1):
            if placed == n_grains:
                break
            x = next_u64(s)
            j = np.int64(((x >> np.uint64(32)) * np.uint64(i + 1)) >> np.uint64(32))
            t = buf[i]
            buf[i] = buf[j]
            buf[j] = t
            if np.int64((x & np.uint64(0xFFFFFFFF)) >> np.uint64(1)) < phi_thr:
                lat[buf[i]] = GRAIN
                pos[placed] = buf[i]
                placed += 1
    for r in range(1, n_rows):
        for q in range(m[r]):
            if placed == n_grains:
                return placed
            c = r * n_cols + kl[r] + 2 * q
            if lat[c] == EMPTY:
                lat[c] = GRAIN
                pos[placed] = c
                placed += 1
    return placed


@jit
def fill_lattice(lat, n_rows, n_cols, k0, n0, n_grains, phi_thr, s, pos, buf):
    """:func:`fill_rows` of the funnel (:func:`funnel_row_sites`)."""
    kl = np.empty(n_rows, np.int64)
    m = np.empty(n_rows, np.int64)
    funnel_row_sites(n_rows, k0, n0, kl, m)
    return fill_rows(lat, n_rows, n_cols, kl, m, n_grains, phi_thr, s, pos, buf)
