"""The arrest-time tail exponent alpha of P(T >= t) ~ t^(1 - alpha), with right censoring,
its interval and its goodness of fit (:func:`power_law_tail`; Clauset, Shalizi & Newman, SIAM
Review 51, 661, 2009). Importable from :mod:`clog.pipeline.flowstats` too."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from clog.pipeline.estimates import _CELLS, _KS_ROWS, LEVEL, _array, _censored, _level, _number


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
