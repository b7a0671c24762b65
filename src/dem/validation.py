"""Numerical checks of the DEM: the time-step and stiffness ladders, the energy balance of a
damping-free run, and the convergence order of velocity Verlet.

* :func:`convergence_rungs`: the **time-step ladder** dt = t_c / f for f in ``dt_fractions`` at
  the scene's k_n, and the **stiffness ladder** k_n in ``k_ns`` (m g / d) at fixed restitution e
  (the scene's own two-grain restitution, so that only the softness changes), dt = t_c(k_n) /
  ``k_dt_fraction``. :func:`realization_record` runs one protocol realization of a rung
  (:func:`dem.run_realization`) as plain numbers; pipeline.convergence runs the ladder as a
  study and compares the rungs.
* :func:`energy_check`: the protocol's placement (:func:`dem.protocol.build_system`) without
  damping, friction or noise falls onto the shutter; the energy drift is the integrator's error.
* :func:`order_check` is the deterministic check that needs no statistics: a compressed 3 x 2
  block of discs in a box under gravity, with damping, friction and spins, keeps its contact set
  for the whole run, so velocity Verlet must converge at second order (Swope et al., J. Chem.
  Phys. 76, 637, 1982; Hairer, Lubich & Wanner, Geometric Numerical Integration, 2006, ch. I.1).

Units: d, m, g, tau = sqrt(d/g). See docs/convergence.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from clog._jit import jit
from clog.dem import integrate as ig
from clog.dem.protocol import build_system, run_realization, snapshot
from clog.dem.run import BATCH_KEYS
from clog.dem.scene import Scene, contact_time
from clog.dem.walls import closest_point

DT_FRACTIONS = (10, 20, 50, 100, 200)
"""Default time-step ladder: dt = t_c / f."""

K_NS = (2e4, 2e5, 2e6)
"""Default stiffness ladder (m g / d)."""

K_DT_FRACTION = 50.0
"""The stiffness ladder's time step: dt = t_c(k_n) / K_DT_FRACTION."""

T_ENERGY = 6.0
"""Length (tau) of the damping-free energy check run: the lattice falls onto the shutter."""

P_GAMMA_N, P_GAMMA_T, P_MU, P_SIGMA, P_MU_WALL = 1, 3, 4, 7, 11
"""Slots of gamma_n, gamma_t, mu, sigma and mu_wall in ``System.par`` (integrate.make_system)."""

_SCENE_FIELDS = {f.name for f in fields(Scene)}


@dataclass(frozen=True)
class Rung:
    """One rung of a ladder: ``ladder`` is "dt" or "k_n"; dt_fraction = t_c / dt."""

    ladder: str
    k_n: float
    dt_fraction: float
    scene: Scene


def _positive_list(name: str, values) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of positive numbers, got {values!r}") from None
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise ValueError(f"{name} must be a non-empty sequence of positive numbers, got {values!r}")
    if len(set(vals)) != len(vals):
        raise ValueError(f"{name} must not repeat a value, got {values!r}")
    return vals


def convergence_rungs(
    D: float,
    mu: float,
    dt_fractions: Sequence[float] = DT_FRACTIONS,
    k_ns: Sequence[float] = K_NS,
    k_dt_fraction: float = K_DT_FRACTION,
    **scene_overrides,
) -> list[Rung]:
    """The rungs of both ladders, finest last in each. ValueError on a bad field or an unstable dt.

    dt ladder: ``replace(base, dt=base.t_c / f)``; k_n ladder: the base scene with k_n and the
    base's restitution e (gamma_n re-derived), dt = t_c(k_n) / k_dt_fraction; the rung with the
    base's own k_n is the base scene itself, so it is shared with the dt ladder when
    k_dt_fraction is one of dt_fractions.
    """
    bad = sorted(set(scene_overrides) - _SCENE_FIELDS)
    if bad:
        raise ValueError(f"{bad[0]} is not a DEM scene field")
    for name in ("dt", "D", "mu"):
        if name in scene_overrides:
            raise ValueError(f"{name} is set by the convergence ladder, not as a scene override")
    fr = sorted(_positive_list("dt_fractions", dt_fractions))
    ks = sorted(_positive_list("k_ns", k_ns))
    (kdf,) = _positive_list("k_dt_fraction", [k_dt_fraction])
    base = Scene(D=D, mu=mu, **scene_overrides)
    rungs = []
    for f in fr:
        rungs.append(Rung("dt", base.k_n, f, _ladder_scene(base, f, "dt_fractions")))
    for k in ks:
        if k == base.k_n:
            sc = base
        else:
            try:
                sc = replace(base, k_n=k, gamma_n=None, e=base.e_eff, dt=None)
            except ValueError as exc:
                raise ValueError(f"k_ns: k_n={k:g}: {exc}") from None
        rungs.append(Rung("k_n", k, kdf, _ladder_scene(sc, kdf, "k_dt_fraction")))
    return rungs


def _ladder_scene(sc: Scene, f: float, field: str) -> Scene:
    try:
        return replace(sc, dt=sc.t_c / f)
    except ValueError as exc:
        raise ValueError(f"{field}: t_c/{f:g} at k_n={sc.k_n:g} is refused: {exc}") from None


# -- one realization, one energy check ---------------------------------------------------------
def realization_record(scene: Scene, state) -> dict:
    """One protocol realization as plain numbers, keyed as dem.run.BATCH_KEYS (outcome, n_out,
    ..., cpu_s, max_overlap_d)."""
    res = run_realization(scene, state)
    return {k: getattr(res, k) for k in BATCH_KEYS}


@jit
def _energy(x, y, vx, vy, w, rad, mass, alive, start, nbj, n_wl, wl_i, wl_w, walls, k_n, g, rot):
    """Total energy (m g d): sum m v^2/2 + I w^2/2 + m g y + k_n delta^2/2 over pair and wall
    contacts (the walls' springs included; I = m R^2 / 2)."""
    e = 0.0
    n = x.size
    for i in range(n):
        if alive[i]:
            e += 0.5 * mass[i] * (vx[i] * vx[i] + vy[i] * vy[i]) + mass[i] * g * y[i]
            if rot:
                e += 0.25 * mass[i] * rad[i] * rad[i] * w[i] * w[i]
    for i in range(n):
        for k in range(start[i], start[i + 1]):
            j = nbj[k]
            dx = x[i] - x[j]
            dy = y[i] - y[j]
            rs = rad[i] + rad[j]
            r2 = dx * dx + dy * dy
            if r2 < rs * rs:
                d = rs - math.sqrt(r2)
                e += 0.5 * k_n * d * d
    for k in range(n_wl):
        i = wl_i[k]
        wv = wl_w[k]
        cx, cy = closest_point(x[i], y[i], walls[wv, 0], walls[wv, 1], walls[wv, 2], walls[wv, 3])
        dx = x[i] - cx
        dy = y[i] - cy
        r2 = dx * dx + dy * dy
        if r2 < rad[i] * rad[i]:
            d = rad[i] - math.sqrt(r2)
            e += 0.5 * k_n * d * d
    return e


def system_energy(s: ig.System) -> float:
    """Total mechanical energy (m g d) of a system at its synchronised full-step velocities
    (the spins' energy too: zero for grains that do not spin, constant without friction)."""
    return _energy(
        s.x, s.y, s.vx, s.vy, s.w, s.rad, s.mass, s.alive, s.start, s.nbj,
        int(s.counts[ig.K_WALL]), s.wl_i, s.wl_w, s.walls, float(s.par[0]), float(s.par[5]),
        True,
    )  # fmt: skip


def energy_check(scene: Scene, state, t_run: float = T_ENERGY, samples: int = 300) -> dict:
    """Energy balance of a damping-free, frictionless copy of ``scene`` (same k_n and dt).

    The grains are placed as in the protocol (build_system), then gamma_n, gamma_t, mu (grains
    and walls) and sigma are set to 0 in the system's parameter array (so the Coulomb cap zeroes
    every tangential force), and they fall onto the closed shutter for ``t_run``. Without
    damping or friction the energy is conserved, so the error is the integrator's:
    energy_error = max_t |E(t) - E(0)| / N in m g d per grain, sampled ``samples`` times.
    """
    if not (isinstance(samples, int) and samples > 0):
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    if not (math.isfinite(t_run) and t_run > 0):
        raise ValueError(f"t_run must be a positive finite number, got {t_run!r}")
    s = build_system(scene, state)
    s.par[[P_GAMMA_N, P_GAMMA_T, P_MU, P_SIGMA, P_MU_WALL]] = 0.0
    ig.init(s)
    e0 = system_energy(s)
    n_total = max(1, int(round(t_run / scene.dt_eff)))
    bounds = np.unique(np.linspace(0, n_total, samples + 1).round().astype(np.int64))
    err = 0.0
    status = int(s.ctl[ig.C_STATUS])
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if status:
            break
        status = ig.step(s, int(b - a))
        err = max(err, abs(system_energy(s) - e0))
    return {
        "energy_error": err / scene.n_grains if status == 0 else math.nan,
        "energy_status": status,
        "energy_t": s.time,
    }


# -- deterministic order check --------------------------------------------------------------------
BOX_OVERLAP = 0.01
"""Overlap (d) of every contact of the compressed box block at rest."""


def _box_system(k_n, gamma_n, mu, rotation, dt, shift, vel, spin):
    """3 x 2 discs (d = 1, m = 1) on a square lattice of spacing 1 - BOX_OVERLAP in a box whose
    floor, lid and side walls overlap the outer discs by BOX_OVERLAP (every contact is pressed),
    each disc then displaced by ``shift`` (6, 2)."""
    a = 1.0 - BOX_OVERLAP
    x = np.array([-a, 0.0, a, -a, 0.0, a])
    y0 = 0.5 - BOX_OVERLAP
    y = np.array([y0, y0, y0, y0 + a, y0 + a, y0 + a])
    x = x + shift[:, 0]
    y = y + shift[:, 1]
    xw = a + 0.5 - BOX_OVERLAP
    top = y0 + a + 0.5 - BOX_OVERLAP
    walls = np.array(
        [[-3, 0, 3, 0], [-3, top, 3, top], [-xw, -2, -xw, 4], [xw, -2, xw, 4]], dtype=float
    )
    p = ig.Params(
        k_n=k_n, gamma_n=gamma_n, k_t=k_n * 2.0 / 7.0, gamma_t=0.5 * gamma_n, mu=mu, g=1.0, dt=dt
    )
    n = x.size
    s = ig.make_system(
        x, y, vel[:, 0], vel[:, 1], np.full(n, 0.5), np.ones(n), walls, p, w=spin,
        rotation=rotation,
    )  # fmt: skip
    ig.init(s)
    return s


@jit
def _gaps(x, y, rad, walls, n_walls, out):
    """Gaps (d; negative: overlap) of every pair i < j, then of every (grain, wall)."""
    n = x.size
    m = 0
    for i in range(n):
        for j in range(i + 1, n):
            out[m] = math.hypot(x[i] - x[j], y[i] - y[j]) - rad[i] - rad[j]
            m += 1
    for w in range(n_walls):
        for i in range(n):
            cx, cy = closest_point(x[i], y[i], walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3])
            out[m] = math.hypot(x[i] - cx, y[i] - cy) - rad[i]
            m += 1
    return m


def _contact_mask(s) -> tuple[np.ndarray, float]:
    """Which pairs and (grain, wall) pairs overlap, and the smallest |overlap or gap| (d)."""
    n = s.x.size
    out = np.empty(n * (n - 1) // 2 + n * s.n_walls)
    _gaps(s.x, s.y, s.rad, s.walls, s.n_walls, out)
    return out < 0.0, float(np.min(np.abs(out)))


def order_check(
    k_n: float = 2e5,
    gamma_n: float = 50.0,
    mu: float = 0.5,
    rotation: bool = True,
    fractions: Sequence[float] = (20, 40, 80, 160),
    refine: int = 4,
    n_tc: int = 10,
    x_pert: float = 0.003,
    v_pert: float = 0.0,
    seed: int = 0,
) -> dict:
    """Convergence order of velocity Verlet on a trajectory whose contacts never open or close.

    The compressed 3 x 2 block (:func:`_box_system`, gravity on, zero shear history) starts
    with its discs displaced by U(-x_pert, x_pert) d and random velocities and spins of scale
    ``v_pert`` (d/tau; np.random.default_rng(seed)) and runs for n_tc
    collision times t_c (two grains, m_eff = m/2) with dt = t_c / f for f in ``fractions`` and a
    reference dt = t_c / (refine max f). The error is the largest |x - x_ref| (positions) and
    |v - v_ref| (velocities) at the end; the order is the least-squares slope of log error
    against log dt. Every step of every run checks the contact set (contacts_changed); every
    step of the reference run checks the friction ratio |F_t| / (mu |F_n|) (slid when it
    reaches 1). Returns a dict of the results.
    """
    fr = sorted(_positive_list("fractions", fractions))
    if len(fr) < 2:
        raise ValueError(f"fractions must hold at least two time steps, got {fractions!r}")
    if not (isinstance(refine, int) and refine >= 2):
        raise ValueError(f"refine must be an integer >= 2, got {refine!r}")
    if not (isinstance(n_tc, int) and n_tc >= 1):
        raise ValueError(f"n_tc must be a positive integer, got {n_tc!r}")
    if not (math.isfinite(v_pert) and v_pert >= 0):
        raise ValueError(f"v_pert must be a non-negative finite number, got {v_pert!r}")
    if not (math.isfinite(x_pert) and 0 <= x_pert < 0.5 * BOX_OVERLAP):
        raise ValueError(f"x_pert must be in [0, {0.5 * BOX_OVERLAP:g}), got {x_pert!r}")
    tc = contact_time(k_n, gamma_n, 0.5)
    if not math.isfinite(tc):
        raise ValueError(f"gamma_n={gamma_n:g} overdamps the contact (no finite t_c)")
    rng = np.random.default_rng(seed)
    shift = x_pert * rng.uniform(-1.0, 1.0, size=(6, 2))
    vel = v_pert * rng.uniform(-1.0, 1.0, size=(6, 2))
    spin = (v_pert / 0.5) * rng.uniform(-1.0, 1.0, size=6) if rotation else None
    ref_f = refine * fr[-1]
    finals, changed, margin, ratio, n_contacts = {}, False, math.inf, 0.0, 0
    for f in [*fr, ref_f]:
        n_steps = int(round(n_tc * f))
        s = _box_system(k_n, gamma_n, mu, rotation, tc / f, shift, vel, spin)
        mask0, m0 = _contact_mask(s)
        n_contacts = int(mask0.sum())
        margin = min(margin, m0)
        for _ in range(n_steps):
            st = ig.step(s, 1)
            if st:
                raise RuntimeError(f"order check blew up: {ig.status_text(st)}")
            mask, m = _contact_mask(s)
            margin = min(margin, m)
            changed |= not np.array_equal(mask, mask0)
            if mu > 0 and f == ref_f:
                snap = snapshot(s)
                fn = np.abs(snap["fn"])
                ratio = max(ratio, float(np.max(snap["ft"] / (mu * np.maximum(fn, 1e-300)))))
        finals[f] = (np.stack([s.x, s.y], 1).copy(), np.stack([s.vx, s.vy], 1).copy(), s.time)
    xr, vr, _ = finals[ref_f]
    dts = np.array([tc / f for f in fr])
    ex = np.array([np.max(np.abs(finals[f][0] - xr)) for f in fr])
    ev = np.array([np.max(np.abs(finals[f][1] - vr)) for f in fr])
    return {
        "order": float(np.polyfit(np.log(dts), np.log(ex), 1)[0]),
        "order_velocity": float(np.polyfit(np.log(dts), np.log(ev), 1)[0]),
        "dt": dts.tolist(),
        "error": ex.tolist(),
        "error_velocity": ev.tolist(),
        "dt_reference": tc / ref_f,
        "t_run": finals[ref_f][2],
        "t_c": tc,
        "n_contacts": n_contacts,
        "contacts_changed": bool(changed),
        "contact_margin": margin,
        "friction_ratio": ratio,
        "slid": bool(ratio >= 1.0),
    }
