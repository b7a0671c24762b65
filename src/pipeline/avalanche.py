"""The intermittent-flow experiment of ``clog avalanche``: recirculating runs of either model
over a grid of (D, mu, sigma, tap), stored in a study, cut into avalanches and summarised.

Each realization is one recirculating run (:mod:`clog.ca.flow`, :mod:`clog.dem.flow`) of
``avalanches + 1`` clogs; its every exit step is stored (``extra``), so the study resumes,
survives SIGKILL and runs on Dask as a screen does, and every table is recomputed from the
stored exits. Tables (written into the study folder):

- ``avalanches.csv``: one row per avalanche: point_id, model, D, mu, sigma, tap, gap (the clog
  threshold, model time), realization,
  index (0 is the first after opening), size, arrest_time (model time: tau for the DEM, CA
  steps for the CA; NaN if the run ended in the avalanche), censored (the clog was unbroken at
  the end), kept (False for the first avalanche after opening, which starts from the settled
  pile, and for a last one cut by the end of the run; the statistics use the kept rows only).
- ``avalanche_summary.csv``: one row per point: the mean size <s> with its 95 % interval, the
  exponential tail's scale, the arrest-time tail exponent alpha with its interval (censored
  maximum likelihood), its goodness-of-fit p-value alpha_gof_p and alpha_note (why alpha is
  empty where it is: :func:`alpha_stats`), and the flow rate W from the steady window with its
  interval and standard error, with their units.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from clog.fingerprint import fingerprint
from clog.flow import decode_steps, segment
from clog.pipeline.errors import ClogError
from clog.pipeline.models import get_model
from clog.pipeline.progress import close as close_progress
from clog.pipeline.results import AvalancheResult
from clog.pipeline.store import Study, is_study, write_atomic
from clog.pipeline.sweep import SweepSize, execute, plan

FLOW_MODELS = {"ca": "ca_flow", "dem": "dem_flow"}
"""The recirculating experiment of each model, as stored in a study."""

TIME_UNIT = {"ca_flow": "CA step", "dem_flow": "tau"}

CPU_S_PER_AVALANCHE = {"ca_flow": 2e-3, "dem_flow": 15.0}
"""CPU seconds per avalanche (mu = 0.5, 1000 grains, D = 2.5-4 with taps and D = 3 under
agitation: bench/bench_avalanche.py, docs/avalanches.md), for the size estimate before a
study has measured its own."""

META_KEY = "avalanche"


@dataclass(frozen=True)
class AvalancheSpec:
    """An avalanche sweep: ``model`` ("ca" or "dem"), the axes (every combination is a
    point), ``avalanches`` per run, ``runs`` per point, the root ``seed``, and ``params``: any
    other field of the model's flow parameters (:class:`clog.ca.flow.CAFlowParams`,
    :class:`clog.dem.flow.FlowScene`), e.g. silo, width, gap, n_grains."""

    model: str
    D: tuple[float, ...]
    mu: tuple[float, ...]
    sigma: tuple[float, ...] = (0.0,)
    tap: tuple[float, ...] = (1.0,)
    avalanches: int = 1000
    runs: int = 1
    seed: int = 1
    params: dict = field(default_factory=dict)

    @property
    def flow_model(self) -> str:
        if self.model not in FLOW_MODELS:
            raise ClogError(f"model must be ca or dem, got {self.model!r}")
        return FLOW_MODELS[self.model]

    def points(self) -> list:
        """The flow parameters of every point (ClogError with one line on a bad value)."""
        m = get_model(self.flow_model)
        if not (isinstance(self.avalanches, int) and self.avalanches >= 1):
            raise ClogError(f"avalanches must be at least 1, got {self.avalanches}")
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise ClogError(f"runs must be at least 1, got {self.runs}")
        for name in ("sigma", "tap"):
            for v in getattr(self, name):
                if not (math.isfinite(v) and v >= 0):
                    raise ClogError(f"{name} must be a non-negative number, got {v:g}")
        out = []
        combos = list(itertools.product(self.D, self.mu, self.sigma, self.tap))
        breaking = [c for c in combos if c[2] > 0 or c[3] > 0]
        if breaking and len(breaking) < len(combos):
            warnings.warn(
                "points with sigma = 0 and tap = 0 are left out: nothing would break their clogs",
                stacklevel=2,
            )
            combos = breaking
        for D, mu, sigma, tap in combos:
            kw = dict(self.params, D=float(D), mu=float(mu), sigma=float(sigma), tap=float(tap))
            kw["avalanches"] = self.avalanches
            try:
                out.append(m.params(**kw))
            except (TypeError, ValueError) as exc:
                where = f"D={D:g}, mu={mu:g}, sigma={sigma:g}, tap={tap:g}"
                raise ClogError(f"{self.model} avalanche point {where}: {exc}") from None
        return out

    def as_meta(self) -> dict:
        return dataclasses.asdict(self)


def run_avalanche(
    out: Path,
    spec: AvalancheSpec,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
    confirm: Callable[[SweepSize], None] | None = None,
) -> AvalancheResult:
    """Run (or resume) the avalanche sweep into the study ``out``; write its
    ``avalanches.csv`` and ``avalanche_summary.csv`` tables and return them as an
    :class:`~clog.pipeline.results.AvalancheResult`. The study keeps, per recirculating model,
    the result of all its runs of that model (``avalanche:<flow model>``: what the report
    draws). ``progress(total, done)`` may return a callback told of each finished run (and,
    through its ``close`` method, of the last); ``confirm(size)`` may refuse the sweep by
    raising before it runs."""
    points = spec.points()
    model = get_model(spec.flow_model)
    reference = CPU_S_PER_AVALANCHE[spec.flow_model] * (spec.avalanches + 1)
    if confirm is not None and not is_study(Path(out)):  # refused: no study is made
        Study.check_target(out)
        n = len(points) * spec.runs
        confirm(SweepSize(spec.flow_model, len(points), spec.runs, n, reference, False))
        confirm = None
    with Study.create(out) as study:
        pl = plan(study, model, points, spec.runs, spec.seed)
        if confirm is not None:
            rate = study.mean_cpu_s(spec.flow_model)
            measured = rate is not None
            rate = rate if measured else reference
            confirm(SweepSize(spec.flow_model, len(points), spec.runs, pl.todo, rate, measured))
        metas = study.get_meta(META_KEY, [])
        if spec.as_meta() not in metas:
            study.set_meta(META_KEY, [*metas, spec.as_meta()])
        if pl.todo:
            model.warm(points[0])
            bar = (
                progress(len(points) * spec.runs, len(points) * spec.runs - pl.todo)
                if progress
                else None
            )
            execute(study, pl, executor, bar)
            close_progress(bar)
        runs = runs_of(study, spec.flow_model, pl.point_ids, spec.seed)
        av = avalanche_table(study, spec.flow_model, runs=runs)
        every = runs_of(study, spec.flow_model)
        av_all = avalanche_table(study, spec.flow_model, runs=every)
        study.put_result(
            f"avalanche:{spec.flow_model}",
            AvalancheResult(spec=spec.as_meta(), fingerprint=fingerprint(spec.flow_model),
                            avalanches=av_all, summary=summary_table(av_all, every)),
        )  # fmt: skip
    summary = summary_table(av, runs)
    write_atomic(Path(out) / "avalanches.csv", lambda p: av.to_csv(p, index=False))
    write_atomic(Path(out) / "avalanche_summary.csv", lambda p: summary.to_csv(p, index=False))
    return AvalancheResult(spec=spec.as_meta(), fingerprint=fingerprint(spec.flow_model),
                           avalanches=av, summary=summary)  # fmt: skip


AVALANCHE_COLUMNS = (
    "point_id", "model", "D", "mu", "sigma", "tap", "gap", "realization", "index", "size",
    "arrest_time", "censored", "kept",
)  # fmt: skip


def runs_of(study: Study, flow_model: str, point_ids: Sequence[int] | None = None, seed=None):
    """The stored runs: a DataFrame with point_id, D, mu, params (dict), r, seed, outcome,
    exits (int64 steps), taps, end_step, dt, n_grains."""
    df = study.realizations(flow_model)
    if point_ids is not None:
        df = df[df["point_id"].isin(list(point_ids))]
    if seed is not None:
        df = df[df["seed"] == seed]
    pts = study.points(flow_model).set_index("point_id")
    rows = []
    for rec in df.itertuples(index=False):
        ex = json.loads(rec.extra)
        rows.append({
            "point_id": int(rec.point_id), "D": float(rec.D), "mu": float(rec.mu),
            "params": json.loads(pts.loc[rec.point_id, "params"]), "r": int(rec.r),
            "seed": int(rec.seed), "outcome": int(rec.outcome),
            "exits": decode_steps(ex["exits"]), "taps": decode_steps(ex["taps"]),
            "end_step": int(ex["end_step"]), "dt": float(ex["dt"]),
            "n_grains": int(ex["n_grains"]), "cpu_s": float(rec.cpu_s),
        })  # fmt: skip
    return pd.DataFrame(rows)


def avalanche_table(
    study: Study, flow_model: str, point_ids=None, seed=None, runs: pd.DataFrame | None = None
) -> pd.DataFrame:
    """One row per avalanche of the stored runs (:data:`AVALANCHE_COLUMNS`, module doc), or of
    ``runs`` (:func:`runs_of`) when given."""
    if runs is None:
        runs = runs_of(study, flow_model, point_ids, seed)
    parts = []
    for run in runs.itertuples(index=False):
        p = run.params
        a = segment(run.exits, run.end_step, float(p["gap"]) / run.dt)  # gap: model time
        if not len(a):
            continue
        kept = a.complete.copy()
        kept[0] = False
        parts.append(pd.DataFrame({
            "point_id": run.point_id, "model": flow_model, "D": run.D, "mu": run.mu,
            "sigma": float(p["sigma"]), "tap": float(p["tap"]), "realization": run.r,
            "index": np.arange(len(a)), "size": a.size, "arrest_time": a.arrest * run.dt,
            "censored": a.censored, "kept": kept, "gap": float(p["gap"]),
        }))  # fmt: skip
    if not parts:
        return pd.DataFrame({c: [] for c in AVALANCHE_COLUMNS})
    return pd.concat(parts, ignore_index=True)[list(AVALANCHE_COLUMNS)]


def summary_table(av: pd.DataFrame, runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per point of an :func:`avalanche_table` (and its :func:`runs_of`, for the flow
    rate): n_avalanches (kept), n_first_discarded, mean_size with its 95 % interval
    (:func:`flowstats.mean_size`), the exponential tail's scale size_scale
    (:func:`flowstats.exponential_tail`), the arrest times' power-law tail (:func:`alpha_stats`:
    alpha with its interval, t_min, n_tail, alpha_gof_p, the clogged verdict and alpha_note,
    which says why alpha is empty where it is), and the flow rate W with its interval and its
    standard error flow_rate_se (:func:`flowstats.flow_rate` of each run's steady window,
    pooled), in grains per ``time_unit``. A statistic without enough data (2 kept avalanches,
    5 exits per batch-means block) is NaN."""
    from clog.pipeline import flowstats as fs

    rows = []
    keys = ["point_id", "model", "D", "mu", "sigma", "tap"]
    for key, g in av.groupby(keys, sort=True):
        row = dict(zip(keys, key, strict=True))
        k = g[g["kept"]]
        row["n_avalanches"] = len(k)
        row["n_first_discarded"] = int((g["index"] == 0).sum())
        row["time_unit"] = TIME_UNIT.get(row["model"], "")
        row.update(_nan_stats())
        sizes = k["size"].to_numpy()
        if len(k) >= 2:
            m = fs.mean_size(sizes)
            row.update(mean_size=m.value, mean_size_low=m.low, mean_size_high=m.high)
            tail = fs.exponential_tail(sizes, n_boot=0)
            row.update(size_scale=tail.value, size_scale_low=tail.low, size_scale_high=tail.high)
        t = g[g["index"] > 0].dropna(subset=["arrest_time"])
        row.update(
            alpha_stats(
                t["arrest_time"].to_numpy(float),
                t["censored"].to_numpy(bool),
                TIME_STEP.get(row["model"]),
            )
        )
        if runs is not None and not runs.empty:
            row.update(_flow_rate(runs[runs["point_id"] == row["point_id"]]))
        rows.append(row)
    return pd.DataFrame(rows)


SCAN_ARRESTS = 40
"""Arrests a point needs for its tail exponent alpha (those after the first avalanche of each
run): t_min comes from the Clauset-Shalizi-Newman scan, with at least :data:`MIN_TAIL`
uncensored arrests in the tail, and the power law must pass its goodness-of-fit test. Below it
alpha is left empty: with t_min fixed in advance (at the gap, say) the fit would assume that
every arrest is in a power-law tail, and too few are left to test it."""
MIN_TAIL = 20
"""Uncensored arrests the scanned tail holds at least (:func:`flowstats.power_law_tail`)."""
MAX_AT_T_MIN = 0.5
"""The largest share of the tail's arrests at t_min itself with which alpha is reported."""
MIN_SPAN = 2.0
"""The factor over which the tail's arrests must spread above t_min for alpha to be reported:
n_tail arrests of a power law span about n_tail^(1/(alpha - 1)) (20 of alpha = 3: a factor
4.5); over less than a doubling no decay law can be told from another, and alpha measures the
width of a cluster of arrests."""
GOF_P = 0.1
"""The goodness-of-fit p-value below which the power law is ruled out (Clauset, Shalizi &
Newman, SIAM Rev. 51, 661, 2009, sec. 4.1) and alpha left empty."""
TIME_STEP = {"ca_flow": 1.0}
"""The lattice of a model's arrest times (:func:`flowstats.power_law_tail`'s resolution): the
CA's are whole steps; the DEM's step (about 1e-4 tau) is far below its gap, and its times are
taken as continuous."""


def alpha_stats(times, censored, resolution=None, *, n_boot: int | None = None) -> dict:
    """The arrest-time tail of one point, as :func:`summary_table` reports it: alpha,
    alpha_low, alpha_high, clogged (:func:`flowstats.power_law_tail`, censored maximum
    likelihood, t_min by the Kolmogorov-Smirnov scan), t_min, n_tail, alpha_gof_p (the
    goodness-of-fit p-value, from ``n_boot`` synthetic sets, default
    :data:`flowstats.GOF_BOOT`) and alpha_note.

    alpha, its interval and the verdict are given only where all of these hold, and else are
    NaN / None with alpha_note saying, in words, the first that fails (t_min, n_tail and the
    p-value stay where computed, to show what was rejected):

    1. :data:`SCAN_ARRESTS` arrests or more, and a tail the scan can fit;
    2. the tail spreads: at most :data:`MAX_AT_T_MIN` of it at t_min itself, and its longest
       arrest at least :data:`MIN_SPAN` t_min. Arrests set by a schedule (taps every gap
       steps) all last nearly the same, or a whole number of tap periods; a power law fitted
       to one such cluster has an alpha set by the cluster's width or by the time step (the
       CA's whole steps), not by a tail, and the goodness-of-fit test cannot rule it out
       (on the lattice it cannot tell a delta from a steep power law, and off it the scan
       can always find some 20 arrests in a narrow cluster that a steep power law fits);
    3. goodness-of-fit p >= :data:`GOF_P`.

    Times and resolution (the lattice of the times, :data:`TIME_STEP`) in model time;
    censored: the clog was unbroken at the end of its run."""
    from clog.pipeline import flowstats as fs

    out = {k: v for k, v in _nan_stats().items() if k in _ALPHA_KEYS}
    t = np.asarray(times, dtype=float)
    n = t.size
    if n < SCAN_ARRESTS:
        out["alpha_note"] = (
            f"{n} arrests: alpha needs {SCAN_ARRESTS} to choose t_min and test the power law"
        )
        return out
    kw = {} if n_boot is None else {"n_boot": n_boot}
    try:
        pl = fs.power_law_tail(t, censored, min_tail=MIN_TAIL, resolution=resolution, **kw)
    except ValueError as exc:  # no tail the scan can fit
        out["alpha_note"] = f"no power-law tail to fit: {exc}"
        return out
    out.update(t_min=pl.t_min, n_tail=pl.n_tail, alpha_gof_p=pl.p_value)
    tail = t[t >= pl.t_min]
    at_t_min, span = float(np.mean(tail == pl.t_min)), float(tail.max() / pl.t_min)
    if at_t_min > MAX_AT_T_MIN:
        out["alpha_note"] = (
            f"the arrests do not spread: {at_t_min:.0%} of the {pl.n_tail} in the tail last"
            f" exactly t_min = {pl.t_min:g}, so there is no tail to fit"
        )
    elif span < MIN_SPAN:
        out["alpha_note"] = (
            f"the arrests do not spread: the {pl.n_tail} in the tail lie within a factor"
            f" {span:.3g} of t_min = {pl.t_min:g}, and a tail exponent needs {MIN_SPAN:g}"
        )
    elif not pl.p_value >= GOF_P:
        out["alpha_note"] = (
            f"not a power law: goodness-of-fit p = {pl.p_value:.3g} < {GOF_P:g} (KS distance"
            f" {pl.ks:.3g} above t_min = {pl.t_min:g}, {pl.n_tail} arrests in the tail)"
        )
    else:
        out.update(alpha=pl.value, alpha_low=pl.low, alpha_high=pl.high, clogged=pl.clogged)
    return out


def _flow_rate(runs: pd.DataFrame, level: float = 0.95) -> dict:
    """W pooled over a point's runs: each run's :func:`flowstats.flow_rate` W_i (the first 10 %
    of the run skipped, arrests left out) weighted by its flowing time T_i, W = sum w_i W_i with
    w_i = T_i / sum T; its standard error se = sqrt(sum (w_i se_i)^2) (the runs independent)
    and its interval W +- t_nu se, nu the Welch-Satterthwaite degrees of freedom (sum
    (w_i se_i)^2)^2 / sum (w_i se_i)^4 / (blocks_i - 1) (Satterthwaite, Biometrics Bull. 2,
    110, 1946; one run: its own batch-means interval), the lower end cut at 0."""
    from scipy import stats

    from clog.pipeline import flowstats as fs

    parts = []
    for run in runs.itertuples(index=False):
        try:
            t = run.exits * run.dt  # model time (the gap's unit too: CA steps, DEM tau)
            w = fs.flow_rate(t, run.end_step * run.dt, float(run.params["gap"]), level=level)
        except ValueError:  # too few exits for its blocks
            continue
        parts.append(w)
    if not parts:
        nan = math.nan
        return {"flow_rate": nan, "flow_rate_low": nan, "flow_rate_high": nan, "flow_rate_se": nan}
    T = np.array([w.flowing_time for w in parts])
    v = np.array([w.value for w in parts])
    var = (T / T.sum() * np.array([w.se for w in parts])) ** 2
    value, se = float(np.sum(T / T.sum() * v)), float(np.sqrt(var.sum()))
    dof = np.array([w.blocks - 1 for w in parts], float)
    nu = var.sum() ** 2 / np.sum(var**2 / dof) if var.sum() > 0 else float(dof.min())
    half = float(stats.t.ppf((1.0 + level) / 2.0, nu)) * se
    return {"flow_rate": value, "flow_rate_low": max(value - half, 0.0),
            "flow_rate_high": value + half, "flow_rate_se": se}  # fmt: skip


def beverloo_of(summary: pd.DataFrame):
    """The Beverloo fit W = C (D - k)^b (:func:`flowstats.beverloo_fit`, b free and b = 3/2)
    of a summary's rows with a flow rate, weighted by their one-sigma errors flow_rate_se (the
    batch-means standard errors, not the half-widths of the 95 % intervals); unweighted, the
    scale from the residuals, when a row lacks a positive error. Expected chi2_red for a right
    law: about (blocks - 1)/(blocks - 3) = 1.29, the errors being estimated from 10 blocks a
    run (the residuals in units of se are Student t with 9 degrees of freedom)."""
    from clog.pipeline import flowstats as fs

    s = summary.dropna(subset=["flow_rate"])
    se = s["flow_rate_se"].to_numpy(float)
    ok = np.all(np.isfinite(se) & (se > 0))
    return fs.beverloo_fit(s["D"].to_numpy(float), s["flow_rate"].to_numpy(float),
                           se if ok else None)  # fmt: skip


def _nan_stats() -> dict:
    nan = math.nan
    return dict(
        mean_size=nan, mean_size_low=nan, mean_size_high=nan, size_scale=nan,
        size_scale_low=nan, size_scale_high=nan, alpha=nan, alpha_low=nan, alpha_high=nan,
        t_min=nan, n_tail=0, alpha_gof_p=nan, clogged=None, alpha_note="", flow_rate=nan,
        flow_rate_low=nan, flow_rate_high=nan, flow_rate_se=nan,
    )  # fmt: skip


_ALPHA_KEYS = ("alpha", "alpha_low", "alpha_high", "t_min", "n_tail", "alpha_gof_p", "clogged",
               "alpha_note")  # fmt: skip
