"""The one transition estimator of every model (clog.pipeline.transition)."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from clog.pipeline import design as dz
from clog.pipeline import transition as tr
from clog.pipeline.errors import ClogError
from clog.pipeline.refine import next_target
from clog.pipeline.stats import fit_transition, logistic
from naive import isotonic_decreasing


def test_the_isotonic_fit_is_the_brute_force_one():
    rng = np.random.default_rng(1)
    for _ in range(30):
        n = int(rng.integers(1, 9))
        p, w = rng.random(n), rng.integers(1, 20, n).astype(float)
        np.testing.assert_allclose(tr.isotonic(p, w), isotonic_decreasing(p, w), atol=1e-12)
    assert (np.diff(tr.isotonic(rng.random(50), np.ones(50))) <= 1e-12).all()


def test_the_crossing_interpolates_between_the_bracketing_widths():
    c = tr._sorted([3.0, 2.0, 4.0], [2, 9, 0], [10, 10, 10])  # unsorted widths are sorted
    i, D = tr.crossing(c)
    assert i == 0 and D == pytest.approx(2.0 + 0.4 / 0.7)  # p = 0.9, 0.2, 0
    c = tr._sorted([2.0, 3.0], [8, 2], [10, 10])
    assert tr.crossing(c)[1] == pytest.approx(2.5)
    assert tr.crossing(tr._sorted([2.0, 3.0], [1, 0], [10, 10])) is None  # no point above 1/2
    # repeated widths are pooled before anything else
    c = tr._sorted([2.0, 2.0, 3.0], [5, 3, 0], [5, 5, 10])
    assert c.D.tolist() == [2.0, 3.0] and c.k.tolist() == [8, 0] and c.n.tolist() == [10, 10]


def test_the_logistic_mle_is_scipys_and_its_deviance_the_binomial_one():
    rng = np.random.default_rng(2)
    D = np.arange(2.0, 5.01, 0.25)
    n = np.full(D.size, 60.0)
    k = rng.binomial(60, logistic(D, 3.4, 0.3)).astype(float)
    d50, w, dev = tr.logistic_mle(D, k, n)
    ref = fit_transition(D, k, n)
    assert d50 == pytest.approx(ref["D50"], abs=2e-4) and w == pytest.approx(ref["width"], rel=2e-3)
    p = logistic(D, d50, w)
    ll = sps.binom.logpmf(k, n, p).sum() - sps.binom.logpmf(k, n, k / n).sum()
    assert dev == pytest.approx(-2 * ll, rel=1e-8)
    assert tr.logistic_mle([1.0, 2.0], [5, 0], [5, 5])[1:] == (0.0, 0.0)  # separated: w -> 0


def test_chi2_sf_is_scipys():
    for dof in range(1, 12):
        for x in (0.0, 0.3, 1.0, 4.0, 11.0, 30.0):
            assert tr.chi2_sf(x, dof) == pytest.approx(sps.chi2.sf(x, dof), rel=1e-10, abs=1e-15)


def _counts(p, D, runs, rng):
    return rng.binomial(runs, p).astype(float), np.full(D.size, float(runs))


def test_a_sparse_line_is_the_design_posterior_itself():
    """A DEM line of a few realizations per width: the window is the whole line, and the
    estimate is the refine design's posterior (its median and 2.5-97.5 % quantiles)."""
    D = np.arange(2.5, 4.51, 0.25)
    k = np.array([4, 4, 3, 3, 2, 1, 0, 0, 0], float)
    n = np.full(D.size, 4.0)
    est = tr.estimate(D, k, n, prior=3.4)
    s = dz.posterior(3.4, dz.Counts.of(D, k, n)).summary()
    assert (est.D50, est.D50_low, est.D50_high, est.width) == (
        s["D50"],
        s["D50_low"],
        s["D50_high"],
        s["width"],
    )
    assert (est.window_low, est.window_high, est.points) == (2.5, 4.5, 9) and est.bracketed


def test_a_kinked_curve_is_estimated_at_its_crossing_not_by_a_global_logistic():
    """A CA-like curve that falls slowly from 1, then steeply (the calibrated CA's span limit):
    a logistic through all of it misses the crossing and its interval excludes it; the
    transition window keeps the estimate at the crossing of the measured widths' true P_jam,
    inside its interval."""
    D = np.arange(1.0, 6.01, 0.25)
    slow = 1 - 0.45 / (1 + np.exp(-(D - 3.0) / 0.35))
    truth = slow * logistic(D, 3.7, 0.08)  # the kink: cut off steeply at 3.7 d
    target = tr.crossing(tr._sorted(D, 1e6 * truth, np.full(D.size, 1e6)))[1]
    rng = np.random.default_rng(3)
    hits, off, global_off = 0, [], []
    for _ in range(40):
        k, n = _counts(truth, D, 200, rng)
        est = tr.estimate(D, k, n)
        off.append(est.D50 - target)
        hits += est.D50_low <= target <= est.D50_high
        global_off.append(fit_transition(D, k, n)["D50"] - target)
    assert abs(np.mean(off)) < 0.03 and hits >= 34, (np.mean(off), hits)
    assert np.mean(global_off) < -0.1  # a logistic through every point pulls D50 down


def test_the_interval_covers_a_logistic_truth_at_about_95_percent():
    """Dense CA-like data on a logistic: the 95 % interval covers the truth in 95 % of trials
    (the 99 % binomial range for 80 trials is 69-80)."""
    D = np.arange(1.0, 6.01, 0.25)
    rng = np.random.default_rng(4)
    cover = 0
    for _ in range(80):
        d50 = rng.uniform(2.5, 4.5)
        k, n = _counts(logistic(D, d50, 0.4), D, 200, rng)
        est = tr.estimate(D, k, n)
        cover += est.D50_low <= d50 <= est.D50_high
    assert cover >= 69, cover


def test_a_ca_line_without_a_crossing_has_no_d50():
    est = tr.estimate([1.0, 2.0, 3.0], [10, 9, 8], [10, 10, 10])
    assert math.isnan(est.D50) and not est.bracketed and est.points == 3
    with pytest.raises(ValueError, match="prior"):
        tr.estimate([1.0, 2.0], [5, 0], [5, 5], prior=math.nan)


def _screen_table(runs, mus=(0.0, 0.5), seed=5):
    rng = np.random.default_rng(seed)
    D = np.arange(1.0, 6.01, 0.25)
    cols = {c: [] for c in ("D", "mu", "runs", "n_jammed", "n_unstable", "cpu_s")}
    for mu in mus:
        k = rng.binomial(runs, logistic(D, 2.0 + 2 * mu, 0.35))
        for d, kk in zip(D, k, strict=True):
            for c, v in zip(cols, (d, mu, runs, kk, 0, 0.01), strict=True):
                cols[c].append(v)
    return {c: np.asarray(v) for c, v in cols.items()}


def test_a_screens_rows_are_one_per_friction_with_their_runs_and_cpu():
    rows, note = tr.screen_rows(_screen_table(100), "ca_raw")
    assert note == "" and list(rows) == list(tr.COLUMNS)
    assert rows["mu"].tolist() == [0.0, 0.5] and (rows["model"] == "ca_raw").all()
    assert rows["runs"].tolist() == [2100, 2100] and rows["cpu_s"] == pytest.approx([0.21, 0.21])
    assert np.all(np.abs(rows["D50"] - np.array([2.0, 3.0])) < 3 * rows["halfwidth"])
    assert all(v is None for v in rows["target_met"])  # the CA has no target
    few, note = tr.screen_rows(_screen_table(3), "ca_raw")
    assert len(few["mu"]) == 0 and "needs 10 or more" in note


def test_a_ca_friction_off_the_grid_is_interpolated_and_outside_it_refused():
    rows = {"mu": np.array([0.0, 0.5, 1.0]), "D50": np.array([2.0, 3.0, 3.5])}
    assert tr.at_friction(rows, 0.5) == 3.0 and tr.at_friction(rows, 0.75) == pytest.approx(3.25)
    with pytest.raises(ClogError, match="outside the CA screen's frictions"):
        tr.at_friction(rows, 1.2)


def test_the_table_orders_models_variants_and_frictions():
    def part(model, variant, mus):
        n = len(mus)
        return {c: np.full(n, 0.0) for c in tr.COLUMNS} | {
            "model": np.array([model] * n, object), "variant": np.array([variant] * n, object),
            "mu": np.array(mus, float), "target_met": np.array([None] * n, object),
        }  # fmt: skip

    t = tr.frame([part("dem", "v", [0.5]), part("dem", "", [0.6, 0.2]),
                  part("ca_calibrated", "", [0.1]), part("ca_raw", "", [0.3])])  # fmt: skip
    assert t["model"].tolist() == ["ca_raw", "ca_calibrated", "dem", "dem", "dem"]
    assert t["mu"].tolist() == [0.3, 0.1, 0.2, 0.6, 0.5]
    assert isinstance(t, pd.DataFrame) and list(t.columns) == list(tr.COLUMNS)


def test_the_band_of_a_row_is_its_logistic_between_p_and_1_minus_p():
    lo, hi = tr.band({"D50": 3.0, "width": 0.2}, 0.1)
    assert logistic(lo, 3.0, 0.2) == pytest.approx(0.9) and hi - 3.0 == pytest.approx(3.0 - lo)


def test_the_posterior_band_of_p_jam_brackets_its_median_and_narrows_with_data():
    D = np.arange(2.5, 4.51, 0.25)
    k = np.array([8, 8, 7, 6, 4, 2, 1, 0, 0], float)
    med, lo, hi = tr.pjam_band(3.4, D, k, np.full(D.size, 8.0), [3.0, 3.5, 4.0])
    assert (lo <= med).all() and (med <= hi).all() and med[0] > med[1] > med[2]
    _, lo4, hi4 = tr.pjam_band(3.4, D, 4 * k, np.full(D.size, 32.0), [3.0, 3.5, 4.0])
    assert ((hi4 - lo4) < (hi - lo)).all()


def test_next_target_grows_until_the_interval_is_tight():
    assert next_target(10, 5, 10, 0.05, 400) == 20  # doubling at most
    assert next_target(300, 150, 300, 0.05, 400) == 380  # predicted need, below 2n
    assert next_target(380, 190, 380, 0.05, 1000) == 384  # +4 at least when still too wide
    assert next_target(400, 200, 400, 0.05, 400) == 400  # capped
    assert next_target(50, 0, 50, 0.05, 400) == 50  # Wilson half-width 0.036: done
