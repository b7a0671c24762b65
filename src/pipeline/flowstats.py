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

import hashlib
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special, stats

LEVEL = 0.95
_CELLS = 2_000_000  # largest candidate x value matrix a threshold scan builds at once
_KS_ROWS = 64  # candidate thresholds per block of the power-law KS scan


@dataclass(frozen=True)
class Estimate:
    """A parameter's value and its confidence interval [low, high]."""

    value: float
    low: float
    high: float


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
class PowerLawTail:
    """Exponent alpha of P(T >= t) = (t/t_min)^(1 - alpha), t >= t_min, and its interval.

    n: times given; n_tail: times >= t_min (with t_min chosen from the times, the one at t_min
    is conditioned on, not fitted); n_censored_tail: censored ones among them; t_min_scanned:
    t_min was chosen from the times (True) or given (False); ks: Kolmogorov-Smirnov distance
    of the tail's Kaplan-Meier curve to the fit; p_value: the goodness-of-fit p-value of that
    distance (:func:`power_law_tail`; NaN when not computed), from n_boot synthetic sets;
    interval: 'gamma' (exact, no censoring in the tail) or 'likelihood-ratio'; clogged: True
    when the whole interval is at alpha <= 2 (the mean arrest time diverges), False when it
    is above 2, None when it straddles 2.
    """

    value: float
    low: float
    high: float
    n: int
    n_tail: int
    n_censored_tail: int
    t_min: float
    t_min_scanned: bool
    ks: float
    p_value: float
    n_boot: int
    interval: str
    clogged: bool | None
    level: float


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


def _level(level) -> float:
    try:
        x = float(level)
    except (TypeError, ValueError):
        raise ValueError(f"level must be a number in (0, 1), got {level!r}") from None
    if not 0.0 < x < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    return x


def _array(name: str, x, *, positive: bool = False, nonnegative: bool = False) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if positive and np.any(a <= 0):
        raise ValueError(f"{name} must be positive, got a minimum of {a.min()!r}")
    if nonnegative and np.any(a < 0):
        raise ValueError(f"{name} must not be negative, got a minimum of {a.min()!r}")
    return a


def _same_length(**arrays) -> None:
    sizes = {k: v.size for k, v in arrays.items()}
    if len(set(sizes.values())) > 1:
        raise ValueError(f"lengths differ: {sizes}")


def _number(name: str, x, *, positive: bool = False) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{name} must be a {'positive ' if positive else ''}number, got {x!r}")
    return v


def _sizes(sizes) -> np.ndarray:
    s = _array("sizes", sizes)
    if np.any(s < 1) or np.any(s != np.floor(s)):
        raise ValueError("sizes must be positive integers (grains per avalanche)")
    return s


def _censored(censored, n: int) -> np.ndarray:
    if censored is None:
        return np.zeros(n, bool)
    c = np.asarray(censored)
    if c.ndim != 1 or c.size != n:
        raise ValueError(f"censored must be one flag per time: {c.size} flags for {n} times")
    if c.dtype != bool and not np.all((c == 0) | (c == 1)):
        raise ValueError("censored must hold booleans (True: the arrest was still unbroken)")
    return c.astype(bool)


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


def _kaplan_meier(t_sorted, c_sorted):
    """(u, S, S_before) of ascending times with right censoring: u the distinct times, S the
    product-limit survival just after each, prod over u_i <= u of (1 - d_i / n_i) (d_i
    uncensored times equal to u_i, n_i times >= u_i), S_before the value just before it
    (Kaplan & Meier, JASA 53, 457, 1958; the same curve as :func:`survival`)."""
    u, first = np.unique(t_sorted, return_index=True)
    at_risk = t_sorted.size - first
    events = np.bincount(np.searchsorted(u, t_sorted[~c_sorted]), minlength=u.size)
    S = np.cumprod(1.0 - events / at_risk)
    return u, S, np.concatenate(([1.0], S[:-1]))


def _power_ks(t_sorted, c_sorted, thresholds, r_eff):
    """Fits and KM-based KS distances of the power-law tails t >= thresholds[j].

    beta = alpha - 1 = r_eff / L, L = sum over tail times of ln(t/t_min). The tail's
    Kaplan-Meier curve is the whole one divided by S(t_min-) (the risk sets above t_min are
    the same); the sup of |S_KM - (t/t_min)^-beta| is reached just before or at a jump, where
    it is max(S_before - F, F - S) (S <= S_before).
    Returns (beta, L, m, r, D) per threshold: m tail times, r uncensored among them.
    """
    n = t_sorted.size
    u, S, S_before = _kaplan_meier(t_sorted, c_sorted)
    logt = np.log(t_sorted)
    suffix_log = np.concatenate((np.cumsum(logt[::-1])[::-1], [0.0]))
    suffix_events = np.concatenate((np.cumsum((~c_sorted)[::-1])[::-1], [0]))
    first = np.searchsorted(t_sorted, thresholds, side="left")
    m = n - first
    r = suffix_events[first]
    L = suffix_log[first] - m * np.log(thresholds)
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = r_eff(r) / L
    start = np.searchsorted(u, thresholds, side="left")
    norm = S_before[start]
    logu, logv = np.log(u), np.log(thresholds)
    D = np.empty(thresholds.size)
    cols = np.arange(u.size)
    for r0 in range(0, thresholds.size, _KS_ROWS):  # blocks of rows, from their first column
        sl = slice(r0, r0 + _KS_ROWS)
        c0 = int(start[sl].min())
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            F = logu[None, c0:] - logv[sl, None]
            F *= -beta[sl, None]
            np.exp(F, out=F)
            F *= norm[sl, None]
            d = S_before[None, c0:] - F
            F -= S[None, c0:]
            np.maximum(d, F, out=d)
            inside = cols[None, c0:] >= start[sl, None]
            D[sl] = d.max(axis=1, where=inside, initial=0.0) / norm[sl]
    return beta, L, m, r, D


def _power_scan(ts, cs, min_tail):
    """The Clauset et al. t_min of ascending times ``ts`` (censored ``cs``): among the distinct
    uncensored times leaving >= min_tail uncensored times at or above them, the one whose
    tail's KS distance to its fit (conditioned on the time at t_min: r - 1) is smallest.
    Returns (t_min, D there); ValueError when no candidate has a finite fit."""
    ev = ts[~cs]
    if ev.size < min_tail:
        raise ValueError(
            f"power_law_tail needs at least min_tail={min_tail} uncensored times to choose "
            f"t_min, got {ev.size}"
        )
    cand = np.unique(ev)
    r_all = ev.size - np.searchsorted(ev, cand, side="left")
    cand = cand[r_all >= min_tail]
    beta, L, m, r, D = _power_ks(ts, cs, cand, lambda r: r - 1)
    ok = (L > 0) & (r > 1)
    if not ok.any():
        raise ValueError("all tail times are equal: alpha is not finite")
    j = int(np.argmin(np.where(ok, D, np.inf)))
    return float(cand[j]), float(D[j])


def _reverse_km_draw(t_tail, c_tail, rng, size):
    """Censoring times (array of shape ``size``) drawn from the reverse Kaplan-Meier curve of
    the tail (its censored times are the events; inf with the mass it leaves beyond its last
    drop): the censoring law of Efron's bootstrap of censored data (JASA 76, 312, 1981)."""
    if not c_tail.any():
        return np.full(size, np.inf)
    u, G, _ = _kaplan_meier(t_tail, ~c_tail)
    i = np.searchsorted(-G, -rng.random(size), side="left")  # first u with G(u) <= U
    return np.where(i < u.size, u[np.minimum(i, u.size - 1)], np.inf)


def _power_draw(rng, size, t_min, beta, resolution, t_tail, c_tail):
    """Tail times of the fit (P(T >= t) = (t/t_min)^-beta, floored to the lattice of
    ``resolution`` above t_min when given), censored by :func:`_reverse_km_draw`: (times,
    censored)."""
    x = t_min * (1.0 - rng.random(size)) ** (-1.0 / beta)
    if resolution is not None:
        x = t_min + resolution * np.floor((x - t_min) / resolution)
    cens_at = _reverse_km_draw(t_tail, c_tail, rng, size)
    return np.minimum(x, cens_at), cens_at < x


def _power_ks_rows(x, c, t_min):
    """KS distances (and validity) of the fits at a given t_min of many sets of equal size at
    once, one per row of x (times >= t_min) and c (censored). Each row sorted by time, the
    uncensored first among equal times, the Kaplan-Meier curve is the running product of (1 -
    1/(m - i)) over its uncensored elements i: at the end of a group of equal times it is the
    curve after them, and inside it lies between the values before and after, so the sup over
    the elements is :func:`_power_ks`'s."""
    order = np.lexsort((c, x))
    x, c = np.take_along_axis(x, order, 1), np.take_along_axis(c, order, 1)
    m = x.shape[1]
    S = np.cumprod(np.where(c, 1.0, 1.0 - 1.0 / (m - np.arange(m))[None, :]), axis=1)
    S_before = np.concatenate((np.ones((x.shape[0], 1)), S[:, :-1]), axis=1)
    lx = np.log(x / t_min)
    r, L = (~c).sum(axis=1), lx.sum(axis=1)
    ok = (r >= 1) & (L > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        F = np.exp(-(r / L)[:, None] * lx)
    return np.maximum(S_before - F, F - S).max(axis=1), ok


def _gof_seed(ts, cs) -> np.random.SeedSequence:
    """A SeedSequence from the bytes of the sorted times and flags: the same data draw the
    same synthetic sets, and different data (the points of a study) independent ones."""
    digest = hashlib.sha256(ts.astype("<f8").tobytes() + cs.astype(np.uint8).tobytes()).digest()
    return np.random.SeedSequence(np.frombuffer(digest, dtype="<u4").tolist())


def _power_gof(ts, cs, t_min, beta, ks, scanned, min_tail, n_boot, seed, resolution):
    """(p, sets used): the share of synthetic data sets, drawn from the fit and refitted by the
    same procedure, whose KS distance is at least ``ks`` (:func:`power_law_tail`)."""
    rng = np.random.default_rng(_gof_seed(ts, cs) if seed is None else seed)
    tail = ts >= t_min
    n, m = ts.size, int(tail.sum())
    body_t, body_c = ts[~tail], cs[~tail]
    t_tail, c_tail = ts[tail], cs[tail]
    if not scanned:  # every set is the m tail times: all sets at once
        D, ok = [], []
        rows = max(1, _CELLS // m)
        for b0 in range(0, n_boot, rows):
            size = (min(rows, n_boot - b0), m)
            d, good = _power_ks_rows(
                *_power_draw(rng, size, t_min, beta, resolution, t_tail, c_tail), t_min
            )
            D.append(d)
            ok.append(good)
        D, ok = np.concatenate(D), np.concatenate(ok)
        used, hits = int(ok.sum()), int(np.sum(ok & (D >= ks)))
        return ((1 + hits) / (1 + used) if used else math.nan), used
    hits = used = 0
    for _ in range(n_boot):
        k = m
        if body_t.size:
            k = int(rng.binomial(n, m / n))
            while k < min_tail:  # the data's tail has >= min_tail times by the scan's rule
                k = int(rng.binomial(n, m / n))
        x, c = _power_draw(rng, k, t_min, beta, resolution, t_tail, c_tail)
        if body_t.size:
            pick = rng.integers(0, body_t.size, n - k)
            x, c = np.concatenate((body_t[pick], x)), np.concatenate((body_c[pick], c))
        order = np.argsort(x, kind="stable")
        try:
            d = _power_scan(x[order], c[order], min_tail)[1]
        except ValueError:  # no finite fit in this set: not counted
            continue
        used += 1
        hits += d >= ks
    return ((1 + hits) / (1 + used) if used else math.nan), used


GOF_BOOT = 300
"""Synthetic sets of :func:`power_law_tail`'s goodness-of-fit p-value: its standard error
sqrt(p (1 - p) / 300) is 0.017 at p = 0.1 and at most 0.029."""


def power_law_tail(
    times,
    censored=None,
    t_min=None,
    level=LEVEL,
    *,
    min_tail: int = 20,
    n_boot: int = GOF_BOOT,
    seed: int | None = None,
    resolution=None,
) -> PowerLawTail:
    """Maximum-likelihood exponent alpha of a continuous power-law tail of arrest times,
    P(T >= t) = (t/t_min)^(1 - alpha) for t >= t_min, with right censoring (Clauset, Shalizi &
    Newman, SIAM Rev. 51, 661, 2009, eq. 3.1; Zuriguel et al., Sci. Rep. 4, 7324, 2014), and
    the goodness-of-fit p-value that says whether the tail is a power law at all.

    Log-likelihood of the tail (beta = alpha - 1): an uncensored time adds ln(beta) - ln t_min
    - alpha ln(t/t_min), a censored one -beta ln(t/t_min); so l = r ln(beta) - beta L + const,
    with r uncensored tail times and L = sum of ln(t/t_min) over all tail times, and the MLE is
    beta = r/L. Interval: with no censored tail time, 2 beta L ~ chi2(2r) exactly
    ('gamma'); otherwise the likelihood-ratio (= profile) interval 2 [l(beta_hat) - l(beta)] <=
    chi2_1(level), whose ends x = beta/beta_hat solve x - 1 - ln x = chi2_1(level)/(2r), by
    Lambert's W ('likelihood-ratio'). Reliable for r >= 20.

    t_min None: the Clauset et al. choice among the uncensored times leaving >= ``min_tail``
    uncensored tail times, the one whose tail has the smallest KS distance between its
    Kaplan-Meier curve and its fit; the fit then conditions on the time at t_min (r - 1 in
    place of r, the exact correction for an order statistic). The interval is conditional on
    t_min and does not count the scan's choice: for pure power laws (n 100-300, with and
    without censoring) its measured coverage at level 0.95 is 0.90-0.93 with t_min chosen,
    0.93-0.97 with t_min given; a bootstrap over the whole procedure (Clauset et al. sec. 3.5)
    is the remedy where that matters.

    p_value (Clauset et al. sec. 4.1): the tail's KS distance D against those of ``n_boot``
    synthetic data sets drawn from the fit and fitted by the same procedure, p = (1 + #{D_sim
    >= D}) / (1 + n_boot) (Davison & Hinkley, Bootstrap Methods, 1997, eq. 4.11); its own
    standard error is sqrt(p (1 - p) / n_boot) (0.017 at p = 0.1 with the default 300 sets).
    With t_min given, a set is n_tail times from the power law above t_min, fitted at the same
    t_min. With t_min scanned, a set has the data's n times, k of them from the power law
    above t_min and n - k resampled from the times below it (with their censoring flags), k
    binomial(n, n_tail/n) drawn again while below ``min_tail`` (the data's tail has at least
    that many by the scan's rule; a set with fewer would be forced to put t_min in the
    resampled body and count as a misfit), and t_min is scanned again. A synthetic tail time T
    is censored at a time C drawn from the reverse Kaplan-Meier curve of the data's tail (its
    censoring law, C independent of T: Efron, JASA 76, 312, 1981) and observed as min(T, C).
    p below 0.1 rules the power law out (Clauset et al.): alpha then describes no tail. A
    large p only says the tail cannot be told from a power law: with a few tens of tail
    times, and the scan free to pick the last ``min_tail`` of them, an exponential or
    lognormal tail often passes. ``n_boot`` 0 skips the test (NaN). Seeded by ``seed``
    (numpy's SeedSequence), by default one derived from the times and flags themselves: the
    same data give the same p, the points of a study independent Monte Carlo errors.

    ``resolution``: the times are whole multiples of it (e.g. the CA's step); the synthetic
    tail times are then floored to the same lattice above t_min, so that their KS distances
    carry the rounding the data's do (a continuous law against times on a lattice h is off by
    about (alpha - 1) h / t_min at t_min, which alone rejects a true power law at large n).
    Times > 0 and resolution in model time.
    """
    level = _level(level)
    t = _array("times", times, positive=True)
    c = _censored(censored, t.size)
    if int(min_tail) != min_tail or min_tail < 2:
        raise ValueError(f"min_tail must be an integer >= 2, got {min_tail!r}")
    if int(n_boot) != n_boot or n_boot < 0:
        raise ValueError(f"n_boot must be a non-negative integer, got {n_boot!r}")
    if resolution is not None:
        resolution = _number("resolution", resolution, positive=True)
        q = t / resolution
        if np.any(np.abs(q - np.round(q)) > 1e-6 * np.maximum(q, 1.0)):
            raise ValueError(f"times must be whole multiples of resolution={resolution!r}")
    order = np.argsort(t, kind="stable")
    ts, cs = t[order], c[order]
    scanned = t_min is None
    if scanned:
        v, ks = _power_scan(ts, cs, int(min_tail))
        r_eff = int(np.sum(~cs[ts >= v])) - 1
    else:
        v = _number("t_min", t_min, positive=True)
        if v > ts[-1]:
            raise ValueError(f"no time at or above t_min={t_min!r} (the largest is {ts[-1]!r})")
        _, _, _, r, D = _power_ks(ts, cs, np.array([v]), lambda r: r)
        ks, r_eff = float(D[0]), int(r[0])
        if r_eff < 1:
            raise ValueError(f"no uncensored time at or above t_min={t_min!r}")
    tail = ts >= v
    L = float(np.sum(np.log(ts[tail] / v)))
    if L <= 0 or r_eff < 1:
        raise ValueError("all tail times equal t_min: alpha is not finite")
    b = r_eff / L
    n_cens = int(np.sum(cs[tail]))
    if n_cens == 0:
        a = (1.0 - level) / 2.0
        lo = stats.chi2.ppf(a, 2 * r_eff) / (2 * L)
        hi = stats.chi2.ppf(1.0 - a, 2 * r_eff) / (2 * L)
        kind = "gamma"
    else:
        h = stats.chi2.ppf(level, 1) / (2 * r_eff)
        z = -math.exp(-(1.0 + h))
        lo = b * -special.lambertw(z, 0).real
        hi = b * -special.lambertw(z, -1).real
        kind = "likelihood-ratio"
    alpha, low, high = 1.0 + b, 1.0 + float(lo), 1.0 + float(hi)
    clogged = True if high <= 2.0 else False if low > 2.0 else None
    p_value, used = math.nan, 0
    if n_boot:
        p_value, used = _power_gof(
            ts, cs, v, b, ks, scanned, int(min_tail), int(n_boot), seed, resolution
        )
    return PowerLawTail(
        value=alpha,
        low=low,
        high=high,
        n=int(t.size),
        n_tail=int(tail.sum()),
        n_censored_tail=n_cens,
        t_min=v,
        t_min_scanned=scanned,
        ks=ks,
        p_value=p_value,
        n_boot=used,
        interval=kind,
        clogged=clogged,
        level=level,
    )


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
