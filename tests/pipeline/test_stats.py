import numpy as np
import pytest

from clog.outcomes import FLOWED, JAMMED, TIMEOUT, UNSTABLE
from clog.pipeline.stats import fit_transition, logistic, summarize, wilson


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    [
        # Wilson score interval (z = 1.95996), e.g. Newcombe, Stat. Med. 17, 857 (1998)
        (0, 10, 0.0, 0.27753),
        (5, 10, 0.23659, 0.76341),
        (81, 263, 0.25529, 0.36621),
        (10, 10, 0.72247, 1.0),
    ],
)
def test_wilson_reference_values(k, n, low, high):
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(low, abs=2e-5)
    assert hi == pytest.approx(high, abs=2e-5)


def test_wilson_coverage_is_near_nominal():
    rng = np.random.default_rng(3)
    p, n = 0.3, 60
    k = rng.binomial(n, p, size=4000)
    lo, hi = wilson(k, np.full_like(k, n))
    cover = np.mean((lo <= p) & (p <= hi))
    assert 0.93 < cover < 0.97


def test_wilson_ends_are_exact_at_zero_and_all():
    lo, hi = wilson(np.array([0, 7]), np.array([7, 7]))
    assert lo[0] == 0.0 and hi[1] == 1.0


def test_wilson_empty_is_uninformative():
    assert wilson(0, 0) == (0.0, 1.0)


def test_summarize_excludes_unstable_and_counts_outcomes():
    outcome = np.array([JAMMED, JAMMED, FLOWED, TIMEOUT, UNSTABLE])
    n_out = np.array([10, 20, 200, 150, 999])
    s = summarize(outcome, n_out, 200 - n_out, np.ones(5))
    assert (s["runs"], s["n_jammed"], s["n_flowed"], s["n_timeout"], s["n_unstable"]) == (
        5,
        2,
        1,
        1,
        1,
    )
    assert s["p_jam"] == 0.5
    assert s["n_out_mean"] == pytest.approx(95.0)
    assert s["n_out_sem"] == pytest.approx(np.std([10, 20, 200, 150], ddof=1) / 2)
    assert s["cpu_s"] == 5.0


@pytest.mark.parametrize(("d50", "w"), [(2.7, 0.3), (4.1, 0.6)])
def test_fit_transition_recovers_a_known_d50(d50, w):
    rng = np.random.default_rng(11)
    D = np.arange(1.0, 6.01, 0.25)
    n = np.full(D.size, 200)
    k = rng.binomial(n, logistic(D, d50, w))
    fit = fit_transition(D, k, n)
    assert fit["ok"]
    assert abs(fit["D50"] - d50) < 3 * fit["D50_se"] + 1e-9
    assert fit["D50_se"] < 0.1
    assert fit["width"] == pytest.approx(w, rel=0.35)


def test_fit_transition_refuses_data_without_a_transition():
    D = np.arange(1.0, 3.0, 0.5)
    assert not fit_transition(D, np.zeros(4), np.full(4, 50))["ok"]
    assert not fit_transition(D, np.full(4, 50), np.full(4, 50))["ok"]


def test_interpolated_transition_of_a_sharp_jump():
    from clog.pipeline.stats import interpolated_transition

    D = np.array([2.46, 3.16, 3.86, 4.55])
    n = np.array([18, 60, 18, 18])
    k = np.array([18, 32, 0, 0])
    assert not fit_transition(D, k, n)["ok"]  # too sharp for the logistic
    it = interpolated_transition(D, k, n)
    assert it["ok"]
    p = k / n
    assert it["D50"] == pytest.approx(3.16 + 0.70 * (p[1] - 0.5) / p[1])
    lo, hi = wilson(k, n)
    # the band: where the curves through the Wilson ends cross 0.5
    assert it["D50_low"] == pytest.approx(2.46 + 0.70 * (lo[0] - 0.5) / (lo[0] - lo[1]))
    assert it["D50_high"] == pytest.approx(3.16 + 0.70 * (hi[1] - 0.5) / (hi[1] - hi[2]))
    assert it["D50_low"] < it["D50"] < it["D50_high"]
    assert it["D50_se"] == pytest.approx(
        (it["D50_high"] - it["D50_low"]) / (2 * 1.959964), rel=1e-4
    )
    assert not interpolated_transition(D, np.zeros(4), n)["ok"]  # never jams: no crossing


def test_wilson_matches_scipy_to_round_off():
    # scipy's binomtest is scalar-only, so stats.wilson keeps its vectorised formula; it must be
    # scipy's Wilson interval (no continuity correction) to round-off
    from scipy.stats import binomtest

    n = np.array([1, 2, 3, 7, 10, 40, 263, 1000, 12345])
    for nn in n:
        k = np.unique(np.linspace(0, nn, 9).round().astype(int))
        lo, hi = wilson(k, np.full_like(k, nn))
        for ki, low, high in zip(k, lo, hi, strict=True):
            ref = binomtest(int(ki), int(nn)).proportion_ci(confidence_level=0.95, method="wilson")
            assert low == pytest.approx(ref.low, abs=1e-12, rel=1e-12), (ki, nn)
            assert high == pytest.approx(ref.high, abs=1e-12, rel=1e-12), (ki, nn)
