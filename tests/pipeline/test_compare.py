"""The CA against the DEM at the same (D, mu): interpolation, Newcombe's interval, D50
differences from transition.csv, biases (clog.pipeline.compare)."""

import math

import numpy as np
import pandas as pd
import pytest

from clog.pipeline import compare
from clog.pipeline.stats import wilson


def _pt(D, mu, k, n):
    lo, hi = wilson(k, n)
    return dict(D=D, mu=mu, runs=n, n_jammed=k, p_jam=k / n, p_jam_low=lo, p_jam_high=hi)


def test_grid_interpolator_is_exact_on_a_bilinear_function():
    t = pd.DataFrame(
        [dict(D=D, mu=mu, v=1 + 2 * D - 3 * mu + D * mu) for D in (1, 2, 4) for mu in (0, 0.5, 1)]
    )
    f = compare.grid_interpolator(t, "v")
    for D, mu in [(1.5, 0.25), (3.0, 0.9), (4.0, 1.0), (2.0, 0.5)]:
        assert f(D, mu) == pytest.approx(1 + 2 * D - 3 * mu + D * mu)
    assert math.isnan(f(4.5, 0.5)) and math.isnan(f(2.0, -0.1))


def test_pjam_comparison_is_at_the_same_point_with_newcombes_interval():
    ca = pd.DataFrame([_pt(D, mu, k, 40) for D, k in ((2.0, 30), (4.0, 10)) for mu in (0.2, 0.4)])
    dem = pd.DataFrame([_pt(3.0, 0.3, 3, 10)])
    (row,) = compare.pjam_comparison(ca, dem).to_dict("records")
    lo2, hi2 = np.mean([wilson(30, 40), wilson(10, 40)], axis=0)  # bilinear: the mean here
    lo1, hi1 = wilson(3, 10)
    assert row["p_ca"] == pytest.approx(0.5) and row["dp"] == pytest.approx(0.3 - 0.5)
    assert (row["p_ca_low"], row["p_ca_high"]) == pytest.approx((lo2, hi2))
    assert row["dp_low"] == pytest.approx(-0.2 - math.hypot(0.3 - lo1, hi2 - 0.5))
    assert row["dp_high"] == pytest.approx(-0.2 + math.hypot(hi1 - 0.3, 0.5 - lo2))
    assert list(compare.pjam_comparison(ca, dem.iloc[:0]).columns) == list(
        compare.COMPARISON_COLUMNS
    )


def test_d50_differences_are_those_of_the_transition_rows():
    t = pd.DataFrame({
        "model": ["ca_raw", "ca_raw", "ca_calibrated", "dem", "dem", "dem"],
        "variant": ["", "", "", "", "", "v"], "mu": [0.25, 0.5, 0.5, 0.5, 0.75, 0.5],
        "D50": [3.0, 4.0, 3.7, 3.6, 3.8, 3.9], "halfwidth": [0.03, 0.04, 0.05, 0.12, 0.1, 0.2],
        "bracketed": [True] * 6,
    })  # fmt: skip
    raw = compare.d50_differences(t, "ca_raw")
    assert raw["mu"].tolist() == [0.5]  # the DEM's 0.75 has no raw row; variants are not compared
    assert raw["dD50"].iloc[0] == pytest.approx(0.4)
    assert raw["dD50_half"].iloc[0] == pytest.approx(math.hypot(0.12, 0.04))
    assert compare.d50_differences(t, "ca_calibrated")["dD50"].iloc[0] == pytest.approx(0.1)


def test_the_bias_pools_the_held_out_points_inside_the_open_band():
    cv = pd.DataFrame({"points_inside": [2, 6, 0], "mae_pjam_raw": [0.3, 0.1, np.nan],
                       "mae_pjam_cal": [0.1, 0.05, np.nan]})  # fmt: skip
    assert compare.cv_bias(cv, "raw") == pytest.approx((0.6 + 0.6) / 8)
    assert math.isnan(compare.cv_bias(None, "raw"))
    comp = pd.DataFrame({"p_dem": [0.5, 0.99, 0.3], "dp": [0.1, 0.9, -0.2]})
    assert compare.rms_inside(comp) == pytest.approx(math.sqrt((0.01 + 0.04) / 2))


def test_the_noise_floor_is_the_mean_absolute_binomial_difference():
    """Sampling alone: two independent binomial estimates of p, from n and from runs
    realizations, differ by about sqrt(2/pi) sqrt(p (1 - p) (1/n + 1/runs)) on average."""
    dem = pd.DataFrame({"p_jam": [0.5, 0.3], "runs": [8, 8]})
    floor = compare.noise_floor(dem, 40)
    rng = np.random.default_rng(6)
    draws = []
    for p in (0.5, 0.3):
        a = rng.binomial(8, p, 200_000) / 8
        b = rng.binomial(40, p, 200_000) / 40
        draws.append(np.abs(a - b).mean())
    assert floor == pytest.approx(np.mean(draws), rel=0.08)
