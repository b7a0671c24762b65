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
  maximum likelihood) and the flow rate W from the steady window, with their units.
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

from clog.flow import decode_steps, segment
from clog.pipeline.errors import ClogError
from clog.pipeline.models import get_model
from clog.pipeline.store import Study, write_atomic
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
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run (or resume) the avalanche sweep into the study ``out``; write and return its
    ``avalanches.csv`` and ``avalanche_summary.csv`` tables."""
    points = spec.points()
    model = get_model(spec.flow_model)
    with Study.create(out) as study:
        pl = plan(study, model, points, spec.runs, spec.seed)
        if confirm is not None:
            rate = study.mean_cpu_s(spec.flow_model)
            measured = rate is not None
            if rate is None:
                rate = CPU_S_PER_AVALANCHE[spec.flow_model] * (spec.avalanches + 1)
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
        runs = runs_of(study, spec.flow_model, pl.point_ids, spec.seed)
        av = avalanche_table(study, spec.flow_model, runs=runs)
    summary = summary_table(av, runs)
    write_atomic(Path(out) / "avalanches.csv", lambda p: av.to_csv(p, index=False))
    write_atomic(Path(out) / "avalanche_summary.csv", lambda p: summary.to_csv(p, index=False))
    return av, summary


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
    (:func:`flowstats.exponential_tail`), the arrest times' tail exponent alpha with its
    interval, t_min, n_tail and the clogged verdict (alpha <= 2;
    :func:`flowstats.power_law_tail`, censored maximum likelihood; t_min as
    :data:`SCAN_ARRESTS` says), and the flow rate W with
    its interval (:func:`flowstats.flow_rate` of each run's steady window, pooled), in grains
    per ``time_unit``. A statistic without enough data (2 kept avalanches,
    :data:`MIN_ARRESTS` arrest times, 5 exits per batch-means block) is NaN."""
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
        if len(t) >= MIN_ARRESTS:
            times, cens = t["arrest_time"].to_numpy(), t["censored"].to_numpy(bool)
            # t_min by the Clauset scan with enough arrests for it, else the clog threshold
            # itself (every arrest is longer than the gap)
            t_min = None if len(t) >= SCAN_ARRESTS else float(g["gap"].iloc[0]) * (1 - 1e-12)
            try:
                pl = fs.power_law_tail(times, cens, t_min=t_min)
            except ValueError:  # too few distinct times for a tail
                pl = None
            if pl is not None:
                row.update(alpha=pl.value, alpha_low=pl.low, alpha_high=pl.high, t_min=pl.t_min,
                           n_tail=pl.n_tail, clogged=pl.clogged)  # fmt: skip
        if runs is not None and not runs.empty:
            row.update(_flow_rate(runs[runs["point_id"] == row["point_id"]]))
        rows.append(row)
    return pd.DataFrame(rows)


MIN_ARRESTS = 10
"""Arrest times a point needs for its tail exponent alpha."""
SCAN_ARRESTS = 40
"""From this many arrests on, alpha's t_min comes from the Clauset-Shalizi-Newman scan (at
least 20 in the tail); below it t_min is the gap, the clog threshold, and every arrest is in
the tail (the interval then has its nominal coverage: docs/avalanches.md)."""


def _flow_rate(runs: pd.DataFrame) -> dict:
    """W pooled over a point's runs: each run's :func:`flowstats.flow_rate` (the first 10 % of
    the run skipped, arrests left out), weighted by its flowing time; the interval combines the
    runs' as independent normal errors."""
    from clog.pipeline import flowstats as fs

    parts = []
    for run in runs.itertuples(index=False):
        try:
            t = run.exits * run.dt  # model time (the gap's unit too: CA steps, DEM tau)
            w = fs.flow_rate(t, run.end_step * run.dt, float(run.params["gap"]))
        except ValueError:  # too few exits for its blocks
            continue
        parts.append(w)
    if not parts:
        return {"flow_rate": math.nan, "flow_rate_low": math.nan, "flow_rate_high": math.nan}
    T = np.array([w.flowing_time for w in parts])
    v = np.array([w.value for w in parts])
    half = np.array([0.5 * (w.high - w.low) for w in parts])
    wt = T / T.sum()
    value = float(np.sum(wt * v))
    err = float(np.sqrt(np.sum((wt * half) ** 2)))
    return {"flow_rate": value, "flow_rate_low": value - err, "flow_rate_high": value + err}


def _nan_stats() -> dict:
    nan = math.nan
    return dict(
        mean_size=nan, mean_size_low=nan, mean_size_high=nan, size_scale=nan,
        size_scale_low=nan, size_scale_high=nan, alpha=nan, alpha_low=nan, alpha_high=nan,
        t_min=nan, n_tail=0, clogged=None, flow_rate=nan, flow_rate_low=nan, flow_rate_high=nan,
    )  # fmt: skip
