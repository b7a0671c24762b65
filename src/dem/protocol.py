"""The reference protocol as one step loop with observers: place, settle, open, discharge.

1. Place n_grains on a square lattice (spacing 1.1 d, 10 columns, lowest row at y = 12.1 d,
   centred on x = 0), each displaced by up to 0.04 d, velocities Gaussian of 0.1 d/tau.
2. Settle for t_settle behind the shutter (a wall along y = 0 across the orifice).
3. Remove the shutter (:func:`open_shutter`; the lid stays) and discharge; grains below
   y = -2 d leave the silo.
4. Every jam_window of discharge: *flowed* if no grain is left; *jammed* if no grain crossed
   the orifice in the window and a stable blocking arch spans it, the same at the window's
   start and end (dem.jam.classify_window); *timeout* after t_max of discharge. A blow-up (NaN,
   an overlap above 10 % of a diameter, a grain outside the silo) ends it as *unstable*.

A realization is a pure function of (scene, state): the placement draws from a copy of
``state``; the Brownian force, when sigma > 0, from a stream derived from it.

**Observers** (in the manner of HOOMD-blue's writers): :func:`run_protocol` calls each observer
``obs(event)`` at the protocol's events, in this order: PLACED (step 0), SETTLED (end of
settling, shutter closed), OPENED (shutter removed, same step), WINDOW (after each jam check),
END (carries the result). An observer with an integer attribute ``every`` > 0 is also called
with a FRAME event after every ``every`` time steps (counted from placement; phase "settle" up
to and including the last settling step). Observers read the state and never change it, so a
realization's result is bit-identical with and without them: between two steps the velocity
Verlet state lives entirely in the system's arrays (positions, full-step velocities, forces
F(t), lists, shear histories, the noise stream, the rebuild flag), so n steps run in chunks give
the same bits as n steps in one call (tests/dem/test_protocol.py checks both).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from clog import outcomes
from clog._jit import jit
from clog.dem import integrate as ig
from clog.dem.contact import normal_force, tangential_force
from clog.dem.scene import JITTER, LATTICE_COLUMNS, LATTICE_SPACING, LATTICE_Y0, V_INIT, Scene
from clog.dem.walls import closest_point, silo_of
from clog.rng import next_u64, normal, uniform

Y_EXIT = -2.0
"""Grains whose centre falls below this height (d) have left the silo and are removed."""

PLACED, FRAME, SETTLED, OPENED = "placed", "frame", "settled", "opened"
WINDOW, END = "window", "end"
"""Event kinds, in protocol order (FRAME: every ``every`` steps of an observer that asks)."""

SETTLE, DISCHARGE = "settle", "discharge"
"""Phases: behind the shutter, and after it opened."""


@dataclass(frozen=True)
class DEMResult:
    """One realization's record (units d, tau), in the result schema of clog.outcomes.

    outcome: clog.outcomes code; reason: why it is unstable ('' otherwise); n_out: grains that
    left before the end (jam, empty silo, timeout or blow-up); remaining: grains inside after
    t_remaining of discharge (or at the end, if the run ended before); arch_size: grains in the
    arch (0 unless jammed); n_steps: time steps done (settling included); t_jam_tau: discharge
    time of the last exit before a jam (tau; nan unless jammed, 0 if none left); t_jam_steps:
    the same in time steps (float); flow_rate_per_tau: n_out / discharge time of the last exit
    (grains/tau; 0 if none left); cpu_s: CPU seconds of this thread (observers included);
    max_overlap_d: the largest overlap (d) of any pair or wall contact at any force evaluation;
    arch: the jam's arch, grain indices left to right (empty unless jammed); snapshot: None, or
    the final state (see :func:`snapshot`).
    """

    outcome: int
    reason: str
    n_out: int
    remaining: int
    arch_size: int
    n_steps: int
    t_jam_tau: float
    t_jam_steps: float
    flow_rate_per_tau: float
    cpu_s: float
    max_overlap_d: float
    arch: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    snapshot: dict | None = None


@dataclass(frozen=True)
class Event:
    """What an observer is told: ``kind`` (PLACED ... END), ``phase`` (SETTLE or DISCHARGE),
    ``step`` (time steps since placement), ``time`` (tau since placement, step x dt).

    WINDOW events carry the jam check's verdict (``jammed``) and the arch found at the window's
    end (``arch``, empty if none); END carries the ``result``. ``system`` is the live
    :class:`dem.integrate.System`: read it, never write it.
    """

    kind: str
    phase: str
    step: int
    time: float
    system: ig.System = field(repr=False)
    scene: Scene = field(repr=False)
    jammed: bool = False
    arch: np.ndarray | None = field(default=None, repr=False)
    result: DEMResult | None = field(default=None, repr=False)

    def frame(self) -> dict:
        """A copy of the state for pictures: step, time, phase, pos (n, 2), vel (n, 2), radius,
        alive (bool)."""
        s = self.system
        return {
            "step": self.step,
            "time": self.time,
            "phase": self.phase,
            "pos": np.stack([s.x, s.y], axis=1),
            "vel": np.stack([s.vx, s.vy], axis=1),
            "radius": s.rad.copy(),
            "alive": s.alive.astype(bool),
        }

    def snapshot(self) -> dict:
        """:func:`snapshot` of the current state (contacts and their forces included)."""
        return snapshot(self.system, self.scene)


Observer = Callable[[Event], None]
"""An observer: called with each :class:`Event`; an ``every`` attribute (int > 0) adds FRAMEs."""


class FrameRecorder:
    """Observer that keeps :meth:`Event.frame` at placement, every ``every`` steps, at the end
    of settling and at the end (one frame per step); ``t_open`` is the opening time (tau)."""

    def __init__(self, every: int):
        if not (isinstance(every, int) and not isinstance(every, bool) and every >= 1):
            raise ValueError(f"every must be a positive integer, got {every!r}")
        self.every = every
        self.frames: list[dict] = []
        self.t_open = math.nan

    def __call__(self, ev: Event) -> None:
        if ev.kind == OPENED:
            self.t_open = ev.time
        elif ev.kind in (PLACED, FRAME, SETTLED, END):
            if not self.frames or self.frames[-1]["step"] != ev.step:
                self.frames.append(ev.frame())


class Snapshotter:
    """Observer that keeps the END state's :func:`snapshot` as ``value``."""

    def __init__(self):
        self.value: dict | None = None

    def __call__(self, ev: Event) -> None:
        if ev.kind == END:
            self.value = ev.snapshot()


# -- placement -------------------------------------------------------------------------------------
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
    to the silo's width when 10 columns would not fit below the wall top. ValueError if the
    grains do not fit."""
    a = LATTICE_SPACING
    silo = silo_of(scene)
    top = scene.wall_height - 1.0
    n_rows_max = int(math.floor((top - LATTICE_Y0) / a)) + 1 if top >= LATTICE_Y0 else 0
    hw0 = silo.half_width(LATTICE_Y0) - 0.6
    xs, ys = [], []
    if scene.n_grains <= LATTICE_COLUMNS * n_rows_max and hw0 >= 0.5 * a * (LATTICE_COLUMNS - 1):
        for k in range(scene.n_grains):
            r, c = divmod(k, LATTICE_COLUMNS)
            xs.append(a * (c - 0.5 * (LATTICE_COLUMNS - 1)))
            ys.append(LATTICE_Y0 + a * r)
    else:
        for r in range(n_rows_max):
            y = LATTICE_Y0 + a * r
            hw = silo.half_width(y) - 0.6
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
        mu_wall=getattr(scene, "mu_wall", None), noise_law=scene.noise_law,
        damper_predict=getattr(scene, "damper_predict", True),
    )  # fmt: skip
    silo = silo_of(scene)
    walls = silo.walls(shutter=True)
    geo = silo.geo()
    s = ig.make_system(
        out[0], out[1], out[2], out[3], rad, mass, walls, p, rotation=scene.rotation,
        rng_state=noise_state, geo=geo,
    )  # fmt: skip
    ig.init(s)
    return s


def open_shutter(s: ig.System, scene: Scene) -> None:
    """Remove the shutter: the walls become the silo's walls (and the lid, if any)."""
    ig.set_walls(s, silo_of(scene).walls(shutter=False))


def steps_of(t: float, dt: float) -> int:
    """Time steps in t (tau) at dt: round(t / dt)."""
    return int(round(t / dt))


# -- the step loop ---------------------------------------------------------------------------------
def _check_observers(observers: Iterable) -> tuple[list, list]:
    every_obs, periodic = [], []
    for obs in observers:
        if not callable(obs):
            raise ValueError(f"an observer must be callable, got {type(obs).__name__}")
        every = getattr(obs, "every", 0) or 0
        if not (isinstance(every, int) and not isinstance(every, bool) and every >= 0):
            raise ValueError(f"an observer's every must be a non-negative integer, got {every!r}")
        every_obs.append(obs)
        if every:
            periodic.append((obs, every))
    return every_obs, periodic


class _Loop:
    """The state of one protocol run: the system, the phase and the observers."""

    def __init__(self, scene: Scene, s: ig.System, observers: Iterable, c0: float):
        self.scene, self.s, self.c0 = scene, s, c0
        self.observers, self.periodic = _check_observers(observers)
        self.phase = SETTLE
        self.s_open = 0

    def emit(self, kind: str, **kw) -> None:
        if not self.observers:
            return
        s = self.s
        ev = Event(kind, self.phase, s.steps, s.time, s, self.scene, **kw)
        for obs in self.observers:
            obs(ev)

    def advance(self, n: int) -> int:
        """Step n times, stopping at each FRAME step of a periodic observer; returns the status."""
        s = self.s
        target = s.steps + n
        while s.steps < target:
            nxt = target
            for _, every in self.periodic:
                nxt = min(nxt, (s.steps // every + 1) * every)
            st = ig.step(s, nxt - s.steps)
            if st:
                return st
            step = s.steps
            if any(step % every == 0 for _, every in self.periodic):
                ev = Event(FRAME, self.phase, step, s.time, s, self.scene)
                for obs, every in self.periodic:
                    if step % every == 0:
                        obs(ev)
        return 0

    def unstable(self, status: int, where: str) -> DEMResult:
        s = self.s
        who = int(s.counts[ig.K_WHO])
        reason = f"{ig.status_text(status)} (grain {who}, {where}, t={s.time:.4g} tau)"
        return self.finish(outcomes.UNSTABLE, reason, None, -1)

    def finish(self, outcome, reason: str, arch, remaining: int) -> DEMResult:
        s, dt = self.s, self.scene.dt_eff
        n_out = s.n_out
        last = float(s.ctl[ig.C_LASTEXIT] - self.s_open) if n_out else 0.0
        t_last = last * dt
        rate = n_out / t_last if n_out and t_last > 0 else 0.0
        jammed = outcome == outcomes.JAMMED
        if remaining < 0:
            remaining = int(s.alive.sum())
        arch = np.empty(0, np.int64) if arch is None else np.asarray(arch, np.int64)
        res = DEMResult(
            outcome=int(outcome),
            reason=reason,
            n_out=n_out,
            remaining=int(remaining),
            arch_size=int(arch.size),
            n_steps=s.steps,
            t_jam_tau=t_last if jammed else math.nan,
            t_jam_steps=last if jammed else math.nan,
            flow_rate_per_tau=float(rate),
            cpu_s=time.thread_time() - self.c0,
            max_overlap_d=s.max_overlap,
            arch=arch,
        )
        self.emit(END, arch=arch, result=res)
        return res


KE_CHECK_TAU = 0.5
"""With ``settle_ke``, the pile's kinetic energy is checked every KE_CHECK_TAU of settling."""

SETTLE_KE_SUGGESTED = 1e-3
"""A ``settle_ke`` for the reference scene (m g d per grain): its piles pass it about 15 tau
after placement (mean speed ~0.04 d/tau), against t_settle = 20 tau (docs/dem.md)."""


def kinetic_energy(s: ig.System) -> float:
    """Mean kinetic energy per alive grain (m g d): 0.5 m v^2 + 0.5 I w^2, I = m R^2 / 2, at
    the full-step velocities (0 when none is alive)."""
    a = s.alive.astype(bool)
    if not a.any():
        return 0.0
    m, r = s.mass[a], s.rad[a]
    e = 0.5 * m * (s.vx[a] ** 2 + s.vy[a] ** 2) + 0.25 * m * r * r * s.w[a] ** 2
    return float(e.mean())


def _check_settle_ke(settle_ke) -> None:
    ok = settle_ke is None or (
        isinstance(settle_ke, (int, float))
        and not isinstance(settle_ke, bool)
        and math.isfinite(settle_ke)
        and settle_ke > 0
    )
    if not ok:
        raise ValueError(f"settle_ke must be None or a positive number, got {settle_ke!r}")


def run_protocol(
    scene: Scene, state, observers: Iterable[Observer] = (), settle_ke: float | None = None
) -> DEMResult:
    """One realization of the protocol from the seed ``state`` (uint64[4], clog.rng), telling
    each observer its events (module doc). The result does not depend on the observers.

    ``settle_ke`` (an option, off by default; m g d per grain): end settling early, at the first
    check (every :data:`KE_CHECK_TAU`) where :func:`kinetic_energy` is below it, t_settle at
    the latest. Off, settling always lasts t_settle (the reference protocol); on, the result
    differs from the reference one (docs/dem.md gives its effect on P_jam)."""
    from clog.dem.jam import classify_window

    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a dem.Scene, got {type(scene).__name__}")
    _check_settle_ke(settle_ke)
    c0 = time.thread_time()
    s = build_system(scene, state)
    loop = _Loop(scene, s, observers, c0)
    dt = scene.dt_eff
    loop.emit(PLACED)
    if s.ctl[ig.C_STATUS]:
        return loop.unstable(s.ctl[ig.C_STATUS], "placement")
    n_settle = steps_of(scene.t_settle, dt)
    if settle_ke is None:
        st = loop.advance(n_settle)
    else:
        every = max(1, steps_of(KE_CHECK_TAU, dt))
        st = 0
        while s.steps < n_settle:
            st = loop.advance(min(every, n_settle - s.steps))
            if st or kinetic_energy(s) < settle_ke:
                break
    if st:
        return loop.unstable(st, "settling")
    loop.emit(SETTLED)
    open_shutter(s, scene)
    loop.phase = DISCHARGE
    loop.s_open = s_open = s.steps
    loop.emit(OPENED)
    n_win = max(1, steps_of(scene.jam_window, dt))
    n_max = steps_of(scene.t_max, dt)
    n_rem = steps_of(scene.t_remaining, dt)
    remaining = -1 if n_rem > 0 else int(s.alive.sum())
    # t_remaining past t_max: the grains inside are counted at the end of the run
    marks = sorted(
        {*range(n_win, n_max + 1, n_win), n_max, *([n_rem] if 0 < n_rem <= n_max else [])}
    )
    win_pos = np.stack([s.x, s.y], axis=1)
    win_out = s.n_out
    geo = dict(D=scene.D, wall_angle_deg=scene.wall_angle_deg, wall_height=scene.wall_height)
    silo = silo_of(scene)
    if silo.flat:  # the arch rests on the floor beside the orifice
        geo["supports"] = silo.supports()
    for mark in marks:
        st = loop.advance(mark - (s.steps - s_open))
        if st:
            return loop.unstable(st, "discharge")
        done = s.steps - s_open
        if done == n_rem:
            remaining = int(s.alive.sum())
        alive = s.alive.astype(bool)
        if not alive.any():
            return loop.finish(outcomes.FLOWED, "", None, 0)
        if done % n_win and done != n_max:
            continue
        pos = np.stack([s.x, s.y], axis=1)
        crossed = s.n_out - win_out + int(np.count_nonzero(alive & (s.y < 0.0)))
        vel = np.stack([s.vx, s.vy], axis=1)
        jammed, arch = classify_window(
            win_pos, pos, vel, s.rad, alive, crossed, int(alive.sum()), **geo
        )
        loop.emit(WINDOW, jammed=jammed, arch=arch)
        if jammed:
            return loop.finish(outcomes.JAMMED, "", arch, remaining)
        win_pos = pos
        win_out = s.n_out
    return loop.finish(outcomes.TIMEOUT, "", None, remaining)


def run_realization(
    scene: Scene,
    state,
    snapshot: bool = False,
    observers: Iterable[Observer] = (),
    settle_ke: float | None = None,
) -> DEMResult:
    """:func:`run_protocol`, with the final :func:`snapshot` in the result when ``snapshot``."""
    if not snapshot:
        return run_protocol(scene, state, observers, settle_ke=settle_ke)
    snap = Snapshotter()
    res = run_protocol(scene, state, [*observers, snap], settle_ke=settle_ke)
    return replace(res, snapshot=snap.value)


# -- the state for pictures ------------------------------------------------------------------------
@jit
def _contact_forces(
    x, y, vx, vy, w, rad, mass, start, nbj, psx, wl_i, wl_w, n_wl, wsx, walls,
    n_wmax, k_n, g_n, k_t, g_t, mu, mu_w, friction_on, out_i, out_j, out_fn, out_ft,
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
                ft, _ = tangential_force(
                    k_t, g_t, mass[i], mu_w, fn, u, u, wsx[i * n_wmax + wv], 0.0
                )
            out_i[m] = i
            out_j[m] = -1 - wv
            out_fn[m] = fn
            out_ft[m] = abs(ft)
            m += 1
    return m


def snapshot(s: ig.System, scene: Scene | None = None) -> dict:
    """The current state for pictures: pos (n, 2), vel (n, 2), radius, alive, contacts (m, 2)
    with j = -1 - w for wall w, normal and tangential force magnitudes fn, ft (m g), walls
    (rows ax, ay, bx, by)."""
    cap = int(s.counts[ig.K_PAIRS] + s.counts[ig.K_WALL]) + 1
    oi = np.empty(cap, np.int64)
    oj = np.empty(cap, np.int64)
    fn = np.empty(cap)
    ft = np.empty(cap)
    p = s.par
    m = _contact_forces(
        s.x, s.y, s.vx, s.vy, s.w, s.rad, s.mass, s.start, s.nbj, s.psx,
        s.wl_i, s.wl_w, int(s.counts[ig.K_WALL]), s.wsx, s.walls, ig.N_WALLS_MAX,
        p[0], p[1], p[2], p[3], p[4], p[11], s.friction, oi, oj, fn, ft,
    )  # fmt: skip
    return {
        "pos": np.stack([s.x, s.y], axis=1),
        "vel": np.stack([s.vx, s.vy], axis=1),
        "radius": s.rad.copy(),
        "alive": s.alive.astype(bool),
        "contacts": np.stack([oi[:m], oj[:m]], axis=1),
        "fn": fn[:m].copy(),
        "ft": ft[:m].copy(),
        "walls": s.walls[: s.n_walls].copy(),
    }
