"""The reference protocol (place, settle behind the shutter, open, discharge), one run or a batch.

1. Place n_grains on a square lattice (spacing 1.1 d, 10 columns, lowest row at y = 12.1 d,
   centred on x = 0), each displaced by up to 0.04 d, velocities Gaussian of 0.1 d/tau.
2. Settle for t_settle behind the shutter (a wall along y = 0 across the orifice).
3. Remove the shutter and discharge; grains below y = -2 d leave the silo.
4. Every jam_window of discharge: *flowed* if no grain is left; *jammed* if no grain crossed
   the orifice in the window and a stable blocking arch spans it, the same at the window's
   start and end (dem.jam.classify_window); *timeout* after t_max of discharge. A blow-up (NaN,
   an overlap above 10 % of a diameter, a grain outside the silo) ends it as *unstable*.

A realization is a pure function of (scene, state): the placement draws from a copy of
``state``; the Brownian force, when sigma > 0, from a stream derived from it.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from clog import outcomes
from clog._jit import jit
from clog.rng import next_u64, normal, uniform
from dem import integrate as ig
from dem.contact import normal_force, tangential_force
from dem.scene import JITTER, LATTICE_COLUMNS, LATTICE_SPACING, LATTICE_Y0, V_INIT, Scene
from dem.walls import closest_point, funnel_half_width, funnel_walls

Y_EXIT = -2.0
"""Grains whose centre falls below this height (d) have left the silo and are removed."""


@dataclass(frozen=True)
class DEMResult:
    """One realization's record (units d, tau).

    outcome: clog.outcomes code; reason: why it is unstable ('' otherwise); n_out: grains that
    left before the end (jam, empty silo, timeout or blow-up); t_jam: discharge time of the last
    exit before a jam (nan unless jammed; 0 if none left); remaining: grains inside after
    t_remaining of discharge (or at the end, if the run ended before); arch: the jam's arch, grain
    indices left to right (empty unless jammed); flow_rate: n_out / time of the last exit
    (grains/tau; 0 if none left); cpu_s: CPU seconds of this thread; n_steps: time steps done;
    snapshot: None, or the final state (see :func:`snapshot`); max_overlap: the largest overlap
    (d) of any pair or wall contact at any force evaluation of the run.
    """

    outcome: int
    reason: str
    n_out: int
    t_jam: float
    remaining: int
    arch: np.ndarray
    flow_rate: float
    cpu_s: float
    n_steps: int
    snapshot: dict | None = None
    max_overlap: float = math.nan


@jit
def _placement(state, xs, ys, jitter, v_init, radius_noise, out):
    """Jittered lattice positions, Gaussian velocities and radii; out rows: x, y, vx, vy, R."""
    n = xs.size
    for i in range(n):
        out[0, i] = xs[i] + jitter * (2.0 * uniform(state) - 1.0)
        out[1, i] = ys[i] + jitter * (2.0 * uniform(state) - 1.0)
    for i in range(n):
        out[2, i] = v_init * normal(state)
        out[3, i] = v_init * normal(state)
    for i in range(n):
        if radius_noise > 0.0:
            out[4, i] = 0.5 * (1.0 + radius_noise * (2.0 * uniform(state) - 1.0))
        else:
            out[4, i] = 0.5


@jit
def _substream(state, out):
    """A new xoshiro state from four outputs of ``state``, each through the splitmix64 mixer."""
    for k in range(4):
        z = next_u64(state) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        out[k] = z ^ (z >> np.uint64(31))


def lattice_sites(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Initial lattice sites (d): 10 columns centred on x = 0 from y = 12.1 upward; rows widen
    to the funnel's width when 10 columns would not fit below the wall top. ValueError if the
    grains do not fit."""
    a = LATTICE_SPACING
    top = scene.wall_height - 1.0
    n_rows_max = int(math.floor((top - LATTICE_Y0) / a)) + 1 if top >= LATTICE_Y0 else 0
    hw0 = funnel_half_width(scene.D, scene.wall_angle_deg, LATTICE_Y0) - 0.6
    xs, ys = [], []
    if scene.n_grains <= LATTICE_COLUMNS * n_rows_max and hw0 >= 0.5 * a * (LATTICE_COLUMNS - 1):
        for k in range(scene.n_grains):
            r, c = divmod(k, LATTICE_COLUMNS)
            xs.append(a * (c - 0.5 * (LATTICE_COLUMNS - 1)))
            ys.append(LATTICE_Y0 + a * r)
    else:
        for r in range(n_rows_max):
            y = LATTICE_Y0 + a * r
            hw = funnel_half_width(scene.D, scene.wall_angle_deg, y) - 0.6
            ncol = max(0, int(math.floor(2.0 * hw / a)) + 1)
            for c in range(ncol):
                if len(xs) < scene.n_grains:
                    xs.append(a * (c - 0.5 * (ncol - 1)))
                    ys.append(y)
        if len(xs) < scene.n_grains:
            raise ValueError(
                f"n_grains={scene.n_grains} does not fit below wall_height={scene.wall_height:g}"
                f" (room for {len(xs)}); raise wall_height"
            )
    return np.array(xs), np.array(ys)


def _check_state(state) -> np.ndarray:
    st = np.asarray(state)
    if st.dtype != np.uint64 or st.shape != (4,):
        raise ValueError(f"state must be a uint64 array of shape (4,), got {st.dtype} {st.shape}")
    if not st.any():
        raise ValueError("state must not be all zeros (xoshiro's forbidden state)")
    return st.copy()


def build_system(scene: Scene, state) -> ig.System:
    """The scene's system after placement, with the shutter closed and forces initialised."""
    st = _check_state(state)
    xs, ys = lattice_sites(scene)
    out = np.empty((5, xs.size))
    _placement(st, xs, ys, JITTER, V_INIT, float(scene.radius_noise), out)
    noise_state = np.empty(4, dtype=np.uint64)
    _substream(st, noise_state)
    rad = out[4]
    mass = (rad / 0.5) ** 2
    p = ig.Params(
        k_n=scene.k_n, gamma_n=scene.gamma_n_eff, k_t=scene.k_t, gamma_t=scene.gamma_t,
        mu=scene.mu, g=1.0, dt=scene.dt_eff, sigma=scene.sigma, skin=scene.skin, y_exit=Y_EXIT,
    )  # fmt: skip
    walls = funnel_walls(scene.D, scene.wall_angle_deg, scene.wall_height, True, scene.lid)
    cot = 1.0 / math.tan(math.radians(scene.wall_angle_deg))
    geo = (1.0, 0.5 * scene.D, cot, scene.wall_height)
    s = ig.make_system(
        out[0], out[1], out[2], out[3], rad, mass, walls, p, rotation=scene.rotation,
        rng_state=noise_state, geo=geo,
    )  # fmt: skip
    ig.init(s)
    return s


def open_shutter(s: ig.System, scene: Scene) -> None:
    """Remove the shutter: the walls become the funnel's two walls (and the lid, if any)."""
    ig.set_walls(
        s, funnel_walls(scene.D, scene.wall_angle_deg, scene.wall_height, False, scene.lid)
    )


def _steps(t: float, dt: float) -> int:
    return int(round(t / dt))


def settle_only(scene: Scene, state) -> tuple[int, float]:
    """Place and settle for scene.t_settle behind the shutter; returns (n_steps, seconds).

    The seconds are the wall time of the compiled time loop alone (placement, list building and
    compilation excluded): the figure bench/bench_dem.py turns into particle-steps per second.
    """
    s = build_system(scene, state)
    ig.kernel_for(s)
    n = _steps(scene.t_settle, scene.dt_eff)
    t0 = time.perf_counter()
    ig.step(s, n)
    return s.steps, time.perf_counter() - t0


def run_realization(scene: Scene, state, snapshot: bool = False) -> DEMResult:
    """One realization of the protocol from the seed ``state`` (uint64[4], clog.rng)."""
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a dem.Scene, got {type(scene).__name__}")
    c0 = time.thread_time()
    s = build_system(scene, state)
    return _protocol(scene, s, c0, snapshot)


def _unstable(scene, s, c0, snap, status, phase):
    who = int(s.counts[ig.K_WHO])
    reason = f"{ig.status_text(status)} (grain {who}, {phase}, t={s.time:.4g} tau)"
    return _result(scene, s, c0, snap, outcomes.UNSTABLE, reason, math.nan, None, -1, 0)


def _result(scene, s, c0, snap, outcome, reason, t_jam, arch, remaining, s_open):
    n_out = s.n_out
    t_last = (s.ctl[ig.C_LASTEXIT] - s_open) * scene.dt_eff if n_out else 0.0
    rate = n_out / t_last if n_out and t_last > 0 else 0.0
    if remaining < 0:
        remaining = int(s.alive.sum())
    return DEMResult(
        outcome=int(outcome),
        reason=reason,
        n_out=n_out,
        t_jam=float(t_jam),
        remaining=int(remaining),
        arch=np.empty(0, np.int64) if arch is None else np.asarray(arch, np.int64),
        flow_rate=float(rate),
        cpu_s=time.thread_time() - c0,
        n_steps=s.steps,
        snapshot=snapshot(s, scene) if snap else None,
        max_overlap=s.max_overlap,
    )


def _protocol(scene: Scene, s: ig.System, c0: float, snap: bool) -> DEMResult:
    from dem.jam import classify_window

    dt = scene.dt_eff
    if s.ctl[ig.C_STATUS]:
        return _unstable(scene, s, c0, snap, s.ctl[ig.C_STATUS], "placement")
    st = ig.step(s, _steps(scene.t_settle, dt))
    if st:
        return _unstable(scene, s, c0, snap, st, "settling")
    open_shutter(s, scene)
    s_open = s.steps
    n_win = max(1, _steps(scene.jam_window, dt))
    n_max = _steps(scene.t_max, dt)
    n_rem = _steps(scene.t_remaining, dt)
    remaining = -1 if n_rem > 0 else int(s.alive.sum())
    # t_remaining past t_max: the grains inside are counted at the end of the run
    marks = sorted(
        {*range(n_win, n_max + 1, n_win), n_max, *([n_rem] if 0 < n_rem <= n_max else [])}
    )
    win_pos = np.stack([s.x, s.y], axis=1)
    win_out = s.n_out
    geo = dict(D=scene.D, wall_angle_deg=scene.wall_angle_deg, wall_height=scene.wall_height)
    for mark in marks:
        st = ig.step(s, mark - (s.steps - s_open))
        if st:
            return _unstable(scene, s, c0, snap, st, "discharge")
        done = s.steps - s_open
        if done == n_rem:
            remaining = int(s.alive.sum())
        alive = s.alive.astype(bool)
        if not alive.any():
            return _result(scene, s, c0, snap, outcomes.FLOWED, "", math.nan, None, 0, s_open)
        if done % n_win and done != n_max:
            continue
        pos = np.stack([s.x, s.y], axis=1)
        crossed = s.n_out - win_out + int(np.count_nonzero(alive & (s.y < 0.0)))
        vel = np.stack([s.vx, s.vy], axis=1)
        jammed, arch = classify_window(
            win_pos, pos, vel, s.rad, alive, crossed, int(alive.sum()), **geo
        )
        if jammed:
            t_jam = (s.ctl[ig.C_LASTEXIT] - s_open) * dt if s.n_out else 0.0
            return _result(scene, s, c0, snap, outcomes.JAMMED, "", t_jam, arch, remaining, s_open)
        win_pos = pos
        win_out = s.n_out
    return _result(scene, s, c0, snap, outcomes.TIMEOUT, "", math.nan, None, remaining, s_open)


@jit
def _contact_forces(
    x, y, vx, vy, w, rad, mass, start, nbj, psx, wl_i, wl_w, n_wl, wsx, walls,
    n_wmax, k_n, g_n, k_t, g_t, mu, friction_on, out_i, out_j, out_fn, out_ft,
):  # fmt: skip
    """Contacts now and their normal and tangential force magnitudes (the laws of dem.contact
    at the current velocities, without advancing the shear)."""
    m = 0
    n = x.size
    for i in range(n):
        for k in range(start[i], start[i + 1]):
            j = nbj[k]
            dx = x[i] - x[j]
            dy = y[i] - y[j]
            rs = rad[i] + rad[j]
            rsq = dx * dx + dy * dy
            if rsq < rs * rs:
                r = math.sqrt(rsq)
                nx = dx / r
                ny = dy / r
                meff = mass[i] * mass[j] / (mass[i] + mass[j])
                vn = (vx[i] - vx[j]) * nx + (vy[i] - vy[j]) * ny
                fn = normal_force(k_n, g_n, meff, rs - r, vn)
                ft = 0.0
                if friction_on:
                    u = ny * (vx[j] - vx[i]) + nx * (vy[i] - vy[j]) - rad[i] * w[i] - rad[j] * w[j]
                    ft, _ = tangential_force(k_t, g_t, meff, mu, fn, u, u, psx[k], 0.0)
                out_i[m] = i
                out_j[m] = j
                out_fn[m] = fn
                out_ft[m] = abs(ft)
                m += 1
    for k in range(n_wl):
        i = wl_i[k]
        wv = wl_w[k]
        cx, cy = closest_point(x[i], y[i], walls[wv, 0], walls[wv, 1], walls[wv, 2], walls[wv, 3])
        dx = x[i] - cx
        dy = y[i] - cy
        rsq = dx * dx + dy * dy
        if rsq < rad[i] * rad[i]:
            r = math.sqrt(rsq)
            nx = dx / r
            ny = dy / r
            fn = normal_force(k_n, g_n, mass[i], rad[i] - r, vx[i] * nx + vy[i] * ny)
            ft = 0.0
            if friction_on:
                u = nx * vy[i] - ny * vx[i] - rad[i] * w[i]
                ft, _ = tangential_force(k_t, g_t, mass[i], mu, fn, u, u, wsx[i * n_wmax + wv], 0.0)
            out_i[m] = i
            out_j[m] = -1 - wv
            out_fn[m] = fn
            out_ft[m] = abs(ft)
            m += 1
    return m


def snapshot(s: ig.System, scene: Scene | None = None) -> dict:
    """The current state for pictures: pos (n, 2), radius, alive, contacts (m, 2) with j = -1 - w
    for wall w, normal and tangential force magnitudes fn, ft (m g), walls (rows ax, ay, bx, by)."""
    cap = int(s.counts[ig.K_PAIRS] + s.counts[ig.K_WALL]) + 1
    oi = np.empty(cap, np.int64)
    oj = np.empty(cap, np.int64)
    fn = np.empty(cap)
    ft = np.empty(cap)
    p = s.par
    m = _contact_forces(
        s.x, s.y, s.vx, s.vy, s.w, s.rad, s.mass, s.start, s.nbj, s.psx,
        s.wl_i, s.wl_w, int(s.counts[ig.K_WALL]), s.wsx, s.walls, ig.N_WALLS_MAX,
        p[0], p[1], p[2], p[3], p[4], s.friction, oi, oj, fn, ft,
    )  # fmt: skip
    return {
        "pos": np.stack([s.x, s.y], axis=1).copy(),
        "radius": s.rad.copy(),
        "alive": s.alive.astype(bool),
        "contacts": np.stack([oi[:m], oj[:m]], axis=1),
        "fn": fn[:m].copy(),
        "ft": ft[:m].copy(),
        "walls": s.walls[: s.n_walls].copy(),
    }


BATCH_KEYS = {
    "outcome": np.int8, "n_out": np.int32, "t_jam": np.float64, "remaining": np.int32,
    "arch_size": np.int32, "flow_rate": np.float64, "cpu_s": np.float64, "n_steps": np.int64,
    "max_overlap": np.float64,
}  # fmt: skip


def run_batch(scene: Scene, states, n_threads: int | None = None) -> dict[str, np.ndarray]:
    """Independent realizations, one per thread (coarse-grained), one per row of ``states``.

    states: (n, 4) uint64, one clog.rng state per realization. n_threads: None -> os.cpu_count().
    Each realization depends only on (scene, its state), so results do not depend on n_threads.
    Returns a dict of arrays (keys of BATCH_KEYS), row r for states[r].
    """
    st = np.asarray(states)
    if st.dtype != np.uint64 or st.ndim != 2 or st.shape[1] != 4:
        raise ValueError(
            f"states must be a uint64 array of shape (n, 4), got {st.dtype} {st.shape}"
        )
    if n_threads is None:
        n_threads = os.cpu_count() or 1
    if not isinstance(n_threads, int) or n_threads < 1:
        raise ValueError(f"n_threads must be a positive integer, got {n_threads!r}")
    n = st.shape[0]
    out = {k: np.zeros(n, dtype=t) for k, t in BATCH_KEYS.items()}
    if n == 0:
        return out
    build_system(scene, st[0])  # compile (or load) the kernels once, before the threads start

    def one(r):
        res = run_realization(scene, st[r])
        return r, res

    with ThreadPoolExecutor(max_workers=min(n_threads, n)) as ex:
        for r, res in ex.map(one, range(n)):
            out["outcome"][r] = res.outcome
            out["n_out"][r] = res.n_out
            out["t_jam"][r] = res.t_jam
            out["remaining"][r] = res.remaining
            out["arch_size"][r] = res.arch.size
            out["flow_rate"][r] = res.flow_rate
            out["cpu_s"][r] = res.cpu_s
            out["n_steps"][r] = res.n_steps
            out["max_overlap"][r] = res.max_overlap
    return out
