"""clog calibrate: the maximum-likelihood fit, its intervals, the study round trip, bad input."""

import math

import numpy as np
import pandas as pd
import pytest

from cli_helpers import invoke, one_line_error
from clog.ca import CAParams, run_batch
from clog.ca.params import friction_share
from clog.outcomes import Outcome
from clog.pipeline import calibrate as cb
from clog.pipeline.errors import ClogError
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.rng import seeds
from standin import StandIn

TRUTH = {"mu_c": 0.3, "span_gain": 1.5, "span_width": 0.2}


def _standin_p(values, mu, D):
    """A CA stand-in with known parameters: P_jam logistic in D, D50 = 2 + gain F(mu), width
    span_width (the calibration's transforms and intervals see the same parameter names)."""
    f = np.array([friction_share(float(m), values["mu_c"]) for m in mu])
    d50 = 2.0 + values["span_gain"] * f
    return 1.0 / (1.0 + np.exp((D - d50) / values["span_width"]))


def _synthetic(rng, n=40):
    mu = np.repeat([0.2, 0.5, 0.9], 7)
    D = np.concatenate(
        [np.linspace(2.1, 3.4, 7), np.linspace(2.4, 3.9, 7), np.linspace(2.6, 4.1, 7)]
    )
    k = rng.binomial(n, _standin_p(TRUTH, mu, D))
    return pd.DataFrame({"mu": mu, "D": D, "k": k, "n": n})


def test_the_fit_recovers_known_parameters_within_their_intervals():
    covered = {k: 0 for k in TRUTH}
    trials = 20
    for seed in range(trials):
        counts = _synthetic(np.random.default_rng(seed))
        start = cb.start_values({"mu_c": 0.6, "span_gain": 1.0, "span_width": 0.4})
        cal = cb.fit(
            counts,
            predict=lambda v, c=counts: _standin_p(v, c["mu"], c["D"]),
            start=start,
            free=tuple(TRUTH),
            max_evaluations=400,
        )
        assert cal.nll < cal.nll_start
        for k, v in TRUTH.items():
            assert cal.low[k] < cal.values[k] < cal.high[k]
            covered[k] += cal.low[k] <= v <= cal.high[k]
    # 95 % intervals: at 20 trials, 16 or fewer covering has probability < 2 % per parameter
    assert all(c >= 17 for c in covered.values()), covered


def test_the_fit_recovers_the_cas_own_parameters_from_ca_data():
    """The CA itself as the 'DEM' at known span parameters: the fit on other seeds finds them."""
    truth = {"span_width": 0.3, "span_gain": 2.0, "span_max0": 2.0, "mu_c": 0.3, "p_rough": 0.6}
    base = {"n_grains": 60}
    D = np.arange(2.0, 4.01, 0.25)
    mu = np.full(D.size, 0.5)
    k = []
    for d in D:
        p = CAParams(D=float(d), mu=0.5, **base, **truth)
        res = run_batch(p, seeds("ca", p, 99, 0, 200), n_threads=2)
        k.append(int(np.count_nonzero(res["outcome"] == int(Outcome.JAMMED))))
    counts = pd.DataFrame({"mu": mu, "D": D, "k": k, "n": 200})
    start = cb.start_values({**truth, "span_gain": 1.5, "span_width": 0.5}, base)
    cal = cb.fit(
        counts,
        start=start,
        free=("span_gain", "span_width"),
        base=base,
        runs=200,
        workers=2,
        max_evaluations=60,
    )
    for name in ("span_gain", "span_width"):
        assert cal.low[name] <= truth[name] <= cal.high[name], (name, cal.table())
    assert cal.values["p_rough"] == truth["p_rough"]  # fixed parameters keep their start


def test_the_free_parameters_follow_the_data():
    two = pd.DataFrame({"mu": [0.25, 0.25, 0.75, 0.75], "D": [3, 3.5, 3, 3.5], "k": 1, "n": 2})
    assert cb.free_parameters(two) == cb.ALWAYS
    with_zero = pd.concat([two, two.assign(mu=0.0)])
    assert cb.free_parameters(with_zero) == cb.FRICTIONLESS + cb.ALWAYS
    many = pd.concat([two.assign(mu=m) for m in (0.2, 0.4, 0.6, 0.8)])
    assert cb.free_parameters(many)[-1] == "mu_shape"


def test_emulator_uses_common_random_numbers():
    emu = cb.Emulator([0.5, 0.5], [3.0, 4.0], {"n_grains": 60}, runs=50)
    a = emu.jams({})
    assert np.array_equal(a, emu.jams({}))  # same seeds whatever the trial
    strong = emu.jams({"p_geo": 0.9, "p_rough": 0.95})
    assert (strong >= a).all() and strong.sum() > a.sum()  # stronger holding: more jams


def test_emulator_jams_are_each_points_run_batch_jams():
    from clog.ca import CAParams, run_batch
    from clog.outcomes import JAMMED

    mu, D = [0.0, 0.25, 0.5, 0.5, 1.0], [1.5, 2.5, 3.0, 4.0, 3.5]
    values = {"p_geo": 0.1, "p_rough": 0.5, "span_width": 0.3}
    emu = cb.Emulator(mu, D, {"n_grains": 60}, runs=30, workers=2)
    want = [
        np.count_nonzero(run_batch(CAParams(D=d, mu=m, n_grains=60, **values), s, 1)["outcome"]
                         == JAMMED)
        for m, d, s in zip(mu, D, np.split(emu.states, len(mu)), strict=True)
    ]  # fmt: skip
    assert emu.jams(values).tolist() == want and 0 < sum(want) < 150


@pytest.mark.parametrize("n_threads", [1, 2, 3, 7])
def test_points_on_a_pool_give_the_one_call_results_whatever_the_threads(n_threads):
    from clog.ca import CAParams
    from clog.ca.run import grid_kernel_args, run_points
    from clog.rng import seeds

    base = CAParams(D=1.0, mu=0.0)
    Ds, mus = np.array([1.5, 2.0, 2.75, 3.0, 4.5]), np.array([0.0, 0.3, 0.5, 0.8, 1.0])
    counts = np.array([5, 0, 9, 1, 6])  # a point with none, and ranges that split points
    args = grid_kernel_args(base, Ds, mus)
    states = np.concatenate([seeds("ca", base, 4, 10 * k, 10 * k + c) for k, c in
                             enumerate(counts.tolist())])  # fmt: skip
    ref = run_points(*args, counts, states)
    res = cb.run_points_parallel(*args, counts, states, n_threads=n_threads)
    assert set(res) == set(ref) and len(res["cpu_s"]) == counts.sum()
    for key in ref:
        if key != "cpu_s":
            assert res[key].dtype == ref[key].dtype
            assert np.array_equal(ref[key], res[key], equal_nan=True), key
    with pytest.raises(ValueError, match="counts"):
        cb.run_points_parallel(*args, counts + 1, states, n_threads=n_threads)
    with pytest.raises(ValueError, match="n_threads"):
        cb.run_points_parallel(*args, counts, states, n_threads=0)


def test_neg_log_likelihood_is_the_binomial_one():
    p = np.array([0.2, 0.7])
    k, n = np.array([1, 3]), np.array([4, 5])
    want = -(1 * math.log(0.2) + 3 * math.log(0.8) + 3 * math.log(0.7) + 2 * math.log(0.3))
    assert cb.neg_log_likelihood(p, k, n) == pytest.approx(want)


@pytest.mark.parametrize(
    "counts, message",
    [
        (pd.DataFrame(columns=["mu", "D", "k", "n"]), "needs DEM realizations"),
        (pd.DataFrame({"mu": [0.5, 0.5, 0.75], "D": [3.0, 3.5, 3.0], "k": 1, "n": 2}),
         "mu = 0.75 has one"),
    ],
)  # fmt: skip
def test_unusable_counts_give_one_clear_error(counts, message):
    with pytest.raises(ClogError, match=message):
        cb.check_counts(counts)


# -- a study: screen, stand-in DEM, calibrate, calibrated screen, through the CLI ---------------


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A CA screen (40 grains) at three frictions, stand-in DEM points at two of them."""
    from clog.pipeline import models
    from clog.pipeline.store import Study
    from clog.pipeline.sweep import execute, plan

    path = tmp_path_factory.mktemp("cal") / "s"
    spec = ScreenSpec(
        D=tuple(np.arange(1.0, 5.01, 0.5)),
        mu=(0.25, 0.5, 0.75),
        runs=20,
        seed=1,
        ca={"n_grains": 40},
    )
    with LocalExecutor(2) as ex:
        run_screen(path, spec, ex)
        sd = StandIn(D50=2.0, w=0.2, slope=1.2)
        scenes = [
            models.MODELS["dem"].params(D=float(D), mu=mu, n_grains=40)
            for mu in (0.25, 0.5)
            for D in np.arange(2.0, 3.51, 0.25)
        ]
        with Study.open(path) as st:
            execute(st, plan(st, sd, scenes, runs=12, seed=1), ex)
    return path


@pytest.fixture(scope="module")
def calibrated(study):
    result = invoke(
        *["calibrate", "--study", str(study), "--runs", "40", "--evaluations", "25",
]
    )  # fmt: skip
    return study, result


def test_calibrate_writes_the_table_and_the_cross_validation(calibrated):
    from clog.pipeline.crossval import CV_COLUMNS
    from clog.pipeline.results import CalibrationResult
    from clog.pipeline.store import Study

    study, result = calibrated
    assert result.exit_code == 0, result.output
    table = pd.read_csv(study / "calibration.csv")
    assert list(table.columns) == ["parameter", "value", "low", "high", "free", "converged"]
    assert set(table["parameter"]) == set(cb.PARAMETERS)
    free = table[table["parameter"].isin(cb.ALWAYS)]
    assert free["free"].all() and not table.loc[~table["free"], "parameter"].isin(cb.ALWAYS).any()
    pinned = free.dropna(subset=["low", "high"])  # NaN: the Hessian is not positive definite
    assert (pinned["low"] <= pinned["value"]).all() and (pinned["value"] <= pinned["high"]).all()
    fixed = table[~table["parameter"].isin(cb.ALWAYS)]
    assert fixed[["low", "high"]].isna().all().all()  # not fitted: no interval
    cv = pd.read_csv(study / "calibration_cv.csv")
    cv["note"] = cv["note"].fillna("")
    assert list(cv["mu"]) == [0.25, 0.5] and list(cv.columns) == list(CV_COLUMNS)
    assert "leave-one-friction-out" in result.output
    with Study.open(study) as st:  # the stored result is the one written, whole
        stored = st.result("calibration", CalibrationResult)
    assert stored.fit.table()["value"].tolist() == pytest.approx(table["value"].tolist(), rel=1e-5)
    pd.testing.assert_frame_equal(stored.cv.reset_index(drop=True), cv, check_dtype=False)
    converged = "NOT CONVERGED" not in result.output
    assert bool(table["converged"].iloc[0]) == stored.fit.converged == converged


def test_calibrated_screen_sits_beside_the_raw_one(calibrated):
    study, _ = calibrated
    raw = pd.read_csv(study / "screen.csv")
    res = invoke(
        *[
            "screen",
            "--study",
            str(study),
            "--calibration",
            str(study),
            "--D",
            "1:5:0.5",
            "--mu",
            "0.25,0.5,0.75",
            "--runs",
            "20",
            "--grains",
            "40",
        ]
    )
    assert res.exit_code == 0, res.output
    cal = pd.read_csv(study / "screen_calibrated.csv")
    assert len(cal) == len(raw) and (study / "screen_calibrated_pjam.png").is_file()
    assert pd.read_csv(study / "screen.csv").equals(raw)  # the raw screen is untouched
    assert not np.allclose(cal["p_jam"], raw["p_jam"])


def test_the_refine_takes_the_calibrated_prior_and_does_not_calibrate(calibrated, tmp_path,
                                                                       monkeypatch):  # fmt: skip
    """A line the DEM has not run starts from the calibrated CA's D50 there (its calibrated
    screen's row of transition.csv); the refine runs the DEM only, so the calibration stays as
    it was, and the study says it was fitted to fewer DEM realizations than it now holds."""
    import shutil

    from clog.pipeline import refine as rf
    from clog.pipeline import transition as tr
    from clog.pipeline.config import from_dict
    from clog.pipeline.results import CalibrationResult
    from clog.pipeline.store import Study
    from clog.pipeline.study_results import load

    study = tmp_path / "s"
    shutil.copytree(calibrated[0], study)
    with Study.open(study) as st:
        before = st.result("calibration", CalibrationResult)
    cfg = from_dict(
        {"silo": {"n_grains": 40},
         "refine": {"mu": [0.5, 0.75], "min_runs": 4, "max_runs": 8, "budget": "2m"}}
    )  # fmt: skip
    monkeypatch.setattr(rf, "get_model", lambda name: StandIn(D50=2.0, w=0.2, slope=1.2))
    ca, cal_id = cb.calibrated_ca(study)
    with LocalExecutor(2) as ex:
        spec = ScreenSpec(D=tuple(np.arange(1.0, 5.01, 0.25)), mu=(0.25, 0.5, 0.75), runs=20,
                          seed=1, ca={"n_grains": 40, **ca})  # fmt: skip
        calibrated_screen = run_screen(study, spec, ex, kind="screen_calibrated",
                                       calibration_id=cal_id)  # fmt: skip
        result = rf.run_refine(study, cfg, ex)
    lines = result.lines.set_index("mu")
    assert lines.loc[0.5, "prior"] == "raw CA"  # measured by the DEM before: the raw CA stays
    assert lines.loc[0.75, "prior"] == "calibrated CA"  # no DEM data there before
    want = tr.at_friction(calibrated_screen.transition, 0.75)
    assert lines.loc[0.75, "prior_D50"] == pytest.approx(want)
    with Study.open(study) as st:
        after = st.result("calibration", CalibrationResult)
        note = load(st).calibration_dem_note()
    assert after.id == before.id and after.fit.values == before.fit.values
    assert "rerun clog calibrate" in note


def test_a_held_out_friction_is_never_seen_by_its_fold(calibrated, tmp_path):
    """Tampering: flip every DEM outcome at mu = 0.5 in a copy of the study and calibrate it
    again. The full fit changes, but the fold that holds mu = 0.5 out fits the other frictions
    alone, from the screen's CA: its prediction of mu = 0.5 is the same, bit for bit."""
    import shutil
    import sqlite3

    from clog.pipeline.results import CalibrationResult
    from clog.pipeline.store import DB_NAME, Study

    study = tmp_path / "s"
    shutil.copytree(calibrated[0], study)
    with Study.open(study) as st:
        before = st.result("calibration", CalibrationResult)
    con = sqlite3.connect(study / DB_NAME)
    con.execute(
        "UPDATE realizations SET outcome = 1 - outcome WHERE outcome IN (0, 1) AND point_id IN"
        " (SELECT point_id FROM points WHERE model = 'dem' AND mu = 0.5)"
    )
    con.commit()
    con.close()
    res = invoke(*["calibrate", "--study", str(study), "--runs", "40", "--evaluations", "25"])
    assert res.exit_code == 0, res.output
    with Study.open(study) as st:
        after = st.result("calibration", CalibrationResult)
    assert after.fit.values != before.fit.values  # the full fit saw the flipped outcomes
    b, a = (r.cv.set_index("mu") for r in (before, after))
    assert a.loc[0.5, "D50_cal"] == b.loc[0.5, "D50_cal"] and a.loc[0.5, "predictable"]
    assert a.loc[0.5, "D50_dem"] != b.loc[0.5, "D50_dem"]  # the DEM's own D50 did move
    cv = pd.read_csv(study / "calibration_cv.csv").set_index("mu")
    assert cv.loc[0.5, "D50_cal"] == pytest.approx(b.loc[0.5, "D50_cal"], rel=1e-5)


def test_a_friction_only_its_own_data_constrain_is_not_predictable():
    """Without mu = 0 in the training data, p_geo and span_max0 are fixed at the raw CA's: the
    mu = 0 fold is no prediction of the calibrated CA, and says so."""
    from clog.pipeline.crossval import cross_validate

    rng = np.random.default_rng(5)
    rows = []
    for mu in (0.0, 0.25, 0.5):
        for D in np.arange(1.5, 4.01, 0.5):
            p = 1 / (1 + np.exp((D - (1.9 + 2 * mu)) / 0.2))
            rows.append((mu, D, int(rng.binomial(8, p)), 8))
    counts = pd.DataFrame(rows, columns=["mu", "D", "k", "n"])
    full = cb.fit(counts, runs=20, max_evaluations=5, intervals=False, base={"n_grains": 40})
    assert {"p_geo", "span_max0"} <= set(full.free)
    table, _ = cross_validate(counts, full, {"n_grains": 40}, runs=20, max_evaluations=3,
                              d50_runs=40)  # fmt: skip
    t = table.set_index("mu")
    assert not t.loc[0.0, "predictable"] and math.isnan(t.loc[0.0, "D50_cal"])
    assert "p_geo, span_max0" in t.loc[0.0, "note"] and math.isfinite(t.loc[0.0, "D50_raw"])
    assert t.loc[0.25, "predictable"] and math.isfinite(t.loc[0.25, "D50_cal"])


def test_the_span_table_gives_s_max_and_the_d50_without_the_span_limit():
    """S_max(mu) is span_max0 + span_gain F(mu); with the span limit the CA's D50 stays below
    S_max, without it (span_width = 0) the same CA's holding rule alone lets wider arches
    form, so its D50 is the larger."""
    from clog.ca.params import friction_share
    from clog.pipeline.crossval import ca_d50, span_table

    values = {"p_geo": 0.06, "p_rough": 0.6, "mu_c": 0.3, "mu_shape": 1.0, "span_width": 0.1,
              "span_max0": 2.0, "span_gain": 0.8}  # fmt: skip
    t = span_table(values, {"n_grains": 40}, [0.5], runs=80, workers=2)
    (r,) = t.itertuples()
    assert r.S_max == pytest.approx(2.0 + 0.8 * friction_share(0.5, 0.3, 1.0))
    on = ca_d50(values, 0.5, {"n_grains": 40}, runs=80, workers=2)
    assert on.D50_high < r.S_max < r.D50_free_low  # the limit sets this CA's transition
    assert list(t.columns) == ["mu", "S_max", "D50_free", "D50_free_low", "D50_free_high"]


def test_bad_calibration_input_gives_one_line(tmp_path, study):
    missing = invoke(*["calibrate", "--study", str(tmp_path / "nope")])
    one_line_error(missing, "no clog study")
    spec = ScreenSpec(D=(2.0, 3.0), mu=(0.5,), runs=5, seed=1, ca={"n_grains": 40})
    with LocalExecutor(1) as ex:
        run_screen(tmp_path / "screen_only", spec, ex)
    one_line_error(
        invoke(*["calibrate", "--study", str(tmp_path / "screen_only")]), "no DEM realizations"
    )
    one_line_error(
        invoke(
            *[
                "screen",
                "--study",
                str(tmp_path / "x"),
                "--calibration",
                str(tmp_path / "screen_only"),
            ]
        ),
        "has no calibration",
    )
    one_line_error(invoke(*["calibrate", "--study", str(study), "--runs", "0"]), "runs")
    one_line_error(invoke(*["calibrate", "--study", str(study), "--d50-runs", "5"]), "d50-runs")


# -- validation on the DEM reference data (tests/data/dem_reference.csv) ---------------------------

DATA = __import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "dem_reference.csv"


@pytest.mark.validate
def test_calibrated_ca_predicts_held_out_dem_frictions_better_than_the_raw_ca():
    """Fitted on the DEM at mu = 0.25 and 0.75 only (reference scene, 40 runs per point), the
    calibrated CA predicts mu = 0.5 and 1 better than the raw CA, and within 0.4 d in D50
    and 0.25 in P_jam at 80 % of the held-out points with DEM P_jam in (0.05, 0.95); mu = 0,
    whose parameters nothing in the training data fits, is not predictable
    (bench/bench_calibration.py checks its tighter goals with more CA runs)."""
    counts = cb.dem_counts(pd.read_csv(DATA))
    train = counts[counts["mu"].isin([0.25, 0.75])]
    test = counts[counts["mu"].isin([0.0, 0.5, 1.0])]
    from clog.pipeline.crossval import predict_held_out

    cal, table, _ = predict_held_out(train, test, runs=200, workers=2, max_evaluations=120)
    assert list(table["mu"]) == [0.0, 0.5, 1.0]
    assert table["predictable"].tolist() == [False, True, True]  # nothing fits p_geo at mu = 0
    table = table[table["predictable"]]
    err_cal, err_raw = table["err_D50_cal"].abs(), table["err_D50_raw"].abs()
    assert (err_cal <= 0.4).all(), table
    assert err_cal.mean() < err_raw.mean(), table
    inside = table["points_inside"]
    assert inside.sum() >= 6
    pooled = {
        k: (table[f"mae_pjam_{k}"].fillna(0) * inside).sum() / inside.sum() for k in ("raw", "cal")
    }
    assert pooled["cal"] < pooled["raw"], table
    # the share of held-out points within 0.25 (recomputed per point from the emulator)
    test = test[test["mu"] > 0]
    emu = cb.Emulator(test["mu"], test["D"], runs=200)
    p_cal = emu.jams(cal.values) / 200
    p_dem = (test["k"] / test["n"]).to_numpy()
    m = (p_dem > 0.05) & (p_dem < 0.95)
    assert (np.abs(p_cal - p_dem)[m] <= 0.25).mean() >= 0.8


def test_a_parameter_the_likelihood_does_not_see_gets_no_interval_and_is_named():
    """Where the information matrix is not positive definite every error is NaN (no covariance
    comes from an indefinite one) and the parameters along its flat directions are named."""
    se, loose = cb._standard_errors(lambda x: 3 * x[0] ** 2 + 0.0 * x[1] + x[2] ** 2,
                                    np.zeros(3), h=0.1)  # fmt: skip
    assert np.isnan(se).all() and loose == [1]
    se, loose = cb._standard_errors(lambda x: x[0] ** 2 + 4 * x[1] ** 2, np.zeros(2), h=0.1)
    assert se == pytest.approx([math.sqrt(0.5), math.sqrt(1 / 8)]) and loose == []
    se, loose = cb._standard_errors(lambda x: (x[0] - x[1]) ** 2, np.zeros(2), h=0.1)
    assert np.isnan(se).all() and loose == [0, 1]  # only their difference is pinned down


def test_dem_counts_read_outcome_codes_and_names():
    rows = pd.DataFrame({"mu": 0.5, "D": [3.0, 3.0, 3.0, 3.5], "outcome": [0, 1, 3, 0]})
    want = pd.DataFrame({"mu": [0.5, 0.5], "D": [3.0, 3.5], "k": [1, 1], "n": [2, 1]})
    pd.testing.assert_frame_equal(cb.dem_counts(rows), want)
    names = rows.assign(outcome=[Outcome(o).name for o in rows["outcome"]])
    pd.testing.assert_frame_equal(cb.dem_counts(names), want)


def test_the_start_keeps_the_raw_cas_frictionless_d50():
    """Switching the span limit on at the start values does not move the frictionless D50."""
    from clog.pipeline.crossval import ca_d50

    grid = np.arange(1.5, 2.3, 1 / 32)
    raw = ca_d50({}, 0.0, runs=800, seed=5, workers=2, grid=grid).D50
    start = ca_d50(cb.start_values(), 0.0, runs=800, seed=5, workers=2, grid=grid).D50
    assert abs(start - raw) < 0.05, (raw, start)


def test_calibration_realizations_count_what_a_calibration_runs(study, tmp_path, monkeypatch):
    """Every fit stopped at its evaluation limit: the bound is the count, realization for
    realization, of the fit, its intervals, the folds' fits, predictions and D50s."""
    import shutil

    path = tmp_path / "s"
    shutil.copytree(study, path)
    ran = []
    real = cb.run_points_parallel

    def counted(iargs, fargs, thr, counts, states, n_threads=None):
        ran.append(len(states))
        return real(iargs, fargs, thr, counts, states, n_threads=n_threads)

    monkeypatch.setattr(cb, "run_points_parallel", counted)
    result = cb.calibrate_study(path, runs=20, workers=2, max_evaluations=4, d50_runs=40)
    cal = result.fit
    m = len(cal.free)
    assert cal.evaluations == 1 + 4 + cb.hessian_evaluations(m) and not cal.converged
    from clog.pipeline.store import Study

    with Study.open(path) as st:
        counts, _ = cb.study_dem_counts(st)
    expected = cb.calibration_realizations(counts["mu"], 20, 4, d50_runs=40)
    assert sum(ran) == expected
    assert result.d50_runs == 40 and result.cross_validated
    per_d50 = cb.D50_COARSE.size * 20 + cb.D50_FINE.size * 40  # one span-table D50 a friction
    assert cb.calibration_realizations(counts["mu"], 20, 4, cv=False, d50_runs=40) == (
        (1 + 4 + cb.hessian_evaluations(m)) * 20 * len(counts) + 2 * per_d50
    )
    assert cb.calibration_realizations([], 20, 4) == 0
