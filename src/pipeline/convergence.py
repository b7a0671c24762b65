"""The DEM convergence study: the dt and k_n ladders run as a sweep into a study folder, the
table that compares each rung with its ladder's finest, and the work-precision figure.

The numerics (the rungs, one realization record, the energy check, the order check) are
:mod:`dem.validation`. For one scene point (D, mu), :func:`run_convergence` runs every rung of
both ladders (:func:`dem.validation.convergence_rungs`) with the same realization seeds
(common random numbers: realization r starts from the same placement whatever the rung),
recording each realization in the study as it finishes. Each rung reports P_jam with its 95 %
Wilson interval, the mean number of grains out N_out, the discharge rate while flowing (mean over
realizations that let grains out of flow_rate_per_tau = n_out / t_last_exit), the largest
overlap of the run, the energy error of a damping-free check run and the CPU seconds per
realization. The deviation of each observable from the ladder's finest rung (smallest dt;
stiffest k_n) is drawn against the CPU seconds, and the cheapest rung whose deviations in P_jam,
N_out and flow rate all stay inside the finest rung's 95 % half-width (and that had no unstable
realization) is marked.

Units: d, m, g, tau = sqrt(d/g). Intervals are 95 % (Wilson for P_jam, 1.96 s.e.m. for means).
See docs/convergence.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from clog.dem.protocol import build_system
from clog.dem.scene import Scene
from clog.dem.validation import (
    DT_FRACTIONS,
    K_DT_FRACTION,
    K_NS,
    T_ENERGY,
    Rung,
    convergence_rungs,
    energy_check,
    order_check,
    realization_record,
    system_energy,
)
from clog.fingerprint import fingerprint
from clog.outcomes import UNSTABLE
from clog.pipeline.errors import ClogError, raise_if_stopped
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.models import params_dict
from clog.pipeline.results import ConvergenceResult
from clog.pipeline.stats import Z95, summarize
from clog.pipeline.store import Study, write_atomic
from clog.pipeline.sweep import seeding_key
from clog.rng import realization_seeds

TABLE_NAME = "convergence.csv"
FIGURE_NAME = "convergence.png"
VARIANT = "convergence"


class ConvergenceError(ClogError, ValueError):
    """Bad input to :func:`run_convergence`: a ValueError that the CLI prints as one line."""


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
) -> ConvergenceResult:
    """Run both ladders at (D, mu), write ``convergence.csv`` and ``convergence.png``; store
    and return the :class:`~clog.pipeline.results.ConvergenceResult` (its ``table``, and its
    ``order``: the scheme's order of accuracy, :func:`clog.dem.validation.order_check` at mu).

    out_dir: a study folder (created if absent); every realization is recorded in its
    study.sqlite (variant "convergence", max_overlap_d in ``extra``) as it finishes, so a rerun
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
    oc = order_check(mu=mu)
    order = {k: (bool(v) if isinstance(v, bool | np.bool_) else float(v))
             for k, v in oc.items() if k in ORDER_KEYS}  # fmt: skip
    result = ConvergenceResult(
        D=float(D),
        mu=float(mu),
        runs=int(runs),
        seed=int(seed),
        fingerprint=fingerprint("dem"),
        order=order,
        table=table,
    )
    with Study.open(out) as study:
        study.put_result(f"convergence:D={float(D)!r}:mu={float(mu)!r}", result)
    write_atomic(out / TABLE_NAME, lambda tmp: table.to_csv(tmp, index=False))
    ax = work_precision(table, title=f"DEM convergence at D={D:g}, mu={mu:g} ({runs} runs/rung)")
    from clog.pipeline.figures import save

    save(ax[0], out / FIGURE_NAME)
    return result


ORDER_KEYS = ("order", "order_velocity", "n_contacts", "contacts_changed")
"""What a convergence result keeps of :func:`clog.dem.validation.order_check`."""


def _energy_key(pid: int, seed: int, t_energy: float) -> str:
    return f"convergence_energy:{pid}:{seed}:{float(t_energy)!r}"


def _execute(study, executor, tasks, seed, t_energy, progress) -> None:
    for task, res in executor.map_unordered(_task, tasks):
        pid = task[4]
        if task[0] == "energy":
            study.set_meta(_energy_key(pid, seed, t_energy), res)
            continue
        rec = {k: [v] for k, v in res.items() if k != "max_overlap_d"}
        rec["extra"] = [{"max_overlap_d": res["max_overlap_d"]}]
        study.record(pid, seed, [task[3]], rec)
        if progress is not None:
            progress(1)
        raise_if_stopped()


def _mean_sem(v: np.ndarray) -> tuple[float, float]:
    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    sem = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
    return float(v.mean()), sem


def _overlap(extra: str) -> float:
    """max_overlap_d (d) of a stored realization's extra JSON (NaN if absent)."""
    e = json.loads(extra)
    return e.get("max_overlap_d", e.get("max_overlap", math.nan))


def _rung_summary(rows: pd.DataFrame, energy: dict | None) -> dict:
    outcome = rows["outcome"].to_numpy()
    s = summarize(outcome, rows["n_out"], rows["remaining"], rows["cpu_s"])
    ok = outcome != UNSTABLE
    n_out = rows["n_out"].to_numpy(float)
    flow = rows["flow_rate_per_tau"].to_numpy(float)
    flowing = ok & (n_out > 0)
    over = np.array([_overlap(x) for x in rows["extra"]], float)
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

    from clog.pipeline import figures  # noqa: F401  (selects the Agg backend)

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
