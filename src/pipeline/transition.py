"""The jamming transition of P_jam(D) at one friction: one estimator for every model.

Every D50 that clog reports (``transition.csv``, the report, the calibration's validation, the
refine's stopping rule) is :func:`estimate` of one line's counts, k jammed of n classified
realizations at each measured width D, whichever model made them:

* **D50** is the width where the jam probability crosses 1/2. It is the median of the posterior
  of D50 under the decreasing logistic P(D) = 1 / (1 + exp((D - D50) / w)) fitted to the
  points of the *transition window* (:func:`window`): the two measured widths that bracket the
  1/2 crossing of the monotone (isotonic, non-increasing) fit of the points, widened by one
  width on each side at a time: always while it holds fewer than :data:`WINDOW_MIN_RUNS`
  classified realizations, then as long as the logistic still fits the widened window (its
  deviance passes the chi^2 test at level :data:`GOF_ALPHA`), up to the whole line. Its 95 %
  interval is the posterior's 2.5-97.5 % quantiles; **width** is the posterior median of w, the
  width of the transition at D50 (-1 / (4 P'(D50))).
* The posterior is :func:`clog.pipeline.design.posterior` on its (D50, w) grid: D50 in steps
  of 0.01 d with a normal prior of standard deviation 1 d about a *prior centre*, w
  log-uniform in [0.01, 3] d. For the DEM the prior centre is the CA's prediction at the line's
  friction (the design's prior); for a CA, which has no other model to lean on, it is the
  isotonic fit's own 1/2 crossing, and a CA line whose points do not cross 1/2 has no D50.
* **bracketed**: a measured point with P > 1/2 lies below one with P < 1/2.

Why a window: a CA's curve is measured at many widths with hundreds of realizations each, and
its shape is not a logistic over the whole range (the calibrated CA's falls slowly from 1, then
steeply where the span limit cuts arches off), so a logistic through all its points puts D50
up to 0.2 d off its measured crossing, with an interval that excludes it. The deviance test
finds where the logistic stops describing the points: a smooth curve keeps a wide window (and
a narrow interval), a kinked one is estimated from the widths next to its crossing. A DEM
line holds a few realizations per width, and tens in all: its window is the whole line until it
holds over :data:`WINDOW_MIN_RUNS` realizations, so its D50 is the design posterior's (the DEM's
sparse points need the logistic's pooling and the CA prior).
This is the adaptive choice of a local fit's span by a lack-of-fit test (Cleveland & Devlin,
JASA 83, 596, 1988, for local regression).

A CA screen of fewer than :data:`MIN_SCREEN_RUNS` realizations per point gets no D50 (each of
its points is a handful of outcomes: a map, not a measurement of the transition).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from clog.pipeline import design as dz
from clog.pipeline.errors import ClogError

if TYPE_CHECKING:
    import pandas as pd

GOF_ALPHA = 0.2
"""The level of the deviance test that stops the transition window's growth."""
WINDOW_MIN_RUNS = 100
"""The transition window grows untested until it holds this many classified realizations."""
MIN_SCREEN_RUNS = 10
"""A CA screen needs this many realizations per point for its transition rows."""

COLUMNS = (
    "model", "variant", "mu", "D50", "D50_low", "D50_high", "halfwidth", "width", "bracketed",
    "target_met", "points", "window_low", "window_high", "runs", "cpu_s",
)  # fmt: skip
"""The columns of ``transition.csv``: one row per (model, variant, friction). ``model``:
"ca_raw", "ca_calibrated" or "dem"; D50 and its 95 % interval, its half-width and the local
width w (grain diameters); ``target_met`` (DEM rows): bracketed and the half-width within the
refine's target; ``points``: widths measured; ``window_low``..``window_high``: the widths the
estimate used; ``runs`` and ``cpu_s``: every realization of the line and its CPU seconds."""

MODEL_NAMES = {"ca_raw": "raw CA", "ca_calibrated": "calibrated CA", "dem": "DEM"}
SCREEN_MODELS = {"screen": "ca_raw", "screen_calibrated": "ca_calibrated"}
"""The transition model of each screen kind."""


def isotonic(p, weights) -> np.ndarray:
    """The non-increasing least-squares fit to ``p`` with ``weights`` (pool adjacent violators;
    Barlow et al., Statistical Inference under Order Restrictions, 1972): P_jam falls with D."""
    p = np.asarray(p, float)
    w = np.asarray(weights, float)
    vals, wts, sizes = [], [], []
    for v, x in zip(p, w, strict=True):
        vals.append(v)
        wts.append(x)
        sizes.append(1)
        while len(vals) > 1 and vals[-2] < vals[-1]:
            x1, x2 = wts[-2], wts[-1]
            merged = (vals[-2] * x1 + vals[-1] * x2) / (x1 + x2) if x1 + x2 > 0 else vals[-1]
            size = sizes[-2] + sizes[-1]
            del vals[-1], wts[-1], sizes[-1]
            vals[-1], wts[-1], sizes[-1] = merged, x1 + x2, size
    return np.repeat(vals, sizes)


def _sorted(D, k, n) -> dz.Counts:
    c = dz.Counts.of(D, k, n)
    order = np.argsort(c.D, kind="stable")
    D, k, n = c.D[order], c.k[order], c.n[order]
    if D.size and np.unique(D).size < D.size:  # pool repeated widths
        u, inv = np.unique(D, return_inverse=True)
        k = np.bincount(inv, weights=k)
        n = np.bincount(inv, weights=n)
        D = u
    return dz.Counts(D, k, n)


def crossing(c: dz.Counts) -> tuple[int, float] | None:
    """(i, D): the isotonic fit of the sorted counts ``c`` is >= 1/2 at point i and below it
    at i + 1, and D is where the line through them crosses 1/2; None without a crossing."""
    if c.D.size < 2:
        return None
    q = isotonic(c.k / c.n, c.n)
    below = np.flatnonzero(q < 0.5)
    above = np.flatnonzero(q >= 0.5)
    if not below.size or not above.size:
        return None
    i = int(above.max())
    if i + 1 >= c.D.size:
        return None
    a, b = q[i], q[i + 1]
    frac = (a - 0.5) / (a - b) if a > b else 0.5
    return i, float(c.D[i] + frac * (c.D[i + 1] - c.D[i]))


def logistic_mle(D, k, n, iterations: int = 60) -> tuple[float, float, float]:
    """(D50, w, deviance) of the maximum-likelihood decreasing logistic P(D) = 1 / (1 +
    exp((D - D50) / w)) for binomial counts, by iteratively reweighted least squares on
    logit P = b0 + b1 D (McCullagh & Nelder, Generalized Linear Models, 1989, sec. 4.4).
    Data the logistic separates (every point 0 or 1, in order) have deviance 0 in the limit
    w -> 0: (nan, 0, 0); an increasing fit gives (nan, nan, deviance)."""
    D, k, n = (np.asarray(a, float) for a in (D, k, n))
    p = k / n
    lo, hi = p.min(), p.max()
    if lo in (0.0, 1.0) and hi in (0.0, 1.0) and np.all(np.diff(p) <= 0):
        return math.nan, 0.0, 0.0
    y = np.clip(p, 0.5 / n, 1 - 0.5 / n)
    eta = np.log(y / (1 - y))
    X = np.column_stack([np.ones_like(D), D])
    beta = np.linalg.lstsq(X * np.sqrt(n * y * (1 - y))[:, None],
                           eta * np.sqrt(n * y * (1 - y)), rcond=None)[0]  # fmt: skip
    for _ in range(iterations):
        eta = np.clip(X @ beta, -30, 30)
        mu = 1 / (1 + np.exp(-eta))
        wts = n * mu * (1 - mu) + 1e-12
        z = eta + (p - mu) / (mu * (1 - mu) + 1e-12)
        sw = np.sqrt(wts)
        new = np.linalg.lstsq(X * sw[:, None], z * sw, rcond=None)[0]
        done = np.max(np.abs(new - beta)) < 1e-9
        beta = new
        if done:
            break
    mu = np.clip(1 / (1 + np.exp(-np.clip(X @ beta, -30, 30))), 1e-12, 1 - 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(k > 0, k * np.log(k / (n * mu)), 0.0)
        b = np.where(n - k > 0, (n - k) * np.log((n - k) / (n * (1 - mu))), 0.0)
    deviance = float(2 * np.sum(a + b))
    if beta[1] >= 0:
        return math.nan, math.nan, deviance
    w = -1 / beta[1]
    return float(beta[0] * w), float(w), deviance


def chi2_sf(x: float, dof: int) -> float:
    """P(chi^2_dof >= x) for a whole number of degrees of freedom >= 1, in closed form
    (Abramowitz & Stegun 26.4.4-5): e^(-x/2) sum_{j < dof/2} (x/2)^j / j! for even dof;
    erfc(sqrt(x/2)) + e^(-x/2) sum_{j < (dof-1)/2} (x/2)^(j+1/2) / Gamma(j + 3/2) for odd."""
    x = max(float(x), 0.0)
    h = x / 2
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for j in range(1, dof // 2):
            term *= h / j
            total += term
        return min(1.0, math.exp(-h) * total)
    total = math.erfc(math.sqrt(h))
    if dof > 1:
        term = math.sqrt(h) / math.gamma(1.5)
        acc = term
        for j in range(1, (dof - 1) // 2):
            term *= h / (j + 0.5)
            acc += term
        total += math.exp(-h) * acc
    return min(1.0, total)


def window(c: dz.Counts, alpha: float = GOF_ALPHA) -> slice:
    """The transition window of the sorted counts ``c`` (module docstring): from the two
    widths that bracket the isotonic 1/2 crossing, one width more on each side at a time, as
    long as the window holds fewer than :data:`WINDOW_MIN_RUNS` classified realizations or the
    maximum-likelihood logistic of the widened window passes the deviance test (chi^2 with
    points - 2 degrees of freedom) at level ``alpha``; every point when they do not cross."""
    cross = crossing(c)
    if cross is None:
        return slice(0, c.D.size)
    a, b = cross[0], cross[0] + 1
    last = c.D.size - 1
    while a > 0 or b < last:
        na, nb = max(a - 1, 0), min(b + 1, last)
        if c.n[a : b + 1].sum() >= WINDOW_MIN_RUNS:
            s = slice(na, nb + 1)
            _, _, dev = logistic_mle(c.D[s], c.k[s], c.n[s])
            if not math.isfinite(dev) or chi2_sf(dev, nb - na - 1) < alpha:
                break
        a, b = na, nb
    return slice(a, b + 1)


@dataclass(frozen=True)
class Estimate:
    """:func:`estimate` of one line: D50 with its 95 % interval and half-width, the local width
    w (d), bracketed, the widths measured and those the estimate used, and the prior centre."""

    D50: float
    D50_low: float
    D50_high: float
    halfwidth: float
    width: float
    bracketed: bool
    points: int
    window_low: float
    window_high: float
    prior: float

    def row(self) -> dict:
        return {k: getattr(self, k) for k in ("D50", "D50_low", "D50_high", "halfwidth",
                                              "width", "bracketed", "points", "window_low",
                                              "window_high")}  # fmt: skip


NO_ESTIMATE = dict(D50=math.nan, D50_low=math.nan, D50_high=math.nan, halfwidth=math.nan,
                   width=math.nan)  # fmt: skip


def estimate(D, k, n, prior: float | None = None, alpha: float = GOF_ALPHA) -> Estimate:
    """D50 of one line's counts (k jammed of n classified realizations at widths D), by the
    module's definition. ``prior``: the prior centre (d); None for a model's own estimate (a
    CA), whose centre is its isotonic crossing and which has no D50 without one."""
    c = _sorted(D, k, n)
    bracketed = c.bracket()[0] if c.D.size else False
    cross = crossing(c)
    if prior is None:
        if cross is None:
            return Estimate(**NO_ESTIMATE, bracketed=bracketed, points=int(c.D.size),
                            window_low=math.nan, window_high=math.nan, prior=math.nan)  # fmt: skip
        prior = cross[1]
    prior = float(prior)
    if not math.isfinite(prior):
        raise ValueError(f"the prior centre must be finite, got {prior!r}")
    w = window(c, alpha)
    sub = dz.Counts(c.D[w], c.k[w], c.n[w])
    post = dz.posterior(prior, sub)
    s = post.summary()
    lo, hi = (float(sub.D[0]), float(sub.D[-1])) if sub.D.size else (math.nan, math.nan)
    return Estimate(
        D50=s["D50"], D50_low=s["D50_low"], D50_high=s["D50_high"],
        halfwidth=post.halfwidth(), width=s["width"], bracketed=bracketed,
        points=int(c.D.size), window_low=lo, window_high=hi, prior=prior,
    )  # fmt: skip


def pjam_band(prior: float, D, k, n, at, level: float = 0.95, cut: float = 1e-10):
    """P_jam at widths ``at`` from the logistic posterior of all the line's counts (the
    design's, :func:`clog.pipeline.design.posterior`): (median, low, high) arrays, the band the
    central ``level`` of the posterior of P(at). Grid cells holding less than ``cut`` of the
    largest cell's weight are left out (their total is below 1e-6)."""
    post = dz.posterior(float(prior), _sorted(D, k, n))
    W = post.weights
    keep = W >= cut * W.max()
    i, j = np.nonzero(keep)
    wt = W[keep] / W[keep].sum()
    D50, width = post.D50[i], post.w[j]
    at = np.atleast_1d(np.asarray(at, float))
    q = ((1 - level) / 2, 0.5, (1 + level) / 2)
    out = np.empty((3, at.size))
    for m, x in enumerate(at):
        p = 1.0 / (1.0 + np.exp(np.clip((x - D50) / width, -700, 700)))
        order = np.argsort(p, kind="stable")
        cdf = np.cumsum(wt[order])
        out[:, m] = np.interp(q, cdf, p[order])
    return out[1], out[0], out[2]


# -- tables ----------------------------------------------------------------------------------------
def row(model: str, variant: str, mu: float, est: Estimate, runs: int, cpu_s: float,
        target: float | None = None) -> dict:  # fmt: skip
    """One row of ``transition.csv`` (:data:`COLUMNS`); ``target``: the refine's D50
    half-width target (DEM rows), which sets ``target_met``."""
    met = None
    if target is not None:
        met = bool(est.bracketed and math.isfinite(est.halfwidth) and est.halfwidth <= target)
    return {"model": model, "variant": variant, "mu": float(mu), **est.row(),
            "target_met": met, "runs": int(runs), "cpu_s": float(cpu_s)}  # fmt: skip


def screen_rows(columns: dict, model: str) -> tuple[dict, str]:
    """The transition rows of a screen's point table (columns D, mu, runs, n_jammed,
    n_unstable, cpu_s, as arrays), one per friction, as columns of :data:`COLUMNS`, and a
    note ("" or why there are none)."""
    D = np.asarray(columns["D"], float)
    mu = np.asarray(columns["mu"], float)
    runs = np.asarray(columns["runs"], float)
    out = {c: [] for c in COLUMNS}
    note = ""
    if D.size and float(np.median(runs)) < MIN_SCREEN_RUNS:
        note = (
            f"no D50 estimated: the screen has {float(np.median(runs)):g} realizations per point"
            f" (the transition needs {MIN_SCREEN_RUNS} or more)"
        )
        mus = np.array([])
    else:
        mus = np.unique(mu)
    n_ok = runs - np.asarray(columns["n_unstable"], float)
    k = np.asarray(columns["n_jammed"], float)
    cpu = np.asarray(columns["cpu_s"], float)
    for m in mus:
        at = mu == m
        est = estimate(D[at], k[at], n_ok[at])
        for c, v in row(model, "", m, est, runs[at].sum(), cpu[at].sum()).items():
            out[c].append(v)
    cols = {}
    for c, v in out.items():
        if c in ("model", "variant", "target_met"):
            cols[c] = np.array(v, dtype=object)
        elif c == "bracketed":
            cols[c] = np.array(v, dtype=bool)
        elif c in ("points", "runs"):
            cols[c] = np.array(v, dtype=np.int64)
        else:
            cols[c] = np.array(v, dtype=float)
    return cols, note


def at_friction(rows, mu: float, what: str = "D50") -> float:
    """A CA's ``what`` (default D50) at friction ``mu`` from its transition rows (a frame or
    columns of :data:`COLUMNS`, one model, base scene): the row's where the grid has ``mu``,
    else linear in mu between the two grid frictions around it; a friction outside the rows'
    range is a :class:`ClogError`; NaN where a neighbour has no estimate."""
    m = np.asarray(rows["mu"], float)
    v = np.asarray(rows[what], float)
    order = np.argsort(m)
    m, v = m[order], v[order]
    if not m.size:
        raise ClogError("the CA screen has no transition rows (see its D50 note)")
    hit = np.flatnonzero(np.isclose(m, mu, rtol=0, atol=1e-9))
    if hit.size:
        return float(v[hit[0]])
    if mu < m[0] or mu > m[-1]:
        raise ClogError(
            f"mu = {mu:g} is outside the CA screen's frictions ({m[0]:g}..{m[-1]:g}); widen the"
            " screen's mu range first"
        )
    return float(np.interp(mu, m, v))


def band(row, p_lo: float = 0.1) -> tuple[float, float]:
    """The widths where the row's local logistic lies in [p_lo, 1 - p_lo]: D50 -+ w ln((1 -
    p_lo) / p_lo) (the fixed design spreads its DEM points across it)."""
    half = float(row["width"]) * math.log((1 - p_lo) / p_lo)
    return float(row["D50"]) - half, float(row["D50"]) + half


def _columns_of(part) -> dict:
    if hasattr(part, "to_numpy"):  # a DataFrame
        return {c: part[c].to_numpy() for c in COLUMNS}
    return {c: np.asarray(part[c]) for c in COLUMNS}


def concat(parts) -> dict[str, np.ndarray]:
    """The rows of ``transition.csv`` from its parts (frames or columns of :data:`COLUMNS`) as
    columns, ordered by model (raw CA, calibrated CA, DEM), variant and friction (no pandas:
    a screen writes the table without it)."""
    cols = [_columns_of(p) for p in parts if p is not None]
    cols = [c for c in cols if len(c["model"])]
    if not cols:
        return {c: np.zeros(0, dtype=object if c in ("model", "variant") else float)
                for c in COLUMNS}  # fmt: skip
    out = {}
    for c in COLUMNS:
        arrays = [x[c] for x in cols]
        kind = object if c in ("model", "variant", "target_met") else None
        out[c] = np.concatenate([np.asarray(a, dtype=kind) for a in arrays])
    rank = {m: i for i, m in enumerate(MODEL_NAMES)}
    order = np.lexsort((
        out["mu"].astype(float),
        np.array([str(v) for v in out["variant"]]),
        np.array([rank.get(str(m), len(rank)) for m in out["model"]]),
    ))  # fmt: skip
    return {c: v[order] for c, v in out.items()}


def frame(parts) -> pd.DataFrame:
    """:func:`concat` of the parts as a DataFrame."""
    import pandas as pd

    return pd.DataFrame(concat(parts))
