"""Velocity Verlet time integration, as an (init, step) pair on a :class:`System`.

    v(t + dt/2) = v(t) + (dt/2) F(t)/m - (dt/2) g e_y,      w(t + dt/2) = w(t) + (dt/2) T(t)/I
    x(t + dt)   = x(t) + dt v(t + dt/2)
    F(t + dt), T(t + dt) from x(t + dt); the shear advances with v(t + dt/2) (as LAMMPS
        nve/sphere), the dampers see the predicted v*(t + dt) = v(t + dt/2) + (dt/2) F(t)/m, so
        dissipation is second-order accurate (LAMMPS damps with v(t + dt/2): first order)
    v(t + dt)   = v(t + dt/2) + (dt/2) F(t + dt)/m - (dt/2) g e_y, and the same for w

Swope et al., J. Chem. Phys. 76, 637 (1982). The whole time loop runs inside one compiled call
(:func:`_advance`), specialised at compile time on the flags (friction, rotation, noise, poly,
lammps_damp): a scene without friction carries no tangential history, one with sigma = 0 draws
no random number.
Grains falling below ``y_exit`` are removed. A neighbour-list overflow returns to Python in the
middle of the step; :func:`step` grows the arrays and resumes the same step, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import types

from clog._jit import jit
from clog.dem.forces import OVERLAP, accumulate_forces, add_brownian_forces, add_uniform_forces
from clog.dem.neighbors import (
    CELL_OVERFLOW,
    NOT_FINITE,
    OK,
    OUTSIDE,
    OVER_TOP,
    PAIR_OVERFLOW,
    rebuild,
)
from clog.dem.scene import NOISE_LAWS, check_noise_law
from clog.dem.walls import wall_frames

N_WALLS_MAX = 6
"""Wall slots per grain in the wall-history arrays (a flat-bottomed silo: two floor segments,
two side walls, the shutter and the lid)."""

NOISE_OFF, NOISE_GAUSSIAN, NOISE_UNIFORM = 0, 1, 2
"""The kernel's ``noise`` flag: no Brownian force (sigma = 0), Gaussian or uniform impulses."""
NOISE_FLAGS = dict(zip(NOISE_LAWS, (NOISE_GAUSSIAN, NOISE_UNIFORM), strict=True))
"""Params.noise_law -> the kernel's noise flag (with sigma > 0)."""

# ctl: int64 control array shared between Python and the kernel
C_STEPS, C_NOUT, C_LASTEXIT, C_STATUS, C_MID, C_NEED, C_REBUILDS = 0, 1, 2, 3, 4, 5, 6
# counts: int64 array written by rebuild / forces
K_PAIRS, K_WALL, K_NEEDED, K_WHO = 0, 1, 2, 3

STATUS_TEXT = {
    NOT_FINITE: "a grain position became NaN or infinite",
    OUTSIDE: "a grain is outside the silo (through a wall, or back down after flying over one)",
    OVER_TOP: "a grain flew out of the silo (over a wall top or too high)",
    OVERLAP: "an overlap exceeded 10 % of a diameter",
}


@jit(inline="always")
def _kick_drift(gr, alive, h, dt, g, hs2, y_exit, rotation, poly, lammps_damp):
    """The first half kick and the drift of every grain (rows of gr as in :func:`_advance`),
    the dead ones' values kept by selects: no branch, so the loop is vectorised. Returns
    (need, gone): some grain moved more than skin / 2 since the list was built, some live grain
    is below y_exit (it is removed by the caller).

    Inlined into :func:`_advance` (Numba's ``inline="always"``; the flags are the caller's
    literals), as :func:`_kick` and ``forces.accumulate_forces``: the whole step is one
    compiled function (docs/dem.md, "How the step's loops are laid out").
    """
    n = gr.shape[1]
    invm0 = 1.0 / gr[9, 0]
    invi0 = 2.0 / (gr[9, 0] * gr[8, 0] * gr[8, 0])
    need = 0
    gone = 0
    for i in range(n):
        a = alive[i] != 0
        if poly:
            im = 1.0 / gr[9, i]
        else:
            im = invm0
        ax = h * gr[5, i] * im
        ay = h * (gr[6, i] * im - g)
        vxi = gr[2, i] + ax
        vyi = gr[3, i] + ay
        if lammps_damp:
            pxi = vxi
            pyi = vyi
        else:
            pxi = vxi + ax
            pyi = vyi + ay
        xi = gr[0, i] + dt * vxi
        yi = gr[1, i] + dt * vyi
        gr[2, i] = vxi if a else gr[2, i]
        gr[3, i] = vyi if a else gr[3, i]
        gr[12, i] = pxi if a else gr[12, i]
        gr[13, i] = pyi if a else gr[13, i]
        if rotation:
            if poly:
                ii = 2.0 * im / (gr[8, i] * gr[8, i])
            else:
                ii = invi0
            aw = h * gr[7, i] * ii
            wi = gr[4, i] + aw
            if lammps_damp:
                pwi = wi
            else:
                pwi = wi + aw
            gr[4, i] = wi if a else gr[4, i]
            gr[14, i] = pwi if a else gr[14, i]
        gr[0, i] = xi if a else gr[0, i]
        gr[1, i] = yi if a else gr[1, i]
        dx = xi - gr[10, i]
        dy = yi - gr[11, i]
        need |= a & (not (dx * dx + dy * dy <= hs2))
        gone |= a & (yi < y_exit)
    return need, gone


@jit(inline="always")
def _kick(gr, alive, h, g, rotation, poly):
    """The second half kick of every live grain (selects, vectorised as :func:`_kick_drift`;
    inlined as it is)."""
    n = gr.shape[1]
    invm0 = 1.0 / gr[9, 0]
    invi0 = 2.0 / (gr[9, 0] * gr[8, 0] * gr[8, 0])
    for i in range(n):
        a = alive[i] != 0
        if poly:
            im = 1.0 / gr[9, i]
        else:
            im = invm0
        vxi = gr[2, i] + h * gr[5, i] * im
        vyi = gr[3, i] + h * (gr[6, i] * im - g)
        gr[2, i] = vxi if a else gr[2, i]
        gr[3, i] = vyi if a else gr[3, i]
        if rotation:
            if poly:
                ii = 2.0 * im / (gr[8, i] * gr[8, i])
            else:
                ii = invi0
            wi = gr[4, i] + h * gr[7, i] * ii
            gr[4, i] = wi if a else gr[4, i]


@jit
def _advance(
    gr, alive, walls, wfr, n_walls, geo, par, rng, ctl, counts, obs,
    start, nbj, nbi, psx, nstart, nnbj, nnbi, nsx, head, nxt, wl_i, wl_w, wsx, own,
    n_steps, friction, rotation, noise, poly, lammps_damp,
):  # fmt: skip
    """Run n_steps velocity Verlet steps (0 steps: just build lists and forces, i.e. init).

    gr rows: x, y, vx, vy, w, fx, fy, tq, rad, mass, xref, yref, vxp, vyp, wp, tout (the
    step count, ctl[C_STEPS], just after each grain's last exit; written only at an exit).
    walls: rows (ax, ay, bx, by); wfr: their frames (:func:`dem.walls.wall_frames`).
    par: k_n, gamma_n, k_t, gamma_t, mu, g, dt, sigma, skin, rmax, y_exit, mu_wall.
    lammps_damp: the dampers see v(t + dt/2), as LAMMPS, instead of the predicted
    v(t + dt/2) + (dt/2) F(t)/m (a compile-time flag, like the others: the default code is
    untouched by it).
    Returns the number of completed steps; ctl[C_STATUS] is nonzero on overflow
    (ctl[C_MID] = 1: resume mid-step) or on a blow-up.
    """
    numba.literally(friction)
    numba.literally(rotation)
    numba.literally(noise)
    numba.literally(poly)
    numba.literally(lammps_damp)
    x = gr[0]
    y = gr[1]
    vx = gr[2]
    vy = gr[3]
    w = gr[4]
    fx = gr[5]
    fy = gr[6]
    tq = gr[7]
    rad = gr[8]
    mass = gr[9]
    xref = gr[10]
    yref = gr[11]
    vxp = gr[12]
    vyp = gr[13]
    wp = gr[14]
    tout = gr[15]
    g = par[5]
    dt = par[6]
    sigma = par[7]
    skin = par[8]
    rmax = par[9]
    y_exit = par[10]
    h = 0.5 * dt
    amp = sigma / math.sqrt(dt)
    hs2 = 0.25 * skin * skin
    n = x.size
    ctl[C_STATUS] = 0
    done = 0
    init = n_steps == 0
    dt_shear = dt  # init: F(0) sees the shear history as it is (LAMMPS setup)
    if init:
        dt_shear = 0.0
    while done < n_steps or init:
        if ctl[C_MID] == 0 and not init:
            need, gone = _kick_drift(gr, alive, h, dt, g, hs2, y_exit, rotation, poly, lammps_damp)
            if gone:
                for i in range(n):
                    if alive[i] and y[i] < y_exit:
                        alive[i] = 0
                        vx[i] = 0.0
                        vy[i] = 0.0
                        w[i] = 0.0
                        vxp[i] = 0.0
                        vyp[i] = 0.0
                        wp[i] = 0.0
                        ctl[C_NOUT] += 1
                        ctl[C_LASTEXIT] = ctl[C_STEPS] + 1
                        tout[i] = ctl[C_STEPS] + 1
                need = 1
            if need:
                ctl[C_NEED] = 1
        ctl[C_MID] = 0
        if ctl[C_NEED] != 0 or init:
            st = rebuild(
                x, y, rad, alive, skin, rmax, walls, n_walls, geo,
                start, nbj, nbi, psx, nstart, nnbj, nnbi, nsx, head, nxt, wl_i, wl_w,
                xref, yref, counts, friction,
            )  # fmt: skip
            if st != OK:
                ctl[C_STATUS] = st
                if st == PAIR_OVERFLOW or st == CELL_OVERFLOW:
                    ctl[C_MID] = 0 if init else 1
                return done
            ctl[C_NEED] = 0
            ctl[C_REBUILDS] += 1
        if init:
            for i in range(n):
                vxp[i] = vx[i]
                vyp[i] = vy[i]
                wp[i] = w[i]
        st = accumulate_forces(
            x, y, vx, vy, w, vxp, vyp, wp, fx, fy, tq, rad, mass, alive,
            nbi, nbj, psx, own, wl_i, wl_w, wsx, walls, wfr, par, dt_shear, counts, obs,
            friction, rotation, poly,
        )  # fmt: skip
        if noise == NOISE_GAUSSIAN:
            add_brownian_forces(fx, fy, alive, amp, rng)
        elif noise == NOISE_UNIFORM:
            add_uniform_forces(fx, fy, alive, amp, rng)
        if init:
            if st != 0:
                ctl[C_STATUS] = st
            return 0
        _kick(gr, alive, h, g, rotation, poly)
        done += 1
        ctl[C_STEPS] += 1
        if st != 0:
            ctl[C_STATUS] = st
            return done
    return done


@dataclass
class Params:
    """Contact and integration parameters (units d, m, g, tau); mu_wall: the grain-wall
    friction (None: mu). damper_predict: the dampers see the predicted v(t + dt/2) +
    (dt/2) F(t)/m (second order, the default); False: v(t + dt/2), as LAMMPS (first order;
    kept to measure the difference, docs/dem.md "Against LAMMPS"). noise_law: the Brownian
    impulses' law, "gaussian" (:func:`dem.forces.add_brownian_forces`) or "uniform" (the same
    mean and variance, :func:`dem.forces.add_uniform_forces`)."""

    k_n: float
    gamma_n: float
    k_t: float
    gamma_t: float
    mu: float
    g: float
    dt: float
    sigma: float = 0.0
    skin: float = 0.1
    y_exit: float = -math.inf
    mu_wall: float | None = None
    damper_predict: bool = True
    noise_law: str = "gaussian"

    @property
    def mu_wall_eff(self) -> float:
        return self.mu if self.mu_wall is None else self.mu_wall


class System:
    """State of one DEM system: SoA grain arrays, walls, lists, histories and control counters.

    Build one with :func:`make_system`, then call :func:`init` once and :func:`step` as often as
    needed. Attributes x, y, vx, vy, w, fx, fy, tq, rad, mass are row views of ``gr``; ``tout``
    is the step count just after each grain's last exit (0 if it never left; exact in float64
    up to 2^53 steps).
    """

    ROWS = ("x", "y", "vx", "vy", "w", "fx", "fy", "tq", "rad", "mass", "xref", "yref",
            "vxp", "vyp", "wp", "tout")  # fmt: skip

    def __getattr__(self, name):
        rows = System.ROWS
        if name in rows:
            return self.gr[rows.index(name)]
        raise AttributeError(name)

    @property
    def flags(self) -> tuple[bool, bool, bool, bool, bool]:
        return (self.friction, self.rotation, self.noise, self.poly, self.lammps_damp)

    @property
    def max_overlap(self) -> float:
        """Largest overlap (d) of any pair or wall contact seen at a force evaluation."""
        return float(self.obs.max())

    @property
    def n_out(self) -> int:
        return int(self.ctl[C_NOUT])

    @property
    def steps(self) -> int:
        return int(self.ctl[C_STEPS])

    @property
    def time(self) -> float:
        return self.ctl[C_STEPS] * self.par[6]

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(i, j) of the current neighbour list (j > i)."""
        n = self.gr.shape[1]
        counts = np.diff(self.start[: n + 1])
        i = np.repeat(np.arange(n), counts)
        return i, self.nbj[: self.counts[K_PAIRS]].copy()

    def pair_history(self) -> dict[tuple[int, int], float]:
        """Shear displacement (d, along t = (-n_y, n_x)) of every listed pair with a history."""
        i, j = self.pairs()
        k = self.counts[K_PAIRS]
        out = {}
        for a, b, sx in zip(i, j, self.psx[:k], strict=True):
            if sx != 0.0:
                out[(int(a), int(b))] = float(sx)
        return out

    def wall_history(self) -> dict[tuple[int, int], float]:
        """Shear displacement (d) of every (grain, wall) pair with a history."""
        idx = np.flatnonzero(self.wsx)
        return {(int(h // N_WALLS_MAX), int(h % N_WALLS_MAX)): float(self.wsx[h]) for h in idx}


def make_system(
    x, y, vx, vy, rad, mass, walls, params: Params, *, w=None, rotation=True, rng_state=None,
    geo=None, pair_capacity=None, cell_capacity=None,
) -> System:  # fmt: skip
    """A :class:`System` from grain arrays (length n), wall rows (ax, ay, bx, by) and parameters.

    rotation: integrate spins (only with friction: without a tangential force there is no
    torque, so the spins ``w`` keep their values and the kernel runs without them, the same
    trajectory bit for bit). rng_state: the noise stream (uint64[4], used only if sigma > 0).
    geo: (enabled, D/2, cot(angle), wall_height) for the outside-the-silo check (None: off).
    Capacities default to sizes that rarely overflow; overflow is handled anyway.
    """
    n = len(x)
    if n < 1:
        raise ValueError("x must hold at least one grain")
    for name, val in (("y", y), ("vx", vx), ("vy", vy), ("rad", rad), ("mass", mass)):
        if np.shape(val) != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {np.shape(val)}")
    if not (np.all(np.asarray(rad) > 0) and np.all(np.asarray(mass) > 0)):
        raise ValueError("rad and mass must be positive")
    mu_w = params.mu_wall_eff
    ok = params.k_n > 0 and params.dt > 0 and params.mu >= 0 and params.sigma >= 0 and mu_w >= 0
    if not ok:
        raise ValueError(
            f"params must have k_n > 0, dt > 0, mu >= 0, mu_wall >= 0, sigma >= 0, got {params}"
        )
    check_noise_law(params.noise_law)
    if (params.mu > 0 or mu_w > 0) and not params.k_t > 0:
        raise ValueError(f"params.k_t must be positive when mu > 0, got {params.k_t}")
    s = System()
    s.gr = np.zeros((len(System.ROWS), n), dtype=np.float64)
    for name, val in (("x", x), ("y", y), ("vx", vx), ("vy", vy), ("rad", rad), ("mass", mass)):
        s.gr[System.ROWS.index(name)] = val
    if w is not None and rotation:
        s.gr[System.ROWS.index("w")] = w
    s.alive = np.ones(n, dtype=np.uint8)
    s.walls = np.zeros((N_WALLS_MAX, 4), dtype=np.float64)
    set_walls(s, walls)
    s.geo = np.zeros(4) if geo is None else np.asarray(geo, dtype=np.float64)
    rad = np.asarray(rad, dtype=np.float64)
    s.poly = bool(np.any(rad != rad[0]) or np.any(np.asarray(mass) != mass[0]))
    s.friction = params.mu > 0.0 or mu_w > 0.0
    s.rotation = bool(rotation) and s.friction  # no friction: no torque, the spins stay put
    s.noise = NOISE_FLAGS[params.noise_law] if params.sigma > 0.0 else NOISE_OFF
    s.lammps_damp = not params.damper_predict
    s.par = np.array(
        [params.k_n, params.gamma_n, params.k_t, params.gamma_t, params.mu, params.g, params.dt,
         params.sigma, params.skin, float(rad.max()), params.y_exit, mu_w],
        dtype=np.float64,
    )  # fmt: skip
    s.rng = np.zeros(4, np.uint64) if rng_state is None else rng_state
    s.ctl = np.zeros(8, dtype=np.int64)
    s.counts = np.zeros(4, dtype=np.int64)
    s.obs = np.zeros(2)  # running max pair / wall overlap (d) since make_system
    s.start = np.zeros(n + 1, dtype=np.int32)
    cap = pair_capacity if pair_capacity is not None else 4 * n + 16
    s.nbj = np.zeros(cap, dtype=np.int32)
    s.nbi = np.zeros(cap, dtype=np.int32)
    s.psx = np.zeros(cap)
    s.nstart = np.zeros(n + 1, dtype=np.int32)
    s.nnbj = np.zeros(cap, dtype=np.int32)
    s.nnbi = np.zeros(cap, dtype=np.int32)
    s.nsx = np.zeros(cap)
    s.own = np.zeros((3, n))  # the force loop's own sums per grain (dem.forces)
    s.head = np.zeros(cell_capacity if cell_capacity is not None else 4 * n + 16, dtype=np.int32)
    s.nxt = np.zeros(n, dtype=np.int32)
    s.wl_i = np.zeros(n * N_WALLS_MAX, dtype=np.int32)
    s.wl_w = np.zeros(n * N_WALLS_MAX, dtype=np.int32)
    s.wsx = np.zeros(n * N_WALLS_MAX)
    s.regrows = 0
    return s


def set_walls(s: System, walls) -> None:
    """Replace the walls (rows ax, ay, bx, by); histories of walls whose row changed are reset."""
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    if walls.shape[0] > N_WALLS_MAX:
        raise ValueError(f"walls: at most {N_WALLS_MAX} segments, got {walls.shape[0]}")
    new = np.zeros((N_WALLS_MAX, 4))
    new[: walls.shape[0]] = walls
    if hasattr(s, "wsx"):
        changed = np.any(new != s.walls, axis=1)
        for wv in np.flatnonzero(changed):
            s.wsx[wv::N_WALLS_MAX] = 0.0
        s.ctl[C_NEED] = 1
    s.walls = new
    s.wfr = wall_frames(new)
    s.n_walls = walls.shape[0]


_ENTRIES: dict = {}


def _kernel_args(s: System, n_steps: int):
    return (
        s.gr, s.alive, s.walls, s.wfr, s.n_walls, s.geo, s.par, s.rng, s.ctl, s.counts, s.obs,
        s.start, s.nbj, s.nbi, s.psx, s.nstart, s.nnbj, s.nnbi, s.nsx, s.head, s.nxt,
        s.wl_i, s.wl_w, s.wsx, s.own, n_steps, *s.flags,
    )  # fmt: skip


def kernel_for(s: System):
    """The compiled variant of :func:`_advance` for the system's flags (compiled once, cached)."""
    flags = s.flags
    ep = _ENTRIES.get(flags)
    if ep is None:
        args = _kernel_args(s, 0)
        nf = len(flags)
        sig = tuple(numba.typeof(a) for a in args[:-nf]) + tuple(types.literal(f) for f in flags)
        _advance.compile(sig)
        ep = _advance.overloads[sig].entry_point
        _ENTRIES[flags] = ep
    return ep


def _grow(s: System) -> None:
    needed = int(s.counts[K_NEEDED])
    if s.ctl[C_STATUS] == PAIR_OVERFLOW:
        cap = max(needed + needed // 2, 2 * s.nbj.size)
        for name in ("nbj", "nbi", "psx", "nnbj", "nnbi", "nsx"):
            old = getattr(s, name)
            new = np.zeros(cap, dtype=old.dtype)
            k = min(old.size, cap)
            new[:k] = old[:k]
            setattr(s, name, new)
    else:
        s.head = np.zeros(max(needed + needed // 2, 2 * s.head.size), dtype=np.int32)
    s.regrows += 1


def _run(s: System, n_steps: int) -> int:
    ep = kernel_for(s)
    done = 0
    while True:
        done += ep(*_kernel_args(s, n_steps - done))
        st = s.ctl[C_STATUS]
        if st == PAIR_OVERFLOW or st == CELL_OVERFLOW:
            _grow(s)
            if n_steps == 0 or done < n_steps or s.ctl[C_MID]:
                continue
        return done


def init(s: System) -> int:
    """Build the lists and the forces at the initial positions. Returns the status (0 = fine)."""
    _run(s, 0)
    return int(s.ctl[C_STATUS])


def step(s: System, n_steps: int) -> int:
    """Advance n_steps (stops early on a blow-up). Returns the status (0 = fine)."""
    if n_steps < 0:
        raise ValueError(f"n_steps must be non-negative, got {n_steps}")
    if n_steps:
        _run(s, n_steps)
    return int(s.ctl[C_STATUS])


def status_text(status: int) -> str:
    """One line describing a blow-up status ('' for none)."""
    return STATUS_TEXT.get(int(status), "")
