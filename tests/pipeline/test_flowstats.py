"""clog.pipeline.flowstats: the intervals cover known parameters of synthetic data at about their
level, the Kaplan-Meier curve matches a product-limit loop, the censored power-law MLE matches a
numerical maximum of its log-likelihood, and bad input is refused."""

import math

import numpy as np
import pytest
from scipy import optimize, signal, stats

from clog.pipeline.flowstats import (
    beverloo_fit,
    exponential_tail,
    flow_rate,
    mean_size,
    mean_size_vs_D2,
    power_law_tail,
    survival,
)

TRIALS = 200


def streams(tag: int, n: int = TRIALS):
    return [np.random.default_rng(s) for s in np.random.SeedSequence([14, tag]).spawn(n)]


def coverage(truth, results, attr=None):
    got = [getattr(r, attr) if attr else r for r in results]
    return float(np.mean([g.low <= truth <= g.high for g in got]))


def pareto(rng, n, alpha, t0=1.0):
    """n times with P(T >= t) = (t/t0)^(1 - alpha), t >= t0."""
    return t0 * (1.0 - rng.random(n)) ** (-1.0 / (alpha - 1.0))


def censor(rng, t, mean):
    """Right-censor t at independent exponential times of the given mean."""
    c = rng.exponential(mean, t.size)
    return np.minimum(t, c), c < t


# mean size ---------------------------------------------------------------------------------


@pytest.mark.parametrize("mean", [2, 30, 1000])
@pytest.mark.parametrize("n", [10, 1000])
def test_mean_size_covers_the_mean_of_geometric_sizes(mean, n):
    res = [mean_size(rng.geometric(1 / mean, n)) for rng in streams(1000 * mean + n)]
    cov = coverage(mean, res)
    print(f"mean_size mean={mean} n={n}: coverage {cov:.3f}")
    assert 0.90 <= cov <= 0.99


def test_mean_size_interval_shrinks_as_one_over_root_n():
    width = {}
    for n in (10, 1000):
        res = [mean_size(rng.geometric(1 / 50, n)) for rng in streams(n, 50)]
        width[n] = np.mean([(r.high - r.low) / r.value for r in res])
    assert width[1000] / width[10] == pytest.approx(0.1, rel=0.25)


def test_mean_size_flags_sizes_that_are_not_geometric():
    rng = np.random.default_rng(2)
    geometric = mean_size(rng.geometric(1 / 20, 2000))
    mixture = mean_size(np.concatenate([rng.geometric(1 / 2, 1000), rng.geometric(1 / 60, 1000)]))
    assert geometric.dispersion == pytest.approx(1.0, abs=0.15)
    assert mixture.dispersion > 1.5


# exponential tail --------------------------------------------------------------------------


@pytest.mark.parametrize("mean", [2, 200])
def test_exponential_tail_covers_the_decay_size(mean):
    s_c = -1.0 / math.log(1.0 - 1.0 / mean)  # P(S >= s) = (1 - p)^(s - 1)
    res = [exponential_tail(rng.geometric(1 / mean, 60), n_boot=0) for rng in streams(mean)]
    cov = coverage(s_c, res)
    print(f"exponential_tail mean={mean} n=60: coverage {cov:.3f}")
    assert 0.90 <= cov <= 0.99


def test_exponential_tail_at_a_given_s_min_fits_the_sizes_above_it():
    rng = np.random.default_rng(3)
    s = rng.geometric(1 / 40, 500)
    r = exponential_tail(s, s_min=25, n_boot=0)
    tail = s[s >= 25]
    E = float(np.sum(tail - 25))
    assert r.n_tail == tail.size
    assert r.value == pytest.approx(1.0 / math.log1p(tail.size / E), rel=1e-12)


def test_exponential_tail_ks_finds_the_exponential_part_of_a_mixture():
    rng = np.random.default_rng(4)
    q_tail = 1 - 1 / 80
    s = np.concatenate([rng.geometric(1 / 3, 300), rng.geometric(1 - q_tail, 300)])
    whole = exponential_tail(s, n_boot=100)
    tail = exponential_tail(s, s_min="ks", n_boot=100)
    assert whole.p_value < 0.05
    assert tail.s_min > 5
    assert tail.low <= -1 / math.log(q_tail) <= tail.high
    assert tail.p_value > 0.05


def test_exponential_tail_p_value_is_not_small_for_geometric_sizes():
    p = [exponential_tail(rng.geometric(1 / 10, 50), n_boot=40).p_value for rng in streams(5, 60)]
    assert np.mean(np.array(p) < 0.1) <= 0.2


def test_exponential_tail_p_value_is_reproducible_from_its_seed():
    s = np.random.default_rng(6).geometric(1 / 10, 80)
    assert exponential_tail(s, seed=9) == exponential_tail(s, seed=9)


# Kaplan-Meier ------------------------------------------------------------------------------


def naive_km(times, censored):
    """Product-limit loop: at each distinct time u, S *= (n - d)/n, n the times >= u, d the
    uncensored ones equal to u."""
    S, rows = 1.0, []
    for u in sorted(set(times)):
        n = sum(1 for t in times if t >= u)
        d = sum(1 for t, c in zip(times, censored, strict=True) if t == u and not c)
        S = S * ((n - d) / n)
        rows.append((u, S, n, d))
    return rows


def test_kaplan_meier_matches_a_product_limit_loop_with_ties_and_censoring():
    rng = np.random.default_rng(7)
    times = rng.integers(1, 9, 30).astype(float).tolist()
    censored = (rng.random(30) < 0.35).tolist()
    censored[:2] = [True, False]
    times[:2] = [times[2], times[2]]  # a censored and an uncensored time tied with a third
    km = survival(times, censored)
    ref = naive_km(times, censored)
    assert km.t.tolist() == [r[0] for r in ref]
    assert np.array_equal(km.S, np.array([r[1] for r in ref]))  # bit for bit
    assert km.at_risk.tolist() == [r[2] for r in ref]
    assert km.events.tolist() == [r[3] for r in ref]
    assert km.n_censored == sum(censored)
    assert np.all((km.low <= km.S) & (km.S <= km.high) | np.isnan(km.high))


@pytest.mark.parametrize("method", ["log-log", "linear"])
def test_kaplan_meier_band_covers_the_survival_function(method):
    alpha, t0 = 2.5, 1.0
    t_star = 2.0 ** (1 / (alpha - 1))  # S(t_star) = 1/2
    hits, widths = [], {}
    for n in (60, 600):
        cover = []
        for rng in streams(n + 7, TRIALS if n == 60 else 40):
            t, c = censor(rng, pareto(rng, n, alpha, t0), 8.0)
            S, lo, hi = survival(t, c, method=method).at(t_star)
            cover.append(lo <= 0.5 <= hi)
            widths.setdefault(n, []).append(hi - lo)
        hits.append(np.mean(cover))
    print(f"survival {method} n=60: coverage {hits[0]:.3f}")
    assert 0.90 <= hits[0] <= 0.99
    assert np.mean(widths[600]) < 0.45 * np.mean(widths[60])


def test_kaplan_meier_band_ends_are_defined():
    km = survival([1.0, 2.0, 3.0], [True, False, False])
    assert (km.low[0], km.high[0]) == (1.0, 1.0)  # before any uncensored time
    assert km.S[-1] == 0.0 and km.low[-1] == 0.0 and math.isnan(km.high[-1])


# power-law tail ----------------------------------------------------------------------------


def censored_power_loglik(beta, t, c, t_min):
    tail = t >= t_min
    x, cc = np.log(t[tail] / t_min), c[tail]
    return np.sum(np.where(cc, -beta * x, math.log(beta) - math.log(t_min) - (beta + 1) * x))


def test_censored_power_law_mle_maximises_the_log_likelihood():
    rng = np.random.default_rng(8)
    t, c = censor(rng, pareto(rng, 400, 2.2, 0.5), 5.0)
    r = power_law_tail(t, c, t_min=0.7, n_boot=0)
    best = optimize.minimize_scalar(
        lambda b: -censored_power_loglik(b, t, c, 0.7),
        bounds=(1e-3, 20),
        method="bounded",
        options={"xatol": 1e-10},
    )
    assert r.interval == "likelihood-ratio" and r.n_censored_tail > 0
    assert r.value == pytest.approx(1 + best.x, rel=1e-7)
    drop = stats.chi2.ppf(0.95, 1) / 2
    top = censored_power_loglik(r.value - 1, t, c, 0.7)
    assert top >= -best.fun - 1e-9
    for end in (r.low, r.high):  # the likelihood-ratio ends
        assert top - censored_power_loglik(end - 1, t, c, 0.7) == pytest.approx(drop, rel=1e-8)


@pytest.mark.parametrize(("alpha", "cens_mean"), [(1.6, None), (1.6, 20.0), (2.5, 3.0)])
def test_power_law_interval_covers_alpha_at_a_given_t_min(alpha, cens_mean):
    res = []
    for rng in streams(int(alpha * 10) + int(cens_mean or 0)):
        t = pareto(rng, 100, alpha)
        t, c = (t, None) if cens_mean is None else censor(rng, t, cens_mean)
        res.append(power_law_tail(t, c, t_min=1.0, n_boot=0))
    cov = coverage(alpha, res)
    print(f"power_law_tail alpha={alpha} censor={cens_mean} t_min=1: coverage {cov:.3f}")
    assert 0.90 <= cov <= 0.99
    assert {r.interval for r in res} == {"gamma" if cens_mean is None else "likelihood-ratio"}


def test_power_law_interval_with_the_ks_chosen_t_min():
    # the interval is conditional on t_min: the scan's choice is not in it, and its coverage
    # of a pure power law is measured lower than the level (about 0.90-0.93 at 0.95)
    res = []
    for rng in streams(31):
        t, c = censor(rng, pareto(rng, 200, 2.0), 20.0)
        res.append(power_law_tail(t, c, n_boot=0))
    cov = coverage(2.0, res)
    print(f"power_law_tail alpha=2 censor=20 t_min by KS: coverage {cov:.3f}")
    assert 0.85 <= cov <= 0.99


def test_power_law_ks_scan_finds_where_the_power_law_starts():
    rng = np.random.default_rng(9)
    t = np.concatenate([rng.uniform(1, 10, 300), pareto(rng, 700, 2.3, 10.0)])
    t, c = censor(rng, t, 400.0)
    r = power_law_tail(t, c, n_boot=0)
    assert 9 <= r.t_min <= 40
    assert r.low <= 2.3 <= r.high
    whole = power_law_tail(t, c, t_min=1.0, n_boot=0)
    assert whole.ks > 2 * r.ks


def test_power_law_interval_shrinks_and_decides_the_clogged_regime():
    rng = np.random.default_rng(10)
    heavy = power_law_tail(pareto(rng, 2000, 1.5), t_min=1.0, n_boot=0)
    light = power_law_tail(pareto(rng, 2000, 3.0), t_min=1.0, n_boot=0)
    small = power_law_tail(pareto(rng, 40, 3.0), t_min=1.0, n_boot=0)
    assert (heavy.clogged, light.clogged) == (True, False)
    assert (light.high - light.low) < 0.25 * (small.high - small.low)
    for r in (heavy, light, small):
        expect = True if r.high <= 2 else False if r.low > 2 else None
        assert r.clogged is expect


# power-law goodness of fit -----------------------------------------------------------------


def binomial_band(trials: int, p: float, level: float = 0.999):
    """The central ``level`` range of the share of ``trials`` Bernoulli(p) successes."""
    lo, hi = stats.binom.interval(level, trials, p)
    return lo / trials, hi / trials


def test_power_law_p_value_is_uniform_for_power_laws_at_a_given_t_min():
    p = []
    for i, rng in enumerate(streams(70, 400)):
        t = pareto(rng, 100, 2.5)
        t, c = censor(rng, t, 10.0) if i % 2 else (t, None)
        r = power_law_tail(t, c, t_min=1.0, n_boot=100)
        assert r.n_boot == 100 and not r.t_min_scanned
        p.append(r.p_value)
    p = np.array(p)
    low, high = binomial_band(p.size, 0.1)
    print(f"power_law_tail p-value, t_min given: P(p < 0.1) = {np.mean(p < 0.1):.3f}")
    assert low <= np.mean(p < 0.1) <= high
    assert stats.kstest(p, "uniform").pvalue > 1e-3


def test_power_law_p_value_is_roughly_uniform_with_the_scan():
    # a body that is no power law below t = 3, a censored power-law tail above it; the
    # semi-parametric bootstrap is known to be a little conservative (p skewed high)
    p = []
    for rng in streams(71, 100):
        t = np.concatenate([rng.uniform(1, 3, 40), pareto(rng, 80, 2.5, 3.0)])
        r = power_law_tail(*censor(rng, t, 30.0), n_boot=50)
        assert r.t_min_scanned and r.n_boot == 50
        p.append(r.p_value)
    p = np.array(p)
    print(f"power_law_tail p-value, t_min scanned: P(p < 0.1) = {np.mean(p < 0.1):.3f}")
    assert np.mean(p < 0.1) <= binomial_band(p.size, 0.1)[1]
    assert 0.3 <= np.median(p) <= 0.7


@pytest.mark.parametrize(
    "draw",
    [lambda rng: 1.0 + rng.exponential(1.0, 300), lambda rng: rng.lognormal(0.5, 0.8, 300)],
    ids=["exponential", "lognormal"],
)
def test_power_law_p_value_is_small_for_tails_that_are_not_power_laws(draw):
    p = [power_law_tail(draw(rng), t_min=1.0, n_boot=100).p_value for rng in streams(72, 20)]
    assert max(p) < 0.1


def test_power_law_p_value_rules_out_arrests_of_one_duration():
    # arrests set by a tap schedule: nearly all 22 or 23 steps (clog avalanche --D 4 --tap 1)
    for rng in streams(73, 5):
        t = rng.choice([22.0, 23.0, 24.0, 42.0], 200, p=[0.875, 0.105, 0.005, 0.015])
        r = power_law_tail(t)
        assert r.p_value < 0.01, r


def test_power_law_p_value_scans_t_min_again_only_when_t_min_was_scanned():
    # a uniform body below t = 3 and a censored power law above it: scanned, or given at the
    # start of the tail, the power law passes (p >= 0.1 in about 90 % of the sets); given at
    # the start of the body it fails
    res = []
    for rng in streams(74, 10):
        t = np.concatenate([rng.uniform(1, 3, 150), pareto(rng, 300, 2.5, 3.0)])
        t, c = censor(rng, t, 100.0)
        scanned = power_law_tail(t, c, n_boot=50)
        at_start = power_law_tail(t, c, t_min=3.0, n_boot=100, seed=5)
        whole = power_law_tail(t, c, t_min=1.0, n_boot=100)
        assert scanned.t_min_scanned and not at_start.t_min_scanned
        assert 2.5 <= scanned.t_min <= 8
        assert whole.p_value < 0.05
        # with t_min given the synthetic sets are the tail alone, refitted at that t_min:
        # the times below it do not enter
        tail = t >= 3.0
        alone = power_law_tail(t[tail], c[tail], t_min=3.0, n_boot=100, seed=5)
        assert (alone.value, alone.p_value) == (at_start.value, at_start.p_value)
        res.append((scanned.p_value, at_start.p_value))
    passed = np.mean(np.array(res) >= 0.1, axis=0)
    assert np.all(passed >= 0.7), passed


def test_power_law_p_value_on_a_lattice_needs_the_resolution():
    # a true power law observed in whole steps: against a continuous law the rounding alone
    # is a KS distance of about (alpha - 1)/t_min, which the synthetic sets must carry too
    plain, lattice = [], []
    for rng in streams(75, 20):
        t = np.floor(pareto(rng, 600, 3.0, 21.0))
        plain.append(power_law_tail(t, t_min=21.0, n_boot=100).p_value)
        lattice.append(power_law_tail(t, t_min=21.0, n_boot=100, resolution=1.0).p_value)
    assert max(plain) < 0.05
    assert np.mean(np.array(lattice) < 0.1) <= binomial_band(20, 0.1)[1]


def test_power_law_p_value_is_reproducible_and_its_error_is_as_stated():
    rng = np.random.default_rng(76)
    t, c = censor(rng, pareto(rng, 150, 2.2), 30.0)
    a, b = power_law_tail(t, c), power_law_tail(t[::-1], c[::-1])
    assert a == b and a.n_boot == 300  # the seed comes from the (sorted) data
    other = [power_law_tail(t, c, seed=s).p_value for s in range(6)]
    se = math.sqrt(a.p_value * (1 - a.p_value) / 300)
    assert 0 < np.std(other) < 3 * se
    assert abs(np.mean(other) - a.p_value) < 4 * se
    assert math.isnan(power_law_tail(t, c, n_boot=0).p_value)


# flow rate ---------------------------------------------------------------------------------


def clogged_poisson(rng, rate, n_avalanches, mean_size, gap, mean_clog):
    """Exit times of avalanches of geometric sizes, exits a Poisson process of ``rate``, each
    pair of avalanches apart by gap + an exponential clog."""
    sizes = rng.geometric(1 / mean_size, n_avalanches)
    steps = rng.exponential(1 / rate, sizes.sum())
    starts = np.cumsum(sizes)[:-1]
    steps[starts] = gap + rng.exponential(mean_clog, starts.size)
    t = np.cumsum(steps)
    return t, float(t[-1] + gap + rng.exponential(mean_clog))


def test_flow_rate_covers_the_rate_of_clogged_poisson_exits():
    rate, gap = 3.0, 5.0
    res, n_arrests = [], []
    for rng in streams(40):
        t, end = clogged_poisson(rng, rate, 30, 60, gap, 40.0)
        r = flow_rate(t, end, gap)
        res.append(r)
        n_arrests.append(r.n_arrests)
    cov = coverage(rate, res)
    print(f"flow_rate: coverage {cov:.3f}")
    assert 0.90 <= cov <= 0.99
    assert min(n_arrests) > 10


def test_flow_rate_interval_shrinks_with_the_run():
    rate, gap = 3.0, 5.0
    width = {}
    for n_av in (20, 500):
        w = []
        for rng in streams(n_av, 30):
            t, end = clogged_poisson(rng, rate, n_av, 60, gap, 40.0)
            r = flow_rate(t, end, gap)
            w.append(r.high - r.low)
        width[n_av] = np.mean(w)
    assert width[500] < 0.35 * width[20]


def test_flow_rate_of_regular_exits_ignores_skip_and_arrests():
    first = np.arange(0.0, 100.0, 0.5)  # rate 2, then a clog of 50, then rate 4
    second = 150.0 + np.arange(0.0, 100.0, 0.25)
    t = np.concatenate([first, second])
    r = flow_rate(t, 260.0, gap=10.0, skip=120.0)
    assert r.value == pytest.approx(4.0) and r.n_arrests == 0
    r = flow_rate(t, 260.0, gap=10.0, skip=0.0)
    steps = np.diff(t)
    assert r.n_arrests == 1
    assert r.value == pytest.approx((t.size - 2) / (steps.sum() - steps.max()))
    assert flow_rate(t, 260.0, gap=10.0).skip == pytest.approx(26.0)


def ar1_modulated_exits(rng, n, rate0, phi, sigma):
    """n exit times whose intervals are exponential of mean exp(-x_i)/rate0, x an AR(1) of
    stationary sd ``sigma`` and lag-one correlation ``phi`` (exit index): runs of fast and
    slow flow lasting about 1/(1 - phi) exits. Long-run rate rate0 exp(-sigma^2/2)."""
    e = rng.standard_normal(n) * sigma * math.sqrt(1 - phi**2)
    e[0] = rng.standard_normal() * sigma
    x = signal.lfilter([1.0], [1.0, -phi], e)
    return np.cumsum(rng.exponential(1.0, n) * np.exp(-x) / rate0)


def test_flow_rate_covers_the_rate_of_correlated_exits_where_iid_errors_do_not():
    rate0, phi, sigma = 2.0, 0.99, 0.5
    rate = rate0 * math.exp(-(sigma**2) / 2)
    batch, naive = [], []
    for rng in streams(41):
        t = ar1_modulated_exits(rng, 20_000, rate0, phi, sigma)
        end = t[-1] + 0.1
        r = flow_rate(t, end, gap=1e9)
        batch.append(r.low <= rate <= r.high)
        steps = np.diff(t[t >= r.skip])  # the same window, errors as if the exits were i.i.d.
        se = r.value * steps.std(ddof=1) / steps.mean() / math.sqrt(steps.size)
        naive.append(abs(r.value - rate) <= stats.norm.ppf(0.975) * se)
    cov = stats.binomtest(int(np.sum(batch)), len(batch)).proportion_ci(0.99)
    print(f"flow_rate AR(1) exits: batch means {np.mean(batch):.3f}, i.i.d. {np.mean(naive):.3f}")
    assert cov.low <= 0.95 <= cov.high
    assert np.mean(naive) < 0.6


def test_flow_rate_interval_stays_at_or_above_zero():
    # exits bunched into one block of the flowing time: W - t sd/sqrt(blocks) < 0
    steps = np.concatenate([np.full(90, 0.01), np.full(10, 9.0)])
    t = np.cumsum(steps)
    r = flow_rate(t, t[-1] + 0.5, gap=10.0, skip=0.0)
    half = stats.t.ppf(0.975, r.blocks - 1) * r.se
    assert r.value - half < 0  # the symmetric interval would leave the physical range
    assert r.low == 0.0 and r.high == pytest.approx(r.value + half)


# Beverloo ----------------------------------------------------------------------------------


def beverloo_data(rng, C=1.3, k=1.2, b=1.5, rel=0.02):
    D = np.linspace(3.0, 12.0, 10)
    W = C * (D - k) ** b
    sigma = rel * W
    return D, W + sigma * rng.standard_normal(D.size), sigma


def test_beverloo_fit_recovers_noiseless_parameters():
    D, _, _ = beverloo_data(np.random.default_rng(0))
    W = 0.9 * (D - 1.4) ** 1.62
    fit = beverloo_fit(D, W)
    assert (fit.free.C.value, fit.free.k.value, fit.free.b.value) == pytest.approx(
        (0.9, 1.4, 1.62), rel=1e-6
    )


@pytest.mark.parametrize("given_errors", [True, False])
def test_beverloo_intervals_cover_the_parameters(given_errors):
    fits = []
    for rng in streams(50 + given_errors):
        D, W, sigma = beverloo_data(rng, rel=0.02)
        if not given_errors:
            sigma = None
            W = 1.3 * (D - 1.2) ** 1.5 + 0.4 * rng.standard_normal(D.size)
        fits.append(beverloo_fit(D, W, sigma))
    covs = {
        "C": coverage(1.3, [f.free for f in fits], "C"),
        "k": coverage(1.2, [f.free for f in fits], "k"),
        "b": coverage(1.5, [f.free for f in fits], "b"),
        "C(b=3/2)": coverage(1.3, [f.b32 for f in fits], "C"),
        "k(b=3/2)": coverage(1.2, [f.b32 for f in fits], "k"),
    }
    print(f"beverloo_fit errors={given_errors}: coverage", covs)
    assert all(0.90 <= v <= 0.99 for v in covs.values()), covs


def test_beverloo_with_k_given_holds_it():
    D, W, sigma = beverloo_data(np.random.default_rng(11))
    fit = beverloo_fit(D, W, sigma, k=1.2)
    assert fit.free.k == fit.b32.k and fit.free.k.value == 1.2
    assert fit.free.dof == D.size - 2 and fit.b32.dof == D.size - 1
    assert fit.b32.b.low == fit.b32.b.high == 1.5


# ln <s> vs D^2 -----------------------------------------------------------------------------


def test_mean_size_vs_D2_covers_the_growth_rate():
    a, c = 0.5, 0.2
    D = np.linspace(2.0, 5.0, 7)
    fits = []
    for rng in streams(60):
        ms = [mean_size(rng.geometric(math.exp(-(a + c * d * d)), 40)) for d in D]
        fits.append(
            mean_size_vs_D2(D, [m.value for m in ms], [m.low for m in ms], [m.high for m in ms])
        )
    cov_c, cov_a = coverage(c, fits, "c"), coverage(a, fits, "a")
    print(f"mean_size_vs_D2: coverage c {cov_c:.3f} a {cov_a:.3f}")
    assert 0.90 <= cov_c <= 0.99 and 0.90 <= cov_a <= 0.99
    assert np.median([f.chi2_red for f in fits]) == pytest.approx(1.0, abs=0.35)


# bad input ---------------------------------------------------------------------------------

OK_T = np.linspace(1.0, 50.0, 60)
OK_D = np.linspace(3.0, 12.0, 6)
OK_W = 1.3 * (OK_D - 1.2) ** 1.5
CALLS = {
    "mean_size": lambda **kw: mean_size(kw.get("x", [3, 1, 4]), **kw.get("extra", {})),
    "exponential_tail": lambda **kw: exponential_tail(
        kw.get("x", [3, 1, 4]), n_boot=0, **kw.get("extra", {})
    ),
    "survival": lambda **kw: survival(
        kw.get("x", [1.0, 2.0]), kw.get("c", [False, True]), **kw.get("extra", {})
    ),
    "power_law_tail": lambda **kw: power_law_tail(
        kw.get("x", OK_T),
        kw.get("c", np.zeros(OK_T.size, bool)),
        t_min=1.0,
        **kw.get("extra", {}),
    ),
    "flow_rate": lambda **kw: flow_rate(kw.get("x", OK_T), 60.0, 2.0, **kw.get("extra", {})),
    "beverloo_fit": lambda **kw: beverloo_fit(OK_D, kw.get("x", OK_W), **kw.get("extra", {})),
    "mean_size_vs_D2": lambda **kw: mean_size_vs_D2(
        OK_D, kw.get("x", OK_W), OK_W / 2, OK_W * 2, **kw.get("extra", {})
    ),
}


@pytest.mark.parametrize("name", CALLS)
def test_good_input_runs(name):
    CALLS[name]()


@pytest.mark.parametrize("name", CALLS)
@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"x": []}, "must not be empty"),
        ({"x": [1.0, np.nan, 3.0] * 20}, "finite"),
        ({"x": [[1.0, 2.0]]}, "one-dimensional"),
        ({"x": ["a", "b"]}, "array of numbers"),
        ({"extra": {"level": 1.0}}, "level must be in"),
        ({"extra": {"level": 0.0}}, "level must be in"),
        ({"extra": {"level": "high"}}, "level must be a number"),
    ],
    ids=["empty", "nan", "2d", "text", "level1", "level0", "leveltext"],
)
def test_bad_input_is_refused(name, kw, message):
    with pytest.raises(ValueError, match=message):
        CALLS[name](**kw)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: mean_size([3, -1, 4]), "positive integers"),
        (lambda: mean_size([3, 1.5]), "positive integers"),
        (lambda: exponential_tail([3, 1, 4], s_min=9), "s_min"),
        (lambda: exponential_tail([3, 1, 4], s_min="best"), "s_min"),
        (lambda: survival([1.0, -2.0], [False, False]), "must not be negative"),
        (lambda: survival([1.0, 2.0], [False]), "one flag per time"),
        (lambda: survival([1.0, 2.0], [0, 2]), "booleans"),
        (lambda: survival([1.0, 2.0], None, method="cox"), "method"),
        (lambda: power_law_tail(-OK_T), "must be positive"),
        (lambda: power_law_tail(OK_T, np.ones(OK_T.size, bool), t_min=1.0), "no uncensored"),
        (lambda: power_law_tail(OK_T[:10]), "min_tail"),
        (lambda: power_law_tail(OK_T, t_min=-1.0), "t_min"),
        (lambda: flow_rate(OK_T[::-1], 60.0, 2.0), "sorted"),
        (lambda: flow_rate(OK_T, 40.0, 2.0), "at most end_time"),
        (lambda: flow_rate(OK_T, 60.0, -2.0), "gap"),
        (lambda: flow_rate(OK_T, 60.0, 2.0, skip=70.0), "skip"),
        (lambda: flow_rate(OK_T[:20], 60.0, 2.0), "at least 50 exits"),
        (lambda: beverloo_fit(OK_D, OK_W[:-1]), "lengths differ"),
        (lambda: beverloo_fit(OK_D, OK_W, -OK_W), "W_err must be positive"),
        (lambda: beverloo_fit(OK_D, OK_W, k=5.0), "below min"),
        (lambda: beverloo_fit(OK_D[:3], OK_W[:3]), "needs more than 3 points"),
        (lambda: mean_size_vs_D2(OK_D, OK_W, OK_W * 2, OK_W * 3), "hold its mean"),
        (lambda: mean_size_vs_D2(OK_D, OK_W, OK_W / 2, OK_W[:-1]), "lengths differ"),
    ],
)
def test_specific_bad_input_is_refused(call, message):
    with pytest.raises(ValueError, match=message):
        call()
