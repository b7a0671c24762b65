"""``clog report``: the CA screen and the DEM refinement of a study, side by side, in one HTML file.

The report folder (default ``<study>/report``) holds ``report.html`` (self-contained: figures
embedded as base64 PNG), the PNG files and the CSV tables it was built from. Every number carries
its 95 % interval (Wilson for P_jam, 1.96 s.e.m. for means, 1 s.e. for fitted D50) and the CPU
seconds spent on the realizations behind it. This module computes what the page shows (sections,
tables as records of text cells, figures, numbers); the page's structure is the jinja2 template
``templates/report.html`` (autoescaped: every text from the study is HTML-escaped).

Aggregation goes by the point's identity (``point_id``: model, full parameters, physics
fingerprint; :mod:`clog.pipeline.identity`), never by (D, mu): two points with the same (D, mu)
but other parameters (e.g. two CA screens with n_grains 500 and 200) are two rows. Points that
differ only in D and mu form a *parameter set*; curves, maps and fits are drawn per set, and the
tables show the parameters that vary (:func:`identity.varying_columns`).

Comparing the models pairs one CA set with one DEM set of equal shared silo physics
(:func:`identity.shared_physics`; a study whose DEM has no CA set to pair with is refused) and uses
the study's CA -> DEM mapping (meta key ``refine``): ``D_dem = a D_ca + b``,
``mu_dem = c mu_ca + e``; without one the identity is used and said so.

* P_jam per DEM point: the CA's P_jam at the mapped point ``((D - b)/a, (mu - e)/c)``, bilinear in
  the CA grid (its Wilson ends likewise), and the difference DEM - CA with Newcombe's hybrid score
  interval (Newcombe, Stat. Med. 17, 873, 1998, method 10).
* D50 per DEM friction: the CA's D50 at the mapped friction (linear in mu between the CA's fitted
  rows) and the DEM's; the D50 line (a check of the mapping, not a calibration of the CA) is
  the weighted least-squares line
  ``D50_dem = slope D50_ca + intercept`` with effective variance ``s_dem^2 + slope^2 s_ca^2``
  (iterated), standard errors from the covariance with absolute sigma, and chi^2 / dof, given only
  with at least three frictions (dof >= 1); a faithful mapping gives slope = a, intercept = b.

* The calibrated CA (meta ``calibration`` of ``clog calibrate``, meta ``screen_calibrated`` of
  ``clog screen --calibration``): the raw CA, the calibrated CA and the DEM at the same (D, mu),
  no mapping (:class:`CalibrationView`; a calibration of other CA or DEM code is shown stale and
  used nowhere). The error-vs-CPU figure adds each CA's total error sqrt(halfwidth^2 + bias^2),
  the bias its held-out mean |P_CA - P_DEM| at DEM points inside :data:`OPEN_BAND`
  (:func:`cv_bias`); the DEM is the reference, bias 0.

The refine's own transition lines (meta ``refine["transition"]``, the rows of
``STUDY/transition.csv``: per model, variant and friction D50 with its 95 % interval, width,
bracketed, runs, CPU s) are shown as they are in the table "Transition lines", and where the
study has them the DEM's D50 everywhere is the design posterior's (:mod:`clog.pipeline.design`)
rather than a fit of the report's: on the transition figure (with its 95 % interval), in Fig. 3
(the logistic with the posterior's median D50 and width), in the DEM map (per refined friction
that logistic, D50 and width joined linearly in mu, never extrapolated beyond the refined
frictions) and in the comparison (bracketed frictions only; 1 s.e. = the 95 % half-width / 1.96).
A study without them keeps the report's own fits and says how to get them.

Figs. 2, 3 and 8 are drawn at :data:`REPRESENTATIVE_MU` (the seed study's friction; the DEM's
nearest friction when it lacks it, and the CA grid's nearest the mapped one), Fig. 4 at the
friction where each variant was run (the refine's lines), Figs. 5-7 at the DEM's slice widths
(measured at every friction). Whatever of the seed study the study lacks is named in one sentence
with the config or command that adds it. The cost table's "CPU share at 0.05 < P_jam < 0.95"
(:func:`open_cpu_share`) is the design's efficiency.

Figure numbers ("seed study Fig. N") are those of Huisman and Mejía, "Clogging in Granular Flow
through a Bottleneck" (2025); the scene is docs/reference-scene.md.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import jinja2
import numpy as np
import pandas as pd

from clog.outcomes import JAMMED, UNSTABLE
from clog.pipeline import figures, identity
from clog.pipeline.design import LATTICE, snap
from clog.pipeline.errors import ClogError
from clog.pipeline.refine import TRANSITION_COLUMNS
from clog.pipeline.stats import (
    Z95,
    fit_transition,
    from_sums,
    interpolated_transition,
    logistic,
    point_table,
    wilson,
)
from clog.pipeline.store import Study, write_atomic

MODELS = ("ca", "dem")
MODEL_NAMES = {"ca": "CA", "dem": "DEM"}
TARGET_HALFWIDTH = 0.05
NO_DEM = "no DEM data yet"
SEED_STUDY = 'Huisman and Mejía, "Clogging in Granular Flow through a Bottleneck" (2025)'
REFERENCE_SCENE = "docs/reference-scene.md"
MAX_EXTRA_MAPS = 3
"""CA parameter sets beyond the compared one that get a map of their own."""
REPRESENTATIVE_MU = 0.6
"""The seed study's representative friction: Figs. 2, 3 and 8 are drawn at it (or the nearest
friction the study has)."""
OPEN_BAND = (0.05, 0.95)
"""A point whose measured P_jam lies strictly inside this band is where a realization still
says something about the transition (the design's efficiency counts CPU seconds there)."""
MAX_VARIANT_PANELS = 4


def _fig_ref(n: int) -> str:
    return f"seed study Fig. {n}: Huisman and Mejía 2025"


# -- the CA -> DEM mapping ---------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Mapping:
    """``D_dem = a D_ca + b``, ``mu_dem = c mu_ca + e``; ``source`` says where it came from."""

    a: float = 1.0
    b: float = 0.0
    c: float = 1.0
    e: float = 0.0
    source: str = "identity (the study has no CA -> DEM mapping)"

    def to_ca(self, D, mu):
        return (np.asarray(D, float) - self.b) / self.a, (np.asarray(mu, float) - self.e) / self.c

    def to_dem(self, D, mu):
        return self.a * np.asarray(D, float) + self.b, self.c * np.asarray(mu, float) + self.e


def load_mapping(study: Study) -> Mapping:
    """The mapping of the study's meta key ``refine`` (identity when absent or malformed)."""
    refine = study.get_meta("refine")
    try:
        m = refine["mapping"]
        a, b = float(m["D"]["scale"]), float(m["D"]["offset"])
        c, e = float(m["mu"]["scale"]), float(m["mu"]["offset"])
    except (TypeError, KeyError, ValueError):
        return Mapping()
    if not all(math.isfinite(v) for v in (a, b, c, e)) or a == 0 or c == 0:
        return Mapping()
    return Mapping(a, b, c, e, source="the study's refine mapping")


# -- points and parameter sets -------------------------------------------------------------------
POINT_COLUMNS = ["point_id", "model", "variant", "D", "mu"]


def points_table(df: pd.DataFrame, points: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per point (``point_id``): outcome counts, P_jam with its Wilson interval, means with
    s.e.m., total CPU seconds and the CPU seconds per realization (mean, s.e.m.).

    Realizations are pooled only within a point. ``points`` (:meth:`Study.points`) adds each
    point's ``params`` JSON (and ``fingerprint``); ``set`` numbers the parameter sets of each model
    (:func:`parameter_sets`). Rows are sorted by model, variant, D, mu, set.
    """
    if df.empty:
        return pd.DataFrame(
            columns=[*POINT_COLUMNS, "set", "runs", "p_jam", "p_jam_low", "p_jam_high"]
        )
    info = df.groupby("point_id", sort=True)[["model", "variant", "D", "mu"]].first()
    if points is not None:
        extra = [c for c in ("params", "fingerprint") if c in points.columns]
        info = info.join(points.set_index("point_id")[extra])
    t = point_table(df, ["point_id"]).set_index("point_id")
    per = df.groupby("point_id", sort=True)["cpu_s"].agg(cpu_per_run="mean", cpu_per_run_sem="sem")
    t = info.join(t).join(per).reset_index()
    t["set"] = parameter_sets(t)
    return t.sort_values(["model", "variant", "D", "mu", "set"], kind="stable").reset_index(
        drop=True
    )


def _set_key(row) -> str:
    params = json.loads(row["params"]) if isinstance(row.get("params"), str) else {}
    rest = {k: v for k, v in params.items() if k not in identity.COORDINATES}
    fp = row.get("fingerprint")
    fp = fp if isinstance(fp, str) else ""
    return json.dumps([row["model"], row["variant"], rest, fp], sort_keys=True, default=str)


def parameter_sets(pts: pd.DataFrame) -> pd.Series:
    """The parameter set of each point: 1, 2, ... per model, in order of first ``point_id``.

    Points of one set differ only in D and mu (same model, variant, every other parameter and
    physics fingerprint): a curve or map draws one set. Without a ``params`` column every
    (model, variant) is one set.
    """
    if pts.empty:
        return pd.Series(dtype=int, index=pts.index)
    keys = pts.apply(_set_key, axis=1)
    order = pts["point_id"] if "point_id" in pts else pd.Series(range(len(pts)), index=pts.index)
    out = pd.Series(0, index=pts.index, dtype=int)
    for model in pts["model"].unique():
        m = pts["model"] == model
        first = order[m].groupby(keys[m]).min().sort_values()
        number = {k: i + 1 for i, k in enumerate(first.index)}
        out[m] = keys[m].map(number).astype(int)
    return out


def _fmt_param(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:g}"
    return "" if v is None else str(v)


def varying_parameters(pts: pd.DataFrame, model: str) -> pd.DataFrame:
    """Parameter columns (and ``fingerprint``) that vary across the points of ``model``."""
    sub = pts[pts["model"] == model]
    if sub.empty or "params" not in sub:
        return pd.DataFrame(index=sub.index)
    cols = identity.varying_columns(sub)
    if "fingerprint" in sub and sub["fingerprint"].astype(str).nunique() > 1:
        cols = cols.assign(fingerprint=sub["fingerprint"].astype(str).str[:12])
    return cols


def set_labels(pts: pd.DataFrame) -> dict[tuple[str, int], str]:
    """``(model, set) -> "n_grains=500, ..."``: the varying parameters of each set ("" if none)."""
    out = {}
    for model in pts["model"].unique():
        sub = pts[pts["model"] == model]
        vary = varying_parameters(pts, model)
        for s, g in sub.groupby("set", sort=True):
            row = vary.loc[g.index[0]] if not vary.empty else {}
            out[(model, int(s))] = ", ".join(
                f"{c}={_fmt_param(row[c])}" for c in vary.columns if c != "fingerprint"
            ) + (f", fingerprint {row['fingerprint']}" if "fingerprint" in vary else "")
    return out


def _set_params(pts: pd.DataFrame, model: str, s: int) -> dict | None:
    g = pts[(pts["model"] == model) & (pts["set"] == s)]
    if g.empty or "params" not in g or not isinstance(g["params"].iloc[0], str):
        return None
    return json.loads(g["params"].iloc[0])


@dataclasses.dataclass(frozen=True)
class Pairing:
    """The parameter sets the report draws and compares (base scene, variant '')."""

    ca: int
    dem: int | None
    ca_sets: tuple[int, ...]  # every base CA set, most realizations first
    dem_sets: tuple[int, ...]
    shared: dict | None  # the shared silo physics of the compared pair


def choose_sets(pts: pd.DataFrame, prefer=None) -> Pairing:
    """The CA and DEM base sets to draw and compare.

    Without DEM points: the CA set with the most realizations. With them: the DEM set with the
    most realizations that has a CA set of equal shared physics, paired with the matching CA set
    with the most realizations. ``prefer`` (CA point ids: the raw screen's) puts the CA set
    holding them first, so that a calibrated screen or a screen of older code, as large as the
    raw one, is never drawn in its place. No such pair is a :class:`ClogError` (one line, from
    :func:`identity.check_comparable`).
    """
    base = pts[pts["variant"] == ""]
    preferred = set()
    if prefer is not None:
        preferred = set(base.loc[base["point_id"].isin(list(prefer)), "set"].astype(int))

    def ordered(model):
        g = base[base["model"] == model].groupby("set")["runs"].sum()
        first = preferred if model == "ca" else set()
        return tuple(int(s) for s in sorted(g.index, key=lambda s: (s not in first, -g[s], s)))

    ca_sets, dem_sets = ordered("ca"), ordered("dem")
    if not ca_sets:
        raise ClogError("the study has no CA screen; run clog screen first")
    if not dem_sets:
        return Pairing(ca_sets[0], None, ca_sets, dem_sets, None)
    for d in dem_sets:
        dp = _set_params(pts, "dem", d)
        if dp is None:  # no parameters to compare (tables built without the store's points)
            return Pairing(ca_sets[0], d, ca_sets, dem_sets, None)
        shared = identity.shared_physics("dem", dp)
        for c in ca_sets:
            if identity.shared_physics("ca", _set_params(pts, "ca", c)) == shared:
                return Pairing(c, d, ca_sets, dem_sets, shared)
    identity.check_comparable(
        _set_params(pts, "ca", ca_sets[0]), _set_params(pts, "dem", dem_sets[0]), "compare"
    )
    raise ClogError("no CA parameter set shares the DEM's silo physics")  # pragma: no cover


# -- fits and comparisons ------------------------------------------------------------------------
def transition_fits(points: pd.DataFrame) -> pd.DataFrame:
    """Logistic fits of P_jam(D) per (model, variant, set, mu) (:func:`stats.fit_transition`).

    ``method`` "logistic" marks a usable fit (:func:`figures.usable_logistic`: ``ok``, a finite
    D50 error and a width error smaller than the width). A fit to (nearly) separated data
    (P_jam jumps from 1 to 0 between two grid widths) has width -> 0 with a huge or no error;
    then D50 comes from :func:`stats.interpolated_transition` (``method`` "interpolated",
    ``D50_low .. D50_high`` its band) when the data fall through 0.5, and the row is left out of
    the comparisons (``usable`` False) otherwise. ``width``/``width_se`` are always the logistic
    attempt's: they describe a curve only where ``method`` is "logistic".
    """
    if "set" not in points:
        points = points.assign(set=1)
    rows = []
    for (model, variant, s, mu), g in points.groupby(["model", "variant", "set", "mu"], sort=True):
        g = g.sort_values("D")
        n = (g["runs"] - g["n_unstable"]).to_numpy(float)
        Dg, kg = g["D"].to_numpy(float), g["n_jammed"].to_numpy(float)
        f = fit_transition(Dg, kg, n)
        f.update(D50_low=math.nan, D50_high=math.nan)
        method = ""
        if figures.usable_logistic(f):
            method = "logistic"
            f.update(D50_low=f["D50"] - f["D50_se"], D50_high=f["D50"] + f["D50_se"])
        else:  # too sharp to fit: where the measured curve falls through 0.5
            it = interpolated_transition(Dg, kg, n)
            if it["ok"] and it["D50_se"] > 0:
                f.update(
                    D50=it["D50"], D50_se=it["D50_se"], D50_low=it["D50_low"],
                    D50_high=it["D50_high"],
                )  # fmt: skip
                method = "interpolated"
        rows.append(
            {
                "model": model,
                "variant": variant,
                "set": int(s),
                "mu": mu,
                "n_D": len(g),
                "runs": int(g["runs"].sum()),
                "cpu_s": float(g["cpu_s"].sum()),
                **f,
                "usable": bool(method),
                "method": method,
            }
        )
    cols = ["model", "variant", "set", "mu", "n_D", "runs", "cpu_s", "D50", "D50_se", "width"]
    extra = ["width_se", "ok", "D50_low", "D50_high", "usable", "method"]
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=[*cols, *extra])


def _bracket(xs: np.ndarray, x: float):
    """(i0, i1, w) with x = (1 - w) xs[i0] + w xs[i1], or None outside [xs[0], xs[-1]]."""
    tol = 1e-9
    if x < xs[0] - tol or x > xs[-1] + tol:
        return None
    i1 = int(np.clip(np.searchsorted(xs, x), 0, xs.size - 1))
    if abs(xs[i1] - x) <= tol or i1 == 0:
        return i1, i1, 0.0
    i0 = i1 - 1
    return i0, i1, float((x - xs[i0]) / (xs[i1] - xs[i0]))


def grid_interpolator(table: pd.DataFrame, col: str) -> Callable[[float, float], float]:
    """``f(D, mu)``: the bilinear value of ``col`` of a (D, mu) point table; NaN outside the grid.

    The table holds one parameter set: one row per (D, mu) (a second row would be averaged). The
    table is pivoted once, however many points ``f`` is asked for.
    """
    piv = table.pivot_table(index="mu", columns="D", values=col)
    Ds, mus, z = piv.columns.to_numpy(float), piv.index.to_numpy(float), piv.to_numpy(float)

    def f(D: float, mu: float) -> float:
        bd, bm = _bracket(Ds, D), _bracket(mus, mu)
        if bd is None or bm is None:
            return math.nan
        (d0, d1, wd), (m0, m1, wm) = bd, bm
        return float(
            (1 - wm) * ((1 - wd) * z[m0, d0] + wd * z[m0, d1])
            + wm * ((1 - wd) * z[m1, d0] + wd * z[m1, d1])
        )

    return f


def pjam_comparison(ca: pd.DataFrame, dem: pd.DataFrame, mapping: Mapping) -> pd.DataFrame:
    """Per DEM point: its P_jam, the CA's at the mapped point, and DEM - CA with Newcombe's
    interval ``d - sqrt((p1 - l1)^2 + (u2 - p2)^2) .. d + sqrt((u1 - p1)^2 + (p2 - l2)^2)``.

    ``ca`` and ``dem`` each hold one parameter set of equal shared physics (:func:`choose_sets`).
    """
    rows = []
    cols = ("p_jam", "p_jam_low", "p_jam_high")
    interp = [grid_interpolator(ca, k) for k in cols] if len(dem) else []
    for _, r in dem.sort_values(["mu", "D"]).iterrows():
        Dc, mc = mapping.to_ca(r["D"], r["mu"])
        p2, l2, u2 = (f(float(Dc), float(mc)) for f in interp)
        p1, l1, u1 = r["p_jam"], r["p_jam_low"], r["p_jam_high"]
        d = p1 - p2
        rows.append(
            {
                "D": r["D"],
                "mu": r["mu"],
                "D_ca": float(Dc),
                "mu_ca": float(mc),
                "p_dem": p1,
                "p_dem_low": l1,
                "p_dem_high": u1,
                "runs_dem": int(r["runs"]),
                "cpu_s_dem": float(r["cpu_s"]),
                "p_ca": p2,
                "p_ca_low": l2,
                "p_ca_high": u2,
                "dp": d,
                "dp_low": d - math.hypot(p1 - l1, u2 - p2),
                "dp_high": d + math.hypot(u1 - p1, p2 - l2),
            }
        )
    cols = ["D", "mu", "D_ca", "mu_ca", "p_dem", "p_dem_low", "p_dem_high", "runs_dem"]
    cols += ["cpu_s_dem", "p_ca", "p_ca_low", "p_ca_high", "dp", "dp_low", "dp_high"]
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=cols)


def _interp_line(x: np.ndarray, y: np.ndarray, at: float) -> float:
    if x.size == 0 or at < x.min() - 1e-9 or at > x.max() + 1e-9:
        return math.nan
    return float(np.interp(at, x, y))


def d50_comparison(fits: pd.DataFrame, mapping: Mapping) -> pd.DataFrame:
    """Per DEM friction (base scene, usable D50): D50 of the DEM and of the CA at the mapped
    friction. ``fits`` holds one CA and one DEM parameter set (:func:`choose_sets`).

    ``D50_ca`` is in CA units, ``D50_ca_mapped = a D50_ca + b`` in DEM units, ``dD50`` is
    DEM - mapped CA with ``se = sqrt(s_dem^2 + a^2 s_ca^2)``.
    """
    base = fits[(fits["variant"] == "") & fits["usable"].astype(bool)]
    ca = base[base["model"] == "ca"].sort_values("mu")
    dem = base[base["model"] == "dem"].sort_values("mu")
    x = ca["mu"].to_numpy(float)
    rows = []
    for _, r in dem.iterrows():
        mc = float(mapping.to_ca(0.0, r["mu"])[1])
        D50c = _interp_line(x, ca["D50"].to_numpy(float), mc)
        sec = _interp_line(x, ca["D50_se"].to_numpy(float), mc)
        cpu_ca = _interp_line(x, ca["cpu_s"].to_numpy(float), mc)
        mapped = mapping.a * D50c + mapping.b
        rows.append(
            {
                "mu": r["mu"],
                "mu_ca": mc,
                "D50_dem": r["D50"],
                "D50_dem_se": r["D50_se"],
                "cpu_s_dem": r["cpu_s"],
                "D50_ca": D50c,
                "D50_ca_se": sec,
                "cpu_s_ca": cpu_ca,
                "D50_ca_mapped": mapped,
                "dD50": r["D50"] - mapped,
                "dD50_se": math.hypot(r["D50_se"], mapping.a * sec),
            }
        )
    cols = ["mu", "mu_ca", "D50_dem", "D50_dem_se", "cpu_s_dem", "D50_ca", "D50_ca_se"]
    cols += ["cpu_s_ca", "D50_ca_mapped", "dD50", "dD50_se"]
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=cols)


def fit_calibration(cal: pd.DataFrame, iterations: int = 50) -> dict:
    """Weighted line ``D50_dem = slope D50_ca + intercept`` through the rows of ``cal``.

    Effective-variance weights ``1 / (s_dem^2 + slope^2 s_ca^2)`` (Orear, Am. J. Phys. 50, 912,
    1982), iterated to a fixed slope; ``dof = n - 2``. Standard errors from ``(X^T W X)^-1``
    (absolute sigma) and ``chi2`` only with at least one degree of freedom: two rows give the line
    through them with NaN errors (nothing validates it), fewer than two give NaNs throughout.
    """
    out = {k: math.nan for k in ("slope", "slope_se", "intercept", "intercept_se", "chi2")}
    out.update(n=0, dof=0)
    if cal.empty:
        return out
    x, y = cal["D50_ca"].to_numpy(float), cal["D50_dem"].to_numpy(float)
    sx, sy = cal["D50_ca_se"].to_numpy(float), cal["D50_dem_se"].to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(sx) & np.isfinite(sy) & (sy > 0)
    x, y, sx, sy = x[ok], y[ok], sx[ok], sy[ok]
    out["n"] = int(x.size)
    if x.size < 2 or np.ptp(x) == 0:
        return out
    slope = 1.0
    X = np.column_stack([x, np.ones_like(x)])
    for _ in range(iterations):
        w = 1.0 / (sy**2 + slope**2 * sx**2)
        A = X.T @ (w[:, None] * X)
        beta = np.linalg.solve(A, X.T @ (w * y))
        done = abs(beta[0] - slope) < 1e-12
        slope = float(beta[0])
        if done:
            break
    out.update(slope=float(beta[0]), intercept=float(beta[1]), dof=int(x.size - 2))
    if x.size >= 3:
        cov = np.linalg.inv(A)
        resid = y - X @ beta
        out.update(
            slope_se=float(math.sqrt(cov[0, 0])),
            intercept_se=float(math.sqrt(cov[1, 1])),
            chi2=float(np.sum(w * resid**2)),
        )
    return out


def convergence(df: pd.DataFrame, max_points: int = 3) -> dict[str, pd.DataFrame]:
    """Wilson half-width of P_jam against cumulative CPU seconds, realization by realization.

    For each model, the base-scene points (by ``point_id``) with the most realizations (ties:
    P_jam nearest 0.5), realizations taken in (seed, r) order, unstable ones counted in the CPU
    time but not in n. Returns ``label -> DataFrame(n, cpu_s, halfwidth, p_jam)``; a label that
    two points would share gets the point id.
    """
    out = {}
    for model in MODELS:
        d = df[(df["model"] == model) & (df["variant"] == "")]
        if d.empty:
            continue
        stats = []
        for pid, g in d.groupby("point_id"):
            ok = g["outcome"] != UNSTABLE
            p = float((g["outcome"][ok] == JAMMED).mean()) if ok.any() else math.nan
            stats.append((-len(g), abs(p - 0.5) if math.isfinite(p) else 1.0, pid))
        chosen = [pid for _, _, pid in sorted(stats)[:max_points]]
        labels = {}
        for pid in chosen:
            g = d[d["point_id"] == pid]
            labels[pid] = f"{MODEL_NAMES[model]} D={g['D'].iloc[0]:g} mu={g['mu'].iloc[0]:g}"
        for pid in chosen:
            g = d[d["point_id"] == pid].sort_values(["seed", "r"])
            ok = (g["outcome"] != UNSTABLE).to_numpy()
            jam = (g["outcome"] == JAMMED).to_numpy()
            n = np.cumsum(ok)
            k = np.cumsum(jam & ok)
            lo, hi = wilson(k, n)
            c = pd.DataFrame(
                {
                    "n": n,
                    "cpu_s": np.cumsum(g["cpu_s"].to_numpy(float)),
                    "halfwidth": (np.asarray(hi) - np.asarray(lo)) / 2,
                    "p_jam": np.where(n > 0, k / np.maximum(n, 1), np.nan),
                }
            )
            label = labels[pid]
            if list(labels.values()).count(label) > 1:
                label += f" (point {pid})"
            out[label] = c[n > 0].reset_index(drop=True)
    return out


def runs_for_halfwidth(h: float = TARGET_HALFWIDTH, p: float = 0.5, z: float = Z95) -> int:
    """Smallest n whose Wilson interval at P_jam = p has half-width at most h."""
    n = np.arange(1, 2_000_001, dtype=float)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return int(n[np.argmax(half <= h)])


def open_cpu_share(df: pd.DataFrame, band: tuple[float, float] = OPEN_BAND) -> float:
    """The share of the CPU seconds of ``df`` (realizations) spent at points (``point_id``) whose
    measured P_jam (jammed / classified realizations) lies strictly inside ``band``.

    Every realization of such a point counts, unstable ones included; a point with no classified
    realization has no P_jam and counts outside. NaN when ``df`` spent no CPU time.
    """
    if df.empty:
        return math.nan
    pid = df["point_id"]
    jam = (df["outcome"] == JAMMED).groupby(pid).sum()
    ok = (df["outcome"] != UNSTABLE).groupby(pid).sum()
    cpu = df["cpu_s"].astype(float).groupby(pid).sum()
    p = jam / ok.where(ok > 0)
    inside = (p > band[0]) & (p < band[1])
    total = float(cpu.sum())
    return float(cpu[inside].sum()) / total if total > 0 else math.nan


def cost_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per model: realizations, CPU s, CPU s per realization (mean, s.e.m.), the CPU seconds
    one point costs at the target precision (P_jam = 0.5, Wilson half-width TARGET_HALFWIDTH)
    and ``cpu_share_open``, the share of the CPU seconds spent at points whose measured P_jam
    lies in OPEN_BAND (:func:`open_cpu_share`: for the DEM, the design's efficiency)."""
    n_star = runs_for_halfwidth()
    rows = []
    for model in MODELS:
        c = df.loc[df["model"] == model, "cpu_s"].to_numpy(float)
        if c.size == 0:
            continue
        mean = float(c.mean())
        sem = float(c.std(ddof=1) / math.sqrt(c.size)) if c.size > 1 else math.nan
        rows.append(
            {
                "model": model,
                "points": int(df.loc[df["model"] == model, "point_id"].nunique()),
                "realizations": int(c.size),
                "cpu_s": float(c.sum()),
                "cpu_per_run": mean,
                "cpu_per_run_sem": sem,
                "runs_for_target": n_star,
                "cpu_for_target": n_star * mean,
                "cpu_for_target_sem": n_star * sem,
                "cpu_share_open": open_cpu_share(df[df["model"] == model]),
            }
        )
    t = pd.DataFrame(rows)
    if {"ca", "dem"} <= set(t.get("model", [])):
        ca = t[t["model"] == "ca"].iloc[0]
        dem = t[t["model"] == "dem"].iloc[0]
        ratio = dem["cpu_per_run"] / ca["cpu_per_run"]
        rel = math.hypot(
            dem["cpu_per_run_sem"] / dem["cpu_per_run"], ca["cpu_per_run_sem"] / ca["cpu_per_run"]
        )
        t["dem_over_ca"] = [ratio, ratio]
        t["dem_over_ca_se"] = [ratio * rel, ratio * rel]
    return t


# -- the jammed snapshots -------------------------------------------------------------------------
def rerun_realization(study: Study, point_id: int, seed: int, r: int, **run_kw):
    """Re-run the stored realization (point, seed, r) exactly, returning the model's result.

    Parameters are rebuilt from the point's stored JSON; the seed state is
    ``realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]``.
    """
    from clog.pipeline.models import get_model
    from clog.rng import realization_seeds, seeding_key

    pts = study.points()
    row = pts[pts["point_id"] == point_id].iloc[0]
    model = row["model"]
    params = get_model(model).params(**json.loads(row["params"]))
    state = realization_seeds(seed, seeding_key(model, params), r, r + 1)[0]
    if model == "dem":
        from clog import dem

        return params, dem.run_realization(params, state, **run_kw)
    from clog import ca

    return params, ca.run_realization(params, state, **run_kw)


def representative_mu(mus, target: float = REPRESENTATIVE_MU) -> float | None:
    """The value of ``mus`` nearest ``target`` (the lower of two equally near); None if empty."""
    u = np.unique(np.asarray(list(mus), dtype=float))
    u = u[np.isfinite(u)]
    if u.size == 0:
        return None
    return float(u[int(np.argmin(np.abs(u - target)))])


def refine_transition(refine) -> pd.DataFrame | None:
    """The refine's transition lines (meta ``refine["transition"]``: the rows of
    ``STUDY/transition.csv``, columns :data:`refine.TRANSITION_COLUMNS`), or None when the study
    has none (a study refined before clog wrote them) or they are malformed."""
    rows = refine.get("transition") if isinstance(refine, dict) else None
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
        return None
    t = pd.DataFrame(rows)
    if not set(TRANSITION_COLUMNS) <= set(t.columns):
        return None
    t = t[list(TRANSITION_COLUMNS)].copy()
    try:
        t["model"] = t["model"].astype(str)
        t["variant"] = t["variant"].fillna("").astype(str)
        for c in ("mu", "D50", "D50_low", "D50_high", "width", "cpu_s"):
            t[c] = pd.to_numeric(t[c], errors="coerce").astype(float)
        t["bracketed"] = t["bracketed"].map(lambda v: v is True or v == 1 or v == "True")
        t["runs"] = pd.to_numeric(t["runs"], errors="coerce").fillna(0).astype(int)
    except (TypeError, ValueError):
        return None
    return t.reset_index(drop=True)


def _refine_frame(refine, key: str, columns: list[str]) -> pd.DataFrame:
    """Meta ``refine[key]`` (a list of records) as a frame with at least ``columns``; empty when
    absent or malformed."""
    rows = refine.get(key) if isinstance(refine, dict) else None
    if isinstance(rows, list) and rows and all(isinstance(r, dict) for r in rows):
        t = pd.DataFrame(rows)
        if set(columns) <= set(t.columns):
            if "variant" in t:
                t["variant"] = t["variant"].fillna("").astype(str)
            return t
    return pd.DataFrame(columns=columns)


def _pick_jammed(df: pd.DataFrame, point_ids):
    """The jammed realization of ``point_ids`` at the widest D (largest arch, first seed, r)."""
    d = df[df["point_id"].isin(list(point_ids)) & (df["outcome"] == JAMMED)]
    if d.empty:
        return None
    d = d.sort_values(["D", "arch_size", "seed", "r"], ascending=[False, False, True, True])
    return d.iloc[0]


# -- formatting -----------------------------------------------------------------------------------
def _digits(u: float) -> int:
    if not math.isfinite(u) or u <= 0:
        return 3
    return max(0, 1 - int(math.floor(math.log10(u))))


def pm(v, u) -> str:
    """``v +- u`` rounded to the two significant digits of ``u``."""
    v, u = float(v), float(u)
    if not math.isfinite(v):
        return "n/a"
    if not math.isfinite(u):
        return f"{v:.4g} ± n/a"
    k = _digits(u)
    return f"{v:.{k}f} ± {u:.{k}f}"


def ci(p, lo, hi) -> str:
    """``p [lo, hi]`` with three decimals."""
    p, lo, hi = float(p), float(lo), float(hi)
    if not math.isfinite(p):
        return "n/a"
    return f"{p:.3f} [{lo:.3f}, {hi:.3f}]"


def _percent(v) -> str:
    v = float(v)
    return "n/a" if not math.isfinite(v) else f"{100 * v:.1f} %"


def _cpu(v) -> str:
    v = float(v)
    return "n/a" if not math.isfinite(v) else (f"{v:.3g}" if v < 1000 else f"{v:.0f}")


def _display_points(t: pd.DataFrame, params: pd.DataFrame) -> pd.DataFrame:
    """A point table for the page: the coordinates, the parameters that vary, the statistics."""
    cols = {
        "variant": t["variant"].replace("", "base"),
        "D": t["D"].map("{:g}".format),
        "mu": t["mu"].map("{:g}".format),
    }
    for c in params.columns:
        cols[c] = params.loc[t.index, c].map(_fmt_param)
    cols.update(
        {
            "runs": t["runs"],
            "jammed / flowed / timeout / unstable": [
                f"{a} / {b} / {c} / {d}"
                for a, b, c, d in zip(
                    t["n_jammed"], t["n_flowed"], t["n_timeout"], t["n_unstable"], strict=True
                )
            ],
            "P_jam [95% Wilson]": [
                ci(p, lo, hi)
                for p, lo, hi in zip(t["p_jam"], t["p_jam_low"], t["p_jam_high"], strict=True)
            ],
            "mean N_out ± 1.96 sem": [
                pm(v, Z95 * s) for v, s in zip(t["n_out_mean"], t["n_out_sem"], strict=True)
            ],
            "mean remaining ± 1.96 sem": [
                pm(v, Z95 * s) for v, s in zip(t["remaining_mean"], t["remaining_sem"], strict=True)
            ],
            "CPU s": t["cpu_s"].map(_cpu),
        }
    )
    return pd.DataFrame(cols, index=t.index)


def _display_fits(f: pd.DataFrame, labels: dict) -> pd.DataFrame:
    cols = {
        "model": f["model"].map(MODEL_NAMES),
        "variant": f["variant"].replace("", "base"),
    }
    set_text = [labels.get((m, int(s)), "") for m, s in zip(f["model"], f["set"], strict=True)]
    if any(set_text):
        cols["parameters"] = set_text
    cols.update(
        {
            "mu": f["mu"].map("{:g}".format),
            "D values": f["n_D"],
            "runs": f["runs"],
            "D50 ± 1 se": [
                (pm(v, s) + (" (interpolated: too sharp to fit)" if how == "interpolated" else ""))
                if use
                else (
                    f"{v:.3g} (fit not usable; no error)" if math.isfinite(v) else "not bracketed"
                )
                for v, s, use, how in zip(
                    f["D50"], f["D50_se"], f["usable"], f["method"], strict=True
                )
            ],
            "width ± 1 se": [
                pm(v, s) if how == "logistic" else "n/a"
                for v, s, how in zip(f["width"], f["width_se"], f["method"], strict=True)
            ],
            "CPU s": f["cpu_s"].map(_cpu),
        }
    )
    return pd.DataFrame(cols)


# -- the page's records -------------------------------------------------------------------------
def _cell(v) -> str:
    if isinstance(v, float | np.floating):
        return "" if math.isnan(v) else f"{v:g}"
    return str(v)


def _table(caption: str, frame: pd.DataFrame, csv: Path | None, id: str | None = None) -> dict:
    """A table record for the template: caption, column names, rows of text cells, CSV name."""
    return {
        "caption": caption,
        "id": id,
        "columns": [str(c) for c in frame.columns],
        "rows": [[_cell(v) for v in row] for row in frame.itertuples(index=False, name=None)],
        "csv": Path(csv).name if csv is not None else None,
    }


@dataclasses.dataclass
class _Section:
    title: str
    id: str
    paragraphs: list[str] = dataclasses.field(default_factory=list)  # plain text
    figure: Path | None = None
    tables: list[dict] = dataclasses.field(default_factory=list)
    more: list[tuple[str, Path]] = dataclasses.field(default_factory=list)
    """Further (caption, figure) pairs, drawn after the first figure and before the tables."""

    def record(self) -> dict:
        def embed(path):
            data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
            return {"file": Path(path).name, "data": data}

        return {
            "title": self.title,
            "id": self.id,
            "paragraphs": [p for p in self.paragraphs if p],
            "figure": embed(self.figure) if self.figure is not None else None,
            "more": [{"caption": c, "figure": embed(f)} for c, f in self.more],
            "tables": self.tables,
        }


def _step(values, default: float) -> float:
    """The median spacing of the sorted unique ``values`` (``default`` with fewer than two)."""
    u = np.unique(np.asarray(values, float))
    return float(np.median(np.diff(u))) if u.size > 1 else default


def _panels(n: int = 2, figsize=(11, 4.3)):
    fig, axes = figures.plt.subplots(1, n, figsize=figsize, constrained_layout=True)
    return fig, np.atleast_1d(axes)


def _no_data(ax, text: str = NO_DEM):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=12)
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def _save_fig(fig, path: Path) -> Path:
    figures.save(fig.axes[0], path)
    return path


def _write_csv(path: Path, table: pd.DataFrame) -> Path:
    return write_atomic(path, lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"))


@functools.cache
def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("clog.pipeline", "templates"),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def render(context: dict) -> str:
    """The page: ``templates/report.html`` filled with ``context`` (autoescaped)."""
    return _environment().get_template("report.html").render(**context)


def _cell_3(v) -> str:
    return f"{float(v):.3f}" if v is not None and math.isfinite(float(v)) else ""


def ca_rows_at(table: pd.DataFrame, mu: float) -> pd.DataFrame | None:
    """A CA screen's P_jam (with its Wilson ends) at friction ``mu`` at each grid width: the
    grid's rows there (``attrs["exact"]`` True), else linear in mu between the two nearest grid
    frictions; None outside the grid's friction range."""
    mus = np.unique(table["mu"].to_numpy(float))
    hit = np.isclose(table["mu"].to_numpy(float), mu, rtol=0, atol=1e-9)
    cols = ["D", "mu", "p_jam", "p_jam_low", "p_jam_high"]
    if hit.any():
        out = table.loc[hit, cols].sort_values("D").reset_index(drop=True)
        out.attrs["exact"] = True
        return out
    if mus.size < 2 or mu < mus[0] or mu > mus[-1]:
        return None
    Ds = np.unique(table["D"].to_numpy(float))
    out = pd.DataFrame({"D": Ds, "mu": mu})
    for c in cols[2:]:
        f = grid_interpolator(table, c)
        out[c] = [f(float(d), float(mu)) for d in Ds]
    out = out[np.isfinite(out["p_jam"])].reset_index(drop=True)
    out.attrs["exact"] = False
    return out if len(out) else None


# -- the calibrated CA ---------------------------------------------------------------------------
SCREEN_KINDS = {"screen": "raw CA", "screen_calibrated": "calibrated CA"}
"""The study's screens (meta keys) the calibrated section compares, and their names."""


def screen_rows(study: Study, pts: pd.DataFrame, kind: str) -> tuple[pd.DataFrame | None, str]:
    """The rows of the study's screen ``kind`` (meta "screen" or "screen_calibrated") run by this
    CA code: per grid point its point_id, D, mu, runs, P_jam with its Wilson interval and CPU s
    (:func:`stats.from_sums` of the screen's seed and r < runs, as ``screen.screen_table``).

    Returns (rows, "") or (None, why): "none" (no such screen), "unreadable", or "other code"
    (its points were run by another CA code). Read only: the points are found by their hash
    among ``pts`` (:func:`points_table` with params and fingerprint), nothing is registered.
    """
    from clog.fingerprint import fingerprint
    from clog.pipeline.models import params_dict
    from clog.pipeline.screen import ScreenSpec
    from clog.pipeline.store import params_hash

    meta = study.get_meta(kind)
    if not isinstance(meta, dict):
        return None, "none"
    try:
        spec = ScreenSpec.from_meta(meta)
        params = spec.params()
    except (ClogError, KeyError, TypeError, ValueError):
        return None, "unreadable"
    if "params" not in pts or "fingerprint" not in pts:
        return None, "unreadable"
    fp = fingerprint("ca")
    ca = pts[(pts["model"] == "ca") & (pts["fingerprint"] == fp)]
    known = {
        params_hash("ca", json.loads(prm), fp): int(pid)
        for pid, prm in zip(ca["point_id"], ca["params"], strict=True)
        if isinstance(prm, str)
    }
    ids = [known.get(params_hash("ca", params_dict(q), fp)) for q in params]
    ids = [i for i in ids if i is not None]
    if not ids:
        return None, "other code"
    t = from_sums(study.summaries("ca", seed=spec.seed, r_max=spec.runs, point_ids=ids))
    return (t.reset_index(drop=True), "") if len(t) else (None, "other code")


def dem_points_frame(counts: pd.DataFrame) -> pd.DataFrame:
    """DEM counts (mu, D, k, n) as points: D, mu, runs, P_jam = k/n with its Wilson interval."""
    k, n = counts["k"].to_numpy(float), counts["n"].to_numpy(float)
    lo, hi = wilson(k, n)
    return pd.DataFrame(
        {
            "D": counts["D"].to_numpy(float), "mu": counts["mu"].to_numpy(float),
            "runs": n.astype(int), "k": k.astype(int), "p_jam": k / n,
            "p_jam_low": np.asarray(lo, float), "p_jam_high": np.asarray(hi, float),
            "cpu_s": counts["cpu_s"].to_numpy(float) if "cpu_s" in counts else math.nan,
        }
    ).sort_values(["mu", "D"]).reset_index(drop=True)  # fmt: skip


def inside_open(p) -> np.ndarray:
    """Whether each P_jam lies strictly inside :data:`OPEN_BAND`."""
    p = np.asarray(p, float)
    return (p > OPEN_BAND[0]) & (p < OPEN_BAND[1])


def cv_bias(cv: pd.DataFrame, which: str) -> float:
    """The CA's held-out bias against the DEM from a leave-one-friction-out table
    (``calibrate.CV_COLUMNS``): the mean of |P_CA - P_DEM| over every held-out DEM point with
    0.05 < P_DEM < 0.95, pooled over the frictions (``mae_pjam_<which>`` weighted by
    ``points_inside``); ``which`` is "raw" or "cal". NaN without such points."""
    if cv is None or cv.empty:
        return math.nan
    n = cv["points_inside"].to_numpy(float)
    m = cv[f"mae_pjam_{which}"].to_numpy(float)
    ok = np.isfinite(m) & (n > 0)
    return float(np.sum(m[ok] * n[ok]) / np.sum(n[ok])) if ok.any() else math.nan


def total_error(halfwidth, bias: float) -> np.ndarray:
    """The total error of a P_jam: sqrt(halfwidth^2 + bias^2) (statistical and systematic)."""
    return np.hypot(np.asarray(halfwidth, float), float(bias))


def runs_for_total(total: float, bias: float) -> float:
    """Realizations at P_jam = 0.5 for a total error ``total`` with systematic part ``bias``:
    the runs for a Wilson half-width sqrt(total^2 - bias^2); inf when bias >= total."""
    if not math.isfinite(bias) or bias >= total:
        return math.inf
    h = math.sqrt(total**2 - bias**2)
    n = runs_for_halfwidth(h)
    return float(n) if n > 1 or h >= 0.5 else math.inf


@dataclasses.dataclass
class CalibrationView:
    """What the report knows of the study's calibration (meta "calibration",
    :mod:`clog.pipeline.calibrate`) and of its two screens.

    ``state``: "none" (no calibration), "stale" (fitted for other CA or DEM code: ``why`` says
    which; shown, never used) or "ok". ``screens``: kind -> (rows, why) of
    :func:`screen_rows`; ``cal_screen_note`` says why the calibrated screen is not drawn ("" when
    it is). ``dem``: the DEM points the calibration was fitted to (:func:`dem_points_frame`).
    """

    meta: dict | None
    state: str
    why: str
    screens: dict
    cal_screen_note: str
    dem: pd.DataFrame
    cv: pd.DataFrame | None

    @classmethod
    def of(cls, study: Study, screens: dict, dem_tab: pd.DataFrame) -> CalibrationView:
        from clog.fingerprint import fingerprint
        from clog.pipeline import calibrate

        meta = calibrate.load(study)
        meta = meta if isinstance(meta, dict) and isinstance(meta.get("values"), dict) else None
        state, why = ("none", "") if meta is None else ("ok", "")
        if meta is not None and meta.get("ca_fingerprint") != fingerprint("ca"):
            state, why = (
                "stale",
                (
                    f"it was fitted for other CA code (CA fingerprint {meta.get('ca_fingerprint')};"
                    f" this code is {fingerprint('ca')})"
                ),
            )
        elif meta is not None and meta.get("dem_fingerprint") != fingerprint("dem"):
            state, why = (
                "stale",
                (
                    f"it was fitted to DEM realizations of other DEM code (DEM fingerprint"
                    f" {meta.get('dem_fingerprint')}; this code is {fingerprint('dem')})"
                ),
            )
        dem = dem_tab
        if meta is not None and isinstance(meta.get("dem_points"), dict):
            try:
                dem = dem_points_frame(pd.DataFrame(meta["dem_points"]))
            except (KeyError, ValueError, TypeError):
                dem = dem_tab
        cv = None
        if meta is not None and isinstance(meta.get("cv"), dict):
            cv = pd.DataFrame(meta["cv"])
            cv = cv if set(calibrate.CV_COLUMNS) <= set(cv.columns) else None
        note = ""
        rows, reason = screens.get("screen_calibrated", (None, "none"))
        if state == "ok":
            if rows is None:
                note = {
                    "none": "the study has no calibrated screen",
                    "other code": "the study's calibrated screen was run by other CA code",
                }.get(reason, "the study's calibrated screen cannot be read")
            else:
                ca = (study.get_meta("screen_calibrated") or {}).get("ca", {})
                differ = [
                    k for k, v in meta["values"].items()
                    if k in ca and not math.isclose(float(ca[k]), float(v), rel_tol=1e-9)
                ]  # fmt: skip
                if differ:
                    note = (
                        "the study's calibrated screen was run with other values of "
                        + ", ".join(differ)
                        + " than the calibration's (an earlier calibration)"
                    )
        return cls(meta, state, why, screens, note, dem, cv)

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def rows(self, kind: str) -> pd.DataFrame | None:
        """A screen's rows (None when absent; the calibrated one only for a current calibration
        and a calibrated screen of its values)."""
        if kind == "screen_calibrated" and (not self.ok or self.cal_screen_note):
            return None
        return self.screens.get(kind, (None, "none"))[0]

    def bias(self, which: str) -> float:
        """:func:`cv_bias` of the current calibration's cross-validation (NaN otherwise)."""
        return cv_bias(self.cv, which) if self.ok else math.nan


# -- intermittent flow (clog avalanche) ------------------------------------------------------------
def _flow_names() -> dict:
    """Each recirculating model of a study and its model's name in the report (CA, DEM)."""
    from clog.pipeline.avalanche import FLOW_MODELS

    return {flow: MODEL_NAMES[m] for m, flow in FLOW_MODELS.items()}


def avalanche_sections(study: Study, out: Path) -> list[_Section]:
    """The intermittent-flow section (empty list when the study has no recirculating runs):
    both models side by side, <s>(D) against D^2, size distributions, arrest-time survival,
    alpha against sigma and D, W(D) with the Beverloo fit, and the summary table."""
    from clog.pipeline import avalanche as avm
    from clog.pipeline import avalanche_figures as af

    names = _flow_names()
    tabs = {}
    for fm in names:
        runs = avm.runs_of(study, fm)
        if runs.empty:
            continue
        av = avm.avalanche_table(study, fm, runs=runs)
        tabs[fm] = (av, avm.summary_table(av, runs))
    if not tabs:
        return []
    summary = pd.concat([t[1] for t in tabs.values()], ignore_index=True)
    csv = out / "avalanche_summary.csv"
    write_atomic(csv, lambda p: summary.to_csv(p, index=False))
    unit = avm.TIME_UNIT

    def panels(name, draw):
        fig, axes = _panels(2)
        for ax, fm in zip(axes, names, strict=True):
            if fm in tabs:
                draw(fm, *tabs[fm], ax)
            else:
                _no_data(ax, f"no {names[fm]} avalanche runs in this study")
            ax.set_title(f"{names[fm]}: {ax.get_title()}" if ax.get_title() else names[fm])
        return _save_fig(fig, out / f"{name}.png")

    first = panels("avalanche_size_vs_D2", lambda fm, av, sm, ax: af.size_vs_D2(sm, ax=ax))
    more = [
        ("Avalanche size distributions P(S >= s) with exponential tail fits (dashed).",
         panels("avalanche_sizes", lambda fm, av, sm, ax: af.size_distribution(av, ax=ax))),
        ("Arrest-time survival (Kaplan-Meier; censored: clogs unbroken at the end of a run);"
         " a power-law tail t^(1 - alpha) is straight on these axes.",
         panels("arrest_survival",
                lambda fm, av, sm, ax: af.arrest_survival(av, unit[fm], ax=ax))),
        ("Tail exponent alpha against the agitation sigma; alpha <= 2 (dotted) is the clogged"
         " regime, where the mean arrest time diverges (Zuriguel et al., Sci. Rep. 4, 7324,"
         " 2014).",
         panels("alpha_vs_sigma", lambda fm, av, sm, ax: af.alpha_vs(sm, "sigma", ax=ax))),
        ("Tail exponent alpha against D.",
         panels("alpha_vs_D", lambda fm, av, sm, ax: af.alpha_vs(sm, "D", ax=ax))),
        ("Flow rate W(D) at constant head from the steady window (first 10 % of each run and"
         " all arrests left out), with the Beverloo fit W = C (D - k)^b.",
         panels("flow_rate_vs_D",
                lambda fm, av, sm, ax: af.flow_rate_vs_D(sm, unit[fm], ax=ax))),
    ]  # fmt: skip
    cols = ["model", "D", "mu", "sigma", "tap", "n_avalanches", "n_first_discarded",
            "mean_size", "mean_size_low", "mean_size_high", "alpha", "alpha_low", "alpha_high",
            "clogged", "flow_rate", "flow_rate_low", "flow_rate_high", "time_unit"]  # fmt: skip
    n_runs = sum(t[0].groupby(["point_id", "realization"]).ngroups for t in tabs.values())
    text = [
        "Recirculating silo (grains that leave are put back above the pile, so the head stays"
        f" steady): {n_runs} runs. An avalanche ends at a time between exits longer than the"
        " run's gap; the first avalanche of every run starts from the settled pile and is"
        " discarded (n_first_discarded), as is a last one cut by the end of a run.",
        "Intervals are 95 %: <s> exact for geometric sizes, alpha from the censored power-law"
        " likelihood (t_min by the Clauset-Shalizi-Newman scan, which costs some coverage:"
        " docs/avalanches.md), W by batch means. CA times are in lattice steps, DEM times in"
        " tau = sqrt(d/g).",
    ]
    table = summary[[c for c in cols if c in summary]]
    return [
        _Section(
            "Intermittent flow: avalanches, clogs and flow rate",
            "avalanches",
            text,
            first,
            [_table("Per point (avalanche_summary.csv)", table, csv)],
            more,
        )
    ]


# -- the report -----------------------------------------------------------------------------------
def build_report(study_path, out_dir=None) -> Path:
    """Build the report of the study at ``study_path``; returns the path of ``report.html``.

    Raises :class:`ClogError` when the study has no CA screen, or DEM points but no CA points of
    the same shared silo physics to compare them with.
    """
    study_path = Path(study_path)
    out = Path(out_dir) if out_dir is not None else study_path / "report"
    t0 = time.perf_counter()
    with Study.open(study_path) as study:
        df = study.realizations()
        mapping = load_mapping(study)
        meta = {k: study.get_meta(k) for k in ("created_by", "screen", "refine")}
        if df[(df["model"] == "ca") & (df["variant"] == "")].empty:
            if not study.get_meta("avalanche"):
                raise ClogError(
                    f"study {str(study_path)!r} has no CA screen; run clog screen first"
                )
            _mkdir(out)
            records = [s.record() for s in avalanche_sections(study, out)]
            return _write_page(study_path, meta, mapping, records, out, t0)
        pts = points_table(df, study.points())
        screens = {kind: screen_rows(study, pts, kind) for kind in SCREEN_KINDS}
        raw = screens["screen"][0]
        pairing = choose_sets(pts, None if raw is None else raw["point_id"])
        _mkdir(out)
        fits = transition_fits(pts)
        sections = _Report(study, df, pts, fits, mapping, pairing, out, screens).sections()
        sections += avalanche_sections(study, out)
        records = [s.record() for s in sections]
    return _write_page(study_path, meta, mapping, records, out, t0)


def _mkdir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ClogError(f"cannot create report folder {str(out)!r}: {exc.strerror}") from None


def _write_page(study_path, meta, mapping, records, out: Path, t0: float) -> Path:
    context = _page(study_path, meta, mapping, records, time.perf_counter() - t0)
    html_path = out / "report.html"
    body = render(context)
    write_atomic(html_path, lambda tmp: tmp.write_text(body, encoding="utf-8"))
    return html_path


def _page(study_path: Path, meta: dict, mapping: Mapping, sections, build_s: float) -> dict:
    settings = []
    for key in ("screen", "refine"):
        if isinstance(meta.get(key), dict):
            # fits: in fits.csv; transition: in the transition lines table (transition.csv)
            value = {k: v for k, v in meta[key].items() if k not in ("fits", "transition")}
            settings.append({"key": key, "value": json.dumps(value, sort_keys=True, default=str)})
    intro = [
        f"Written by {meta.get('created_by') or 'clog'}; CA -> DEM mapping: {mapping.source}"
        f" (D_dem = {mapping.a:g} D_ca + {mapping.b:g}, mu_dem = {mapping.c:g} mu_ca +"
        f" {mapping.e:g}). Intervals are 95 % unless marked (Wilson for P_jam, 1.96 s.e.m. for"
        " means, 1 s.e. for fitted D50 and widths). Realizations are pooled only within a point"
        " (same model, parameters and physics fingerprint). Report built in"
        f" {build_s:.1f} s.",
        f"Figure numbers (seed study Fig. N) are those of the seed study, {SEED_STUDY}. The scene"
        f" is the reference scene of {REFERENCE_SCENE} in the clog repository.",
    ]
    return {
        "study_name": study_path.name,
        "study_path": str(study_path),
        "intro": intro,
        "settings": settings,
        "sections": sections,
    }


class _Report:
    """The sections of one report: figures written to ``out``, text and table records."""

    def __init__(
        self,
        study,
        df,
        pts,
        fits,
        mapping: Mapping,
        pairing: Pairing,
        out: Path,
        screens: dict | None = None,
    ):
        self.study, self.df, self.pts, self.fits = study, df, pts, fits
        self.mapping, self.pairing, self.out = mapping, pairing, out
        self.labels = set_labels(pts)
        base = pts[pts["variant"] == ""]
        self.tab = {
            "ca": base[(base["model"] == "ca") & (base["set"] == pairing.ca)],
            "dem": base[(base["model"] == "dem") & (base["set"] == pairing.dem)]
            if pairing.dem is not None
            else base.iloc[0:0],
        }
        self.set_of = {"ca": pairing.ca, "dem": pairing.dem}
        self.has_dem = pairing.dem is not None
        refine = study.get_meta("refine")
        self.refine = refine if isinstance(refine, dict) else {}
        self.trans = refine_transition(self.refine)
        self.refine_points = _refine_frame(
            self.refine, "points", ["point_id", "variant", "role", "D_dem", "mu_dem"]
        )
        self.refine_lines = _refine_frame(self.refine, "lines", ["variant", "mu_ca", "mu_dem"])
        self.trans_dem, self.trans_note = self._dem_lines()
        self.rep = self._representative()
        self.widths, self.widths_note = self._fixed_widths()
        self.screens = screens or {k: screen_rows(study, pts, k) for k in SCREEN_KINDS}
        self.cal = CalibrationView.of(study, self.screens, self.tab["dem"])

    # -- what the refine measured
    def _dem_lines(self) -> tuple[pd.DataFrame | None, str]:
        """The refine's DEM transition lines of the base scene (one row per friction, sorted),
        when they describe the DEM set drawn here; else None and why (or "")."""
        if self.trans is None or not self.has_dem:
            return None, ""
        t = self.trans
        rows = t[(t["model"] == "dem") & (t["variant"] == "")].sort_values("mu")
        if rows.empty:
            return None, ""
        rp = self.refine_points
        base = set(rp.loc[rp["variant"] == "", "point_id"].astype(int)) if len(rp) else set()
        if base and not base & set(self.tab["dem"]["point_id"].astype(int)):
            return None, (
                "The refine's transition lines (transition.csv) are of DEM points of another"
                " parameter set than the one drawn here, so the DEM's D50 comes from the report's"
                " own fits."
            )
        return rows.reset_index(drop=True), ""

    def trans_row(self, mu) -> dict | None:
        """The refine's DEM transition line (base scene) at friction ``mu``, if any."""
        if self.trans_dem is None or mu is None:
            return None
        t = self.trans_dem
        hit = t[np.isclose(t["mu"].to_numpy(float), float(mu), rtol=0, atol=1e-9)]
        return hit.iloc[0].to_dict() if len(hit) else None

    def _representative(self) -> dict:
        """The friction Figs. 2, 3 and 8 draw: the DEM's nearest REPRESENTATIVE_MU, and the CA
        grid friction nearest that friction mapped to CA units."""
        dem = representative_mu(self.tab["dem"]["mu"]) if self.has_dem else None
        want = float(self.mapping.to_ca(0.0, REPRESENTATIVE_MU if dem is None else dem)[1])
        return {"dem": dem, "ca": representative_mu(self.tab["ca"]["mu"], want), "ca_want": want}

    def mus_of(self, model: str):
        mu = self.rep[model]
        return None if mu is None else [mu]

    def _add_mu_hint(self, mu_dem: float) -> str:
        mu_ca = float(self.mapping.to_ca(0.0, mu_dem)[1])
        hint = f"add {mu_ca:g} to [refine] mu in the study's config"
        if not math.isclose(mu_ca, mu_dem):
            hint += f" (CA units: DEM mu = {mu_dem:g} by the mapping)"
        return hint + " and rerun clog refine"

    def rep_text(self) -> str:
        """Which friction the panels show, and what to run when the study lacks mu = 0.6."""
        dem, ca, want = self.rep["dem"], self.rep["ca"], self.rep["ca_want"]
        seed = REPRESENTATIVE_MU
        ca_part = f"the CA at mu = {ca:g}" if ca is not None else "no CA friction"
        if not math.isclose(ca if ca is not None else math.nan, want):
            ca_part += f" (the CA grid friction nearest {want:.3g})"
        elif dem is not None and not math.isclose(ca, dem):
            ca_part += " (the DEM's friction mapped to CA units)"
        if dem is None:
            return (
                f"Drawn at the friction of the seed study, mu = {seed:g}: {ca_part}. The DEM panel"
                f" is empty ({NO_DEM}): {self._add_mu_hint(seed)}."
            )
        if math.isclose(dem, seed):
            return (
                f"Drawn at the seed study's representative friction: the DEM at mu = {dem:g},"
                f" {ca_part}; the other frictions are in the points tables."
            )
        return (
            f"Drawn at the DEM at mu = {dem:g} (its friction nearest the seed study's mu ="
            f" {seed:g}), {ca_part}. Left out: the DEM at mu = {seed:g}, which the study lacks;"
            f" to get it, {self._add_mu_hint(seed)}."
        )

    def _fixed_widths(self) -> tuple[dict, str]:
        """The widths Figs. 5-7 draw against mu per model (None: the default pick) and, where the
        DEM has no width measured at every friction, the sentence that says so.

        The DEM: its slice widths (refine points of role "slice", base scene) when it has any;
        else the widths measured at every friction; else those measured at two or more. With
        slices, the CA draws its grid widths nearest the slices mapped to CA units.
        """
        out = {"ca": None, "dem": None}
        dem = self.tab["dem"]
        if dem.empty:
            return out, ""
        rp = self.refine_points
        slices = []
        if len(rp) and "role" in rp:
            ids = set(dem["point_id"].astype(int))
            sl = rp[(rp["role"] == "slice") & (rp["variant"] == "")]
            sl = sl[sl["point_id"].astype(int).isin(ids)]
            slices = sorted({float(d) for d in dem.loc[dem["point_id"].isin(sl["point_id"]), "D"]})
        mus = np.unique(dem["mu"].to_numpy(float))
        per_D = dem.groupby("D")["mu"].nunique()
        if slices:
            out["dem"] = slices
            ca_D = np.unique(self.tab["ca"]["D"].to_numpy(float))
            if ca_D.size:
                mapped = self.mapping.to_ca(np.array(slices), 0.0)[0]
                out["ca"] = sorted({float(ca_D[np.argmin(np.abs(ca_D - d))]) for d in mapped})
            return out, ""
        if mus.size < 2:
            return out, (
                f"The DEM has one friction (mu = {mus[0]:g}), so its curves against mu are single"
                " points; to get more, add frictions to [refine] mu in the study's config and"
                " rerun clog refine."
            )
        every = per_D[per_D == mus.size].index.to_numpy(float)
        if every.size:
            out["dem"] = figures.pick(every)
            return out, ""
        some = per_D[per_D >= 2].index.to_numpy(float)
        out["dem"] = figures.pick(some) if some.size else []
        if self.trans_dem is not None:
            span = self.trans_dem["D50"].to_numpy(float)
        else:
            span = dem["D"].to_numpy(float)
        span = span[np.isfinite(span)]
        suggest = ", ".join(f"{d:g}" for d in sorted({snap(span.min()), snap(span.max())}))
        shown = "the widths measured at two or more frictions" if some.size else "nothing"
        return out, (
            f"Left out: DEM curves at widths measured at every friction (the DEM has no slice"
            f" points), so its panel shows {shown}; to get them, set [refine] slice_D ="
            f" [{suggest}] (multiples of {LATTICE:g} d; examples/seed-study.toml has the seed"
            " study's) in the study's config and rerun clog refine."
        )

    def vs_mu(self, plot):
        """A Figs. 5-7 panel: ``plot(table, Ds, ax, model)`` at the model's fixed widths."""

        def draw(t, ax, m):
            Ds = self.widths[m]
            if Ds is not None and not len(Ds):
                _no_data(ax, "no width measured\nat two frictions")
                ax.set_title(MODEL_NAMES[m])
                return
            plot(t, Ds, ax, m)

        return draw

    def widths_text(self) -> str:
        w = self.widths
        if not self.has_dem or not w["dem"]:
            return self.widths_note
        text = "DEM widths: " + ", ".join(f"{d:g}" for d in w["dem"])
        if w["ca"] is not None:
            text += (
                " (its slice widths, measured at every friction); CA widths: the CA grid's"
                " nearest to them mapped to CA units, " + ", ".join(f"{d:g}" for d in w["ca"])
            )
        elif not self.widths_note:
            text += " (measured at every friction)"
        return f"{text}. {self.widths_note}".strip()

    # -- helpers
    def set_fits(self, model: str) -> pd.DataFrame:
        f = self.fits
        s = self.set_of[model]
        return f[(f["model"] == model) & (f["variant"] == "") & (f["set"] == s)]

    def cpu_of(self, model: str, t=None) -> str:
        t = self.tab[model] if t is None else t
        runs, cpu = int(t["runs"].sum()), _cpu(t["cpu_s"].sum())
        return f"{MODEL_NAMES[model]}: {runs} realizations, {cpu} CPU s"

    def set_note(self, model: str) -> str:
        """Which parameter set a model's panel draws, when the model has several."""
        sets = self.pts.loc[
            (self.pts["model"] == model) & (self.pts["variant"] == ""), "set"
        ].unique()
        if len(sets) < 2 or self.set_of[model] is None:
            return ""
        label = self.labels.get((model, self.set_of[model]), "")
        return (
            f" The {MODEL_NAMES[model]} panel draws one of its {len(sets)} parameter sets"
            f" ({label}); every set is in the {MODEL_NAMES[model]} points table."
        )

    def side_by_side(self, name, title, plot, text, extra: str = "") -> _Section:
        fig, axes = _panels()
        for ax, model in zip(axes, MODELS, strict=True):
            if self.tab[model].empty:
                _no_data(ax)
                ax.set_title(f"{MODEL_NAMES[model]}")
                continue
            plot(self.tab[model], ax, model)
        path = _save_fig(fig, self.out / f"{name}.png")
        runs = "; ".join(self.cpu_of(m) for m in MODELS if not self.tab[m].empty)
        notes = "".join(self.set_note(m) for m in MODELS)
        return _Section(title, name, [f"{text} Data: {runs}.{notes}", extra], path)

    # -- sections
    def sections(self) -> list[_Section]:
        S = [
            self.pjam_vs_D(),
            self.side_by_side(
                "nout_vs_D",
                f"Mean grains out against D ({_fig_ref(2)})",
                lambda t, ax, m: figures.nout_vs_D(
                    t, mus=self.mus_of(m), ax=ax, title=f"{MODEL_NAMES[m]}: N_out vs D"
                ),
                "Mean number of grains that left the silo, 95 % intervals (1.96 s.e.m.).",
                self.rep_text(),
            ),
            self.side_by_side(
                "nout_vs_mu",
                f"Mean grains out against friction for several D ({_fig_ref(5)})",
                self.vs_mu(
                    lambda t, Ds, ax, m: figures.nout_vs_mu(
                        t, Ds, ax=ax, title=f"{MODEL_NAMES[m]}: N_out vs mu"
                    )
                ),
                "Mean number of grains that left the silo, 95 % intervals (1.96 s.e.m.).",
                self.widths_text(),
            ),
            self.side_by_side(
                "pjam_vs_mu",
                f"P_jam against friction for several D ({_fig_ref(6)})",
                self.vs_mu(
                    lambda t, Ds, ax, m: figures.pjam_vs_mu(
                        t, Ds, ax=ax, title=f"{MODEL_NAMES[m]}: P_jam vs mu"
                    )
                ),
                "P_jam with its 95 % Wilson interval.",
                self.widths_text(),
            ),
            self.remaining(),
            self.variants(),
            self.transition(),
            self.dem_map(),
            self.snapshots(),
            self.comparison(),
            self.calibrated(),
            self.cost(),
            self.tables(),
        ]
        return S

    def fit_note(self, model: str, mus) -> str:
        """What the P_jam(D) panel of ``model`` draws per friction: a curve only where usable."""
        f = self.set_fits(model)
        parts = []
        for m in mus:
            row = f[np.isclose(f["mu"].to_numpy(float), m, rtol=0, atol=1e-9)]
            if row.empty:
                continue
            r = row.iloc[0]
            if r["method"] == "logistic":
                parts.append(f"mu = {m:g}: logistic, D50 = {pm(r['D50'], r['D50_se'])}")
                continue
            why = (
                f"the logistic fit is not usable (width {r['width']:.2g} ± {r['width_se']:.2g})"
                if math.isfinite(r["width"])
                else "no logistic fit (the points do not bracket the transition)"
            )
            if r["method"] == "interpolated":
                parts.append(
                    f"mu = {m:g}: {why}; points only, with the interpolated D50 crossing"
                    f" {r['D50']:.3g} [{r['D50_low']:.3g}, {r['D50_high']:.3g}] (x)"
                )
            else:
                parts.append(f"mu = {m:g}: {why}; points only")
        return f"{MODEL_NAMES[model]}: " + "; ".join(parts) + "." if parts else ""

    def posterior_note(self, mu: float) -> str:
        r = self.trans_row(mu)
        note = (
            f"DEM: mu = {mu:g}: the refine's design posterior (transition.csv), median D50 ="
            f" {r['D50']:.3f} with 95 % interval [{r['D50_low']:.3f}, {r['D50_high']:.3f}] (bar at"
            f" P = 0.5) and median width {r['width']:.3g}, drawn as the logistic with these"
        )
        if not r["bracketed"]:
            note += "; not yet bracketed by measured points, so the D50 still leans on the CA prior"
        return note + "."

    def pjam_vs_D(self) -> _Section:
        mapping = self.mapping

        def plot(t, ax, model):
            mus = self.mus_of(model)
            title = f"{MODEL_NAMES[model]}: P_jam vs D"
            row = self.trans_row(mus[0]) if model == "dem" and mus else None
            if row is not None:
                figures.pjam_vs_D(t, mus, ax=ax, title=title)
                figures.posterior_curve(
                    ax, row, (t["D"].min(), t["D"].max()), color="C0",
                    label=rf"design posterior, $\mu$ = {mus[0]:g}",
                )  # fmt: skip
            else:
                fits = {float(r["mu"]): r.to_dict() for _, r in self.set_fits(model).iterrows()}
                figures.pjam_vs_D(t, mus, ax=ax, fits=fits, title=title)
            if model == "dem":
                self.ca_prediction_on_dem_axes(ax, mus or figures.pick(t["mu"]), t["D"])

        notes = " ".join(
            self.posterior_note(self.rep[m])
            if m == "dem" and self.trans_row(self.rep[m]) is not None
            else self.fit_note(m, self.mus_of(m) or figures.pick(self.tab[m]["mu"]))
            for m in MODELS
            if not self.tab[m].empty
        )
        text = (
            "Markers: P_jam with its 95 % Wilson interval. Solid lines: the maximum-likelihood"
            " logistic 1/(1 + exp((D - D50)/w)) of a friction, drawn only where the fit is usable"
            " (it converged, D50 has a finite error and the width's error is smaller than the"
            " width); elsewhere only the measured points are drawn, with an x at P = 0.5 where"
            " the D50 is interpolated (the measured P_jam falling through 0.5, band from the"
            f" Wilson ends). {notes} Dashed (DEM panel): the CA's usable logistic at the mapped"
            f" friction, mapped to DEM units ({mapping.source}), over the D range the CA"
            " measured."
        )
        return self.side_by_side(
            "pjam_vs_D",
            f"P_jam against D at fixed friction ({_fig_ref(3)})",
            plot,
            text,
            " ".join(p for p in (self.rep_text(), self.trans_note) if p),
        )

    def ca_prediction_on_dem_axes(self, ax, dem_mus, Ds):
        """Dashed: the CA's logistic at the mapped friction in DEM units (D50 -> a D50 + b), only
        between CA frictions whose logistic fits are usable (NaN width elsewhere), and only over
        the D range the CA measured (mapped to DEM units): never extrapolated."""
        mapping = self.mapping
        base = self.set_fits("ca")
        base = base[base["usable"].astype(bool)].sort_values("mu")
        x = base["mu"].to_numpy(float)
        width = np.where(base["method"] == "logistic", base["width"].to_numpy(float), np.nan)
        ca_D = mapping.a * self.tab["ca"]["D"].to_numpy(float) + mapping.b
        lo, hi = max(min(Ds), ca_D.min()), min(max(Ds), ca_D.max())
        grid = np.linspace(lo, hi, 200) if lo < hi else np.array([])
        for i, m in enumerate(dem_mus):
            mc = float(mapping.to_ca(0.0, m)[1])
            d50 = _interp_line(x, base["D50"].to_numpy(float), mc)
            w = _interp_line(x, width, mc)
            if math.isfinite(d50) and math.isfinite(w) and grid.size:
                ax.plot(
                    grid,
                    logistic(grid, mapping.a * d50 + mapping.b, abs(mapping.a) * w),
                    "--",
                    color=f"C{i % 10}",
                    lw=1,
                    label=rf"CA mapped, $\mu$ = {m:g}",
                )
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)

    def remaining(self) -> _Section:
        dem_params = _set_params(self.pts, "dem", self.pairing.dem) if self.has_dem else None
        t_rem = (
            float(dem_params["t_remaining"]) if dem_params and "t_remaining" in dem_params else None
        )
        ca_def = figures.remaining_definition("ca")
        dem_def = figures.remaining_definition("dem", t_rem)

        def plot(t, Ds, ax, model):
            figures.remaining_vs_mu(
                t, Ds, ax=ax, model=model, t_remaining=t_rem,
                title=f"{MODEL_NAMES[model]}: {figures.remaining_definition(model, t_rem)}",
            )  # fmt: skip

        text = (
            "Mean remaining grains against friction, 95 % intervals. The two panels show"
            f" different observables, each on its own axis: CA: {ca_def}; DEM: {dem_def}."
            " They are not the same quantity and are not to be compared point by point."
        )
        return self.side_by_side(
            "remaining_vs_mu",
            f"Grains remaining against friction ({_fig_ref(7)})",
            self.vs_mu(plot),
            text,
            self.widths_text(),
        )

    def variant_mus(self, model: str, t: pd.DataFrame) -> list[float]:
        """The frictions Fig. 4 draws a model's variants at: for the DEM of a refine, where each
        variant was run (its refine lines, DEM units; of several, the one nearest
        REPRESENTATIVE_MU); else the friction most variant points have."""
        var = t[t["variant"] != ""]
        lines = self.refine_lines
        if model == "dem" and len(lines):
            have = np.unique(var["mu"].to_numpy(float))
            mus = set()
            for _, g in lines[lines["variant"] != ""].groupby("variant"):
                run = [m for m in g["mu_dem"].astype(float) if np.isclose(have, m, atol=1e-9).any()]
                if run:
                    mus.add(representative_mu(run))
            if mus:
                return sorted(mus)
        return [float(var["mu"].value_counts().idxmax())]

    def variants(self) -> _Section:
        title = f"Scene variants side by side ({_fig_ref(4)})"
        pts = self.pts
        models = [m for m in MODELS if (pts.loc[pts["model"] == m, "variant"] != "").any()]
        if not models:
            mu_ca = float(self.mapping.to_ca(0.0, REPRESENTATIVE_MU)[1])
            return _Section(
                title,
                "variants",
                [
                    "Left out: the study has no scene variants (radius noise, agitation, ...),"
                    " which the seed study's Fig. 4 compares; to get them, add a [[variants]]"
                    ' table to the study\'s config (e.g. name = "radius noise 10 %", radius_noise'
                    f" = 0.1, mu = [{mu_ca:g}]; examples/seed-study.toml has the seed study's) and"
                    " rerun clog refine."
                ],
            )
        panels = []
        for m in models:
            t = pts[(pts["model"] == m) & ((pts["variant"] != "") | (pts["set"] == self.set_of[m]))]
            # one curve per (variant, set): a variant name that two parameter sets share gets
            # the set's parameters in its label
            keys = list(t.groupby(["variant", "set"]).groups)
            shared_name = {v for v, _ in keys if sum(vv == v for vv, _ in keys) > 1}
            t = t.assign(
                variant=[
                    f"{v or 'base'} [{self.labels.get((m, int(s)), s)}]" if v in shared_name else v
                    for v, s in zip(t["variant"], t["set"], strict=True)
                ]
            )
            panels += [(m, mu, t) for mu in self.variant_mus(m, t)]
        left = panels[MAX_VARIANT_PANELS:]
        panels = panels[:MAX_VARIANT_PANELS]
        fig, axes = figures.plt.subplots(
            2, len(panels), figsize=(5.5 * len(panels), 8), constrained_layout=True, squeeze=False
        )
        texts, missing = [], []
        for j, (m, mu, t) in enumerate(panels):
            head = f"{MODEL_NAMES[m]}, mu = {mu:g}"
            figures.variants_vs_D(t, mu, "n_out_mean", ax=axes[0, j], title=head)
            figures.variants_vs_D(t, mu, "p_jam", ax=axes[1, j], title=head)
            sub = t[np.isclose(t["mu"], mu, rtol=0, atol=1e-9)]
            names = sorted(set(sub["variant"]) - {""})
            texts.append(
                f"{head}: variants {', '.join(names)}"
                f" ({int(sub['runs'].sum())} realizations, {_cpu(sub['cpu_s'].sum())} CPU s)"
            )
            if not (sub["variant"] == "").any():
                where = (
                    f"the base scene at mu = {mu:g}, where the variants {', '.join(names)} were"
                    " run, so they have no base curve to compare with"
                )
                hint = self._add_mu_hint(mu) if m == "dem" else "screen the CA there"
                missing.append(f"Left out: {where}; to get it, {hint}.")
        path = _save_fig(fig, self.out / "variants.png")
        source = (
            " The DEM's variants at the friction where the refine ran each (its lines; of"
            f" several, the one nearest mu = {REPRESENTATIVE_MU:g}, the others are in the points"
            " tables)."
            if len(self.refine_lines)
            else ""
        )
        text = (
            "Mean N_out (top) and P_jam (bottom) against D, 95 % intervals, the base scene with"
            f" its variants at one friction per column.{source} " + "; ".join(texts) + "."
        )
        if left:
            text += (
                f" {len(left)} more (model, friction) column(s) are not drawn"
                f" ({', '.join(f'{MODEL_NAMES[m]} mu = {mu:g}' for m, mu, _ in left)}); their"
                " points are in the points tables."
            )
        return _Section(title, "variants", [text, *missing], path)

    def transition_table(self) -> list[dict]:
        """The refine's transition lines, exactly its rows (``STUDY/transition.csv``)."""
        t = self.trans
        if t is None:
            return []
        disp = pd.DataFrame(
            {
                "model": t["model"].map(lambda m: MODEL_NAMES.get(m, m)),
                "variant": t["variant"].replace("", "base"),
                "mu (DEM)": t["mu"].map("{:g}".format),
                "D50 [95%]": [
                    f"{v:.3f} [{lo:.3f}, {hi:.3f}]" if math.isfinite(v) else "n/a"
                    for v, lo, hi in zip(t["D50"], t["D50_low"], t["D50_high"], strict=True)
                ],
                "width": t["width"].map(lambda w: f"{w:.3f}" if math.isfinite(w) else "n/a"),
                "bracketed": t["bracketed"].map({True: "yes", False: "no"}),
                "runs": t["runs"],
                "CPU s": t["cpu_s"].map(_cpu),
            }
        )
        csv = _write_csv(self.out / "transition.csv", t)
        return [_table("Transition lines (transition.csv)", disp, csv, "transition-lines")]

    def transition(self) -> _Section:
        mapping, pts = self.mapping, self.pts
        ca = self.tab["ca"]
        lines = {}
        c = self.set_fits("ca")
        c = c[c["usable"].astype(bool)].sort_values("mu")
        posterior = self.trans_dem is not None
        # with the refine's lines, both models' intervals are 95 % (as in transition.csv)
        k = Z95 if posterior else 1.0
        D50c, sec = c["D50"].to_numpy(float), c["D50_se"].to_numpy(float)
        lines["CA D50"] = pd.DataFrame(
            {"mu": c["mu"].to_numpy(float), "D50": D50c, "D50_low": D50c - k * sec,
             "D50_high": D50c + k * sec}
        )  # fmt: skip
        if posterior:
            d = self.trans_dem
            Dc, mc = mapping.to_ca(d["D50"], d["mu"])
            lo, _ = mapping.to_ca(d["D50_low"], d["mu"])
            hi, _ = mapping.to_ca(d["D50_high"], d["mu"])
            lines["DEM D50, design posterior (mapped to CA units)"] = pd.DataFrame(
                {"mu": mc, "D50": Dc, "D50_low": np.minimum(lo, hi), "D50_high": np.maximum(lo, hi)}
            )
        else:
            d = self.set_fits("dem") if self.has_dem else self.fits.iloc[0:0]
            d = d[d["usable"].astype(bool)].sort_values("mu")
            if not d.empty:
                Dc, mc = mapping.to_ca(d["D50"], d["mu"])
                se = d["D50_se"].to_numpy(float) / abs(mapping.a)
                lines["DEM D50 (mapped to CA units)"] = pd.DataFrame(
                    {"mu": mc, "D50": Dc, "D50_low": Dc - se, "D50_high": Dc + se}
                )
        others = [s for s in self.pairing.ca_sets if s != self.pairing.ca][:MAX_EXTRA_MAPS]
        fig, axes = _panels(1 + len(others), figsize=(6.4 * (1 + len(others)), 4.8))
        label = self.labels.get(("ca", self.pairing.ca), "")
        figures.pjam_heatmap(
            ca,
            ax=axes[0],
            d50=lines,
            title="CA P_jam map and the transition lines D50(mu)" + (f"\n{label}" if label else ""),
        )
        base = pts[(pts["model"] == "ca") & (pts["variant"] == "")]
        for ax, s in zip(axes[1:], others, strict=True):
            figures.pjam_heatmap(
                base[base["set"] == s],
                ax=ax,
                title=f"CA P_jam map, {self.labels.get(('ca', s), f'set {s}')}",
            )
        path = _save_fig(fig, self.out / "transition.png")
        drawn = pd.concat(
            [ln.assign(line=label) for label, ln in lines.items()], ignore_index=True
        )[["line", "mu", "D50", "D50_low", "D50_high"]]
        if posterior:
            unbracketed = [f"{m:g}" for m, b in zip(d["mu"], d["bracketed"], strict=True) if not b]
            points = (
                "Points: the CA's D50 per friction with its 95 % interval (1.96 s.e. of the"
                " logistic fit where usable, else the interpolated 0.5 crossing) and the DEM's"
                " D50 per refined friction from the refine's sequential design: the median of its"
                " grid posterior with the 2.5-97.5 % quantiles, the numbers of the table below"
                f" (transition.csv); {len(c)} CA rows and {len(d)} DEM rows."
            )
            if unbracketed:
                points += (
                    f" The DEM's measured points do not yet bracket P = 0.5 at mu ="
                    f" {', '.join(unbracketed)}: there its D50 leans on the CA prior."
                )
        else:
            points = (
                "Points: D50 with 1 s.e. per friction (the logistic fit where usable, else the"
                f" interpolated 0.5 crossing); {len(c)} CA rows and {len(d)} DEM rows bracket the"
                " transition."
            )
        text = (
            f"Colour: the CA's P_jam ({int(ca['runs'].sum())} realizations,"
            f" {_cpu(ca['cpu_s'].sum())} CPU s). {points} DEM values are"
            f" mapped to CA units by {mapping.source} (D_ca = (D_dem - {mapping.b:g}) /"
            f" {mapping.a:g}, mu_ca = (mu_dem - {mapping.e:g}) / {mapping.c:g})."
        )
        if others:
            text += (
                f" The study has {len(self.pairing.ca_sets)} CA parameter sets; each map draws one"
                f" (left: {label}{', compared with the DEM' if self.has_dem else ''})."
            )
            if len(self.pairing.ca_sets) > 1 + len(others):
                text += f" Only {1 + len(others)} are drawn; all are in the CA points table."
        if (pts["model"] == "dem").sum() == 0:
            text += f" DEM: {NO_DEM}."
        elif d.empty:
            text += " No DEM friction has a D50 with an error estimate yet."
        notes = [self.trans_note]
        if self.has_dem and self.trans is None:
            notes.append(
                "Left out: the refine's transition lines (the DEM's D50 per friction from its"
                " design posterior, transition.csv), which this study has none of, so the DEM's"
                " D50 here is the report's own fit; to get them, rerun clog refine on the study."
            )
        tables = self.transition_table()
        tables.append(_table("", pd.DataFrame(), _write_csv(self.out / "d50_lines.csv", drawn)))
        if len(tables) > 1:
            notes.append(
                "The table holds the refine's rows (transition.csv), one per model, variant and"
                " friction (DEM units): DEM rows from the design's grid posterior (median D50,"
                " its 2.5-97.5 % quantiles, median width) over the realizations the refine used;"
                " CA rows from the CA's logistic fit at the line's CA friction (D50 +- 1.96 s.e.),"
                " mapped to DEM units. Bracketed: a measured point with P_jam > 0.5 lies below"
                " one with P_jam < 0.5."
            )
        return _Section(
            "Transition line D50(mu) on the CA map", "transition", [text, *notes], path, tables
        )

    def dem_map(self) -> _Section:
        """The DEM's fitted P_jam(D, mu) beside the CA's map (both in DEM units)."""
        title = "DEM map: the DEM's fitted P_jam(D, mu) beside the CA's"
        if not self.has_dem:
            return _Section(title, "dem_map", [f"DEM: {NO_DEM}."])
        mapping, dem = self.mapping, self.tab["dem"]
        ca = self.tab["ca"]
        Dd, md = mapping.to_dem(ca["D"], ca["mu"])
        ca_dem = ca.assign(D=Dd, mu=md)
        lines = self.trans_dem
        xs = np.concatenate([Dd, dem["D"].to_numpy(float)])
        ys = np.concatenate([md, dem["mu"].to_numpy(float)])
        if lines is not None:
            xs = np.concatenate([xs, lines["D50_low"], lines["D50_high"]])
        pad_x, pad_y = 0.5 * _step(Dd, 0.25), 0.5 * _step(md, 0.05)
        D_range = (float(np.nanmin(xs) - pad_x), float(np.nanmax(xs) + pad_x))
        mu_range = (float(np.nanmin(ys) - pad_y), float(np.nanmax(ys) + pad_y))
        fig, axes = _panels(2, figsize=(12.8, 4.8))
        figures.pjam_heatmap(ca_dem, ax=axes[0], title="CA P_jam map (in DEM units)")
        figures.dem_map(
            lines if lines is not None else pd.DataFrame(columns=list(TRANSITION_COLUMNS)),
            dem, D_range, mu_range, ax=axes[1],
            title="DEM: measured points"
            if lines is None
            else "DEM: fitted P_jam(D, mu) and its measured points"
            if len(lines) >= 2
            else "DEM: D50 of its one friction and its measured points",
        )  # fmt: skip
        for ax in axes:
            ax.set_xlim(*D_range)
            ax.set_ylim(*mu_range)
        path = _save_fig(fig, self.out / "dem_map.png")
        ca_text = (
            f"Left: the CA's P_jam map ({int(ca['runs'].sum())} realizations), drawn in DEM units"
            f" by {mapping.source} (D_dem = {mapping.a:g} D_ca + {mapping.b:g}, mu_dem ="
            f" {mapping.c:g} mu_ca + {mapping.e:g}). Right, on the same colour scale:"
        )
        pts_text = (
            f"squares: the {len(dem)} measured DEM points ({int(dem['runs'].sum())} realizations,"
            f" {_cpu(dem['cpu_s'].sum())} CPU s) coloured by their measured P_jam."
        )
        tables = []
        if lines is None:
            text = f"{ca_text} {pts_text}"
            why = self.trans_note or (
                "Left out: the DEM's fitted surface, which is drawn from the refine's transition"
                " lines (transition.csv), which this study has none of; to get it, rerun clog"
                " refine on the study."
            )
            return _Section(title, "dem_map", [text, why], path)
        mus = ", ".join(f"{m:g}" for m in lines["mu"])
        if len(lines) >= 2:
            text = (
                f"{ca_text} the DEM's fitted P_jam(D, mu): at each of its {len(lines)} refined"
                f" frictions (mu = {mus}) the logistic 1/(1 + exp((D - D50)/w)) with the design"
                " posterior's median D50 and median width (transition.csv, base scene), D50 and w"
                " interpolated linearly in mu between them; nothing is drawn outside mu ="
                f" {lines['mu'].min():g}..{lines['mu'].max():g} (never extrapolated). White line:"
                " P = 0.5, the D50(mu) line; light band: its 95 % interval (the posterior's"
                f" 2.5-97.5 % quantiles, interpolated likewise); white dots: the measured"
                f" frictions' D50 with that interval; {pts_text}"
            )
        else:
            text = (
                f"{ca_text} the DEM has one refined friction (mu = {mus}), so there is no surface"
                " to interpolate between frictions: only its curve's P = 0.5 point is drawn (the"
                " design posterior's median D50 with its 95 % interval, transition.csv); "
                f"{pts_text} For a map, add frictions to [refine] mu in the study's config and"
                " rerun clog refine."
            )
        csv = _write_csv(self.out / "dem_map.csv", lines)
        tables.append(_table("", pd.DataFrame(), csv))
        return _Section(title, "dem_map", [text], path, tables)

    def snapshots(self) -> _Section:
        """Fig. 8: a jammed realization of each model re-run from its stored seed, side by side."""
        title = f"Jammed outlets: the arch and the contact forces ({_fig_ref(8)})"
        fig, axes = _panels(figsize=(11, 6.4))
        texts = [self.snapshot_panel(model, ax) for ax, model in zip(axes, MODELS, strict=True)]
        path = _save_fig(fig, self.out / "arch.png")
        return _Section(title, "arch", [" ".join(texts), self.rep_text()], path)

    def snapshot_panel(self, model: str, ax) -> str:
        name = MODEL_NAMES[model]
        if self.tab[model].empty:
            _no_data(ax)
            return f"{name}: {NO_DEM}."
        t, mu = self.tab[model], self.rep[model]
        at = t[np.isclose(t["mu"].to_numpy(float), mu, rtol=0, atol=1e-9)]
        row = _pick_jammed(self.df, at["point_id"])
        note = ""
        if row is None:
            row = _pick_jammed(self.df, t["point_id"])
            if row is not None:
                note = f" (no {name} realization jammed at mu = {mu:g})"
        if row is None:
            _no_data(ax, f"no {name} realization jammed")
            return f"{name}: no realization of the base scene jammed in this study."
        kw = {"snapshot": True} if model == "dem" else {"record": True}
        t0 = time.thread_time()
        try:
            _, res = rerun_realization(
                self.study, int(row["point_id"]), int(row["seed"]), int(row["r"]), **kw
            )
        except (TypeError, ValueError) as exc:  # parameters stored by another code version
            _no_data(ax, f"{name}: cannot re-run")
            return (
                f"{name}: realization r = {row['r']} of seed {row['seed']} at D = {row['D']:g},"
                f" mu = {row['mu']:g}{note} could not be re-run ({exc})."
            )
        cpu = time.thread_time() - t0
        where = f"D = {row['D']:g}, mu = {row['mu']:g}, seed {row['seed']}, r {row['r']}"
        same = "same" if int(res.n_out) == int(row["n_out"]) else "DIFFERENT"
        if model == "dem":
            from clog.pipeline.show import dem_snap

            snap = dem_snap(res.snapshot)
            arch = np.asarray(res.arch, int)
            figures.grains(snap, arch, ax=ax, title=f"DEM {where}")
            detail = (
                f"{int(snap['alive'].sum())} grains remain, the arch (red) has {arch.size} grains;"
                " black segments join touching grains (and a grain to the wall it touches), width"
                " proportional to the normal force."
            )
        else:
            from clog import ca

            ca.plot_state(res, ax=ax)
            ax.set_title(f"CA {where}")
            detail = f"{res.remaining} grains remain, the arch has {res.arch_size} sites."
        return (
            f"{name}: realization r = {row['r']} of seed {row['seed']} at D = {row['D']:g},"
            f" mu = {row['mu']:g}{note}, re-run from its stored seed in {cpu:.3g} CPU s ({same}"
            f" N_out as stored: {row['n_out']}); {detail}"
        )

    def comparison(self) -> _Section:
        title = "How well the raw CA predicts the DEM (through the study's mapping)"
        if not self.has_dem:
            return _Section(title, "ca_vs_dem", [f"{NO_DEM}."])
        mapping, out = self.mapping, self.out
        comp = pjam_comparison(self.tab["ca"], self.tab["dem"], mapping)
        pair_fits = pd.concat([self.set_fits("ca"), self.dem_d50s()], ignore_index=True)
        d50 = d50_comparison(pair_fits, mapping)
        fit = fit_calibration(d50)
        fig, axes = _panels(3, figsize=(15, 4.5))
        figures.pjam_difference(comp, ax=axes[0])
        if d50.empty:
            for ax in axes[1:]:
                _no_data(ax, "no friction where both models\nhave a D50 with an error")
        else:
            figures.d50_difference(d50, ax=axes[1])
            figures.d50_calibration(d50, fit, ax=axes[2])
        path = _save_fig(fig, out / "ca_vs_dem.png")
        fit_t = pd.DataFrame([{**fit, "a_study": mapping.a, "b_study": mapping.b}])
        tables = [
            _table(
                "P_jam per DEM point against the CA at the mapped point",
                pd.DataFrame(
                    {
                        "D": comp["D"].map("{:g}".format),
                        "mu": comp["mu"].map("{:g}".format),
                        "mapped CA point (D, mu)": [
                            f"({a:.3g}, {b:.3g})"
                            for a, b in zip(comp["D_ca"], comp["mu_ca"], strict=True)
                        ],
                        "DEM P_jam [95%]": [
                            ci(*v)
                            for v in zip(
                                comp["p_dem"], comp["p_dem_low"], comp["p_dem_high"], strict=True
                            )
                        ],
                        "CA P_jam [95%]": [
                            ci(*v)
                            for v in zip(
                                comp["p_ca"], comp["p_ca_low"], comp["p_ca_high"], strict=True
                            )
                        ],
                        "DEM - CA [95% Newcombe]": [
                            ci(*v)
                            for v in zip(comp["dp"], comp["dp_low"], comp["dp_high"], strict=True)
                        ],
                        "DEM runs": comp["runs_dem"],
                        "DEM CPU s": comp["cpu_s_dem"].map(_cpu),
                    }
                ),
                _write_csv(out / "pjam_comparison.csv", comp),
                "pjam-comparison",
            ),
            _table(
                "D50 per DEM friction",
                pd.DataFrame(
                    {
                        "mu (DEM)": d50["mu"].map("{:g}".format),
                        "mu (CA)": d50["mu_ca"].map("{:.3g}".format),
                        "DEM D50 ± 1 se": [
                            pm(*v) for v in zip(d50["D50_dem"], d50["D50_dem_se"], strict=True)
                        ],
                        "CA D50 ± 1 se [CA units]": [
                            pm(*v) for v in zip(d50["D50_ca"], d50["D50_ca_se"], strict=True)
                        ],
                        "DEM - mapped CA ± 1 se": [
                            pm(*v) for v in zip(d50["dD50"], d50["dD50_se"], strict=True)
                        ],
                        "DEM CPU s": d50["cpu_s_dem"].map(_cpu),
                        "CA CPU s": d50["cpu_s_ca"].map(_cpu),
                    }
                ),
                _write_csv(out / "d50_comparison.csv", d50),
                "d50-comparison",
            ),
            _table("", pd.DataFrame(), _write_csv(out / "d50_line.csv", fit_t)),
        ]
        n_close = int(((comp["dp_low"] <= 0) & (comp["dp_high"] >= 0)).sum()) if len(comp) else 0
        n = fit["n"]
        if n >= 3 and math.isfinite(fit["slope_se"]):
            fit_text = (
                f"Weighted least squares D50_dem = slope x D50_ca + intercept over {n} frictions"
                f" (effective variance s_dem^2 + slope^2 s_ca^2, 1 s.e.): slope ="
                f" {pm(fit['slope'], fit['slope_se'])}, intercept ="
                f" {pm(fit['intercept'], fit['intercept_se'])} grain diameters, chi^2 ="
                f" {fit['chi2']:.3g} for {fit['dof']} degrees of freedom; the study's mapping has"
                f" a = {mapping.a:g}, b = {mapping.b:g}."
            )
        elif n == 2 and math.isfinite(fit["slope"]):
            fit_text = (
                f"The line D50_dem = slope x D50_ca + intercept through the 2 frictions: slope ="
                f" {fit['slope']:.3g}, intercept = {fit['intercept']:.3g} grain diameters"
                f" ({figures.CAL_TWO_POINTS}); the study's mapping has a = {mapping.a:g},"
                f" b = {mapping.b:g}."
            )
        else:
            fit_text = (
                "The D50 line needs at least two frictions where both models have a D50"
                f" with an error (and three for an error on its parameters); this study has {n}."
            )
        pair = ""
        if self.pairing.shared:
            ca_l = self.labels.get(("ca", self.pairing.ca), "")
            dem_l = self.labels.get(("dem", self.pairing.dem), "")
            pair = (
                f"Compared: the CA points{f' with {ca_l}' if ca_l else ''} and the DEM"
                f" points{f' with {dem_l}' if dem_l else ''}, which share their silo physics"
                f" ({identity.describe(self.pairing.shared)})."
            )
        skipped = [s for s in self.pairing.dem_sets if s != self.pairing.dem]
        if skipped:
            pair += (
                f" {len(skipped)} other DEM parameter set(s)"
                f" ({'; '.join(self.labels.get(('dem', s), str(s)) for s in skipped)}) are not"
                " compared; their points are in the DEM points table."
            )
        text = (
            f"Left: DEM minus CA P_jam at each DEM point with Newcombe's 95 % interval; {n_close}"
            f" of {len(comp)} intervals contain 0. Middle: DEM D50 minus the CA's D50 mapped to"
            " DEM units (a D50_ca + b), 1 s.e. Right: D50 of the DEM against the CA's D50 at the"
            f" friction mapped by {mapping.source}. {fit_text} The friction scale itself is taken"
            " from the mapping, not fitted: for a D50_ca(mu) line that is linear (or a power law)"
            " in mu, a D50_ca(c mu) + b cannot separate a from c. The line is a check of the"
            " refine's CA -> DEM mapping (which places the DEM points), not a calibration of the"
            " CA: a faithful mapping gives slope = a and intercept = b. The CA itself is"
            " calibrated on the DEM in the section 'Calibrated CA' below, which compares both"
            " models at the same (D, mu)."
        )
        if self.trans_dem is not None:
            text += (
                " DEM D50s: the refine's design posterior (transition.csv), the median with 1 s.e."
                " taken as its 95 % half-width / 1.96, at the frictions its measured points"
                " bracket (an unbracketed one leans on the CA prior and is not compared)."
            )
        return _Section(title, "ca_vs_dem", [pair, text], path, tables)

    # -- the calibrated CA
    def calibration_todo(self) -> str:
        st = str(self.study.path)
        return (
            f"To calibrate, run clog calibrate --study {st} (a maximum-likelihood fit of the CA's"
            " free parameters to the study's DEM realizations, validated by leaving one DEM"
            f" friction out), then clog screen --out {st} --calibration {st} (the calibrated"
            " CA's map) and rerun clog report."
        )

    def calibrated(self) -> _Section:
        """The raw CA, the calibrated CA and the DEM side by side (meta "calibration")."""
        title = "Calibrated CA: the raw CA, the calibrated CA and the DEM"
        sid = "calibrated"
        c = self.cal
        if c.state == "none":
            need = "" if self.has_dem else (
                f" The calibration needs DEM realizations ({NO_DEM}): run clog refine first."
            )  # fmt: skip
            return _Section(title, sid, [
                f"Left out: this study has no calibration of the CA on the DEM.{need}",
                self.calibration_todo(),
            ])  # fmt: skip
        tables = [self.calibration_parameters()]
        if c.state == "stale":
            text = (
                f"STALE: the study's calibration is not used in this report, since {c.why}; its"
                " values are listed for reference only. Rerun clog calibrate --study"
                f" {self.study.path}, then clog screen --out {self.study.path} --calibration"
                f" {self.study.path}, and rerun clog report."
            )
            tables[0]["caption"] += " (STALE: fitted for other code, not used)"
            return _Section(title, sid, [text], None, tables)
        m = c.meta
        cv_text, cv_table = self.cross_validation()
        if cv_table is not None:
            tables.append(cv_table)
        raw, cal = c.rows("screen"), c.rows("screen_calibrated")
        comp = {
            name: pjam_comparison(rows, c.dem, Mapping())
            for name, rows in (("raw CA", raw), ("calibrated CA", cal))
            if rows is not None
        }
        free = ", ".join(m["free"])
        intro = (
            f"The CA's free parameters ({free}) fitted by maximum likelihood to {m['n_points']}"
            f" DEM points ({m['n_realizations']} realizations at mu ="
            f" {', '.join(f'{f:g}' for f in m['frictions'])}): each DEM point's jam count is"
            " binomial with the CA's P_jam there, estimated from"
            f" {m['runs']} CA realizations per point (seed {m['seed']}); -log L fell from"
            f" {m['nll_start']:.4g} at the start to {m['nll']:.4g} ({m['evaluations']}"
            f" evaluations, {_cpu(m['cpu_s'])} CPU s; clog.pipeline.calibrate). The calibration"
            " compares the CA and the DEM at the same (D, mu), without the refine's CA -> DEM"
            " mapping, and so does this section. Every other section draws the raw CA (the"
            " study's screen); the calibrated screen's points are a CA parameter set of their"
            " own (in the points table, and with a map of their own in the transition section)."
        )
        todo = ""
        if cal is None:
            todo = (
                f"Left out: the calibrated CA's map and curves, since {c.cal_screen_note}; to get"
                f" them, run clog screen --out {self.study.path} --calibration"
                f" {self.study.path} and rerun clog report."
            )
        maps = self.calibrated_maps(raw, cal)
        curves, curves_text = self.calibrated_curves(raw, cal, comp)
        comp_all = pd.concat(
            [v.assign(ca=k) for k, v in comp.items()], ignore_index=True
        ) if comp else pd.DataFrame()  # fmt: skip
        if len(comp_all):
            tables.append(
                _table("", pd.DataFrame(), _write_csv(self.out / "calibrated_residuals.csv",
                                                      comp_all))
            )  # fmt: skip
        maps_text = (
            "Left: the raw CA's P_jam map (the study's screen); middle: the calibrated CA's"
            " (the calibrated screen, clog screen --calibration); right: the DEM (as in the DEM"
            " map section: its fitted surface where the refine has transition lines, with its"
            " measured points as squares). Same colour scale; white line: P_jam = 0.5. D in grain"
            " diameters, mu the friction coefficient, both models at the same (D, mu)."
        )
        more = [(curves_text, curves)] if curves is not None else []
        return _Section(title, sid, [intro, cv_text, todo, maps_text], maps, tables, more)

    def calibration_parameters(self) -> dict:
        """The table of every calibratable CA parameter: raw value, calibrated value, interval."""
        from clog.ca import CAParams

        m = self.cal.meta
        base = m.get("base", {}) or {}
        try:
            raw = CAParams(D=3.0, mu=0.5, **base)
        except (TypeError, ValueError):
            raw = None
        screened = (self.study.get_meta("screen") or {}).get("ca", {})
        free = set(m.get("free", []))
        rows = []
        for k, v in m["values"].items():
            r0 = screened.get(k, getattr(raw, k, math.nan) if raw is not None else math.nan)
            lo, hi = m.get("low", {}).get(k, math.nan), m.get("high", {}).get(k, math.nan)
            if k not in free:
                interval = "fixed (not fitted)"
            elif lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
                interval = "free, not pinned down by the data (no interval)"
            else:
                interval = f"[{lo:.3g}, {hi:.3g}]"
            rows.append({"parameter": k, "raw CA": _cell(float(r0)) if r0 is not None else "",
                         "calibrated": f"{float(v):.4g}", "95 % interval": interval})  # fmt: skip
        csv = _write_csv(self.out / "calibration.csv", pd.DataFrame([
            {"parameter": k, "value": float(v), "low": m.get("low", {}).get(k, math.nan),
             "high": m.get("high", {}).get(k, math.nan), "free": k in free}
            for k, v in m["values"].items()
        ]))  # fmt: skip
        caption = (
            "Calibrated CA parameters (maximum likelihood; 95 % interval: the quadratic"
            " approximation of the profile likelihood, from the observed information, mapped back"
            " from the fit's unbounded coordinates; fixed: kept at its start value)"
        )
        return _table(caption, pd.DataFrame(rows), csv, "calibration")

    def noise_floor(self) -> float:
        """The mean |P_CA - P_DEM| that sampling alone gives at the DEM points inside the open
        band: the mean over them of sqrt(2/pi) sqrt(p (1 - p) (1/n + 1/runs)), p the DEM's P_jam,
        n its realizations, runs the calibration's CA realizations per point (normal approx.)."""
        d = self.cal.dem
        if d is None or d.empty:
            return math.nan
        p, n = d["p_jam"].to_numpy(float), d["runs"].to_numpy(float)
        ins = inside_open(p)
        if not ins.any():
            return math.nan
        runs = float(self.cal.meta.get("runs", math.inf))
        sd = np.sqrt(p * (1 - p) * (1 / n + 1 / runs))[ins]
        return float(np.sqrt(2 / np.pi) * sd.mean())

    def cross_validation(self) -> tuple[str, dict | None]:
        """The leave-one-friction-out table and the sentence that says how it went."""
        cv = self.cal.cv
        if cv is None or cv.empty:
            return (
                "Left out: the cross-validation, which needs DEM points at two or more frictions"
                " (the calibration has none stored); with them, clog calibrate runs it.",
                None,
            )
        cv = cv.sort_values("mu").reset_index(drop=True)

        def pct(v):
            return _percent(v) if math.isfinite(v) else ""

        disp = pd.DataFrame({
            "held-out mu": cv["mu"].map("{:g}".format),
            "DEM points (inside)": [f"{int(a)} ({int(b)})" for a, b in
                                    zip(cv["points"], cv["points_inside"], strict=True)],
            "DEM D50": cv["D50_dem"].map("{:.3f}".format),
            "raw CA D50 (error)": [f"{a:.3f} ({e:+.3f})" for a, e in
                                   zip(cv["D50_raw"], cv["err_D50_raw"], strict=True)],
            "calibrated CA D50 (error)": [f"{a:.3f} ({e:+.3f})" for a, e in
                                          zip(cv["D50_cal"], cv["err_D50_cal"], strict=True)],
            "mean |dP| raw": cv["mae_pjam_raw"].map(_cell_3),
            "mean |dP| calibrated": cv["mae_pjam_cal"].map(_cell_3),
            "within 0.15 raw": cv["within_015_raw"].map(pct),
            "within 0.15 calibrated": cv["within_015_cal"].map(pct),
        })  # fmt: skip
        csv = _write_csv(self.out / "calibration_cv.csv", cv)
        caption = (
            "Leave-one-friction-out cross-validation: each row's friction held out, the CA fitted"
            " to the other frictions, then its predictions at the held-out friction. D50 in grain"
            " diameters, error = CA - DEM; |dP| = |P_CA - P_DEM| at the held-out DEM points whose"
            f" DEM P_jam lies in ({OPEN_BAND[0]:g}, {OPEN_BAND[1]:g}) ('inside'); within 0.15:"
            " the share of those points with |dP| <= 0.15"
        )
        table = _table(caption, disp, csv, "calibration-cv")

        def rms(x):
            x = np.asarray(x, float)
            x = x[np.isfinite(x)]
            return float(np.sqrt(np.mean(x**2))) if x.size else math.nan

        e_raw, e_cal = rms(cv["err_D50_raw"]), rms(cv["err_D50_cal"])
        closer = int((cv["err_D50_cal"].abs() < cv["err_D50_raw"].abs()).sum())
        b_raw, b_cal = cv_bias(cv, "raw"), cv_bias(cv, "cal")
        n_in = int(cv["points_inside"].sum())
        w = cv["points_inside"].to_numpy(float)
        ok = w > 0
        w_raw = (
            float(np.sum(cv["within_015_raw"].to_numpy(float)[ok] * w[ok]) / w[ok].sum())
            if ok.any()
            else math.nan
        )
        w_cal = (
            float(np.sum(cv["within_015_cal"].to_numpy(float)[ok] * w[ok]) / w[ok].sum())
            if ok.any()
            else math.nan
        )
        if math.isfinite(e_cal) and math.isfinite(e_raw):
            verdict = ("better than" if e_cal < 0.8 * e_raw and (not math.isfinite(b_cal)
                       or b_cal <= b_raw) else "worse than" if e_cal > 1.25 * e_raw
                       else "about as good as")  # fmt: skip
        else:
            verdict = "not comparable with"
        floor = self.noise_floor()
        text = (
            f"Held out, the calibrated CA did {verdict} the raw CA. Over the {len(cv)} frictions"
            f" left out in turn, its D50 was off the DEM's by {e_cal:.3f} grain diameters RMS (raw"
            f" CA: {e_raw:.3f}), closer than the raw CA's at {closer} of {len(cv)}; at the"
            f" {n_in} held-out DEM points inside ({OPEN_BAND[0]:g}, {OPEN_BAND[1]:g}) its P_jam"
            f" was off by {_cell_3(b_cal)} on average (raw CA: {_cell_3(b_raw)}), within 0.15 at"
            f" {_percent(w_cal) if math.isfinite(w_cal) else 'n/a'} of them (raw CA:"
            f" {_percent(w_raw) if math.isfinite(w_raw) else 'n/a'})."
        )
        if math.isfinite(floor):
            text += (
                f" Sampling alone would give a mean |dP| of about {floor:.3f} there (the DEM's few"
                " realizations per point and the CA's runs; sqrt(2/pi) x the binomial standard"
                " deviation, averaged over those points), so a mean |dP| near that is as close as"
                " these DEM data can tell."
            )
        if len(cv) < 3:
            text += f" With {len(cv)} frictions this validation is thin."
        return text, table

    def calibrated_maps(self, raw, cal) -> Path:
        """Three maps on one colour scale: the raw CA, the calibrated CA, the DEM."""
        dem = self.tab["dem"]
        lines = self.trans_dem
        frames = [t for t in (raw, cal) if t is not None]
        xs = np.concatenate([t["D"].to_numpy(float) for t in frames] + [dem["D"].to_numpy(float)])
        ys = np.concatenate([t["mu"].to_numpy(float) for t in frames] + [dem["mu"].to_numpy(float)])
        ref = frames[0] if frames else dem
        pad_x, pad_y = 0.5 * _step(ref["D"], 0.25), 0.5 * _step(ref["mu"], 0.05)
        D_range = (float(np.nanmin(xs) - pad_x), float(np.nanmax(xs) + pad_x))
        mu_range = (float(np.nanmin(ys) - pad_y), float(np.nanmax(ys) + pad_y))
        fig, axes = _panels(3, figsize=(17, 4.8))
        for ax, t, name in ((axes[0], raw, "raw CA"), (axes[1], cal, "calibrated CA")):
            if t is None:
                what = "screen --calibration" if name == "calibrated CA" else "screen"
                _no_data(ax, f"no {name} screen of this code:\nrun clog {what}")
                ax.set_title(name)
            else:
                figures.pjam_heatmap(t, ax=ax, title=f"{name}: P_jam(D, mu), {int(t['runs'].sum())}"
                                     " realizations")  # fmt: skip
        if dem.empty:
            _no_data(axes[2])
        else:
            figures.dem_map(
                lines if lines is not None else pd.DataFrame(columns=list(TRANSITION_COLUMNS)),
                dem, D_range, mu_range, ax=axes[2],
                title="DEM: measured points" if lines is None else "DEM: fitted P_jam(D, mu)",
            )  # fmt: skip
        for ax in axes:
            if ax.has_data():
                ax.set_xlim(*D_range)
                ax.set_ylim(*mu_range)
        return _save_fig(fig, self.out / "calibrated_maps.png")

    def calibrated_curves(self, raw, cal, comp) -> tuple[Path | None, str]:
        """P_jam against D per DEM friction (top) and the residuals at the DEM points (bottom)."""
        dem = self.cal.dem
        if dem is None or dem.empty:
            return None, ""
        mus = sorted(dem["mu"].unique())
        fig, axes = figures.plt.subplots(2, len(mus), figsize=(max(3.6 * len(mus), 7), 7.2),
                                         constrained_layout=True, squeeze=False,
                                         sharey="row")  # fmt: skip
        screens = (("raw CA", raw), ("calibrated CA", cal))
        absent = {}
        for j, mu in enumerate(mus):
            d = dem[np.isclose(dem["mu"], mu, rtol=0, atol=1e-9)]
            curves = {}
            for name, t in screens:
                if t is None:
                    continue
                at = ca_rows_at(t, mu)
                if at is None:
                    absent.setdefault(name, []).append(mu)
                    continue
                curves[f"{name}{'' if at.attrs.get('exact') else ' (interpolated in mu)'}"] = at
            figures.pjam_models_vs_D(d, curves, ax=axes[0, j], title=f"mu = {mu:g}")
            res = {k: v[np.isclose(v["mu"], mu, rtol=0, atol=1e-9)] for k, v in comp.items()}
            figures.pjam_residuals(res, ax=axes[1, j], title=f"DEM - CA, mu = {mu:g}")
            lo, hi = d["D"].min(), d["D"].max()
            pad = max(0.5, 0.15 * (hi - lo))
            axes[0, j].set_xlim(lo - pad, hi + pad)
            axes[1, j].set_xlim(lo - pad, hi + pad)
        path = _save_fig(fig, self.out / "calibrated_pjam.png")
        stats = []
        for name, v in comp.items():
            ins = inside_open(v["p_dem"])
            dp = v["dp"].to_numpy(float)[ins]
            dp = dp[np.isfinite(dp)]
            if dp.size:
                stats.append(f"{name} {float(np.sqrt(np.mean(dp**2))):.3f}")
        text = (
            "Top, one panel per DEM friction: the DEM's P_jam at its points (black squares, 95 %"
            " Wilson interval; the counts the calibration was fitted to) and the CA's measured"
            " P_jam at its screen's grid widths (lines through its points, band: 95 % Wilson),"
            " raw and calibrated, from the screens' rows at that friction (interpolated linearly"
            " between the two nearest grid frictions where the grid lacks it, and marked so)."
            " Bottom: the residual P_DEM - P_CA at each DEM point, the CA's P_jam interpolated"
            " bilinearly in its screen grid, with Newcombe's 95 % interval (pjam_comparison;"
            " calibrated_residuals.csv); the two CAs are offset slightly in D."
        )
        if stats:
            text += (
                f" RMS residual at the DEM points with {OPEN_BAND[0]:g} < P_DEM < {OPEN_BAND[1]:g}:"
                f" {'; '.join(stats)}. These are in-sample for the calibrated CA (it was fitted to"
                " these very points); the cross-validation above is the out-of-sample test."
            )
        for name, ms in absent.items():
            text += (
                f" Left out: the {name} at mu = {', '.join(f'{m:g}' for m in ms)}, outside its"
                " screen's friction range; to get it, widen the screen's mu range and rerun clog"
                " screen."
            )
        return path, text

    def dem_d50s(self) -> pd.DataFrame:
        """The DEM's D50 per friction for the comparison: the refine's design posterior where the
        study has its transition lines (bracketed frictions only; se = the 95 % half-width /
        1.96), else the report's own fits."""
        if self.trans_dem is None:
            return self.set_fits("dem")
        t = self.trans_dem
        return pd.DataFrame(
            {
                "model": "dem", "variant": "", "set": self.pairing.dem, "mu": t["mu"],
                "runs": t["runs"], "cpu_s": t["cpu_s"], "D50": t["D50"],
                "D50_se": (t["D50_high"] - t["D50_low"]) / (2 * Z95), "width": t["width"],
                "usable": t["bracketed"].astype(bool), "method": "posterior",
            }
        )  # fmt: skip

    def slice_cpu_share(self) -> float | None:
        """The share of the DEM's CPU seconds spent at the refine's slice points (None: none)."""
        rp = self.refine_points
        if not len(rp) or "role" not in rp:
            return None
        ids = set(rp.loc[rp["role"] == "slice", "point_id"].astype(int))
        dem = self.df[self.df["model"] == "dem"]
        total = float(dem["cpu_s"].sum())
        if not ids or total <= 0:
            return None
        return float(dem.loc[dem["point_id"].isin(ids), "cpu_s"].sum()) / total

    def cost_curves(self) -> tuple[dict[str, pd.DataFrame], dict]:
        """The error-vs-CPU curves: per CA (raw screen; calibrated screen, when current) its
        points with the most realizations, their Wilson half-width and, where its held-out bias
        is known, the total error (:func:`total_error`); the DEM's with bias 0 (the reference).
        Also the bias of each CA ("raw", "cal") and where it came from."""
        df = self.df
        c = self.cal
        bias = {"raw": c.bias("raw"), "cal": c.bias("cal")}
        source = {"raw": "cv" if math.isfinite(bias["raw"]) else "", "cal": "cv"}
        if not math.isfinite(bias["raw"]) and self.has_dem:
            rows = c.rows("screen")
            if rows is not None:
                comp = pjam_comparison(rows, c.dem, Mapping())
                ins = inside_open(comp["p_dem"]) & np.isfinite(comp["dp"].to_numpy(float))
                if ins.any():
                    bias["raw"] = float(np.abs(comp["dp"].to_numpy(float)[ins]).mean())
                    source["raw"] = "screen"
        out = {}
        ca = df[df["model"] == "ca"]
        groups = []
        for kind, key in (("screen", "raw"), ("screen_calibrated", "cal")):
            rows = c.rows(kind)
            if rows is not None:
                groups.append((SCREEN_KINDS[kind], key, ca[ca["point_id"].isin(rows["point_id"])]))
        if not groups:  # no screen of this code: whatever CA points the study has
            groups.append(("CA", "raw", ca))
        for name, key, sub in groups:
            for label, curve in convergence(sub, max_points=1).items():
                label = name + label[len("CA") :]
                if math.isfinite(bias[key]):
                    curve = curve.assign(
                        bias=bias[key], total=total_error(curve["halfwidth"], bias[key])
                    )
                out[label] = curve
        for label, curve in convergence(df[df["model"] == "dem"]).items():
            out[label] = curve.assign(bias=0.0, total=curve["halfwidth"])
        return out, {"bias": bias, "source": source}

    def cheapness(self, cost: pd.DataFrame, info: dict) -> str:
        """The cost headline: what a CA answer costs against the DEM at equal total error."""
        if "dem_over_ca" not in cost:
            return f" DEM: {NO_DEM}."
        r, r_se = cost["dem_over_ca"].iloc[0], cost["dem_over_ca_se"].iloc[0]
        text = (
            f" Per realization a DEM run costs {pm(r, r_se)} times a CA run (CPU s per"
            " realization, 1 s.e.), but that ratio is the price of equal statistical error only:"
        )
        bias, E = info["bias"], TARGET_HALFWIDTH
        known = {k: b for k, b in bias.items() if math.isfinite(b)}
        if not known:
            return text + (
                " the CA's bias against the DEM is unknown here (no DEM points inside the open band"
                " to measure it), so this report claims no saving at equal total error."
            )
        cpu = cost.set_index("model")["cpu_per_run"]
        n_dem = runs_for_halfwidth(E)
        dem_cpu = n_dem * float(cpu["dem"])
        parts = []
        names = {"raw": "the raw CA", "cal": "the calibrated CA"}
        for key, b in known.items():
            n_ca = runs_for_total(E, b)
            if math.isinf(n_ca):
                parts.append(
                    f"{names[key]} cannot reach a total error of ±{E:g} at any cost (its bias is"
                    f" {b:.3f})"
                )
            else:
                ratio = dem_cpu / (n_ca * float(cpu["ca"]))
                parts.append(
                    f"{names[key]} needs {int(n_ca)} realizations for a total error of ±{E:g} at"
                    f" P_jam = 0.5 (bias {b:.3f}) against the DEM's {n_dem}, so it is about"
                    f" {ratio:.3g} times cheaper there"
                )
        text += " " + "; ".join(parts) + "."
        worth = ", ".join(f"{names[k]} ±{b:.3f}" for k, b in known.items())
        text += (
            f" A CA answer is worth its P_jam to within its bias at best ({worth}): cheap (one CA"
            f" point of {n_dem} realizations costs about {_cpu(n_dem * float(cpu['ca']))} CPU s),"
            " but no finer than that."
        )
        floors = ", ".join(f"{names[k]} {b:.3f}" for k, b in known.items())
        text += (
            f" Below its bias no number of CA realizations helps (floors: {floors}); any answer"
            f" more precise needs the DEM: at ±{E:g}, {n_dem} DEM realizations, about"
            f" {_cpu(dem_cpu)} CPU s per point."
        )
        return text

    def cost(self) -> _Section:
        df, out = self.df, self.out
        conv, info = self.cost_curves()
        cost = cost_table(df)
        ax = figures.error_vs_cpu(conv)
        path = out / "error_vs_cpu.png"
        figures.save(ax, path)
        conv_all = (
            pd.concat([c.assign(curve=label) for label, c in conv.items()], ignore_index=True)
            if conv
            else pd.DataFrame(columns=["curve", "n", "cpu_s", "halfwidth", "p_jam"])
        )
        n_star = runs_for_halfwidth()
        disp = pd.DataFrame(
            {
                "model": cost["model"].map(MODEL_NAMES),
                "points": cost["points"],
                "realizations": cost["realizations"],
                "CPU s": cost["cpu_s"].map(_cpu),
                "CPU s per realization ± 1 sem": [
                    pm(*v) for v in zip(cost["cpu_per_run"], cost["cpu_per_run_sem"], strict=True)
                ],
                f"CPU s for one point at ±{TARGET_HALFWIDTH} ({n_star} runs)": [
                    pm(*v)
                    for v in zip(cost["cpu_for_target"], cost["cpu_for_target_sem"], strict=True)
                ],
                f"CPU share at {OPEN_BAND[0]:g} < P_jam < {OPEN_BAND[1]:g}": cost[
                    "cpu_share_open"
                ].map(_percent),
            }
        )
        bias, source = info["bias"], info["source"]
        text = (
            "Solid: the statistical error, the 95 % Wilson half-width of P_jam at the points with"
            " the most realizations (per CA screen and for the DEM), against the CPU seconds"
            " spent on them (cumulative, in realization order); dotted lines fall as 1/sqrt(n)."
            " Dashed: the total error sqrt(halfwidth^2 + bias^2), where a CA's bias is its"
            " systematic error against the DEM: the mean |P_CA - P_DEM| over the DEM points with"
            f" {OPEN_BAND[0]:g} < P_DEM < {OPEN_BAND[1]:g}, each predicted without its own data"
            " (leave-one-friction-out cross-validation of clog calibrate, pooled over the held-out"
            " frictions; the raw CA is fitted to nothing, so its prediction there is simply the"
            " raw CA's), drawn as a thin horizontal line: the floor a CA's total error cannot"
            " go below however many realizations it runs. The DEM is the reference: bias 0, its"
            " total error is its half-width. The bias includes the DEM's own sampling noise at"
            " those points (see the calibrated CA section), so it is an upper estimate of the"
            f" CA's systematic error. One point at P_jam = 0.5 needs {n_star} realizations for a"
            f" half-width of {TARGET_HALFWIDTH}."
        )
        shown = {"raw": "raw CA", "cal": "calibrated CA"}
        for k, b in bias.items():
            if not math.isfinite(b):
                continue
            where = ("the cross-validation" if source[k] == "cv" else
                     "the raw screen at the DEM points (no calibration yet)")  # fmt: skip
            text += f" Bias of the {shown[k]}: {b:.3f} (from {where})."
        if not math.isfinite(bias["cal"]):
            why = (
                "the study has no calibration" if self.cal.state == "none"
                else "the study's calibration is stale (fitted for other code)"
                if self.cal.state == "stale" else "the calibration has no cross-validation"
            )  # fmt: skip
            text += (
                f" Left out: the calibrated CA's curves, since {why}; to get them, run clog"
                " calibrate and clog screen --calibration."
            )
        text += self.cheapness(cost, info)
        text += (
            f" CPU share at {OPEN_BAND[0]:g} < P_jam < {OPEN_BAND[1]:g}: the share of a model's CPU"
            " seconds spent at points whose measured P_jam lies strictly inside that band, where"
            " a realization still tells something about the transition (at a point that nearly"
            " always jams or flows it tells almost nothing). For the DEM it is the design's"
            " efficiency (every DEM point counts: slice and variant points too); for the CA"
            " screen, the share of its grid inside the transition."
        )
        slice_share = self.slice_cpu_share()
        if slice_share is not None:
            text += (
                f" Slice points (widths every friction measures, for the curves against mu) took"
                f" {_percent(slice_share)} of the DEM's CPU seconds, inside the band or not."
            )
        tables = [
            _table("Run time", disp, _write_csv(out / "cost.csv", cost), "cost"),
            _table("", pd.DataFrame(), _write_csv(out / "convergence.csv", conv_all)),
        ]
        return _Section("Error against run time", "cost", [text], path, tables)

    def tables(self) -> _Section:
        pts, out = self.pts, self.out
        vary = {m: varying_parameters(pts, m) for m in MODELS}
        csv_frame = pts.copy()
        for m in MODELS:
            for c in vary[m].columns:
                if c == "fingerprint":  # the full one is already a column
                    continue
                if c not in csv_frame:
                    csv_frame[c] = pd.Series(dtype=object)
                csv_frame.loc[vary[m].index, c] = vary[m][c]
        points_csv = _write_csv(out / "points.csv", csv_frame)
        tables = []
        for m in MODELS:
            t = pts[pts["model"] == m]
            if t.empty:
                continue
            shown = list(vary[m].columns)
            caption = f"{MODEL_NAMES[m]} points" + (
                f" (the parameters that vary: {', '.join(shown)})" if shown else ""
            )
            tables.append(_table(caption, _display_points(t, vary[m]), points_csv, f"points-{m}"))
        fits_csv = _write_csv(out / "fits.csv", self.fits)
        tables.append(
            _table("Transition fits", _display_fits(self.fits, self.labels), fits_csv, "fits")
        )
        text = (
            "One row per point (model, parameters, physics fingerprint): realizations of different"
            " parameters are never pooled, so two points at the same (D, mu) are two rows."
        )
        return _Section("Tables", "tables", [text], None, tables)
