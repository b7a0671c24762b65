"""The CA against the DEM: P_jam at the DEM's points and D50 at its frictions, at the same
(D, mu) (no mapping between the models' units: the calibrated CA is fitted to the DEM there).

* P_jam per DEM point (:func:`pjam_comparison`): the CA's P_jam at the point, bilinear in the
  CA's screen grid (its Wilson ends likewise), and the difference DEM - CA with Newcombe's
  hybrid score interval (Newcombe, Stat. Med. 17, 873, 1998, method 10).
* D50 per DEM friction (:func:`d50_differences`): CA - DEM from the rows of ``transition.csv``,
  with the 95 % half-widths combined in quadrature.
* A CA's bias (:func:`cv_bias`, :func:`rms_inside`): its mean or RMS |P_CA - P_DEM| at the DEM
  points whose P_jam lies inside :data:`OPEN_BAND`, where a point still tells something about
  the transition; :func:`noise_floor` is what sampling alone gives there.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pandas as pd

from clog.pipeline.stats import wilson

OPEN_BAND = (0.05, 0.95)
"""A point whose measured P_jam lies strictly inside this band is where a realization still
says something about the transition."""


def inside_open(p) -> np.ndarray:
    """Whether each P_jam lies strictly inside :data:`OPEN_BAND`."""
    p = np.asarray(p, float)
    return (p > OPEN_BAND[0]) & (p < OPEN_BAND[1])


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

    The table holds one row per (D, mu) (a second row would be averaged); it is pivoted once,
    however many points ``f`` is asked for.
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


COMPARISON_COLUMNS = (
    "D", "mu", "p_dem", "p_dem_low", "p_dem_high", "runs_dem", "p_ca", "p_ca_low", "p_ca_high",
    "dp", "dp_low", "dp_high",
)  # fmt: skip


def pjam_comparison(ca: pd.DataFrame, dem: pd.DataFrame) -> pd.DataFrame:
    """Per DEM point (``dem``: columns D, mu, p_jam, p_jam_low, p_jam_high, runs): its P_jam,
    the CA's at the same (D, mu) (``ca``: a screen's table), and DEM - CA with Newcombe's
    interval ``d - sqrt((p1 - l1)^2 + (u2 - p2)^2) .. d + sqrt((u1 - p1)^2 + (p2 - l2)^2)``."""
    rows = []
    interp = [grid_interpolator(ca, k) for k in ("p_jam", "p_jam_low", "p_jam_high")]
    for r in dem.sort_values(["mu", "D"]).itertuples():
        p2, l2, u2 = (f(float(r.D), float(r.mu)) for f in interp)
        p1, l1, u1 = float(r.p_jam), float(r.p_jam_low), float(r.p_jam_high)
        d = p1 - p2
        lo, hi = d - math.hypot(p1 - l1, u2 - p2), d + math.hypot(u1 - p1, p2 - l2)
        rows.append((float(r.D), float(r.mu), p1, l1, u1, int(r.runs), p2, l2, u2, d, lo, hi))
    return pd.DataFrame(rows, columns=list(COMPARISON_COLUMNS))


def dem_points(counts: pd.DataFrame) -> pd.DataFrame:
    """DEM counts (mu, D, k, n) as points: D, mu, runs, P_jam = k / n with its Wilson
    interval."""
    k, n = counts["k"].to_numpy(float), counts["n"].to_numpy(float)
    lo, hi = wilson(k, n)
    return pd.DataFrame({
        "D": counts["D"].to_numpy(float), "mu": counts["mu"].to_numpy(float),
        "runs": n.astype(int), "k": k.astype(int), "p_jam": k / n,
        "p_jam_low": np.asarray(lo, float), "p_jam_high": np.asarray(hi, float),
    }).sort_values(["mu", "D"]).reset_index(drop=True)  # fmt: skip


def rms_inside(comp: pd.DataFrame) -> float:
    """The RMS of DEM - CA over the compared points inside :data:`OPEN_BAND` (NaN: none)."""
    if comp is None or comp.empty:
        return math.nan
    dp = comp["dp"].to_numpy(float)
    ok = inside_open(comp["p_dem"]) & np.isfinite(dp)
    return float(np.sqrt(np.mean(dp[ok] ** 2))) if ok.any() else math.nan


D50_COLUMNS = ("variant", "mu", "D50_dem", "D50_ca", "dD50", "dD50_half", "bracketed")


def d50_differences(transition: pd.DataFrame, model: str) -> pd.DataFrame:
    """Per DEM line of ``transition.csv`` whose friction the CA ``model`` ("ca_raw",
    "ca_calibrated") has a row at: both D50s, CA - DEM and its 95 % half-width (the two
    half-widths in quadrature), and whether the DEM's points bracket its transition."""
    t = transition
    dem = t[(t["model"] == "dem") & (t["variant"] == "")]
    ca = t[(t["model"] == model) & (t["variant"] == "")]
    rows = []
    for r in dem.itertuples():
        hit = ca[np.isclose(ca["mu"].to_numpy(float), float(r.mu), rtol=0, atol=1e-9)]
        if hit.empty:
            continue
        c = hit.iloc[0]
        rows.append(("", float(r.mu), float(r.D50), float(c["D50"]), float(c["D50"] - r.D50),
                     math.hypot(float(r.halfwidth), float(c["halfwidth"])),
                     bool(r.bracketed)))  # fmt: skip
    return pd.DataFrame(rows, columns=list(D50_COLUMNS))


def cv_bias(cv: pd.DataFrame | None, which: str) -> float:
    """The CA's held-out bias against the DEM from a leave-one-friction-out table
    (:data:`clog.pipeline.crossval.CV_COLUMNS`): the mean of |P_CA - P_DEM| over every held-out
    DEM point inside :data:`OPEN_BAND`, pooled over the frictions (``mae_pjam_<which>`` weighted
    by ``points_inside``); ``which`` is "raw" or "cal". NaN without such points."""
    if cv is None or cv.empty:
        return math.nan
    n = cv["points_inside"].to_numpy(float)
    m = cv[f"mae_pjam_{which}"].to_numpy(float)
    ok = np.isfinite(m) & (n > 0)
    return float(np.sum(m[ok] * n[ok]) / np.sum(n[ok])) if ok.any() else math.nan


def noise_floor(dem: pd.DataFrame, runs: float) -> float:
    """The mean |P_CA - P_DEM| that sampling alone gives at the DEM points (``dem``: columns
    p_jam, runs) inside :data:`OPEN_BAND`: the mean over them of sqrt(2/pi) sqrt(p (1 - p)
    (1/n + 1/runs)), p the DEM's P_jam, n its realizations, ``runs`` the CA's realizations per
    point (the mean absolute value of a normal difference)."""
    if dem is None or dem.empty:
        return math.nan
    p, n = dem["p_jam"].to_numpy(float), dem["runs"].to_numpy(float)
    ins = inside_open(p)
    if not ins.any():
        return math.nan
    sd = np.sqrt(p * (1 - p) * (1 / n + 1 / float(runs)))[ins]
    return float(np.sqrt(2 / np.pi) * sd.mean())


def total_error(halfwidth, bias: float) -> np.ndarray:
    """The total error of a P_jam: sqrt(halfwidth^2 + bias^2) (statistical and systematic)."""
    return np.hypot(np.asarray(halfwidth, float), float(bias))
