"""Locate the jamming transition of the CA map and place DEM points in it.

For each friction value the CA's P_jam(D) is fitted by maximum likelihood with the decreasing
logistic P = 1 / (1 + exp((D - D50) / w)) (:func:`pipeline.stats.fit_transition`). The
*transition band* is where the fit lies between ``p_lo`` and ``1 - p_lo``:
``D50 - w ln((1 - p_lo)/p_lo) <= D <= D50 + w ln((1 - p_lo)/p_lo)``; DEM points are spread
evenly across it.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from clog.pipeline.errors import ClogError
from clog.pipeline.stats import fit_transition


def fit_map(table: pd.DataFrame) -> pd.DataFrame:
    """D50(mu) of a point table (columns D, mu, n_jammed, n_flowed, n_timeout)."""
    rows = []
    for mu, g in table.groupby("mu", sort=True):
        n = g["n_jammed"] + g["n_flowed"] + g["n_timeout"]
        fit = fit_transition(g["D"].to_numpy(), g["n_jammed"].to_numpy(), n.to_numpy())
        rows.append({"mu": float(mu), **fit})
    return pd.DataFrame(rows, columns=["mu", "D50", "D50_se", "width", "width_se", "ok"])


def empirical_band(D, p, p_lo: float = 0.1) -> tuple[float, float] | None:
    """Band from the data alone, for maps too sharp to fit: from the widest D with
    P_jam >= 1 - p_lo below the 0.5 crossing to the narrowest D with P_jam <= p_lo above it."""
    D = np.asarray(D, float)
    p = np.asarray(p, float)
    order = np.argsort(D)
    D, p = D[order], p[order]
    cross = np.flatnonzero((p[:-1] >= 0.5) & (p[1:] < 0.5))
    if cross.size == 0:
        return None
    i = int(cross[0])
    above = np.flatnonzero((p >= 1 - p_lo) & (np.arange(D.size) <= i))
    below = np.flatnonzero((p <= p_lo) & (np.arange(D.size) > i))
    lo = D[above.max()] if above.size else D[i]
    hi = D[below.min()] if below.size else D[min(i + 1, D.size - 1)]
    return float(lo), float(hi)


def band(fit: dict, p_lo: float = 0.1) -> tuple[float, float]:
    """The D range where the fitted P_jam lies in [p_lo, 1 - p_lo]."""
    if not fit["ok"]:
        raise ValueError("no transition fitted")
    half = fit["width"] * math.log((1 - p_lo) / p_lo)
    return fit["D50"] - half, fit["D50"] + half


def _nearest_band(table: pd.DataFrame, fits: pd.DataFrame, want: float, p_lo: float):
    """(fit, lo, hi): the fit at the CA grid friction nearest ``want`` and the D range where
    the CA's P_jam lies in [p_lo, 1 - p_lo]: the logistic's, or, for a map too sharp to fit,
    the data's (:func:`empirical_band`). A friction whose map shows no transition is an error
    naming it."""
    fit = fits.iloc[int(np.argmin(np.abs(fits["mu"].to_numpy() - want)))].to_dict()
    if fit["ok"]:
        return fit, *band(fit, p_lo)
    g = table[np.isclose(table["mu"], fit["mu"])]
    n = g["n_jammed"] + g["n_flowed"] + g["n_timeout"]
    emp = empirical_band(g["D"], g["n_jammed"] / n.where(n > 0), p_lo)
    if emp is None:
        raise ClogError(
            f"the CA map shows no jamming transition at mu = {fit['mu']:g} within"
            f" D = {table['D'].min():g}..{table['D'].max():g}; widen the screen's D range"
        )
    return fit, *emp


def ca_prior(table: pd.DataFrame, mus) -> pd.DataFrame:
    """The CA's D50 at each requested friction (nearest CA grid value): the logistic fit's, or,
    for a map too sharp to fit, where the measured P_jam falls through 0.5 (the middle of the
    band at p_lo = 0.5, which for a usable fit is the fit's D50 itself)."""
    fits = fit_map(table)
    rows = []
    for want in mus:
        fit, lo, hi = _nearest_band(table, fits, want, 0.5)
        rows.append({"mu_ca": float(fit["mu"]), "D50_ca": 0.5 * (lo + hi)})
    return pd.DataFrame(rows).drop_duplicates("mu_ca").reset_index(drop=True)


def choose_points(table: pd.DataFrame, mus, n_points: int, p_lo: float = 0.1) -> pd.DataFrame:
    """DEM points (in CA units) across the transition band of each requested friction.

    Each requested mu is matched to the nearest friction value of the CA grid. The band is
    clipped to the D range the CA screened; a friction whose map shows no transition (all
    jammed or all flowing) is an error naming it.
    """
    fits = fit_map(table)
    D_min, D_max = float(table["D"].min()), float(table["D"].max())
    rows = []
    for want in mus:
        fit, lo, hi = _nearest_band(table, fits, want, p_lo)
        lo, hi = max(lo, D_min), min(hi, D_max)
        Ds = [0.5 * (lo + hi)] if n_points == 1 else np.linspace(lo, hi, n_points)
        for D in Ds:
            rows.append(
                {
                    "mu_ca": fit["mu"],
                    "D_ca": round(float(D), 3),
                    "D50_ca": fit["D50"],
                    "D50_ca_se": fit["D50_se"],
                    "width_ca": fit["width"],
                }
            )
    return pd.DataFrame(rows).drop_duplicates(["mu_ca", "D_ca"]).reset_index(drop=True)
