"""Error against run time (clog.pipeline.costs)."""

import math

import numpy as np
import pandas as pd
import pytest

from clog.outcomes import FLOWED, JAMMED, UNSTABLE
from clog.pipeline import costs
from clog.pipeline.stats import wilson


def test_runs_for_halfwidth_is_the_smallest_sufficient_n():
    n = costs.runs_for_halfwidth(0.05)
    lo, hi = wilson(n / 2, n)
    lo1, hi1 = wilson((n - 1) / 2, n - 1)
    assert (hi - lo) / 2 <= 0.05 < (hi1 - lo1) / 2
    assert 370 < n < 390  # ~ z^2 / (4 h^2) = 384


def test_runs_for_a_total_error_need_the_bias_below_it():
    assert math.isinf(costs.runs_for_total(0.05, 0.05)) and math.isinf(
        costs.runs_for_total(0.05, 0.2)
    )
    n = costs.runs_for_total(0.05, 0.03)
    assert n == costs.runs_for_halfwidth(0.04)  # sqrt(0.05^2 - 0.03^2)


def test_convergence_and_cost_follow_the_realizations():
    rows = [
        dict(model=m, variant="", D=2.0, mu=0.1, point_id=i, seed=1, r=r,
             outcome=JAMMED if r % 3 else FLOWED, cpu_s=c)
        for i, (m, c, n) in enumerate((("ca", 0.001, 60), ("dem", 2.0, 12))) for r in range(n)
    ]  # fmt: skip
    df = pd.DataFrame(rows)
    conv = costs.convergence(df[df["model"] == "ca"], label="CA")
    ca = conv["CA D=2 mu=0.1"]
    assert ca["n"].tolist() == list(range(1, 61))
    np.testing.assert_allclose(ca["cpu_s"], 0.001 * np.arange(1, 61))
    k = np.cumsum([1 if r % 3 else 0 for r in range(60)])
    lo, hi = wilson(k, np.arange(1, 61))
    np.testing.assert_allclose(ca["halfwidth"], (hi - lo) / 2)
    cost = costs.cost_table(df).set_index("model")
    assert cost.loc["dem", "dem_over_ca"] == pytest.approx(2000.0)
    assert cost.loc["ca", "cpu_for_target"] == pytest.approx(0.001 * costs.runs_for_halfwidth())
    cheaper = costs.cheaper_at_equal_error(cost.reset_index(), {"raw CA": 0.03, "bad": 0.2})
    n_dem = costs.runs_for_halfwidth()
    runs, ratio = cheaper["raw CA"]
    assert runs == costs.runs_for_total(0.05, 0.03)
    assert ratio == pytest.approx(n_dem * 2.0 / (runs * 0.001))
    assert math.isinf(cheaper["bad"][0]) and math.isnan(cheaper["bad"][1])


def test_open_cpu_share_counts_every_realization_of_an_open_point():
    rows = [dict(point_id=1, outcome=o, cpu_s=1.0) for o in (JAMMED, FLOWED, UNSTABLE)]  # p = 1/2
    rows += [dict(point_id=2, outcome=JAMMED, cpu_s=2.0) for _ in range(3)]  # p = 1: settled
    rows += [dict(point_id=3, outcome=UNSTABLE, cpu_s=5.0)]  # no P_jam: outside
    assert costs.open_cpu_share(pd.DataFrame(rows)) == pytest.approx(3.0 / 14.0)
