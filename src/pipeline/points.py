"""A study's points as a table: one row per point (model, parameters, physics fingerprint),
never per (D, mu), so realizations of different parameters are never pooled.

Points that differ only in D and mu form a *parameter set* (:func:`parameter_sets`); the
tables show the parameters that vary (:func:`clog.pipeline.identity.varying_columns`).
"""

from __future__ import annotations

import json
import math

import pandas as pd

from clog.pipeline import identity
from clog.pipeline.stats import point_table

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
