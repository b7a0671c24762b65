import numpy as np
import pandas as pd
import pytest

from clog.pipeline.errors import ClogError
from clog.pipeline.refine import next_target
from clog.pipeline.stats import logistic
from clog.pipeline.transition import band, choose_points, fit_map


def synthetic_map(d50_of_mu, width=0.35, runs=200, seed=5):
    """A CA-like point table whose true D50(mu) is known."""
    rng = np.random.default_rng(seed)
    rows = []
    for mu in np.round(np.arange(0.0, 1.01, 0.1), 10):
        for D in np.arange(1.0, 6.01, 0.25):
            k = rng.binomial(runs, logistic(D, d50_of_mu(mu), width))
            rows.append({"D": D, "mu": mu, "n_jammed": k, "n_flowed": runs - k, "n_timeout": 0})
    return pd.DataFrame(rows)


def d50_true(mu):
    return 2.2 + 2.5 * mu


def test_fit_map_recovers_the_known_transition_line():
    fits = fit_map(synthetic_map(d50_true))
    assert fits["ok"].all()
    err = fits["D50"] - d50_true(fits["mu"])
    assert np.all(np.abs(err) < 3 * fits["D50_se"] + 1e-6)
    assert np.all(fits["D50_se"] < 0.05)


def test_points_span_the_band_of_each_requested_mu():
    table = synthetic_map(d50_true)
    pts = choose_points(table, [0.18, 0.5], n_points=3)
    assert sorted(set(pts["mu_ca"])) == [0.2, 0.5]  # nearest grid values
    for mu, g in pts.groupby("mu_ca"):
        D = np.sort(g["D_ca"].to_numpy())
        assert len(D) == 3
        assert D[1] == pytest.approx(d50_true(mu), abs=0.1)
        # the ends sit where the true curve is near 0.9 and 0.1
        assert logistic(D[0], d50_true(mu), 0.35) == pytest.approx(0.9, abs=0.05)
        assert logistic(D[-1], d50_true(mu), 0.35) == pytest.approx(0.1, abs=0.05)


def test_band_of_a_fit():
    lo, hi = band({"ok": True, "D50": 3.0, "width": 0.5}, p_lo=0.1)
    assert logistic(lo, 3.0, 0.5) == pytest.approx(0.9)
    assert logistic(hi, 3.0, 0.5) == pytest.approx(0.1)


def test_no_transition_is_a_clear_error():
    table = synthetic_map(lambda mu: 50.0)  # everything jams in the screened range
    with pytest.raises(ClogError, match="no jamming transition at mu = 0.5"):
        choose_points(table, [0.5], 3)


def test_next_target_grows_until_the_interval_is_tight():
    assert next_target(10, 5, 10, 0.05, 400) == 20  # doubling at most
    assert next_target(300, 150, 300, 0.05, 400) == 380  # predicted need, below 2n
    assert next_target(380, 190, 380, 0.05, 1000) == 384  # +4 at least when still too wide
    assert next_target(400, 200, 400, 0.05, 400) == 400  # capped
    assert next_target(50, 0, 50, 0.05, 400) == 50  # Wilson half-width 0.036: done


def test_a_map_too_sharp_to_fit_still_gives_a_band():
    from clog.pipeline.stats import fit_transition
    from clog.pipeline.transition import empirical_band

    D = np.arange(1.0, 4.01, 0.5)
    k = np.array([100, 100, 100, 0, 0, 0, 0])
    assert not fit_transition(D, k, np.full(7, 100))["ok"]  # separated: no finite error
    assert empirical_band(D, k / 100) == (2.0, 2.5)
    rows = [
        {"D": d, "mu": 0.5, "n_jammed": kk, "n_flowed": 100 - kk, "n_timeout": 0}
        for d, kk in zip(D, k, strict=True)
    ]
    pts = choose_points(pd.DataFrame(rows), [0.5], 3)
    assert pts["D_ca"].tolist() == [2.0, 2.25, 2.5]
