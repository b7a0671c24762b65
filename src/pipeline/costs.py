"""Error against run time: what a P_jam of each model costs at a given precision.

* :func:`convergence`: the Wilson half-width of P_jam against the cumulative CPU seconds,
  realization by realization, at a model's best-measured points;
* :func:`cost_table`: per model, the CPU seconds per realization and what one point costs at
  the target precision (P_jam = 0.5, Wilson half-width :data:`TARGET_HALFWIDTH`), and the share
  of the CPU seconds spent where a realization still says something about the transition
  (:func:`open_cpu_share`, the DEM design's efficiency);
* :func:`runs_for_total`: the realizations a CA needs for a total error (statistical and
  systematic, :func:`clog.pipeline.compare.total_error`) given its bias against the DEM.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from clog.outcomes import JAMMED, UNSTABLE
from clog.pipeline.compare import OPEN_BAND
from clog.pipeline.stats import Z95, wilson

TARGET_HALFWIDTH = 0.05
"""The precision a point's P_jam is priced at (95 % Wilson half-width at P_jam = 0.5)."""
MODELS = ("ca", "dem")
MODEL_NAMES = {"ca": "CA", "dem": "DEM"}


def runs_for_halfwidth(h: float = TARGET_HALFWIDTH, p: float = 0.5, z: float = Z95) -> int:
    """Smallest n whose Wilson interval at P_jam = p has half-width at most h."""
    n = np.arange(1, 2_000_001, dtype=float)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return int(n[np.argmax(half <= h)])


def runs_for_total(total: float, bias: float) -> float:
    """Realizations at P_jam = 0.5 for a total error ``total`` with systematic part ``bias``:
    the runs for a Wilson half-width sqrt(total^2 - bias^2); inf when bias >= total."""
    if not math.isfinite(bias) or bias >= total:
        return math.inf
    h = math.sqrt(total**2 - bias**2)
    n = runs_for_halfwidth(h)
    return float(n) if n > 1 or h >= 0.5 else math.inf


def convergence(df: pd.DataFrame, max_points: int = 3, label: str = "") -> dict:
    """Wilson half-width of P_jam against cumulative CPU seconds, realization by realization.

    ``df``: realizations of one model (columns point_id, D, mu, seed, r, outcome, cpu_s). The
    points with the most realizations (ties: P_jam nearest 0.5), realizations taken in (seed,
    r) order, unstable ones counted in the CPU time but not in n. Returns ``label -> DataFrame(n,
    cpu_s, halfwidth, p_jam)``, each label "``label`` D=.. mu=.." (with the point id where two
    points would share one)."""
    out = {}
    if df.empty:
        return out
    stats = []
    for pid, g in df.groupby("point_id"):
        ok = g["outcome"] != UNSTABLE
        p = float((g["outcome"][ok] == JAMMED).mean()) if ok.any() else math.nan
        stats.append((-len(g), abs(p - 0.5) if math.isfinite(p) else 1.0, pid))
    chosen = [pid for _, _, pid in sorted(stats)[:max_points]]
    labels = {}
    for pid in chosen:
        g = df[df["point_id"] == pid]
        labels[pid] = f"{label} D={g['D'].iloc[0]:g} mu={g['mu'].iloc[0]:g}".strip()
    for pid in chosen:
        g = df[df["point_id"] == pid].sort_values(["seed", "r"])
        ok = (g["outcome"] != UNSTABLE).to_numpy()
        jam = (g["outcome"] == JAMMED).to_numpy()
        n = np.cumsum(ok)
        k = np.cumsum(jam & ok)
        lo, hi = wilson(k, n)
        c = pd.DataFrame({
            "n": n, "cpu_s": np.cumsum(g["cpu_s"].to_numpy(float)),
            "halfwidth": (np.asarray(hi) - np.asarray(lo)) / 2,
            "p_jam": np.where(n > 0, k / np.maximum(n, 1), np.nan),
        })  # fmt: skip
        name = labels[pid]
        if list(labels.values()).count(name) > 1:
            name += f" (point {pid})"
        out[name] = c[n > 0].reset_index(drop=True)
    return out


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
    """Per model (``df``: realizations with a ``model`` column): points, realizations, CPU s,
    CPU s per realization (mean, s.e.m.), the CPU seconds one point costs at the target
    precision and ``cpu_share_open`` (:func:`open_cpu_share`); with both models, the DEM's cost
    per realization over the CA's (``dem_over_ca``, with its s.e.)."""
    n_star = runs_for_halfwidth()
    rows = []
    for model in MODELS:
        c = df.loc[df["model"] == model, "cpu_s"].to_numpy(float)
        if c.size == 0:
            continue
        mean = float(c.mean())
        sem = float(c.std(ddof=1) / math.sqrt(c.size)) if c.size > 1 else math.nan
        rows.append({
            "model": model, "points": int(df.loc[df["model"] == model, "point_id"].nunique()),
            "realizations": int(c.size), "cpu_s": float(c.sum()), "cpu_per_run": mean,
            "cpu_per_run_sem": sem, "runs_for_target": n_star, "cpu_for_target": n_star * mean,
            "cpu_for_target_sem": n_star * sem,
            "cpu_share_open": open_cpu_share(df[df["model"] == model]),
        })  # fmt: skip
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


def cheaper_at_equal_error(cost: pd.DataFrame, bias: dict, E: float = TARGET_HALFWIDTH) -> dict:
    """For each CA (``bias``: name -> its bias against the DEM), the realizations it needs for
    a total error ``E`` at P_jam = 0.5 and how many times cheaper that is than the DEM's
    ``runs_for_halfwidth(E)`` realizations (inf runs: the bias alone exceeds ``E``). Returns
    name -> (runs, ratio); the DEM's runs under "dem"."""
    cpu = cost.set_index("model")["cpu_per_run"]
    n_dem = runs_for_halfwidth(E)
    out = {"dem": (float(n_dem), 1.0)}
    for name, b in bias.items():
        n_ca = runs_for_total(E, b)
        ratio = math.nan if math.isinf(n_ca) else n_dem * float(cpu["dem"]) / (
            n_ca * float(cpu["ca"])
        )  # fmt: skip
        out[name] = (n_ca, ratio)
    return out
