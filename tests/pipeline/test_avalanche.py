"""clog avalanche: the recirculating sweep in a study, its tables, resume, faults, bad input."""

import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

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
        res = invoke("avalanche", *ARGS, "--out", out, "--workers", workers)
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
    cmd = [sys.executable, "-m", "clog", "avalanche", *ARGS, "--out", str(out), "--workers", "1"]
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
    res = invoke("avalanche", "--D", "3", "--avalanches", "5", "--out", out, *args)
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
        av, sm = run_avalanche(tmp_path / "s", spec, ex)
    assert sm["n_avalanches"].item() == 20 and av["kept"].sum() == 20
