"""Estimators of intermittent silo flow, each with a confidence interval (default level 0.95).

The inputs come from :func:`clog.flow.segment` (avalanche sizes; arrest times, the last one
possibly right-censored) and from a run's exit times (steps x dt, in model time: tau for the
DEM, sweeps for the CA):

- :func:`mean_size`: <s> of geometric avalanche sizes (exact inverse-sampling interval);
- :func:`exponential_tail`: the decay size s_c of P(S >= s) ~ exp(-(s - s_min)/s_c);
- :func:`survival`: the Kaplan-Meier survival function of arrest times with its band;
- :func:`power_law_tail`: the exponent alpha of P(T >= t) ~ t^(1 - alpha), with censoring;
- :func:`flow_rate`: the flow rate W of the flowing part of a run (batch means);
- :func:`beverloo_fit`: W = C (D - k)^b, free b and b = 3/2;
- :func:`mean_size_vs_D2`: ln <s> = a + c D^2.

A single-parameter estimator returns ``value, low, high, n`` and its own extras; a fit returns
one :class:`Estimate` per parameter.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from clog.pipeline.estimates import (  # noqa: F401 (shared with the power-law tail)
    _CELLS,
    LEVEL,
    Estimate,
    _array,
    _censored,
    _level,
    _number,
    _same_length,
)
from clog.pipeline.powerlaw import (  # noqa: F401 (the tail exponent is one of these estimators)
    GOF_BOOT,
    PowerLawTail,
    _kaplan_meier,
    power_law_tail,
)


@dataclass(frozen=True)
class MeanSize:
    """Mean avalanche size <s> (grains) and its interval; n sizes. ``dispersion``: sample
    variance / (m (m - 1)), the variance of a geometric law of mean m (about 1 when the sizes
    are geometric; well above 1 means the exact geometric interval is too narrow)."""

    value: float
    low: float
    high: float
    n: int
    level: float
    dispersion: float


@dataclass(frozen=True)
class ExponentialTail:
    """Decay size s_c (grains) of P(S >= s) = exp(-(s - s_min)/s_c), s >= s_min, and its
    interval. n: sizes given; n_tail: sizes >= s_min; ks: Kolmogorov-Smirnov distance of the
    tail to the fit; p_value: its parametric-bootstrap p-value (NaN when not computed)."""

    value: float
    low: float
    high: float
    n: int
    n_tail: int
    s_min: int
    ks: float
    p_value: float
    level: float


@dataclass(frozen=True)
class Survival:
    """Kaplan-Meier survival S(t) just after each distinct observed time t (ascending), with
    its pointwise band [low, high]; at_risk and events: the times >= t and the uncensored
    times equal to t. n: times; n_censored: censored ones; method: the band's formula."""

    t: np.ndarray
    S: np.ndarray
    low: np.ndarray
    high: np.ndarray
    at_risk: np.ndarray
    events: np.ndarray
    n: int
    n_censored: int
    level: float
    method: str

    def at(self, t):
        """(S, low, high) of the step functions at the times ``t`` (1 before the first)."""
        x = np.asarray(t, dtype=float)
        i = np.searchsorted(self.t, x, side="right") - 1
        pick = [np.where(i >= 0, a[np.maximum(i, 0)], 1.0) for a in (self.S, self.low, self.high)]
        return tuple(float(a) for a in pick) if x.ndim == 0 else tuple(pick)


@dataclass(frozen=True)
class FlowRate:
    """Flow rate W (grains per unit time) of the flowing part of a run and its interval.

    n: exits counted (intervals between exits at most ``gap`` after ``skip``); flowing_time:
    their total duration; n_arrests: intervals longer than ``gap`` dropped; blocks: batches
    of the batch-means interval; skip: the time ignored after opening; se: the batch-means
    standard error of W (one sigma, ``blocks`` - 1 degrees of freedom).
    """

    value: float
    low: float
    high: float
    se: float
    n: int
    flowing_time: float
    n_arrests: int
    blocks: int
    skip: float
    level: float


@dataclass(frozen=True)
class BeverlooFit:
    """One fit of W = C (D - k)^b: n points, dof = n - free parameters, chi2_red = weighted
    residual sum of squares / dof (the residual variance when no errors are given)."""

    C: Estimate
    k: Estimate
    b: Estimate
    n: int
    dof: int
    chi2_red: float
    level: float


@dataclass(frozen=True)
class Beverloo:
    """The Beverloo fit with b free and with b = 3/2 (2D)."""

    free: BeverlooFit
    b32: BeverlooFit


@dataclass(frozen=True)
class SizeGrowth:
    """Fit ln <s> = a + c D^2: n points, dof = n - 2, chi2_red as :class:`BeverlooFit`."""

    c: Estimate
    a: Estimate
    n: int
    dof: int
    chi2_red: float
    level: float


def _sizes(sizes) -> np.ndarray:
    s = _array("sizes", sizes)
    if np.any(s < 1) or np.any(s != np.floor(s)):
        raise ValueError("sizes must be positive integers (grains per avalanche)")
    return s


def _geometric_p(k: int, trials: float, level: float) -> tuple[float, float]:
    """Exact interval for the success probability p of a geometric law from k >= 1 draws
    that took ``trials`` Bernoulli trials in all: T ~ negative binomial, P(T <= t) =
    I_p(k, t - k + 1), inverted at (1 - level)/2 on each side (the Clopper-Pearson
    construction for inverse sampling; Casella & Berger, Statistical Inference, 2nd ed., 2002,
    sec. 9.2.3)."""
    a = (1.0 - level) / 2.0
    p_low = float(stats.beta.ppf(a, k, trials - k + 1))
    p_high = 1.0 if trials <= k else float(stats.beta.ppf(1.0 - a, k, trials - k))
    return p_low, p_high


def mean_size(sizes, level=LEVEL) -> MeanSize:
    """Mean avalanche size <s> = sum(s)/n with the exact interval of a geometric law.

    Sizes S >= 1 with P(S = s) = p (1 - p)^(s - 1) (the discrete exponential of silo
    avalanches: Janda et al., EPL 84, 44002, 2008) have <s> = 1/p and sum(S) negative
    binomial, so the interval is exact (slightly conservative by discreteness) for any n >= 1
    and any mean: [1/p_high, 1/p_low] from :func:`_geometric_p`. For large <s> it becomes the
    chi-square interval of an exponential mean, 2 n <s> / chi2_{2n}. ``dispersion`` flags
    sizes far from geometric. Sizes in grains; the result in grains.
    """
    level = _level(level)
    s = _sizes(sizes)
    n = s.size
    total = float(s.sum())
    p_low, p_high = _geometric_p(n, total, level)
    m = total / n
    disp = float(s.var(ddof=1) / (m * (m - 1))) if n > 1 and m > 1 else math.nan
    return MeanSize(m, 1.0 / p_high, 1.0 / p_low, n, level, disp)


def _geometric_ks(x, counts, starts, thresholds, k_eff):
    """Fits and KS distances of the geometric tails x >= thresholds[j] (x: the distinct sizes,
    ascending, with their ``counts``; starts[j]: index of the first distinct size in tail j).

    Tail excess X = S - v (v the threshold) with P(X >= j) = q^j; q = E/(E + k_eff), E the
    summed excess (the geometric MLE when k_eff is the tail count). The KS distance of a
    discrete law is sup over integers |F_n - F|: it is reached at an observed size u or just
    before the next one, where F(s) = 1 - q^(s - v + 1). Returns (q, E, k, D) per threshold.
    """
    n = counts.sum()
    before = np.concatenate(([0], np.cumsum(counts)))
    total = np.concatenate((np.cumsum((x * counts)[::-1])[::-1], [0.0]))
    k = n - before[starts]
    E = total[starts] - k * thresholds
    q = np.divide(E, E + k_eff(k), out=np.zeros_like(E), where=E > 0)
    D = np.empty(thresholds.size)
    nxt = np.append(x[1:], np.inf)
    rows = max(1, _CELLS // x.size)
    for r0 in range(0, thresholds.size, rows):
        sl = slice(r0, r0 + rows)
        v = thresholds[sl, None]
        qq = q[sl, None]
        inside = np.arange(x.size)[None, :] >= starts[sl, None]
        Fn = (before[None, 1:] - before[starts[sl], None]) / k[sl, None]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            F_at = 1.0 - qq ** (x[None, :] - v + 1)
            F_next = np.where(np.isfinite(nxt)[None, :], 1.0 - qq ** (nxt[None, :] - v), 1.0)
        d = np.maximum(np.abs(Fn - F_at), np.abs(Fn - F_next))
        D[sl] = np.where(inside, d, 0.0).max(axis=1)
    return q, E, k, D


def _geometric_tail(s_sorted, s_min, min_tail):
    """(s_min, q, E, k_eff, D) of the tail fit. s_min a number: the tail s >= s_min, k_eff the
    tail count. 'min': the smallest size; 'ks': the distinct size leaving >= min_tail sizes
    (the smallest always a candidate) whose tail has the smallest KS distance; in both, the
    fit conditions on the size that sets s_min (k_eff = tail count - 1)."""
    x, counts = np.unique(s_sorted, return_counts=True)
    if isinstance(s_min, str):
        before = np.concatenate(([0], np.cumsum(counts)))[:-1]
        starts = np.flatnonzero(s_sorted.size - before >= min_tail) if s_min == "ks" else []
        starts = np.union1d([0], starts).astype(np.int64)
        q, E, k, D = _geometric_ks(x, counts, starts, x[starts], lambda k: k - 1)
        j = int(np.argmin(D))
        return float(x[starts[j]]), float(q[j]), float(E[j]), int(k[j]) - 1, float(D[j])
    starts = np.array([np.searchsorted(x, s_min)])
    q, E, k, D = _geometric_ks(x, counts, starts, np.array([float(s_min)]), lambda k: k)
    return float(s_min), float(q[0]), float(E[0]), int(k[0]), float(D[0])


def exponential_tail(
    sizes, s_min=None, level=LEVEL, *, min_tail: int = 10, n_boot: int = 100, seed: int = 0
) -> ExponentialTail:
    """Discrete-exponential (geometric) fit of the size tail, P(S >= s) = q^(s - s_min) for
    integers s >= s_min, q = exp(-1/s_c) (Janda et al., EPL 84, 44002, 2008; Thomas & Durian,
    PRL 114, 178001, 2015).

    MLE: with E = sum(s - s_min) over the k tail sizes, q = E/(E + k), s_c = 1/ln(1 + k/E);
    interval: the exact geometric one of (s - s_min + 1) (:func:`_geometric_p`) mapped by
    s_c = -1/ln(1 - p). s_min: an integer (the tail s >= s_min, all k sizes in the fit); None
    (default): the smallest size; 'ks': the Clauset, Shalizi & Newman (SIAM Rev. 51, 661, 2009)
    choice, the distinct size whose tail (at least ``min_tail`` sizes; the smallest size always
    a candidate) has the smallest KS distance to its fit. When s_min is taken from the sizes,
    the fit conditions on the size at s_min (k - 1 in place of k: exact for a continuous law
    by Renyi's representation of exponential order statistics); the interval is exact for
    None and does not count the 'ks' selection (coverage about 0.92 at level 0.95 for pure
    geometric sizes, n = 100). p_value: semi-parametric bootstrap of Clauset et al. sec. 4.1
    (``n_boot`` synthetic sets, the head resampled, the tail drawn from the fit, s_min chosen
    again by the same rule), (1 + #{D_sim >= D}) / (1 + n_boot); ``n_boot`` 0 skips it (NaN).
    Seeded by ``seed`` through numpy's SeedSequence. Sizes and s_c in grains.
    """
    level = _level(level)
    s = np.sort(_sizes(sizes))
    if int(min_tail) != min_tail or min_tail < 2:
        raise ValueError(f"min_tail must be an integer >= 2, got {min_tail!r}")
    if int(n_boot) != n_boot or n_boot < 0:
        raise ValueError(f"n_boot must be a non-negative integer, got {n_boot!r}")
    if s_min is None or isinstance(s_min, str):
        if s_min not in (None, "ks"):
            raise ValueError(f"s_min must be None, 'ks' or an integer, got {s_min!r}")
        if s.size < 2:
            raise ValueError("exponential_tail needs at least 2 sizes when it chooses s_min")
        s_min = s_min or "min"
    else:
        s_min = _number("s_min", s_min)
        if s_min != math.floor(s_min) or not 1 <= s_min <= s[-1]:
            raise ValueError(f"s_min must be an integer in [1, max(sizes)], got {s_min!r}")
    v, q, E, k_eff, D = _geometric_tail(s, s_min, min_tail)
    p_low, p_high = _geometric_p(k_eff, E + k_eff, level)
    n_tail = int(np.sum(s >= v))
    p_value = math.nan
    if n_boot:
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        head = s[s < v]
        hits = 0
        for _ in range(int(n_boot)):
            m = n_tail
            if head.size and isinstance(s_min, str):
                m = max(int(rng.binomial(s.size, n_tail / s.size)), 2)
            sim = np.concatenate((rng.choice(head, s.size - m), v + rng.geometric(1 - q, m) - 1))
            hits += _geometric_tail(np.sort(sim), s_min, min_tail)[4] >= D
        p_value = (1 + hits) / (1 + int(n_boot))
    return ExponentialTail(
        _decay_size(1.0 - q),
        _decay_size(p_high),
        _decay_size(p_low),
        int(s.size),
        n_tail,
        int(v),
        D,
        p_value,
        level,
    )


def _decay_size(p: float) -> float:
    """s_c = -1/ln(1 - p) of a geometric tail with P(X >= j) = (1 - p)^j (0 when p = 1)."""
    return 0.0 if p >= 1.0 else float(-1.0 / math.log1p(-p))


def survival(times, censored=None, level=LEVEL, *, method: str = "log-log") -> Survival:
    """Kaplan-Meier survival function S(t) = prod over t_i <= t of (n_i - d_i)/n_i of arrest
    times with right censoring (Kaplan & Meier, JASA 53, 457, 1958), by ``scipy.stats.ecdf``
    (scipy >= 1.11); a censored time counts as at risk at its own time.

    Band: pointwise at ``level`` from Greenwood's variance, on the log(-log S) scale
    (``method`` 'log-log', the default: stays in [0, 1] and covers well at small n; Kalbfleisch
    & Prentice, The Statistical Analysis of Failure Time Data, 2nd ed., 2002, sec. 4.3) or
    linear ('linear', clipped to [0, 1]). Before the first uncensored time the band is [1, 1];
    where S = 0 (the last time is uncensored) the upper end is undefined: NaN. Times >= 0, in
    model time.
    """
    level = _level(level)
    if method not in ("log-log", "linear"):
        raise ValueError(f"method must be 'log-log' or 'linear', got {method!r}")
    t = _array("times", times, nonnegative=True)
    c = _censored(censored, t.size)
    res = stats.ecdf(stats.CensoredData(uncensored=t[~c], right=t[c]))
    sf = res.sf
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message="The confidence interval is undefined", category=RuntimeWarning
        )
        ci = sf.confidence_interval(confidence_level=level, method=method)
    S = np.asarray(sf.probabilities, dtype=float)
    low = np.asarray(ci.low.probabilities, dtype=float).copy()
    high = np.asarray(ci.high.probabilities, dtype=float).copy()
    u = np.asarray(sf.quantiles, dtype=float)
    at_risk = t.size - np.searchsorted(np.sort(t), u, side="left")
    events = np.bincount(np.searchsorted(u, t[~c]), minlength=u.size)
    untouched = S == 1.0
    low[untouched], high[untouched] = 1.0, 1.0
    low[S == 0.0] = 0.0
    high[S == 0.0] = math.nan
    return Survival(u, S, low, high, at_risk, events, int(t.size), int(c.sum()), level, method)


def flow_rate(exit_times, end_time, gap, skip=None, level=LEVEL, *, blocks: int = 10) -> FlowRate:
    """Flow rate W = N / T (grains per unit time) of the flowing part of a constant-head run.

    The first ``skip`` of the run is ignored (default: its first 10 %, the discharge's start
    from the settled pile); of the exits after it, the N intervals between consecutive exits
    of at most ``gap`` are the flow, of total duration T, and the longer ones (arrests) are
    dropped with the partial intervals at both ends. Interval: batch means (Schmeiser, Oper.
    Res. 30, 556, 1982), since consecutive exits are correlated: the flowing time is cut into
    ``blocks`` equal spans of T/blocks, W_b = (exits in span b)/(T/blocks), whose mean is W,
    se = sd(W_b)/sqrt(blocks) and W +- t_{blocks-1} se, its lower end cut at 0 (a rate is not
    negative; only exits bunched into a few blocks reach it). Needs at least 5 exits per
    block. Times, gap and skip in model time (steps x dt).
    """
    level = _level(level)
    t = _array("exit_times", exit_times, nonnegative=True)
    end = _number("end_time", end_time, positive=True)
    g = _number("gap", gap, positive=True)
    if np.any(np.diff(t) < 0) or t[-1] > end:
        raise ValueError("exit_times must be sorted and at most end_time")
    if int(blocks) != blocks or blocks < 2:
        raise ValueError(f"blocks must be an integer >= 2, got {blocks!r}")
    blocks = int(blocks)
    sk = 0.1 * end if skip is None else _number("skip", skip)
    if not 0 <= sk < end:
        raise ValueError(f"skip must be in [0, end_time), got {skip!r}")
    dt = np.diff(t[t >= sk])
    flowing = dt <= g
    steps = dt[flowing]
    n = int(steps.size)
    T = float(steps.sum())
    if n < 5 * blocks or T <= 0:
        raise ValueError(
            f"flow_rate needs at least {5 * blocks} exits in flowing time for {blocks} blocks, "
            f"got {n}"
        )
    span = T / blocks
    which = np.minimum((np.cumsum(steps) / span).astype(np.int64), blocks - 1)
    Wb = np.bincount(which, minlength=blocks) / span
    se = float(Wb.std(ddof=1) / math.sqrt(blocks))
    half = stats.t.ppf((1.0 + level) / 2.0, blocks - 1) * se
    W = n / T
    return FlowRate(
        W, max(W - half, 0.0), W + half, se, n, T, int((~flowing).sum()), blocks, sk, level
    )


def _beverloo(D, C, k, b):
    return C * np.clip(D - k, 1e-300, None) ** b


def _fit(f, x, y, sigma, p0, lower, upper, level):
    """curve_fit with bounds; returns (params, lows, highs, dof, chi2_red). Intervals:
    p +- q se from the covariance; q from Student's t with dof degrees when the scale is
    estimated, the normal when ``sigma`` holds absolute errors. A singular covariance gives
    infinite intervals."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optimize.OptimizeWarning)
        p, cov = optimize.curve_fit(
            f,
            x,
            y,
            p0=p0,
            sigma=sigma,
            absolute_sigma=sigma is not None,
            bounds=(lower, upper),
            maxfev=20_000,
        )
    dof = x.size - p.size
    w = 1.0 if sigma is None else sigma
    chi2_red = float(np.sum(((y - f(x, *p)) / w) ** 2) / dof)
    if sigma is None:
        q = stats.t.ppf((1.0 + level) / 2.0, dof)
    else:
        q = stats.norm.ppf((1.0 + level) / 2.0)
    se = np.sqrt(np.diag(cov)) if np.all(np.isfinite(cov)) else np.full(p.size, math.inf)
    return p.tolist(), (p - q * se).tolist(), (p + q * se).tolist(), dof, chi2_red


def beverloo_fit(D, W, W_err=None, k=None, level=LEVEL) -> Beverloo:
    """Fit the 2D Beverloo law W = C (D - k)^b (Beverloo, Leniger & van de Velde, Chem. Eng.
    Sci. 15, 260, 1961; b = 3/2 in 2D: Janda, Zuriguel & Maza, PRL 108, 248001, 2012) by
    weighted nonlinear least squares (``scipy.optimize.curve_fit``; W_err the absolute errors
    of W, absolute_sigma), once with b free and once with b = 3/2.

    k None: fitted, bounded below min(D) so that D - k > 0; a number: held there (its
    interval is [k, k]). Each interval: value +- q se from the covariance, q Student's t with
    n - (free parameters) degrees when W_err is None (scale from the residuals), the normal
    quantile when W_err is given (known errors). D in grain diameters, W in grains per unit
    time; C in W's units per d^b.
    """
    level = _level(level)
    x = _array("D", D, positive=True)
    y = _array("W", W, positive=True)
    _same_length(D=x, W=y)
    sig = None
    if W_err is not None:
        sig = _array("W_err", W_err, positive=True)
        _same_length(D=x, W_err=sig)
    span = float(x.max() - x.min())
    top = float(x.min()) - 1e-9 * max(1.0, span)
    if k is not None:
        k = _number("k", k)
        if k >= x.min():
            raise ValueError(f"k must be below min(D)={x.min()!r} so that D - k > 0, got {k!r}")
    n_free = 3 if k is None else 2
    if x.size <= n_free or np.unique(x).size < n_free:
        raise ValueError(
            f"beverloo_fit needs more than {n_free} points at {n_free} distinct D, got {x.size}"
        )
    # start: the b = 3/2 line W^(2/3) = C^(2/3) (D - k)
    slope, icpt = np.polyfit(x, y ** (2 / 3), 1)
    C0 = slope**1.5 if slope > 0 else float(np.mean(y) / np.mean(x) ** 1.5)
    k0 = -icpt / slope if slope > 0 else 0.0
    k0 = min(k0, float(x.min()) - 0.1 * max(span, 1.0)) if k is None else k
    free = _beverloo_one(x, y, sig, k, None, (C0, k0, top), level)
    return Beverloo(free, _beverloo_one(x, y, sig, k, 1.5, (C0, k0, top), level))


def _beverloo_one(x, y, sig, k, b, start, level) -> BeverlooFit:
    """One fit of W = C (D - k)^b with k and b each free (None) or held at the given value."""
    C0, k0, top = start

    def model(d, C, *free):
        rest = iter(free)
        return _beverloo(d, C, next(rest) if k is None else k, next(rest) if b is None else b)

    p0, lower, upper = [C0], [0.0], [np.inf]
    if k is None:
        p0, lower, upper = p0 + [k0], lower + [-np.inf], upper + [top]
    if b is None:
        p0, lower, upper = p0 + [1.5], lower + [0.05], upper + [10.0]
    p, lo, hi, dof, chi = _fit(model, x, y, sig, p0, lower, upper, level)
    est = iter([Estimate(*v) for v in zip(p, lo, hi, strict=True)])
    C = next(est)
    K = next(est) if k is None else Estimate(k, k, k)
    B = next(est) if b is None else Estimate(b, b, b)
    return BeverlooFit(C, K, B, int(x.size), dof, chi, level)


def mean_size_vs_D2(
    D, mean_sizes, lows, highs, level=LEVEL, *, interval_level: float = LEVEL
) -> SizeGrowth:
    """Weighted least-squares fit of ln <s> = a + c D^2 (Thomas & Durian, PRL 114, 178001,
    2015: in 2D the mean avalanche size grows as exp(c D^2)).

    Each point's error on the log scale is sigma_i = (ln high_i - ln low_i) / (2 z), z the
    normal quantile of ``interval_level`` (the level of the given intervals, e.g. from
    :func:`mean_size`); the fit weighs by 1/sigma_i^2 with these as absolute errors, so the
    intervals are value +- z_level se from (X^T W X)^-1 (Gauss-Markov); a chi2_red well above
    1 means scatter beyond the errors, and intervals too narrow. D in grain diameters; c in
    1/d^2.
    """
    level = _level(level)
    in_level = _level(interval_level)
    x = _array("D", D, positive=True)
    m = _array("mean_sizes", mean_sizes, positive=True)
    lo = _array("lows", lows, positive=True)
    hi = _array("highs", highs, positive=True)
    _same_length(D=x, mean_sizes=m, lows=lo, highs=hi)
    if np.any(lo > m) or np.any(hi < m) or np.any(hi <= lo):
        raise ValueError(
            "each interval must hold its mean: lows <= mean_sizes <= highs, low < high"
        )
    if x.size < 3 or np.unique(x).size < 2:
        raise ValueError(f"mean_size_vs_D2 needs at least 3 points at 2 distinct D, got {x.size}")
    sigma = (np.log(hi) - np.log(lo)) / (2.0 * stats.norm.ppf((1.0 + in_level) / 2.0))
    X = np.column_stack((np.ones_like(x), x**2)) / sigma[:, None]
    y = np.log(m) / sigma
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    cov = np.linalg.inv(X.T @ X)
    dof = x.size - 2
    chi2_red = float(np.sum((y - X @ coef) ** 2) / dof)
    q = stats.norm.ppf((1.0 + level) / 2.0) * np.sqrt(np.diag(cov))
    a, c = coef
    return SizeGrowth(
        Estimate(float(c), float(c - q[1]), float(c + q[1])),
        Estimate(float(a), float(a - q[0]), float(a + q[0])),
        int(x.size),
        dof,
        chi2_red,
        level,
    )
