"""Numerical convergence of the DEM and the cost of each answer (work-precision).

For one scene point (D, mu), :func:`run_convergence` runs the DEM protocol over two ladders,

* the **time-step ladder**: dt = t_c / f for f in ``dt_fractions`` at the scene's k_n;
* the **stiffness ladder**: k_n in ``k_ns`` (m g / d) at fixed restitution e (the scene's own
  two-grain restitution, so that only the softness changes), dt = t_c(k_n) / ``k_dt_fraction``,

with the same realization seeds on every rung (common random numbers: realization r starts from
the same placement whatever the rung). Each rung reports P_jam with its 95 % Wilson interval,
the mean number of grains out N_out, the discharge rate while flowing (mean over realizations
that let grains out of n_out / t_last_exit), the largest overlap of the run, the energy error of a
damping-free check run and the CPU seconds per realization. The deviation of each observable
from the ladder's finest rung (smallest dt; stiffest k_n) is drawn against the CPU seconds, and
the cheapest rung whose deviations in P_jam, N_out and flow rate all stay inside the finest
rung's 95 % half-width (and that had no unstable realization) is marked.

:func:`order_check` is the deterministic check that needs no statistics: a compressed 3 x 2
block of discs in a box under gravity, with damping, friction and spins, keeps its contact set
for the whole run, so velocity Verlet must converge at second order (Swope et al., J. Chem.
Phys. 76, 637, 1982; Hairer, Lubich & Wanner, Geometric Numerical Integration, 2006, ch. I.1).

Units: d, m, g, tau = sqrt(d/g). Intervals are 95 % (Wilson for P_jam, 1.96 s.e.m. for means).
See docs/convergence.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd

from clog._jit import jit
from clog.outcomes import UNSTABLE
from clog.rng import realization_seeds
from dem import integrate as ig
from dem.run import build_system, run_realization, snapshot
from dem.scene import Scene, contact_time
from dem.walls import closest_point
from pipeline.errors import ClogError
from pipeline.executors import LocalExecutor
from pipeline.models import params_dict
from pipeline.stats import Z95, summarize
from pipeline.store import Study, write_atomic
from pipeline.sweep import seeding_key

DT_FRACTIONS = (10, 20, 50, 100, 200)
"""Default time-step ladder: dt = t_c / f."""

K_NS = (2e4, 2e5, 2e6)
"""Default stiffness ladder (m g / d)."""

K_DT_FRACTION = 50.0
"""The stiffness ladder's time step: dt = t_c(k_n) / K_DT_FRACTION."""

T_ENERGY = 6.0
"""Length (tau) of the damping-free energy check run: the lattice falls onto the shutter."""

P_GAMMA_N, P_GAMMA_T, P_MU, P_SIGMA = 1, 3, 4, 7
"""Slots of gamma_n, gamma_t, mu and sigma in ``System.par`` (see dem.integrate.make_system)."""

TABLE_NAME = "convergence.csv"
FIGURE_NAME = "convergence.png"
VARIANT = "convergence"

_SCENE_FIELDS = {f.name for f in fields(Scene)}


class ConvergenceError(ClogError, ValueError):
    """Bad input to :func:`run_convergence`: a ValueError that the CLI prints as one line."""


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
    """One protocol realization as plain numbers (outcome, n_out, ..., max_overlap, cpu_s)."""
    res = run_realization(scene, state)
    return {
        "outcome": res.outcome,
        "n_out": res.n_out,
        "remaining": res.remaining,
        "arch_size": int(res.arch.size),
        "t_jam": res.t_jam,
        "flow_rate": res.flow_rate,
        "n_steps": res.n_steps,
        "cpu_s": res.cpu_s,
        "max_overlap": res.max_overlap,
    }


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
    """Total mechanical energy (m g d) of a system at its synchronised full-step velocities."""
    return _energy(
        s.x, s.y, s.vx, s.vy, s.w, s.rad, s.mass, s.alive, s.start, s.nbj,
        int(s.counts[ig.K_WALL]), s.wl_i, s.wl_w, s.walls, float(s.par[0]), float(s.par[5]),
        s.rotation,
    )  # fmt: skip


def energy_check(scene: Scene, state, t_run: float = T_ENERGY, samples: int = 300) -> dict:
    """Energy balance of a damping-free, frictionless copy of ``scene`` (same k_n and dt).

    The grains are placed as in the protocol (build_system), then gamma_n, gamma_t, mu and sigma
    are set to 0 in the system's parameter array (so the Coulomb cap zeroes every tangential
    force), and they fall onto the closed shutter for ``t_run``. Without damping or friction the
    energy is conserved, so the error is the integrator's:
    energy_error = max_t |E(t) - E(0)| / N in m g d per grain, sampled ``samples`` times.
    """
    if not (isinstance(samples, int) and samples > 0):
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    if not (math.isfinite(t_run) and t_run > 0):
        raise ValueError(f"t_run must be a positive finite number, got {t_run!r}")
    s = build_system(scene, state)
    s.par[[P_GAMMA_N, P_GAMMA_T, P_MU, P_SIGMA]] = 0.0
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


def _task(task) -> dict:
    kind, scene, state = task[0], task[1], task[2]
    if kind == "energy":
        return energy_check(scene, state, task[3])
    return realization_record(scene, state)


# -- the ladder run ------------------------------------------------------------------------------
def run_convergence(
    out_dir,
    D: float,
    mu: float,
    runs: int,
    seed: int,
    dt_fractions: Sequence[float] = DT_FRACTIONS,
    k_ns: Sequence[float] = K_NS,
    executor=None,
    progress: Callable[[int, int], Callable[[int], None] | None] | None = None,
    *,
    k_dt_fraction: float = K_DT_FRACTION,
    t_energy: float = T_ENERGY,
    **scene_overrides,
) -> pd.DataFrame:
    """Run both ladders at (D, mu), write ``convergence.csv`` and ``convergence.png``.

    out_dir: a study folder (created if absent); every realization is recorded in its
    study.sqlite (variant "convergence", max_overlap in ``extra``) as it finishes, so a rerun
    resumes. runs: realizations per rung; seed: the study seed (realization r of every rung
    uses realization_seeds(seed, seeding_key("dem", base scene), r, r + 1)). executor: an entered
    executor (default: a LocalExecutor on all cores); ``progress(total, already_done)`` may
    return a callback that is told how many realizations just finished (total = distinct rungs
    x runs; the energy checks are not counted). Returns the table (one row per ladder rung; see
    docs/convergence.md for the columns). Bad input raises :class:`ConvergenceError` (a
    ValueError and a ClogError) before anything runs.
    """
    try:
        if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
            raise ValueError(f"runs must be a positive integer, got {runs!r}")
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if not (isinstance(t_energy, int | float) and math.isfinite(t_energy) and t_energy > 0):
            raise ValueError(f"t_energy must be a positive finite number, got {t_energy!r}")
        rungs = convergence_rungs(D, mu, dt_fractions, k_ns, k_dt_fraction, **scene_overrides)
        base = Scene(D=D, mu=mu, **scene_overrides)
    except ValueError as exc:
        raise ConvergenceError(str(exc)) from None
    states = realization_seeds(seed, seeding_key("dem", base), 0, runs)
    scenes = list(dict.fromkeys(r.scene for r in rungs))
    out = Path(out_dir)
    with Study.create(out) as study:
        pids = [study.point_id("dem", params_dict(sc), VARIANT) for sc in scenes]
        tasks = []
        for sc, pid in zip(scenes, pids, strict=True):
            key = _energy_key(pid, seed, t_energy)
            if study.get_meta(key) is None:
                tasks.append(("energy", sc, states[0], float(t_energy), pid))
            done = study.done(pid, seed)
            tasks += [("real", sc, states[r], r, pid) for r in range(runs) if r not in done]
        if tasks:
            n_real = sum(t[0] == "real" for t in tasks)
            total = len(scenes) * runs
            cb = progress(total, total - n_real) if progress else None
            for sc in scenes:  # compile or load each kernel variant before the threads start
                system_energy(build_system(sc, states[0]))
            if executor is None:
                with LocalExecutor() as ex:
                    _execute(study, ex, tasks, seed, t_energy, cb)
            else:
                _execute(study, executor, tasks, seed, t_energy, cb)
        rows = study.realizations("dem")
        energy = {pid: study.get_meta(_energy_key(pid, seed, t_energy)) for pid in pids}
    rows = rows[(rows["seed"] == seed) & (rows["r"] < runs) & rows["point_id"].isin(pids)]
    per_scene = {}
    for sc, pid in zip(scenes, pids, strict=True):
        per_scene[sc] = _rung_summary(rows[rows["point_id"] == pid], energy[pid])
    table = convergence_table(rungs, per_scene)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / TABLE_NAME, lambda tmp: table.to_csv(tmp, index=False))
    ax = work_precision(table, title=f"DEM convergence at D={D:g}, mu={mu:g} ({runs} runs/rung)")
    from pipeline.figures import save

    save(ax[0], out / FIGURE_NAME)
    return table


def _energy_key(pid: int, seed: int, t_energy: float) -> str:
    return f"convergence_energy:{pid}:{seed}:{float(t_energy)!r}"


def _execute(study, executor, tasks, seed, t_energy, progress) -> None:
    for task, res in executor.map_unordered(_task, tasks):
        pid = task[4]
        if task[0] == "energy":
            study.set_meta(_energy_key(pid, seed, t_energy), res)
            continue
        rec = {k: [v] for k, v in res.items() if k != "max_overlap"}
        rec["extra"] = [{"max_overlap": res["max_overlap"]}]
        study.record(pid, seed, [task[3]], rec)
        if progress is not None:
            progress(1)


def _mean_sem(v: np.ndarray) -> tuple[float, float]:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    sem = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return float(v.mean()), sem


def _rung_summary(rows: pd.DataFrame, energy: dict | None) -> dict:
    import json

    outcome = rows["outcome"].to_numpy()
    s = summarize(outcome, rows["n_out"], rows["remaining"], rows["cpu_s"])
    ok = outcome != UNSTABLE
    n_out = rows["n_out"].to_numpy(float)
    flow = rows["flow_rate"].to_numpy(float)
    flowing = ok & (n_out > 0)
    over = np.array([json.loads(x).get("max_overlap", math.nan) for x in rows["extra"]], float)
    fm, fs = _mean_sem(flow[flowing])
    om, osem = _mean_sem(over[ok])
    cpu = rows["cpu_s"].to_numpy(float)
    return {
        **{k: s[k] for k in ("runs", "n_jammed", "n_flowed", "n_timeout", "n_unstable")},
        **{k: s[k] for k in ("p_jam", "p_jam_low", "p_jam_high", "p_jam_halfwidth")},
        "n_out_mean": s["n_out_mean"],
        "n_out_sem": s["n_out_sem"],
        "flow_rate_mean": fm,
        "flow_rate_sem": fs,
        "n_flowing": int(flowing.sum()),
        "max_overlap_mean": om,
        "max_overlap_sem": osem,
        "max_overlap_max": float(np.nanmax(over)) if np.isfinite(over).any() else math.nan,
        "energy_error": (energy or {}).get("energy_error", math.nan),
        "cpu_s_mean": float(cpu.mean()) if cpu.size else math.nan,
        "cpu_s_total": float(cpu.sum()),
    }


def convergence_table(rungs: Sequence[Rung], per_scene: dict) -> pd.DataFrame:
    """One row per rung: its summary, deviations from its ladder's finest rung, acceptance.

    d_X = X - X_finest with d_X_err = 1.96 sqrt(sem^2 + sem_finest^2) (P_jam: the two Wilson
    half-widths in quadrature). A rung is acceptable when it has no unstable realization and its
    deviations stay inside the finest rung's statistical interval: |d_p_jam| <= the finest
    Wilson half-width, |d_n_out| and |d_flow_rate| <= 1.96 s.e.m. of the finest means (an
    undefined finest value agrees only with an undefined one); ``cheapest`` marks the
    acceptable rung of least CPU time in each ladder.
    """
    rows = []
    for r in rungs:
        sc = r.scene
        rows.append(
            {
                "ladder": r.ladder,
                "k_n": r.k_n,
                "dt": sc.dt_eff,
                "dt_fraction": r.dt_fraction,
                "t_c": sc.t_c,
                "gamma_n": sc.gamma_n_eff,
                "e": sc.e_eff,
                **per_scene[sc],
            }
        )
    t = pd.DataFrame(rows)
    t["finest"] = False
    for name in ("d_p_jam", "d_p_jam_err", "d_n_out", "d_n_out_err", "d_flow_rate",
                 "d_flow_rate_err", "d_max_overlap", "d_max_overlap_err"):  # fmt: skip
        t[name] = math.nan
    t["acceptable"] = False
    t["cheapest"] = False
    for ladder, g in t.groupby("ladder", sort=False):
        fine = g.index[g["k_n"].argmax()] if ladder == "k_n" else g.index[g["dt_fraction"].argmax()]
        t.loc[fine, "finest"] = True
        f = t.loc[fine]
        t.loc[g.index, "d_p_jam"] = g["p_jam"] - f["p_jam"]
        t.loc[g.index, "d_p_jam_err"] = np.hypot(g["p_jam_halfwidth"], f["p_jam_halfwidth"])
        for obs in ("n_out", "flow_rate", "max_overlap"):
            t.loc[g.index, f"d_{obs}"] = g[f"{obs}_mean"] - f[f"{obs}_mean"]
            t.loc[g.index, f"d_{obs}_err"] = Z95 * np.hypot(g[f"{obs}_sem"], f[f"{obs}_sem"])
        ok = (g["n_unstable"] == 0) & (g["runs"] > 0)
        ok &= _within(t.loc[g.index, "d_p_jam"], f["p_jam_halfwidth"], g["p_jam"], f["p_jam"])
        for obs in ("n_out", "flow_rate"):
            d = t.loc[g.index, f"d_{obs}"]
            ok &= _within(d, Z95 * f[f"{obs}_sem"], g[f"{obs}_mean"], f[f"{obs}_mean"])
        ok.loc[fine] = bool(f["n_unstable"] == 0 and f["runs"] > 0)
        t.loc[g.index, "acceptable"] = ok
        if ok.any():
            t.loc[g.loc[ok, "cpu_s_mean"].idxmin(), "cheapest"] = True
    return t


def _within(d: pd.Series, tol: float, v: pd.Series, v_fine: float) -> pd.Series:
    """|d| <= tol (+1e-12); where the finest value is undefined, agree iff v is undefined too."""
    if not math.isfinite(v_fine):
        return v.astype(float).isna()
    if not math.isfinite(tol):
        return d.astype(float).abs() <= 1e-12
    return d.astype(float).abs() <= tol + 1e-12


# -- the work-precision diagram ------------------------------------------------------------------
_PANELS = (
    ("p_jam", r"$\Delta P_\mathrm{jam}$"),
    ("n_out", r"$\Delta \langle N_\mathrm{out}\rangle$"),
    ("flow_rate", r"$\Delta$ flow rate [grains/$\tau$]"),
    ("max_overlap", r"$\Delta$ mean max overlap [d]"),
)


def work_precision(table: pd.DataFrame, ax=None, title: str | None = None):
    """Deviation from each ladder's finest rung against CPU seconds per realization.

    One panel per observable (P_jam, N_out, flow rate, max overlap) with 95 % error bars of the
    difference and the finest rung's 95 % interval shaded, plus the energy error of the
    damping-free check run (log-log). The cheapest acceptable rung of each ladder is ringed.
    ``ax``: an array of 6 axes, or None. Returns the axes array.
    """
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    from pipeline import figures  # noqa: F401  (selects the Agg backend)

    if ax is None:
        fig, ax = plt.subplots(2, 3, figsize=(13, 7.5), constrained_layout=True)
    axes = np.asarray(ax).ravel()
    styles = {"dt": ("o-", "C0", "time step ladder"), "k_n": ("s--", "C1", "stiffness ladder")}
    for ladder, g in table.groupby("ladder", sort=False):
        fmt, col, label = styles.get(ladder, ("^-", "C2", ladder))
        g = g.sort_values("cpu_s_mean")
        f = g[g["finest"]].iloc[0]
        x = g["cpu_s_mean"].to_numpy(float)
        for a, (obs, ylab) in zip(axes, _PANELS, strict=False):
            y = g[f"d_{obs}"].to_numpy(float)
            e = np.nan_to_num(g[f"d_{obs}_err"].to_numpy(float))
            a.errorbar(x, y, yerr=e, fmt=fmt, color=col, ms=4, capsize=3, label=label)
            tol = f["p_jam_halfwidth"] if obs == "p_jam" else Z95 * f[f"{obs}_sem"]
            if math.isfinite(tol):
                a.axhspan(-tol, tol, color=col, alpha=0.12, lw=0)
            for xi, yi, lab in zip(x, y, _labels(g), strict=True):
                if math.isfinite(yi):
                    a.annotate(lab, (xi, yi), fontsize=6, xytext=(3, 3), textcoords="offset points")
            c = g[g["cheapest"]]
            if len(c):
                a.plot(c["cpu_s_mean"], c[f"d_{obs}"], "o", ms=13, mfc="none", mec=col, mew=1.5)
            a.axhline(0.0, color="0.5", lw=0.6)
            a.set_xscale("log")
            a.xaxis.set_minor_formatter(NullFormatter())
            a.set_xlabel("CPU seconds per realization")
            a.set_ylabel(ylab)
        ee = g["energy_error"].to_numpy(float)
        ok = np.isfinite(ee) & (ee > 0)
        if ok.any():
            axes[4].loglog(x[ok], ee[ok], fmt, color=col, ms=4, label=label)
    axes[4].xaxis.set_minor_formatter(NullFormatter())
    axes[4].set_xlabel("CPU seconds per realization")
    axes[4].set_ylabel("energy error, damping-free run [m g d / grain]")
    axes[0].legend(fontsize=7)
    axes[5].axis("off")
    axes[5].text(
        0.0,
        0.95,
        "deviation from the finest rung of each ladder\n(smallest dt; stiffest $k_n$)\n"
        "bars: 95 % of the difference\nshaded: the finest rung's 95 % interval\n"
        "ringed: cheapest rung with P_jam, N_out and\nflow rate inside that interval\n"
        "labels: t_c/dt or k_n",
        va="top",
        fontsize=9,
        transform=axes[5].transAxes,
    )
    axes[0].figure.suptitle(title or "DEM work-precision")
    return axes


def _labels(g: pd.DataFrame) -> list[str]:
    if g["ladder"].iloc[0] == "k_n":
        return [f"{k:.0e}" for k in g["k_n"]]
    return [f"/{f:g}" for f in g["dt_fraction"]]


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
