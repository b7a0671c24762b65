"""Statistics of realization outcomes: Wilson intervals, means with standard errors, P_jam fits.

P_jam at a point is the fraction of classified realizations (jammed, flowed or timeout) that
jammed within the observation time; ``unstable`` realizations are excluded and counted apart.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from clog.outcomes import FLOWED, JAMMED, TIMEOUT, UNSTABLE

if TYPE_CHECKING:  # pandas loads where a frame is made (a screen's process needs none)
    import pandas as pd

Z95 = 1.959963984540054  # float(scipy.stats.norm.ppf(0.975)), without importing scipy


def wilson(k, n, z: float = Z95):
    """Wilson score interval for a binomial proportion k / n.

    ``p_hat = k/n``; centre ``(p_hat + z^2/2n) / (1 + z^2/n)``; half-width
    ``z sqrt(p_hat (1 - p_hat)/n + z^2/4n^2) / (1 + z^2/n)`` (Wilson, JASA 22, 209, 1927).
    Works element-wise on arrays; ``n = 0`` gives the uninformative interval [0, 1].
    Returns ``(low, high)``. Equal to round-off to scipy's
    ``binomtest(k, n).proportion_ci(method="wilson")`` (tests/pipeline/test_stats.py), which is
    scalar-only: this vectorised form serves whole tables and cumulative curves at once.
    """
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, k / np.where(n > 0, n, 1), 0.5)
        denom = 1 + z * z / np.where(n > 0, n, 1)
        centre = (p + z * z / (2 * np.where(n > 0, n, 1))) / denom
        half = (
            z
            * np.sqrt(
                p * (1 - p) / np.where(n > 0, n, 1) + z * z / (4 * np.where(n > 0, n, 1) ** 2)
            )
            / denom
        )
    # the interval ends exactly at 0 when k = 0 and at 1 when k = n (no round-off residue)
    low = np.where((n > 0) & (k > 0), np.clip(centre - half, 0, 1), 0.0)
    high = np.where((n > 0) & (k < n), np.clip(centre + half, 0, 1), 1.0)
    if low.ndim == 0:
        return float(low), float(high)
    return low, high


def summarize(outcome, n_out, remaining, cpu_s) -> dict:
    """Per-point summary of realization arrays (one grid point)."""
    outcome = np.asarray(outcome)
    n_out = np.asarray(n_out, dtype=float)
    remaining = np.asarray(remaining, dtype=float)
    ok = outcome != UNSTABLE
    n = int(ok.sum())
    k = int((outcome == JAMMED).sum())
    lo, hi = wilson(k, n)
    n_out_ok = n_out[ok]
    rem_ok = remaining[ok]
    return {
        "runs": int(outcome.size),
        "n_jammed": k,
        "n_flowed": int((outcome == FLOWED).sum()),
        "n_timeout": int((outcome == TIMEOUT).sum()),
        "n_unstable": int((~ok).sum()),
        "p_jam": k / n if n else math.nan,
        "p_jam_low": lo,
        "p_jam_high": hi,
        "p_jam_halfwidth": (hi - lo) / 2,
        "n_out_mean": float(n_out_ok.mean()) if n else math.nan,
        "n_out_sem": float(n_out_ok.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
        "remaining_mean": float(rem_ok.mean()) if n else math.nan,
        "remaining_sem": float(rem_ok.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
        "cpu_s": float(np.sum(cpu_s)),
    }


def logistic(x, x50, width):
    """Decreasing logistic P(x) = 1 / (1 + exp((x - x50) / width))."""
    return 1.0 / (1.0 + np.exp(np.clip((x - x50) / width, -700, 700)))


def fit_transition(D, k, n) -> dict:
    """Maximum-likelihood fit of P_jam(D) = 1 / (1 + exp((D - D50)/w)) to binomial counts.

    Returns D50, the width w, their standard errors from the inverse Hessian of the
    log-likelihood, and ``ok`` (False when the data do not bracket the transition well enough
    to fit, in which case D50 is NaN).
    """
    D = np.asarray(D, float)
    k = np.asarray(k, float)
    n = np.asarray(n, float)
    m = n > 0
    D, k, n = D[m], k[m], n[m]
    out = {
        "D50": math.nan,
        "D50_se": math.nan,
        "width": math.nan,
        "width_se": math.nan,
        "ok": False,
    }
    if D.size < 2 or k.sum() == 0 or k.sum() == n.sum():
        return out
    p = k / n

    def nll(theta):
        x50, logw = theta
        q = np.clip(logistic(D, x50, math.exp(logw)), 1e-12, 1 - 1e-12)
        return -np.sum(k * np.log(q) + (n - k) * np.log(1 - q))

    # start: the D where the empirical curve crosses 0.5
    i = int(np.argmin(np.abs(p - 0.5)))
    x0 = np.array([D[i], math.log(max(np.ptp(D) / 10, 1e-3))])
    from scipy import optimize  # imported here: a screen's table does not need scipy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = optimize.minimize(
            nll, x0, method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9}
        )
    x50, logw = res.x
    h = _hessian(nll, res.x)
    try:
        cov = np.linalg.inv(h)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.array([math.nan, math.nan])
    w = math.exp(logw)
    out.update(D50=float(x50), width=float(w), D50_se=float(se[0]), width_se=float(se[1] * w))
    # completely separated data (P jumps from 1 to 0 between two widths) drive w -> 0 with no
    # finite standard error: not a usable fit
    finite = bool(np.isfinite(se).all() and se[0] > 0)
    out["ok"] = bool(res.success and finite and D.min() - np.ptp(D) <= x50 <= D.max() + np.ptp(D))
    return out


def _hessian(f, x, eps=1e-4):
    x = np.asarray(x, float)
    h = np.zeros((x.size, x.size))
    for i in range(x.size):
        for j in range(x.size):
            ei = np.zeros_like(x)
            ej = np.zeros_like(x)
            ei[i] = eps
            ej[j] = eps
            h[i, j] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)) / (
                4 * eps * eps
            )
    return h


def point_table(df: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Summaries of a realization table grouped by the point columns ``by``."""
    import pandas as pd

    rows = []
    for key, g in df.groupby(by, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        s = summarize(g["outcome"], g["n_out"], g["remaining"], g["cpu_s"])
        rows.append({**dict(zip(by, key, strict=True)), **s})
    return pd.DataFrame(rows)


SUMMARY_KEPT = (
    "point_id", "D", "mu", "variant", "runs", "n_jammed", "n_flowed", "n_timeout", "n_unstable",
)  # fmt: skip
"""The columns of :meth:`Study.summaries` that a point summary keeps as they are."""


def sums_columns(sums) -> dict[str, np.ndarray]:
    """The columns of :func:`from_sums` as NumPy arrays, in its order, from a mapping of the
    sums' columns (those of :meth:`Study.summaries`; any of :data:`SUMMARY_KEPT` it lacks is
    left out). ``p_jam = n_jammed / n_ok`` with its Wilson interval (:func:`wilson`), the means
    of n_out and remaining over the n_ok classified runs and their standard errors
    ``sqrt(var / n)``, var the unbiased variance ``(ss - n mean^2) / (n - 1)``."""
    out = {c: np.asarray(sums[c]) for c in SUMMARY_KEPT if c in sums}
    n = np.asarray(sums["n_ok"], dtype=float)
    k = np.asarray(sums["n_jammed"])
    lo, hi = wilson(k, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["p_jam"] = np.where(n > 0, k / n, np.nan)
        out["p_jam_low"], out["p_jam_high"] = lo, hi
        out["p_jam_halfwidth"] = (hi - lo) / 2
        for col in ("n_out", "remaining"):
            mean = np.asarray(sums[f"s_{col}"]) / n
            var = (np.asarray(sums[f"ss_{col}"]) - n * mean**2) / (n - 1)
            out[f"{col}_mean"] = np.where(n > 0, mean, np.nan)
            out[f"{col}_sem"] = np.where(n > 1, np.sqrt(np.clip(var, 0, None) / n), np.nan)
    out["cpu_s"] = np.asarray(sums["cpu_s"], dtype=float)
    return out


def from_sums(sums: pd.DataFrame) -> pd.DataFrame:
    """Point summaries (as :func:`summarize`) from :meth:`Study.summaries` sums (read, not
    changed): :func:`sums_columns` as a frame."""
    t = sums
    out = t[list(SUMMARY_KEPT)].copy()
    for c, v in sums_columns({c: t[c].to_numpy() for c in t.columns}).items():
        if c not in SUMMARY_KEPT:
            out[c] = v
    return out


def interpolated_transition(D, k, n, z: float = Z95) -> dict:
    """D50 where the piecewise-linear P_jam(D) first falls through 0.5, with a 95 % band.

    For transitions too sharp for :func:`fit_transition` (P jumps between two measured widths,
    so the logistic width goes to 0 and has no error). The band is where the curves through
    the points' Wilson lower and upper ends cross 0.5 (lower P crosses at smaller D); the
    reported ``D50_se`` is that band's half-width / z. ``ok`` is False when the data do not
    fall through 0.5.
    """
    D = np.asarray(D, float)
    k = np.asarray(k, float)
    n = np.asarray(n, float)
    m = n > 0
    D, k, n = D[m], k[m], n[m]
    order = np.argsort(D)
    D, k, n = D[order], k[order], n[order]
    out = {
        "D50": math.nan,
        "D50_low": math.nan,
        "D50_high": math.nan,
        "D50_se": math.nan,
        "ok": False,
    }
    if D.size < 2:
        return out
    lo, hi = wilson(k, n, z)

    def crossing(p):
        idx = np.flatnonzero((p[:-1] >= 0.5) & (p[1:] < 0.5))
        if idx.size == 0:
            return D[0] if p[0] < 0.5 else (D[-1] if p[-1] >= 0.5 else math.nan)
        i = int(idx[0])
        return float(D[i] + (D[i + 1] - D[i]) * (p[i] - 0.5) / (p[i] - p[i + 1]))

    p = k / n
    if not (p.max() >= 0.5 > p.min()):
        return out
    d50, d_lo, d_hi = crossing(p), crossing(np.asarray(lo)), crossing(np.asarray(hi))
    out.update(
        D50=d50,
        D50_low=min(d_lo, d50),
        D50_high=max(d_hi, d50),
        D50_se=(max(d_hi, d50) - min(d_lo, d50)) / (2 * z),
        ok=bool(np.isfinite(d50)),
    )
    return out
