"""Sequential design of DEM points: the DEM finds its own transition.

For one line (a scene variant at one friction) the DEM's jam probability is modelled as the
decreasing logistic P(D) = 1 / (1 + exp((D - D50) / w)) (the psychometric function of QUEST+,
Watson, J. Vision 17(3):10, 2017, and of the Psi method, Kontsevich & Tyler, Vision Res. 39,
1999). Its posterior over (D50, w) is held on a grid: D50 in steps of :data:`D50_STEP` d, w
log-spaced in [:data:`W_MIN`, :data:`W_MAX`] d. The prior is the CA's prediction only: D50 normal
about the CA's (mapped) D50 with standard deviation :data:`PRIOR_SD` d (the CA's D50 lies 0.3-1.3
d from the DEM's on the reference scene), w log-uniform. The likelihood is binomial in every DEM
realization of the line's points.

Each round, a line whose 95 % D50 interval is wider than the target gets ``batch`` realizations
at each of its two best candidate widths: the points of the D lattice (multiples of
:data:`LATTICE` d) whose ``batch`` further realizations minimise the expected posterior variance
of D50 (preposterior analysis, averaged over the predictive binomial outcome). A point whose
Wilson interval already lies inside [0, 0.05] or [0.95, 1] is settled and gets no more. Until
measured points bracket the transition (one with P > 0.5 below one with P < 0.5), only candidates
on the missing side are allowed, so a step sharper than the lattice spacing is closed in on by
bisection. Everything here is a pure function of the counts, so a refine replays its rounds
exactly from the stored realizations.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from clog.pipeline.stats import wilson

LATTICE = 0.125
"""DEM points lie on multiples of this width (d), so frictions share D values."""
D50_STEP = 0.01
W_MIN, W_MAX, N_W = 0.01, 3.0, 32
PRIOR_SD = 1.0
"""Standard deviation (d) of the D50 prior about the CA's prediction."""
SPAN = 3.5
"""The D50 grid and the candidates reach this far (d) beyond the prior mean and the data."""
SETTLED = 0.05
"""A point whose Wilson 95 % interval lies within [0, SETTLED] or [1 - SETTLED, 1] is settled."""


def snap(D: float) -> float:
    """The nearest lattice width (at least one lattice step)."""
    return max(LATTICE, round(float(D) / LATTICE) * LATTICE)


@dataclass(frozen=True)
class Counts:
    """Measured points of one line: widths D, jams k, classified runs n (arrays)."""

    D: np.ndarray
    k: np.ndarray
    n: np.ndarray

    @classmethod
    def of(cls, D, k, n) -> Counts:
        D, k, n = (np.asarray(a, float) for a in (D, k, n))
        keep = n > 0
        return cls(D[keep], k[keep], n[keep])

    def bracket(self) -> tuple[bool, bool]:
        """(a point with P > 0.5 exists below a point with P < 0.5, any point has P < 0.5)."""
        p = self.k / self.n
        hi = self.D[p > 0.5]
        lo = self.D[p < 0.5]
        return bool(hi.size and lo.size and hi.min() < lo.max()), bool(lo.size)

    def settled(self) -> np.ndarray:
        lo, hi = wilson(self.k, self.n)
        return (np.asarray(hi) <= SETTLED) | (np.asarray(lo) >= 1 - SETTLED)


@dataclass(frozen=True)
class Posterior:
    """A normalised grid posterior over (D50, w): ``weights[i, j]`` for D50[i], w[j]."""

    D50: np.ndarray
    w: np.ndarray
    weights: np.ndarray

    def marginal(self) -> np.ndarray:
        return self.weights.sum(axis=1)

    def quantiles(self, qs) -> np.ndarray:
        cdf = np.cumsum(self.marginal())
        return np.interp(qs, cdf, self.D50)

    def summary(self) -> dict:
        lo, med, hi = self.quantiles([0.025, 0.5, 0.975])
        wm = self.weights.sum(axis=0)
        w_med = float(np.interp(0.5, np.cumsum(wm), self.w))
        return {"D50": float(med), "D50_low": float(lo), "D50_high": float(hi), "width": w_med}

    def halfwidth(self) -> float:
        lo, hi = self.quantiles([0.025, 0.975])
        return float(hi - lo) / 2

    def variance(self) -> float:
        m = self.marginal()
        mean = float(m @ self.D50)
        return float(m @ (self.D50 - mean) ** 2)


def _log_p(D, D50, w):
    """log P and log (1 - P) of the logistic at D for grids D50 (a, 1) and w (1, b)."""
    z = (D - D50) / w
    log_q = -np.logaddexp(0.0, -z)  # log(1 - P) = log sigmoid(z)
    return log_q - z, log_q


def grid_bounds(prior_mean: float, counts: Counts) -> tuple[int, int]:
    """Whole-d bounds of the D50 grid: SPAN beyond the prior mean and the data."""
    lo = min(prior_mean, counts.D.min(initial=prior_mean)) - SPAN
    hi = max(prior_mean, counts.D.max(initial=prior_mean)) + SPAN
    return max(0, math.floor(lo)), math.ceil(hi)


@functools.lru_cache(maxsize=256)
def _grid(lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
    D50 = lo + D50_STEP * np.arange(round((hi - lo) / D50_STEP) + 1)
    return D50, np.geomspace(W_MIN, W_MAX, N_W)


@functools.lru_cache(maxsize=256)
def _loglike(D: float, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
    """log P and log(1 - P) at width D over the grid (lo, hi): cached, as rounds revisit the
    same lattice widths."""
    D50, w = _grid(lo, hi)
    return _log_p(D, D50[:, None], w[None, :])


def posterior(prior_mean: float, counts: Counts) -> Posterior:
    """The grid posterior of (D50, w) given the line's counts and the CA prior."""
    lo, hi = grid_bounds(prior_mean, counts)
    D50, w = _grid(lo, hi)
    logw = -0.5 * ((D50[:, None] - prior_mean) / PRIOR_SD) ** 2 + np.zeros((1, w.size))
    for D, k, n in zip(counts.D, counts.k, counts.n, strict=True):
        lp, lq = _loglike(float(D), lo, hi)
        logw = logw + k * lp + (n - k) * lq
    weights = np.exp(logw - logw.max())
    return Posterior(D50, w, weights / weights.sum())


def expected_variance(post: Posterior, D: float, m: int) -> float:
    """E over the predictive outcome of the posterior variance of D50 after ``m`` more
    realizations at ``D``."""
    lo, hi = int(round(post.D50[0])), int(round(post.D50[-1]))
    lp, lq = _loglike(float(D), lo, hi)
    out = 0.0
    for y in range(m + 1):
        like = math.comb(m, y) * np.exp(y * lp + (m - y) * lq)
        joint = post.weights * like
        py = joint.sum()
        if py <= 0:
            continue
        marg = joint.sum(axis=1) / py
        mean = marg @ post.D50
        out += py * float(marg @ (post.D50 - mean) ** 2)
    return out


@dataclass(frozen=True)
class LineState:
    """What the design knows of a line: the posterior summary and whether it is done."""

    D50: float
    D50_low: float
    D50_high: float
    width: float
    bracketed: bool
    halfwidth: float


def line_state(post: Posterior, counts: Counts) -> LineState:
    s = post.summary()
    return LineState(**s, bracketed=counts.bracket()[0], halfwidth=post.halfwidth())


def next_points(
    post: Posterior,
    counts: Counts,
    runs_at: dict[float, int],
    m: int,
    max_runs: int,
    n_points: int = 2,
    D_range: tuple[float, float] | None = None,
) -> list[float]:
    """The lattice widths that get ``m`` more realizations next (best first; may be empty).

    ``runs_at`` maps every width of the line already run to its realizations so far (capped
    points, those at ``max_runs``, are not candidates); settled points are not candidates.
    ``D_range`` bounds the candidates (default: the grid of the posterior).
    """
    lo, hi = D_range if D_range is not None else (post.D50[0], post.D50[-1])
    lo = max(snap(lo), LATTICE)
    cands = np.arange(lo, hi + LATTICE / 2, LATTICE)
    settled = {float(d) for d, s in zip(counts.D, counts.settled(), strict=True) if s}
    bracketed, any_low = counts.bracket()
    if not bracketed and counts.D.size:
        p = counts.k / counts.n
        if not any_low:  # every measured point jams more often than not: go wider
            cands = cands[cands > counts.D[p >= 0.5].max()]
        elif not (p > 0.5).any():  # every point flows more often than not: go narrower
            cands = cands[cands < counts.D[p <= 0.5].min()]
        else:  # both sides measured, but not in order: between them
            cands = cands[(cands > counts.D[p < 0.5].min()) & (cands < counts.D[p > 0.5].max())]
    # only within a few widths of the plausible D50s is there anything to learn
    q_lo, q_hi = post.quantiles([0.0005, 0.9995])
    w_hi = float(np.interp(0.975, np.cumsum(post.weights.sum(axis=0)), post.w))
    near = (cands >= q_lo - 3 * w_hi - LATTICE) & (cands <= q_hi + 3 * w_hi + LATTICE)
    if near.any():
        cands = cands[near]
    scored = []
    for D in cands:
        D = float(round(D / LATTICE) * LATTICE)
        if D in settled or runs_at.get(D, 0) + m > max_runs:
            continue
        scored.append((expected_variance(post, D, m), D))
    scored.sort()
    return [D for _, D in scored[:n_points]]


def initial_points(prior_mean: float, n_points: int = 2) -> list[float]:
    """Round 0: ``n_points`` lattice widths at evenly spaced quantiles of the CA prior."""
    from scipy import stats as sps  # only here: a screen's transition rows need no scipy

    qs = (np.arange(n_points) + 0.5) / n_points
    Ds = sorted({snap(prior_mean + PRIOR_SD * float(sps.norm.ppf(q)) * 0.9) for q in qs})
    return Ds
