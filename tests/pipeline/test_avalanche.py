"""clog avalanche: the recirculating sweep in a study, its tables, resume, faults, bad input."""

import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from cli_helpers import invoke, one_line_error
from clog.ca.flow import CAFlowParams, run_flow
from clog.flow import segment
from clog.pipeline.avalanche import AVALANCHE_COLUMNS, AvalancheSpec, runs_of
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.store import Study
from clog.rng import seeds

ARGS = ["--D", "3,4", "--mu", "0.5", "--sigma", "0,0.01", "--tap", "0,1", "--avalanches", "60",
        "--runs", "2", "--grains", "400"]  # fmt: skip


def run(out, workers):
    """The ARGS sweep into ``out``; it warns that the sigma = 0, tap = 0 corner is left out
    (nothing would unclog it)."""
    with pytest.warns(UserWarning, match="left out"):
        res = invoke("avalanche", *ARGS, "--study", out, "--workers", workers)
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("av") / "study"
    run(out, 2)
    return out


def test_tables_hold_every_avalanche_of_the_stored_runs(study):
    av = pd.read_csv(study / "avalanches.csv")
    sm = pd.read_csv(study / "avalanche_summary.csv")
    assert list(av.columns) == list(AVALANCHE_COLUMNS)
    assert len(sm) == 2 * 3  # D x (sigma, tap) without the (0, 0) corner
    assert not ((sm["sigma"] == 0) & (sm["tap"] == 0)).any()
    # each run: its first avalanche discarded, 60 kept, the last cut by the end
    per_run = av.groupby(["point_id", "realization"])
    assert (per_run["kept"].sum() == 60).all()
    assert (av.loc[av["index"] == 0, "kept"] == False).all()  # noqa: E712
    assert (sm["n_avalanches"] == 120).all() and (sm["n_first_discarded"] == 2).all()
    assert (sm["time_unit"] == "CA step").all()
    # recomputed from a run of the same seed outside the store: identical avalanches
    with Study.open(study) as st:
        runs = runs_of(st, "ca_flow")
    row = runs.iloc[0]
    p = CAFlowParams(**row["params"])
    rec = run_flow(p, seeds("ca_flow", row["params"], 1, row["r"], row["r"] + 1)[0])
    assert np.array_equal(rec.exit_steps, row["exits"])
    a = segment(rec.exit_steps, rec.end_step, p.gap)
    mine = av[(av["point_id"] == row["point_id"]) & (av["realization"] == row["r"])]
    assert mine["size"].tolist() == a.size.tolist()


def test_summary_statistics_are_the_kept_rows(study):
    from clog.pipeline import flowstats as fs

    av = pd.read_csv(study / "avalanches.csv")
    sm = pd.read_csv(study / "avalanche_summary.csv")
    r = sm.iloc[0]
    k = av[(av["point_id"] == r["point_id"]) & av["kept"]]
    m = fs.mean_size(k["size"].to_numpy())
    assert r["mean_size"] == pytest.approx(m.value)
    assert r["mean_size_low"] < r["mean_size"] < r["mean_size_high"]
    assert (sm["flow_rate"] > 0).all()
    # <s> grows with D at every (sigma, tap): disjoint intervals
    for _, g in sm.groupby(["sigma", "tap"]):
        g = g.sort_values("D")
        assert g["mean_size_high"].iloc[0] < g["mean_size_low"].iloc[1]


def test_rerun_resumes_with_nothing_to_do_and_the_same_tables(study):
    before = (study / "avalanches.csv").read_text()
    run(study, 1)
    assert (study / "avalanches.csv").read_text() == before
    with Study.open(study) as st:
        assert st.count("ca_flow") == 6 * 2


def test_same_seed_same_runs_whatever_the_workers(tmp_path, study):
    out = tmp_path / "one"
    run(out, 1)
    a = pd.read_csv(out / "avalanches.csv").drop(columns="point_id")
    b = pd.read_csv(study / "avalanches.csv").drop(columns="point_id")
    pd.testing.assert_frame_equal(a, b)


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path, study):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "clog", "avalanche", *ARGS, "--study", str(out), "--workers", "1"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        if (out / "study.sqlite").exists():
            try:
                with Study.open(out) as st:
                    if st.count("ca_flow") >= 2:
                        break
            except Exception:  # the schema is being created
                pass
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    with Study.open(out) as st:
        assert 2 <= st.count("ca_flow") < 12  # killed in the middle of the work
    run(out, 2)
    a = pd.read_csv(out / "avalanches.csv").drop(columns="point_id")
    b = pd.read_csv(study / "avalanches.csv").drop(columns="point_id")
    pd.testing.assert_frame_equal(a, b)


def test_the_report_draws_the_avalanche_section(study):
    res = invoke("report", "--study", study)
    assert res.exit_code == 0, res.output
    html = (study / "report" / "report.html").read_text()
    assert "Intermittent flow" in html and "no DEM avalanche runs" not in html  # text in a png
    for name in ("avalanche_size_vs_D2", "avalanche_sizes", "arrest_survival", "alpha_vs_sigma",
                 "flow_rate_vs_D"):  # fmt: skip
        assert (study / "report" / f"{name}.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--sigma", "-0.1"], ["sigma"]),
        (["--tap", "-1"], ["tap"]),
        (["--avalanches", "0"], ["avalanches"]),
        (["--sigma", "0", "--tap", "0"], ["never break"]),
        (["--D", "-3"], ["D"]),
        (["--mu", "nan"], ["mu"]),
        (["--silo", "flat", "--width", "3"], ["width"]),
        (["--width", "20"], ["--silo flat"]),
        (["--runs", "0"], ["runs"]),
        (["--mu-wall", "-0.2"], ["mu_wall"]),
        (["--model", "dem", "--mu-wall", "nan"], ["mu_wall"]),
    ],
)
def test_bad_input_is_one_line_and_stores_nothing(tmp_path, args, needles):
    out = tmp_path / "bad"
    res = invoke("avalanche", "--D", "3", "--avalanches", "5", "--study", out, *args)
    one_line_error(res, *needles)
    assert not (out / "study.sqlite").exists()


@pytest.mark.parametrize("command", [["refine"], ["calibrate"]])
def test_an_avalanche_study_read_as_a_screen_is_one_line(study, command):
    before = (study / "study.sqlite").read_bytes()
    res = invoke(*command, "--study", study)
    one_line_error(res, "avalanche study")
    assert (study / "study.sqlite").read_bytes() == before


def test_spec_refuses_unknown_model():
    with pytest.raises(Exception, match="model"):
        AvalancheSpec("lbm", (3.0,), (0.5,)).points()


def test_executor_runs_the_spec_directly(tmp_path):
    from clog.pipeline.avalanche import run_avalanche

    spec = AvalancheSpec("ca", (3.0,), (0.5,), avalanches=20, params={"n_grains": 200})
    with LocalExecutor(1) as ex:
        res = run_avalanche(tmp_path / "s", spec, ex)
        av, sm = res.avalanches, res.summary
    assert sm["n_avalanches"].item() == 20 and av["kept"].sum() == 20


# the arrest-time tail and the flow rate of the summary -------------------------------------


def streams(tag: int, n: int):
    return [np.random.default_rng(s) for s in np.random.SeedSequence([15, tag]).spawn(n)]


def pareto(rng, n, alpha, t0=1.0):
    return t0 * (1.0 - rng.random(n)) ** (-1.0 / (alpha - 1.0))


def one_point(times, censored=None, model="dem_flow", gap=2.0):
    """An avalanche table of one point whose arrests (after the first avalanche, whose own
    arrest is left out by the statistics) last ``times``."""
    n = len(times)
    c = np.zeros(n, bool) if censored is None else np.asarray(censored, bool)
    return pd.DataFrame({
        "point_id": 1, "model": model, "D": 3.0, "mu": 0.5, "sigma": 0.5, "tap": 0.0,
        "gap": gap, "realization": 0, "index": np.arange(n + 1), "size": 10,
        "arrest_time": np.concatenate([[gap + 1.0], times]),
        "censored": np.concatenate([[False], c]), "kept": np.arange(n + 1) > 0,
    })[list(AVALANCHE_COLUMNS)]  # fmt: skip


def test_arrests_of_one_duration_get_no_alpha_and_the_command_says_why(tmp_path):
    # the CA's defaults, taps every gap steps and no agitation: nearly every arrest lasts
    # 22 or 23 steps, set by the tap schedule; no tail exponent describes that
    out = tmp_path / "taps"
    res = invoke("avalanche", "--D", "4", "--mu", "0.5", "--avalanches", "200", "--study", out)
    assert res.exit_code == 0, res.output
    sm = pd.read_csv(out / "avalanche_summary.csv")
    av = pd.read_csv(out / "avalanches.csv")
    arrests = av.loc[av["index"] > 0, "arrest_time"].dropna()
    assert arrests.size >= 150 and np.mean((arrests >= 22) & (arrests <= 23)) > 0.9
    r = sm.iloc[0]
    assert np.isnan(r["alpha"]) and np.isnan(r["alpha_low"]) and np.isnan(r["alpha_high"])
    assert np.isnan(r["clogged"])  # neither verdict
    assert "do not spread" in r["alpha_note"]
    assert r["alpha_gof_p"] < 0.1  # the goodness-of-fit test rules the power law out as well
    assert "no alpha at D=4, mu=0.5, sigma=0, tap=1: the arrests do not spread" in res.output


def test_alpha_needs_scan_arrests_and_then_scans_t_min():
    from clog.pipeline.avalanche import SCAN_ARRESTS, summary_table

    t = pareto(np.random.default_rng(3), SCAN_ARRESTS, 2.5, 2.0)
    few = summary_table(one_point(t[:-1])).iloc[0]
    assert np.isnan(few["alpha"]) and few["clogged"] is None and np.isnan(few["t_min"])
    assert few["alpha_note"] == (
        f"{SCAN_ARRESTS - 1} arrests: alpha needs {SCAN_ARRESTS} to choose t_min and test the"
        " power law"
    )
    enough = summary_table(one_point(t)).iloc[0]
    assert enough["t_min"] in t and enough["n_tail"] >= 20  # t_min from the scan, not the gap
    assert enough["alpha_gof_p"] >= 0.1 and enough["alpha_note"] == ""
    assert enough["alpha_low"] <= 2.5 <= enough["alpha_high"]


def test_alpha_is_left_empty_where_the_goodness_of_fit_test_rules_the_power_law_out():
    from clog.pipeline.avalanche import GOF_P, alpha_stats

    # CA arrests of one, two or three tap periods (each 22-23 or 42-43 or 62-63 steps): they
    # spread, but as a comb, not a power law
    rng = np.random.default_rng(4)
    t = rng.choice([22.0, 23, 42, 43, 62, 63], 400, p=[0.3, 0.15, 0.25, 0.15, 0.1, 0.05])
    r = alpha_stats(t, np.zeros(t.size, bool), resolution=1.0)
    assert r["alpha_gof_p"] < GOF_P and np.isnan(r["alpha"]) and r["clogged"] is None
    assert r["alpha_note"].startswith("not a power law: goodness-of-fit p = ")


def test_alpha_is_left_empty_for_a_narrow_cluster_of_arrests():
    from clog.pipeline.avalanche import MIN_SPAN, alpha_stats

    # DEM-like tapped arrests, continuous: 1, 2, 3 or 4 tap periods of 2 tau, each within
    # 0.02 tau; the scan finds a steep "power law" in the top cluster (alpha in the hundreds)
    rng = np.random.default_rng(5)
    periods = [(1, 200), (2, 100), (3, 60), (4, 40)]
    t = np.concatenate([2.0 * k + rng.normal(0, 0.02, m) for k, m in periods])
    r = alpha_stats(t, np.zeros(t.size, bool))
    assert np.isnan(r["alpha"]) and r["t_min"] > 7.5
    assert "do not spread" in r["alpha_note"] and f"needs {MIN_SPAN:g}" in r["alpha_note"]


def test_alpha_verdict_says_clogged_only_for_a_heavy_tail():
    from clog.pipeline.avalanche import alpha_stats

    rng = np.random.default_rng(5)
    verdict = {}
    for alpha in (1.5, 3.0):
        t = pareto(rng, 400, alpha, 2.0)
        end = 2.0 + rng.exponential(500.0, t.size)  # a few clogs unbroken at the run's end
        r = alpha_stats(np.minimum(t, end), end < t, n_boot=100)
        assert r["alpha_gof_p"] >= 0.1 and r["alpha_low"] <= alpha <= r["alpha_high"]
        verdict[alpha] = r["clogged"]
    assert verdict == {1.5: True, 3.0: False}


def test_alpha_interval_covers_the_exponent_of_true_power_law_tails():
    # body below t = 3 (no power law), censored power law above; alpha is reported where the
    # scan and the goodness-of-fit test accept the tail, and then covers at about its level
    from clog.pipeline.avalanche import alpha_stats

    given = covered = 0
    trials = streams(6, 150)
    for rng in trials:
        t = np.concatenate([rng.uniform(1, 3, 50), pareto(rng, 100, 2.5, 3.0)])
        c = rng.exponential(200.0, t.size)
        r = alpha_stats(np.minimum(t, c), c < t, n_boot=40)
        if np.isfinite(r["alpha"]):
            given += 1
            covered += r["alpha_low"] <= 2.5 <= r["alpha_high"]
    cov = stats.binomtest(covered, given).proportion_ci(0.99)
    print(f"alpha_stats: alpha given for {given}/{len(trials)}, coverage {covered / given:.3f}")
    assert given >= 0.8 * len(trials)
    # the interval is conditional on the scanned t_min, whose choice costs it a few points of
    # coverage (0.90-0.93 at 0.95: flowstats.power_law_tail)
    assert cov.low <= 0.95 and cov.high >= 0.90


def flowing_runs(rng, D, W, t_run=60.0, dt=1e-3, gap=2.0):
    """runs_of-like rows: one run per D of Poisson exits at W(D) grains per unit time (exits
    in whole steps of dt), long enough not to clog."""
    rows = []
    for i, (d, w) in enumerate(zip(D, W, strict=True)):
        steps = np.round(np.cumsum(rng.exponential(1 / w, int(w * t_run))) / dt).astype(np.int64)
        rows.append({
            "point_id": i + 1, "D": float(d), "mu": 0.5, "r": 0, "seed": 1, "outcome": 0,
            "params": {"gap": gap, "sigma": 0.5, "tap": 0.0}, "exits": steps,
            "taps": np.empty(0, np.int64), "end_step": int(steps[-1] + 10), "dt": dt,
            "n_grains": 1000, "cpu_s": 0.0,
        })  # fmt: skip
    return pd.DataFrame(rows)


def test_beverloo_of_weighs_by_one_sigma_errors_not_interval_half_widths():
    from clog.pipeline.avalanche import beverloo_of

    C, k, b = 1.3, 1.2, 1.5
    D = np.arange(5.0, 13.0)
    fits = []
    for rng in streams(7, 150):
        W0 = C * (D - k) ** b
        sigma = 0.02 * W0  # known: the summary's standard errors
        W = W0 + sigma * rng.standard_normal(D.size)
        half = stats.t.ppf(0.975, 9) * sigma  # the 95 % batch-means half-widths, 2.26 sigma
        fits.append(beverloo_of(pd.DataFrame({
            "D": D, "flow_rate": W, "flow_rate_low": W - half, "flow_rate_high": W + half,
            "flow_rate_se": sigma,
        })))  # fmt: skip
    chi2 = np.mean([f.free.chi2_red for f in fits])
    hits = {
        name: sum(getattr(f.free, name).low <= truth <= getattr(f.free, name).high for f in fits)
        for name, truth in (("b", b), ("k", k), ("C", C))
    }
    print(f"beverloo_of, known errors: mean chi2_red {chi2:.2f}, coverage", hits, "of", len(fits))
    assert 0.75 <= chi2 <= 1.3  # half-widths as errors would give 1/2.26^2 = 0.2
    for name, h in hits.items():
        cov = stats.binomtest(h, len(fits)).proportion_ci(0.99)
        assert cov.low <= 0.95 <= cov.high, (name, h)


def test_beverloo_of_the_summary_of_flowing_runs():
    # the bench's and the figure's path: runs -> summary_table (W and its batch-means standard
    # error) -> beverloo_of; the errors are estimated from 10 blocks a run, so the standardised
    # residuals are Student t with 9 degrees of freedom and chi2_red about 9/7
    from clog.pipeline.avalanche import avalanche_table, beverloo_of, summary_table

    D = np.arange(5.0, 13.0)
    W = 1.3 * (D - 1.2) ** 1.5
    fits = []
    for rng in streams(8, 25):
        runs = flowing_runs(rng, D, W)
        sm = summary_table(avalanche_table(None, "dem_flow", runs=runs), runs)
        half = 0.5 * (sm["flow_rate_high"] - sm["flow_rate_low"])
        assert np.allclose(half, stats.t.ppf(0.975, 9) * sm["flow_rate_se"])
        fits.append(beverloo_of(sm))
    chi2 = np.mean([f.b32.chi2_red for f in fits])
    print(f"beverloo_of(summary): mean chi2_red {chi2:.2f} (b = 3/2, the true law)")
    assert 0.85 <= chi2 <= 1.8  # weighted by the half-widths it would be about 0.25


def test_pooled_flow_rate_interval_stays_in_its_range():
    from clog.pipeline.avalanche import avalanche_table, summary_table

    # two runs whose exits, after the skipped first 10 %, bunch into one block of ten: the
    # symmetric interval would go below 0
    steps = np.concatenate([np.full(25, 1000), np.full(200, 10), np.full(20, 9000)]).cumsum()
    runs = pd.DataFrame([{
        "point_id": 1, "D": 3.0, "mu": 0.5, "r": r, "seed": 1, "outcome": 0,
        "params": {"gap": 10.0, "sigma": 0.5, "tap": 0.0}, "exits": steps,
        "taps": np.empty(0, np.int64), "end_step": int(steps[-1] + 500), "dt": 1e-3,
        "n_grains": 1000, "cpu_s": 0.0,
    } for r in (0, 1)])  # fmt: skip
    sm = summary_table(avalanche_table(None, "dem_flow", runs=runs), runs).iloc[0]
    assert sm["flow_rate"] - 2 * sm["flow_rate_se"] < 0
    assert sm["flow_rate_low"] == 0.0 < sm["flow_rate"] < sm["flow_rate_high"]
