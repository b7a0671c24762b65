"""Slow, obviously correct DEM reference: all pairs, all walls, pure NumPy/Python (tests only).

Same physics as dem (LAMMPS gran/hooke/history with the 2D scalar shear along t = (-n_y, n_x),
velocity Verlet, shear advanced with the half-step velocities, dampers fed the predicted
full-step velocities), written without lists, cells or compile-time variants: every pair i < j
and every (grain, wall) is tested at every step. Shear histories live in dicts keyed by (i, j)
and (i, wall). A grain whose centre falls below p.y_exit after a drift leaves: it is marked dead
in ``alive`` (None: all alive), its velocities are zeroed, and it takes no part in any force or
kick again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class NaiveState:
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    w: np.ndarray
    rad: np.ndarray
    mass: np.ndarray
    walls: np.ndarray
    shear: dict = field(default_factory=dict)
    wshear: dict = field(default_factory=dict)
    fx: np.ndarray | None = None
    fy: np.ndarray | None = None
    tq: np.ndarray | None = None
    alive: np.ndarray | None = None

    def live(self) -> np.ndarray:
        return np.ones(self.x.size, bool) if self.alive is None else self.alive


def _tangential(kt, gt, meff, mu, fn, u, up, s, dt):
    """Scalar Cundall-Strack law along t = (-n_y, n_x): returns (F_t, new shear)."""
    s = s + u * dt
    ft = -(kt * s + meff * gt * up)
    cap = mu * abs(fn)
    if abs(ft) > cap:
        if s != 0.0:
            s = (cap / abs(ft)) * (s + meff * gt * up / kt) - meff * gt * up / kt
            ft = math.copysign(cap, ft)
        else:
            ft = 0.0
    return ft, s


def forces(st: NaiveState, p, rotation=True, pvel=None, pw=None, shear_dt=None):
    """Forces and torques on every grain; updates st.shear / st.wshear (by shear_dt, default
    p.dt; init uses 0: the forces at t = 0 see the shear history as given).

    The shear advances with the velocities st.vx, st.vy, st.w; the dampers use pvel, pw
    (the predicted full-step velocities; default: the same velocities).
    """
    n = st.x.size
    f = np.zeros((n, 2))
    t = np.zeros(n)
    pos = np.stack([st.x, st.y], axis=1)
    vel = np.stack([st.vx, st.vy], axis=1)
    w = st.w if rotation else np.zeros(n)
    pvel = vel if pvel is None else pvel
    pw = w if (pw is None or not rotation) else pw
    friction = p.mu > 0.0
    sdt = p.dt if shear_dt is None else shear_dt
    live = st.live()
    for i in range(n):
        for j in range(i + 1, n):
            if not (live[i] and live[j]):
                st.shear.pop((i, j), None)
                continue
            d = pos[i] - pos[j]
            r = math.hypot(*d)
            rs = st.rad[i] + st.rad[j]
            if r >= rs:
                st.shear.pop((i, j), None)
                continue
            nrm = d / r
            meff = st.mass[i] * st.mass[j] / (st.mass[i] + st.mass[j])
            vr = vel[i] - vel[j]
            ur = pvel[i] - pvel[j]
            un = np.dot(ur, nrm)
            fn = p.k_n * (rs - r) - meff * p.gamma_n * un
            fc = fn * nrm
            if friction:
                tan = np.array([-nrm[1], nrm[0]])
                # contact-point velocity of i relative to j: v_i - v_j - (R_i w_i + R_j w_j) t
                dm = d - 0.5 * sdt * vr  # the shear advances along the midpoint tangent
                tm = np.array([-dm[1], dm[0]]) / math.hypot(*dm)
                u = np.dot(vr, tm) - (st.rad[i] * w[i] + st.rad[j] * w[j])
                up = np.dot(ur, tan) - (st.rad[i] * pw[i] + st.rad[j] * pw[j])
                s0 = st.shear.get((i, j), 0.0)
                ft, s = _tangential(p.k_t, p.gamma_t, meff, p.mu, fn, u, up, s0, sdt)
                st.shear[(i, j)] = s
                fc = fc + ft * tan
                tor = np.cross(nrm, ft * tan)  # z component of n x F_t
                t[i] -= st.rad[i] * tor
                t[j] -= st.rad[j] * tor
            f[i] += fc
            f[j] -= fc
    for i in range(n):
        for k, (ax, ay, bx, by) in enumerate(st.walls):
            if not live[i]:
                st.wshear.pop((i, k), None)
                continue
            a = np.array([ax, ay])
            e = np.array([bx - ax, by - ay])
            tt = min(1.0, max(0.0, np.dot(pos[i] - a, e) / np.dot(e, e)))
            d = pos[i] - (a + tt * e)
            r = math.hypot(*d)
            if r >= st.rad[i]:
                st.wshear.pop((i, k), None)
                continue
            nrm = d / r
            m = st.mass[i]
            un = np.dot(pvel[i], nrm)
            fn = p.k_n * (st.rad[i] - r) - m * p.gamma_n * un
            fc = fn * nrm
            if friction:
                tan = np.array([-nrm[1], nrm[0]])
                pm = pos[i] - 0.5 * sdt * vel[i]
                tm_ = min(1.0, max(0.0, np.dot(pm - a, e) / np.dot(e, e)))
                dm = pm - (a + tm_ * e)
                tm = np.array([-dm[1], dm[0]]) / math.hypot(*dm)
                u = np.dot(vel[i], tm) - st.rad[i] * w[i]
                up = np.dot(pvel[i], tan) - st.rad[i] * pw[i]
                s0 = st.wshear.get((i, k), 0.0)
                ft, s = _tangential(p.k_t, p.gamma_t, m, p.mu, fn, u, up, s0, sdt)
                st.wshear[(i, k)] = s
                fc = fc + ft * tan
                t[i] -= st.rad[i] * np.cross(nrm, ft * tan)
            f[i] += fc
    return f[:, 0], f[:, 1], t


def init(st: NaiveState, p, rotation=True):
    st.fx, st.fy, st.tq = forces(st, p, rotation, shear_dt=0.0)


def step(st: NaiveState, p, rotation=True):
    """One velocity Verlet step (gravity p.g along -y, I = m R^2 / 2); dampers see the
    predicted velocity v(t + dt/2) + (dt/2) a(t). Grains below p.y_exit after the drift leave
    (their velocities zeroed); dead grains do not move."""
    h = 0.5 * p.dt
    live = st.live()
    inertia = 0.5 * st.mass * st.rad**2
    ax = h * st.fx / st.mass
    ay = h * (st.fy / st.mass - p.g)
    aw = h * st.tq / inertia
    st.vx = np.where(live, st.vx + ax, st.vx)
    st.vy = np.where(live, st.vy + ay, st.vy)
    if rotation:
        st.w = np.where(live, st.w + aw, st.w)
    st.x = np.where(live, st.x + p.dt * st.vx, st.x)
    st.y = np.where(live, st.y + p.dt * st.vy, st.y)
    pvel = np.stack([st.vx + ax, st.vy + ay], axis=1)
    gone = live & (st.y < p.y_exit)
    if gone.any():
        live = live & ~gone
        st.alive = live
        for a in (st.vx, st.vy, st.w):
            a[gone] = 0.0
    st.fx, st.fy, st.tq = forces(st, p, rotation, pvel, st.w + aw)
    st.vx = np.where(live, st.vx + h * st.fx / st.mass, st.vx)
    st.vy = np.where(live, st.vy + h * (st.fy / st.mass - p.g), st.vy)
    if rotation:
        st.w = np.where(live, st.w + h * st.tq / inertia, st.w)
