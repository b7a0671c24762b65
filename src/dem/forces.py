"""Force and torque accumulation over the neighbour and wall lists (one physics step's forces).

For every listed pair in contact, the normal law and (when mu > 0) the Cundall-Strack law of
:mod:`dem.contact` give F = F_n n + F_t t on i and -F on j (t = (-n_y, n_x)), and torques
-R_i F_t on i and -R_j F_t on j, i.e. -R (n x F_t) as LAMMPS gran/hooke/history. Shear history
is reset when a contact opens. Walls act the same way with m_eff = m_i. With sigma > 0 each
grain also gets a Gaussian force sigma xi / sqrt(dt) per component, so that its impulse over
dt has variance sigma^2 dt (:func:`add_brownian_forces`); xi comes from the ziggurat (exact
N(0, 1), about one 64-bit draw per deviate) rather than Box-Muller's log, sqrt, cos and sin.
With the uniform law (:func:`add_uniform_forces`) xi is uniform on [-sqrt 3, sqrt 3]: the same
mean and variance, a third of the cost.

Kernel flags (compile-time literals): friction, rotation, poly (per-grain radii/masses); the
Brownian force is added afterwards by :func:`add_brownian_forces` or :func:`add_uniform_forces`.
"""

from __future__ import annotations

import math

import numpy as np

from clog._jit import jit
from clog.dem.branch import likely
from clog.dem.contact import normal_force, tangential_force
from clog.dem.walls import closest_point
from clog.rng import ZIG_KI, ZIG_WI, xoshiro_step, ziggurat_normal4

OVERLAP = 5
"""Status code: an overlap above 10 % of a diameter."""


_ZIG_WI_SIGNED = np.concatenate([ZIG_WI, -ZIG_WI])
"""The ziggurat's abscissa scales wi, then -wi: indexed by the draw's low 9 bits (the layer and
the sign), x = u52 wi[layer] comes out signed from one product (a product by -wi is exactly the
negated product by wi)."""


@jit(inline="always")
def _normal(s0, s1, s2, s3):
    """:func:`clog.rng.ziggurat_normal4`, bit for bit, with its first try's inner-box test
    inlined and hinted as likely (98.8 % of deviates end there), and the sign taken from
    :data:`_ZIG_WI_SIGNED`.

    On a miss the deviate is drawn again by ``ziggurat_normal4`` from the same state: it makes
    the same first try, misses in the same way and goes on to the wedge or the tail, so the
    stream and the deviates are unchanged. Without the hint, the wedge's ``exp`` and the tail's
    ``log`` (calls) kept the Brownian loop's pointers, counter and amplitude on the stack.
    """
    r, t0, t1, t2, t3 = xoshiro_step(s0, s1, s2, s3)
    rabs = np.int64((r >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF))
    if likely(rabs < ZIG_KI[np.intp(r & np.uint64(0xFF))]):
        return np.float64(rabs) * _ZIG_WI_SIGNED[np.intp(r & np.uint64(0x1FF))], t0, t1, t2, t3
    return ziggurat_normal4(s0, s1, s2, s3)


@jit
def add_brownian_forces(fx, fy, alive, amp, rng):
    """Add amp xi to fx, fy of every alive grain, xi ~ N(0, 1) by the ziggurat (about one 64-bit
    draw per deviate, no transcendental), x before y, grain by grain.

    Called after :func:`accumulate_forces`, whose code is then the same in noisy and noiseless
    scenes; the stream's four words stay in registers through the loop (:func:`_normal`).
    """
    s0, s1, s2, s3 = rng[0], rng[1], rng[2], rng[3]  # in registers through the loop
    for i in range(fx.size):
        if alive[i]:
            z, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
            fx[i] += amp * z
            z, s0, s1, s2, s3 = _normal(s0, s1, s2, s3)
            fy[i] += amp * z
    rng[0], rng[1], rng[2], rng[3] = s0, s1, s2, s3


UNIFORM_SCALE = math.sqrt(12.0 / (2.0**64 - 1.0))
"""The scale that gives (k + 1/2) UNIFORM_SCALE, k a signed 32-bit integer, variance 1: the 2^32
points k + 1/2 are symmetric about 0 with variance (2^64 - 1) / 12."""


@jit
def add_uniform_forces(fx, fy, alive, amp, rng):
    """Add amp xi to fx, fy of every alive grain, xi uniform with mean 0 and variance 1: from one
    64-bit draw per grain, x from its low 32 bits and y from its high 32 bits, each read as a
    signed integer k and xi = (k + 1/2) :data:`UNIFORM_SCALE` (2^32 equally likely values in
    (-sqrt 3, sqrt 3)).

    The impulse over dt has the Gaussian law's mean 0 and variance sigma^2 dt, and independent
    impulses, so the process converges to the same Brownian forcing as dt -> 0 (weak order 1,
    Duenweg & Paul, Int. J. Mod. Phys. C 2, 817, 1991); every second moment of a linear system
    (a grain on a linear spring-dashpot) is the same as with Gaussian impulses. LAMMPS's fix
    langevin draws its random forces this way (uniform, scaled to the variance). What differs
    is the fourth cumulant of one step's impulse (kurtosis 9/5 instead of 3), which a sum of m
    steps dilutes as -1.2 / m: a rare fluctuation of k standard deviations over a relaxation
    time of m steps is less likely by about exp(-k^4 / (20 m)) (docs/dem.md, "Noise laws").
    """
    s0, s1, s2, s3 = rng[0], rng[1], rng[2], rng[3]
    a = amp * UNIFORM_SCALE
    for i in range(fx.size):
        if alive[i]:
            r, s0, s1, s2, s3 = xoshiro_step(s0, s1, s2, s3)
            fx[i] += a * (np.float64(np.int32(r & np.uint64(0xFFFFFFFF))) + 0.5)
            fy[i] += a * (np.float64(np.int32(r >> np.uint64(32))) + 0.5)
    rng[0], rng[1], rng[2], rng[3] = s0, s1, s2, s3


@jit(inline="always")
def _unit(dx, dy, rsq):
    """(r, n_x, n_y): the length r = sqrt(rsq) of (dx, dy) and its direction (dx, dy) / r."""
    r = math.sqrt(rsq)
    rinv = 1.0 / r
    return r, dx * rinv, dy * rinv


@jit(inline="always")
def accumulate_forces(
    x, y, vx, vy, w, vxp, vyp, wp, fx, fy, tq, rad, mass, alive,
    nbi, nbj, psx, own, wl_i, wl_w, wsx, walls, wfr, par, dt_shear, counts, obs,
    friction, rotation, poly,
):  # fmt: skip
    """Zero and accumulate fx, fy, tq. Returns 0, or OVERLAP (grain index in counts[3]).

    par: the parameters of :func:`dem.integrate._advance` (k_n, gamma_n, k_t, gamma_t, mu at 0-4,
    mu_wall at 11); walls, wfr: the wall rows (ax, ay, bx, by) and their frames (t_x, t_y, L,
    :func:`dem.walls.wall_frames`); counts[0], counts[1]: the listed pairs and wall contacts;
    wsx holds wsx.size // n wall slots per grain. Its 30 arguments are free: it is inlined
    (below). While it was a call of its own, a call of 30 arguments or more went through a
    tuple, whose reference counting cost a third of a microsecond a step.

    Pairs: listed pair k is (nbi[k], nbj[k]), nbi[k] < nbj[k], k < counts[0], sorted by nbi as
    the neighbour list stores them. One flat loop over the pairs, with no branch on the grain:
    a loop over grains with an inner loop over each grain's two or three pairs costs a
    mispredicted branch at every inner loop's end, and so does a test of whether the pair's
    first grain changed. The partner j gets -F in place (F_j -= F, in pair order), the first
    grain i adds F to its own sums ``own`` (3, n: x, y, torque), and F_i = (partner sum) +
    (own sum) at the end: bit for bit the sums of a grain-by-grain loop with a local sum.

    mu: the grains' Coulomb friction; mu_w: the walls' (the same value unless a scene sets
    mu_wall).

    obs[0], obs[1]: running maxima of the pair and wall overlaps (d), raised in place.
    dt_shear: the step that advances the shear (dt; 0 at init, where F(0) must use s(0), as
    LAMMPS's setup, which does not update the shear history).

    v, w: half-step velocities (they advance the shear, s += v_t dt, midpoint rule, with the
    tangent taken at the midpoint positions x - (dt/2) v, so that the shear is second-order
    accurate when the contact normal turns);
    vp, wp: predicted full-step velocities v(t+dt/2) + (dt/2) a(t) (they enter the dampers), so
    that the dissipative forces are second-order accurate in dt.

    Inlined into ``integrate._advance`` (``inline="always"``): the flags are the caller's
    literals there, and the step pays no call with some 180 scalar arguments (each array is
    seven) per force evaluation.
    """
    n = x.size
    k_n, g_n, k_t, g_t, mu, mu_w = par[0], par[1], par[2], par[3], par[4], par[11]
    n_pairs = counts[0]
    n_wl = counts[1]
    n_wmax = wsx.size // n
    r0 = rad[0]
    m0 = mass[0]
    meff0 = 0.5 * m0
    lim0 = 0.2 * r0
    for i in range(n):
        fx[i] = 0.0
        fy[i] = 0.0
        own[0, i] = 0.0
        own[1, i] = 0.0
        if rotation:
            tq[i] = 0.0
            own[2, i] = 0.0
    status = 0
    omax = obs[0]
    hs = 0.5 * dt_shear
    for k in range(n_pairs):
        i = np.uint32(nbi[k])  # unsigned: no negative-index wraparound code
        j = np.uint32(nbj[k])
        xi = x[i]
        yi = y[i]
        dx = xi - x[j]
        dy = yi - y[j]
        rsq = dx * dx + dy * dy
        if poly:
            ri = rad[i]
            rj = rad[j]
            radsum = ri + rj
        else:
            ri = r0
            rj = r0
            radsum = 2.0 * r0
        if rsq >= radsum * radsum:
            if friction:
                psx[k] = 0.0
            continue
        r, nx, ny = _unit(dx, dy, rsq)
        overlap = radsum - r
        if overlap > omax:
            omax = overlap
        if poly:
            mi = mass[i]
            mj = mass[j]
            meff = mi * mj / (mi + mj)
            if overlap > 0.1 * radsum:
                status = OVERLAP
                counts[3] = i
        else:
            meff = meff0
            if overlap > lim0:
                status = OVERLAP
                counts[3] = i
        pxi = vxp[i]
        pyi = vyp[i]
        prx = pxi - vxp[j]
        pry = pyi - vyp[j]
        pn = prx * nx + pry * ny
        fn = normal_force(k_n, g_n, meff, overlap, pn)
        fcx = fn * nx
        fcy = fn * ny
        if friction:
            vxi = vx[i]
            vyi = vy[i]
            # the shear advances along the tangent at the step's midpoint x - (dt/2) v
            mx = dx - hs * (vxi - vx[j])
            my = dy - hs * (vyi - vy[j])
            mr = 1.0 / math.sqrt(mx * mx + my * my)
            u = (my * (vx[j] - vxi) + mx * (vyi - vy[j])) * mr
            up = ny * (vxp[j] - pxi) + nx * (pyi - vyp[j])
            if rotation:
                u -= w[i] * ri + rj * w[j]
                up -= wp[i] * ri + rj * wp[j]
            ft, sh = tangential_force(k_t, g_t, meff, mu, fn, u, up, psx[k], dt_shear)
            psx[k] = sh
            fcx -= ft * ny
            fcy += ft * nx
            if rotation:
                own[2, i] -= ri * ft
                tq[j] -= rj * ft
        own[0, i] += fcx
        own[1, i] += fcy
        fx[j] -= fcx
        fy[j] -= fcy
    for i in range(n):
        fx[i] += own[0, i]
        fy[i] += own[1, i]
        if rotation:
            tq[i] += own[2, i]
    obs[0] = omax
    wmax = obs[1]
    for k in range(n_wl):
        i = wl_i[k]
        wv = wl_w[k]
        h = i * n_wmax + wv
        xi = x[i]
        yi = y[i]
        if poly:
            ri = rad[i]
            mi = mass[i]
        else:
            ri = r0
            mi = m0
        ax = walls[wv, 0]
        ay = walls[wv, 1]
        tx = wfr[wv, 0]
        ty = wfr[wv, 1]
        ln = wfr[wv, 2]
        sa = (xi - ax) * tx + (yi - ay) * ty  # along the wall from a
        line = sa >= 0.0 and sa <= ln
        if line:  # the straight part: the distance to the wall's line, no square root
            ha = (yi - ay) * tx - (xi - ax) * ty
            r = abs(ha)
            if r >= ri:
                if friction:
                    wsx[h] = 0.0
                continue
            nx = -ty if ha > 0.0 else ty
            ny = tx if ha > 0.0 else -tx
        else:  # an end point
            cx, cy = closest_point(xi, yi, ax, ay, walls[wv, 2], walls[wv, 3])
            dx = xi - cx
            dy = yi - cy
            rsq = dx * dx + dy * dy
            if rsq >= ri * ri:
                if friction:
                    wsx[h] = 0.0
                continue
            r, nx, ny = _unit(dx, dy, rsq)
        overlap = ri - r
        if overlap > wmax:
            wmax = overlap
        if overlap > 0.2 * ri:
            status = OVERLAP
            counts[3] = i
        prx = vxp[i]
        pry = vyp[i]
        pn = prx * nx + pry * ny
        fn = normal_force(k_n, g_n, mi, overlap, pn)
        fcx = fn * nx
        fcy = fn * ny
        if friction:
            vxi = vx[i]
            vyi = vy[i]
            # the shear advances along the tangent at the midpoint x - (dt/2) v: on the
            # straight part, where the midpoint is too, its normal is the wall's own
            sm = sa - hs * (vxi * tx + vyi * ty)
            if line and sm >= 0.0 and sm <= ln:
                u = nx * vyi - ny * vxi
            else:
                mxi = xi - hs * vxi
                myi = yi - hs * vyi
                cx, cy = closest_point(mxi, myi, ax, ay, walls[wv, 2], walls[wv, 3])
                mx = mxi - cx
                my = myi - cy
                mr = 1.0 / math.sqrt(mx * mx + my * my)
                u = (mx * vyi - my * vxi) * mr
            up = nx * pry - ny * prx
            if rotation:
                u -= ri * w[i]
                up -= ri * wp[i]
            ft, sh = tangential_force(k_t, g_t, mi, mu_w, fn, u, up, wsx[h], dt_shear)
            wsx[h] = sh
            fcx -= ft * ny
            fcy += ft * nx
            if rotation:
                tq[i] -= ri * ft
        fx[i] += fcx
        fy[i] += fcy
    obs[1] = wmax
    return status
