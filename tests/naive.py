"""Slow, obviously correct references for the CA (pure Python on a 2D NumPy lattice), and for
the DEM's uniform Brownian forces.

Everything here is written from the rules as stated in docs/ca.md and ca.rules, on (row, column)
coordinates, with a pure-Python xoshiro256** (Python integers), so that the compiled kernels can
be checked bit for bit: same draws, same order, same lattice.
"""

from __future__ import annotations

import math

import numpy as np

EMPTY, GRAIN, WALL, VOID = 0, 1, 2, 3
_M = (1 << 64) - 1


class Xoshiro:
    """xoshiro256** (Blackman & Vigna 2021) on Python integers."""

    def __init__(self, state):
        self.s = [int(v) for v in state]

    def next(self) -> int:
        s = self.s
        result = _rotl((s[1] * 5) & _M, 7) * 9 & _M
        t = (s[1] << 17) & _M
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = _rotl(s[3], 45)
        return result

    def uniform(self) -> float:
        return (self.next() >> 11) * (1.0 / 9007199254740992.0)

    def state(self) -> np.ndarray:
        return np.array(self.s, dtype=np.uint64)


def _rotl(x: int, k: int) -> int:
    return ((x << k) | (x >> (64 - k))) & _M


def uniform_impulses(state, alive, amp: float, n_calls: int) -> np.ndarray:
    """The DEM's uniform Brownian forces, written from their definition (docs/dem.md, "Noise
    laws"): per call and alive grain, one 64-bit draw; x from its low 32 bits, y from its high
    32 bits, each read as a signed integer k, force amp (k + 1/2) sqrt(12 / (2^64 - 1)).
    Returns (n_calls, 2, n); ``state`` (uint64[4]) is advanced in place."""
    rng = Xoshiro(state)
    scale = amp * math.sqrt(12.0 / (2.0**64 - 1.0))
    out = np.zeros((n_calls, 2, len(alive)))
    for c in range(n_calls):
        for i, a in enumerate(alive):
            if a:
                r = rng.next()
                for comp, word in enumerate((r & 0xFFFFFFFF, r >> 32)):
                    k = word - (1 << 32) if word >= 1 << 31 else word
                    out[c, comp, i] = scale * (k + 0.5)
    state[:] = rng.state()
    return out


def funnel_lattice(n_rows: int, n_cols: int, k0: int, n0: int, closed: bool) -> np.ndarray:
    """The empty funnel from its continuum description: a site (r, k) (parity k + r + k0 + 1
    even) at x = (k - kc) / 2 with kc = k0 + n0 - 1 is in the funnel if r >= 1 and
    |x| <= (n0 + r - 2) / 2 (row r holds n0 + r - 1 sites, widening by half a site per side per
    row: walls at 60 degrees); the exit cells (r = 0) under the orifice are |x| <= n0 / 2."""
    lat = np.full((n_rows, n_cols), VOID, dtype=np.uint8)
    kc = k0 + n0 - 1
    for r in range(n_rows):
        for k in range(n_cols):
            if (k + r + k0 + 1) % 2:
                continue
            x = (k - kc) / 2
            if r >= 1:
                lat[r, k] = EMPTY if abs(x) <= (n0 + r - 2) / 2 else WALL
            else:
                lat[r, k] = (WALL if closed else EMPTY) if abs(x) <= n0 / 2 else WALL
    return lat


def fill(lat: np.ndarray, k0: int, n0: int, n_grains: int, phi_thr: int, rng: Xoshiro):
    """Bottom-up random fill (see ca.lattice.fill_lattice); returns the grain list [(r, k)]."""
    pos = []
    n_rows = lat.shape[0]
    for r in range(1, n_rows):
        if len(pos) == n_grains:
            break
        sites = [(r, k0 - (r - 1) + 2 * q) for q in range(n0 + r - 1)]
        for i in range(len(sites) - 1, -1, -1):
            if len(pos) == n_grains:
                break
            x = rng.next()
            j = ((x >> 32) * (i + 1)) >> 32
            sites[i], sites[j] = sites[j], sites[i]
            if ((x & 0xFFFFFFFF) >> 1) < phi_thr:
                lat[sites[i]] = GRAIN
                pos.append(sites[i])
    for r in range(1, n_rows):
        for q in range(n0 + r - 1):
            if len(pos) == n_grains:
                return pos
            site = (r, k0 - (r - 1) + 2 * q)
            if lat[site] == EMPTY:
                lat[site] = GRAIN
                pos.append(site)
    return pos


def step(lat, pos, held, rng: Xoshiro, thr_row, thr_wall=None):
    """One random-sequential step (the rules of ca.rules, written out). ``held`` is a 2D array of
    per-site flags like ``lat``; a grain wedged against a wall holds below ``thr_wall`` (default:
    ``thr_row``). Mutates lat, pos, held; returns (exits, moves)."""
    exits = moves = 0
    for i in range(len(pos) - 1, -1, -1):
        x = rng.next()
        j = ((x >> 32) * (i + 1)) >> 32
        pos[i], pos[j] = pos[j], pos[i]
        r, k = site = pos[i]
        lower_left, lower_right = (r - 1, k - 1), (r - 1, k + 1)
        left, right = (r, k - 2), (r, k + 2)
        free_ll = lat[lower_left] == EMPTY
        free_lr = lat[lower_right] == EMPTY
        if not free_ll and not free_lr:
            held[site] = 0
            # surface roll: L (R) empty and its own lower-left (lower-right) site empty
            roll_l = lat[left] == EMPTY and lat[r - 1, k - 3] == EMPTY
            roll_r = lat[right] == EMPTY and lat[r - 1, k + 3] == EMPTY
            if not roll_l and not roll_r:
                continue
            if roll_l and roll_r:
                dest = left if x & 1 == 0 else right
            else:
                dest = left if roll_l else right
            held[left] = held[right] = 0
            lat[site] = EMPTY
            lat[dest] = GRAIN
            pos[i] = dest
            moves += 1
            continue
        if free_ll and free_lr:
            wedged = lat[left] != EMPTY and lat[right] != EMPTY
        elif free_lr:
            wedged = lat[lower_left] == WALL and lat[right] != EMPTY
        else:
            wedged = lat[lower_right] == WALL and lat[left] != EMPTY
        if wedged:
            if held[site]:
                continue
            on_wall = not (free_ll and free_lr) or WALL in (lat[left], lat[right])
            thr = thr_wall if (on_wall and thr_wall is not None) else thr_row
            if ((x & 0xFFFFFFFF) >> 1) < thr[r]:
                held[site] = 1
                continue
        if free_ll and free_lr:
            dest = lower_left if x & 1 == 0 else lower_right
        else:
            dest = lower_left if free_ll else lower_right
        held[site] = held[left] = held[right] = 0
        lat[site] = EMPTY
        moves += 1
        if dest[0] == 0:
            exits += 1
            pos[i] = pos[-1]
            pos.pop()
        else:
            lat[dest] = GRAIN
            pos[i] = dest
    return exits, moves


def arch(lat: np.ndarray):
    """Arch grains by the definition in ca.arch (cavity flood fill), as a sorted list of
    (row, col), or None."""
    n_rows, n_cols = lat.shape
    cavity = {(0, k) for k in range(n_cols) if lat[0, k] == EMPTY}
    todo = list(cavity)
    front = set()
    while todo:
        r, k = todo.pop()
        if r + 1 >= n_rows:
            continue
        for u in ((r + 1, k - 1), (r + 1, k + 1)):
            if lat[u] == EMPTY and u not in cavity:
                cavity.add(u)
                todo.append(u)
            elif lat[u] == GRAIN:
                front.add(u)
    grains = np.argwhere(lat == GRAIN)
    if not front or max(r for r, _ in cavity) >= grains[:, 0].max():
        return None
    return sorted(front, key=lambda s: (s[1], s[0]))


def realize(args: tuple, state, record_steps: bool = False):
    """A whole realization (fill, settle closed, open, discharge, jam test) from kernel_args
    ``args`` (see ca.run.kernel_args); returns (outcome, n_out, steps, remaining, arch_size,
    grain_updates, n0, final lattice, last_exit)."""
    (n_lo, frac, n_rows, n_cols, k0, n_grains, phi_thr, thr_row, window, max_steps,
     settle_steps) = args  # fmt: skip
    rng = Xoshiro(state)
    n0 = n_lo + 1 if rng.uniform() < frac else n_lo
    lat = funnel_lattice(n_rows, n_cols, k0, n0, closed=True)
    pos = fill(lat, k0, n0, n_grains, phi_thr, rng)
    held = np.zeros(lat.shape, dtype=np.uint8)
    work = 0
    for _ in range(settle_steps):
        work += len(pos)
        _, moves = step(lat, pos, held, rng, thr_row)
        if moves == 0:
            break
    open_lat = funnel_lattice(n_rows, n_cols, k0, n0, closed=False)
    lat[0] = open_lat[0]
    outcome, arch_size, t, last_exit = 2, 0, 0, 0
    while t < max_steps:
        work += len(pos)
        exits, moves = step(lat, pos, held, rng, thr_row)
        t += 1
        if exits:
            last_exit = t
        if not pos:
            outcome = 1
            break
        quiet = t - last_exit
        if moves == 0 or (quiet > 0 and quiet % window == 0):
            a = arch(lat)
            if a is not None:
                outcome, arch_size = 0, len(a)
                if quiet % window:
                    t += window - quiet % window
                break
            if moves == 0:
                t = max_steps
                break
    return outcome, n_grains - len(pos), t, len(pos), arch_size, work, n0, lat, last_exit


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval (Wilson 1927) for k successes in n trials, 95% by default."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def flow(lat, pos, held, rng: Xoshiro, thr_row, thr_wall, top, kl_top, m_top, sig_thr, tap_thr,
         gap, max_steps, max_arrests):  # fmt: skip
    """The recirculating discharge of ca.flow (from an opened, settled silo), written out: each
    step :func:`step`, then each exit's grain back on a random empty site of row ``top``
    (at most 2 m_top tries a step), agitation and taps releasing held grains (31-bit uniforms
    below the thresholds); a step that moved nothing, with no agitation and no grain waiting,
    jumps to the next tap (nothing can change before it). Returns (exit steps, tap steps, end
    step, arrests)."""
    exits, taps = [], []
    t, last, anyx, arrests, owed = 0, 0, False, 0, 0

    def release(thr):
        for site in pos:
            if held[site] and ((rng.next() & 0xFFFFFFFF) >> 1) < thr:
                held[site] = 0

    while t < max_steps:
        ex, moves = step(lat, pos, held, rng, thr_row, thr_wall)
        t += 1
        if ex:
            exits += [t] * ex
            if anyx and t - last > gap:
                arrests += 1
            anyx, last = True, t
            owed += ex
            if arrests >= max_arrests:
                break
        tries = 0
        while owed and tries < 2 * m_top:
            q = ((rng.next() >> 32) * m_top) >> 32
            site = (top, kl_top + 2 * q)
            tries += 1
            if lat[site] == EMPTY:
                lat[site] = GRAIN
                pos.append(site)
                owed -= 1
        if sig_thr > 0:
            release(sig_thr)
        quiet = t - last
        if tap_thr > 0 and quiet > gap and moves == 0 and sig_thr == 0 and owed == 0:
            while (quiet - 1) % gap and t < max_steps:
                t += 1
                quiet += 1
        if tap_thr > 0 and quiet > gap and (quiet - 1) % gap == 0:
            taps.append(t)
            release(tap_thr)
    return exits, taps, t, arrests


def isotonic_decreasing(p, w):
    """The non-increasing least-squares fit by brute force: the weighted mean of each block of
    the partition that the minimum-maximum formula gives, y_i = min over a <= i of max over
    b >= i of the mean of p[a..b] (Robertson, Wright & Dykstra 1988, thm 1.4.4, for the
    decreasing order)."""
    p, w = np.asarray(p, float), np.asarray(w, float)
    n = p.size
    out = np.empty(n)
    for i in range(n):
        best = np.inf
        for a in range(i + 1):
            worst = -np.inf
            for b in range(i, n):
                m = np.sum(p[a : b + 1] * w[a : b + 1]) / np.sum(w[a : b + 1])
                worst = max(worst, m)
            best = min(best, worst)
        out[i] = best
    return out
