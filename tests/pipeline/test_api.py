"""The Python API is the only door: every command is a function of ``clog.pipeline.api`` with
the command's options and defaults, and the command line and the API give the same tables.

A tiny study (40 grains) is made twice, stage by stage, once through the API and once through
the command line, and a third time by the main job (``clog run``); the refine runs a stand-in
DEM with a known transition (tests/standin.py), so the three are made in seconds.
"""

import inspect
import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest

import clog
from cli_helpers import invoke, one_line_error
from clog.pipeline import api, job
from clog.pipeline import refine as rf
from clog.pipeline.cli import main
from clog.pipeline.store import DB_NAME
from standin import StandIn

SCREEN = {"D": "1:5:0.5", "mu": "0.25,0.5", "runs": 20, "seed": 3}
REFINE = {"mu": "0.3,0.5", "budget": "60s", "min_runs": 4, "max_runs": 8, "target_d50": 0.2}
CALIBRATE = {"runs": 20, "evaluations": 5, "d50_runs": 40}
STUDY_TOML = """
[silo]
n_grains = 40
[screen]
D = "1:5:0.5"
mu = [0.25, 0.5]
runs = 20
seed = 3
[refine]
mu = [0.3, 0.5]
budget = "60s"
min_runs = 4
max_runs = 8
target_d50 = 0.2
"""
TABLES = [
    "screen.csv", "screen_calibrated.csv", "refine.csv", "transition.csv", "calibration.csv",
    "calibration_cv.csv",
]  # fmt: skip


def options(**kw) -> list[str]:
    """Keyword arguments as command-line options: min_runs=4 -> --min-runs 4."""
    return [a for k, v in kw.items() for a in (f"--{k.replace('_', '-')}", str(v))]


def frame(path) -> pd.DataFrame:
    """A table without its CPU seconds, which vary from run to run."""
    t = pd.read_csv(path, keep_default_na=False)
    return t.drop(columns=[c for c in t.columns if "cpu" in c])


def same_tables(a, b, names) -> None:
    for name in names:
        pd.testing.assert_frame_equal(frame(a / name), frame(b / name), obj=name)


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """The study made through the API stage by stage (``api``), through the CLI stage by stage
    (``cli``) and by the CLI's main job (``run``), with the CLI's output of each command; the
    main job's study is reported and exported through both."""
    root = tmp_path_factory.mktemp("api")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rf, "get_model", lambda name: StandIn(D50=2.0, w=0.2, slope=1.2))
        mp.setattr(job, "MAIN_JOB_CALIBRATION", dict(CALIBRATE))
        a, b, c = root / "api", root / "cli", root / "run"
        got = {"api": a, "cli": b, "run": c, "out": {}}
        got["screen"] = clog.screen(a, grains=40, workers=2, **SCREEN)
        got["refine"] = clog.refine(a, workers=2, **REFINE)  # the silo and seed: the study's
        got["calibration"] = clog.calibrate(a, workers=2, **CALIBRATE)
        got["calibrated"] = clog.screen(a, calibration=a, workers=2)  # on the study's grid
        toml = root / "tiny.toml"
        toml.write_text(STUDY_TOML)
        steps = {
            "screen": ["screen", "--study", b, *options(**SCREEN), "--grains", 40],
            "refine": ["refine", "--study", b, *options(**REFINE)],
            "calibrate": ["calibrate", "--study", b, *options(**CALIBRATE)],
            "calibrated": ["screen", "--study", b, "--calibration", b],
            "run": ["run", "--study", c, "--config", toml],
        }
        for name, args in steps.items():
            res = invoke(*args, "--workers", 2)
            assert res.exit_code == 0, res.output
            got["out"][name] = res
        got["report"] = clog.report(c, out=c / "report_api")
        got["export"] = clog.export(c, out=c / "export_api")
        res = invoke("export", "--study", c)
        assert res.exit_code == 0, res.output
    return got


def test_every_command_is_an_api_function_with_the_commands_defaults():
    """clog.<command> is api.<command>; each of the command's options is a keyword argument of
    it with the same default, and every argument after the first is keyword-only."""
    assert set(api.COMMANDS) == set(main.commands) and set(api.COMMANDS) <= set(dir(clog))
    for name in api.COMMANDS:
        fn = getattr(api, name)
        assert getattr(clog, name) is fn and fn.__doc__
        sig = inspect.signature(fn).parameters
        first, *rest = sig.values()
        assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in rest), name
        for param in main.commands[name].params:
            if param.hidden or param.name in ("help", "yes"):
                continue
            assert param.name in sig, (name, param.name)
            default = sig[param.name].default
            assert param.default == default or str(param.default) == str(default), (
                name, param.name, param.default, default,
            )  # fmt: skip


def test_the_cli_and_the_api_give_the_same_tables(studies):
    same_tables(studies["api"], studies["cli"], TABLES)


def test_the_main_job_gives_the_tables_of_its_stages_run_one_by_one(studies):
    same_tables(studies["api"], studies["run"], TABLES)


def test_report_and_export_write_the_same_files_through_the_cli_and_the_api(studies):
    """The main job's report (as clog report writes it) and clog.report's, and clog export's
    and clog.export's, hold the same tables byte for byte."""
    c = studies["run"]
    assert studies["report"] == c / "report_api" / "report.html" and studies["report"].is_file()
    tables = sorted(p.name for p in (c / "report").glob("*.csv"))
    assert {"points.csv", "transition.csv"} <= set(tables)
    for name in tables:
        assert (c / "report" / name).read_bytes() == (c / "report_api" / name).read_bytes()
    exported = sorted(p.name for p in studies["export"])
    assert "realizations.csv" in exported
    for name in exported:
        assert (c / "export" / name).read_bytes() == (c / "export_api" / name).read_bytes()


def test_the_refine_takes_the_studys_silo_and_seed_and_refines_off_the_grid(studies):
    """The screen ran at 40 grains, seed 3, mu = 0.25 and 0.5; the refine, given neither, runs
    the DEM with 40 grains and seed 3, and its line at mu = 0.3 is at 0.3 with the CA's D50
    interpolated between the screen's two frictions as its prior."""
    refined = studies["refine"]
    assert refined.silo["n_grains"] == 40 and refined.seed == 3
    points = pd.read_csv(studies["api"] / "refine.csv")
    assert sorted(points["mu"].unique()) == [0.3, 0.5]
    rows = pd.read_csv(studies["api"] / "transition.csv", keep_default_na=False)
    ca = rows[rows.model == "ca_raw"].set_index("mu")["D50"]
    lines = refined.lines.set_index("mu")
    assert lines.loc[0.3, "prior_D50"] == pytest.approx(
        np.interp(0.3, [0.25, 0.5], [ca[0.25], ca[0.5]]), rel=1e-5
    )
    assert lines.loc[0.5, "prior_D50"] == pytest.approx(ca[0.5], rel=1e-5)
    dem = rows[rows.model == "dem"].set_index("mu")
    for mu in (0.3, 0.5):  # the stand-in's own transition, not the CA's
        assert abs(dem.loc[mu, "D50"] - (2.0 + 1.2 * mu)) < 0.3


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--grains", 200], ["grains = 200 contradicts the study", "40 grains"]),
        (["--mu", "0.7"], ["mu = 0.7 is outside the CA screen's frictions (0.25..0.5)"]),
        (["--mu", "0.1,0.3"], ["mu = 0.1 is outside"]),
    ],
)
def test_a_refine_that_contradicts_its_study_is_one_line_and_leaves_it(studies, args, needles):
    study = studies["cli"]
    before = (study / DB_NAME).read_bytes()
    one_line_error(invoke("refine", "--study", study, *args), *needles)
    assert (study / DB_NAME).read_bytes() == before


def test_the_refine_and_the_calibration_print_one_line_each_that_ends_done_once(studies):
    """Off a terminal (a log), the refine's line is printed per round and per tenth of its
    budget: its round, time against the budget, DEM realizations and widest D50 half-width,
    and "done" once, at the end; the calibration's names its evaluations against their limit
    and the best -log L."""
    for name in ("refine", "run"):
        err = studies["out"][name].stderr.splitlines()
        ours = [ln for ln in err if ln.startswith("refine round")]
        assert len(ours) >= 3 and len({ln.split(" |")[0] for ln in ours}) >= 3, err  # rounds
        assert [ln for ln in ours if ln.endswith("| done")] == ours[-1:], err
        assert sum("done" in ln for ln in err if ln.startswith("refine")) == 1, err
        assert " / 1:00 | " in ours[-1] and "(target 0.20)" in ours[-1]
    err = studies["out"]["calibrate"].stderr.splitlines()
    fit = [ln for ln in err if ln.startswith("calibrate: fit")]
    assert fit[-1].endswith("| done") and sum("done" in ln for ln in fit) == 1
    assert "evaluations" in fit[-1] and "best -log L" in fit[-1]
    made = re.search(r"\| ([\d,]+) / [\d,]+ evaluations", fit[-1]).group(1).replace(",", "")
    said = re.search(r"in (\d+) evaluations", studies["out"]["calibrate"].stdout).group(1)
    assert made == said  # the line ends at the evaluations made, as the summary says
    cv = [ln for ln in err if ln.startswith("calibrate: leave-one-friction-out")]
    assert cv[-1].endswith("| done") and sum("done" in ln for ln in cv) == 1


def test_show_prints_the_realizations_outcome_and_files_as_the_api_returns_them(tmp_path):
    res = invoke("show", "--r", 2, "--grains", 40, "--frames", 4, "--out", tmp_path / "cli")
    assert res.exit_code == 0, res.output
    assert res.stderr.splitlines() == ["clog: note: --r is now --realization; --r goes in the next"
                                       " release"]  # fmt: skip
    shown = clog.show(realization=2, grains=40, frames=4, out=tmp_path / "api")
    lines = res.stdout.splitlines()
    assert lines[0] == (
        f"CA realization 2 at D = 3, mu = 0.5 (seed 1): {shown.outcome}, N_out = {shown.n_out}"
    )
    assert lines[1:] == [f"{k}: {tmp_path / 'cli' / p.name}" for k, p in shown.paths.items()]
    cli_json = json.loads((tmp_path / "cli" / shown.paths["json"].name).read_text())
    api_json = json.loads(shown.paths["json"].read_text())
    assert cli_json.pop("cpu_s") > 0 and api_json.pop("cpu_s") > 0
    assert cli_json == api_json
    assert cli_json["outcome"] == shown.outcome and cli_json["n_out"] == shown.n_out
    assert shown.paths["json"].name == "ca_D3_mu0.5_seed1_r2.json"


def test_show_of_the_dem_through_the_api(tmp_path):
    short = {"t_settle": 2.0, "t_max": 10.0, "jam_window": 2.0, "t_remaining": 3.0}
    shown = clog.show("dem", D=1.5, mu=0.1, grains=40, frames=6, out=tmp_path, params=short)
    info = json.loads(shown.paths["json"].read_text())
    assert (shown.outcome, shown.n_out) == (info["outcome"], info["n_out"])
    assert info["scene"]["n_grains"] == 40 and info["scene"]["t_settle"] == 2.0
    assert set(shown.paths) == {"start", "open", "end", "gif", "xyz", "json"}


def test_avalanche_through_the_cli_and_the_api(tmp_path):
    kw = {"D": "3", "avalanches": 20, "grains": 200}
    res = invoke("avalanche", "--study", tmp_path / "cli", *options(**kw))
    assert res.exit_code == 0, res.output
    clog.avalanche(tmp_path / "api", **kw)
    same_tables(tmp_path / "api", tmp_path / "cli", ["avalanches.csv", "avalanche_summary.csv"])
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("avalanche |")]
    assert lines[-1].startswith("avalanche | 1 / 1 runs") and lines[-1].endswith("| done")
    assert sum("done" in ln for ln in lines) == 1


def test_convergence_prints_the_ladder_and_the_order_as_the_api_returns_them(tmp_path):
    kw = {"D": 2.0, "runs": 2, "dt": "10,20", "kn": "2e5", "grains": 30}
    res = invoke("convergence", "--study", tmp_path / "cli", *options(**kw), "--workers", 2)
    assert res.exit_code == 0, res.output
    result = clog.convergence(tmp_path / "api", workers=2, **kw)
    same_tables(tmp_path / "api", tmp_path / "cli", ["convergence.csv"])
    table = pd.read_csv(tmp_path / "cli" / "convergence.csv")
    assert set(table["ladder"]) == {"dt", "k_n"} and (table["cpu_s_total"] > 0).all()
    assert table.loc[table["ladder"] == "dt", "dt_fraction"].tolist() == [10.0, 20.0]
    assert (tmp_path / "cli" / "convergence.png").stat().st_size > 0
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("order of the scheme"))
    assert f"positions {result.order['order']:.2f}," in line
    assert abs(result.order["order"] - 2.0) < 0.3
    one_line_error(invoke("convergence", "--dt", "0", "--study", tmp_path / "x"), "dt")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "command",
    [
        ["screen", "--D", "0.5:2:0.5"],
        ["show", "--D", "0.9"],
        ["avalanche", "--D", "0.5,3"],
        ["convergence", "--D", "0.75"],
    ],
)
def test_an_orifice_narrower_than_a_grain_is_refused_by_every_command(tmp_path, command):
    where = "--out" if command[0] == "show" else "--study"
    one_line_error(invoke(*command, where, tmp_path / "x"), "D must be at least 1")
    assert not (tmp_path / "x").exists()


def test_a_sweep_the_size_guard_refuses_leaves_no_study(tmp_path):
    """Over one CPU hour off a terminal, without --yes: refused in one line, before the study
    folder is made."""
    args = ["--model", "dem", "--D", "3,4", "--avalanches", 1000, "--runs", 4]
    res = invoke("avalanche", *args, "--study", tmp_path / "av")
    one_line_error(res, "refusing an avalanche of 2 points x 4 runs", "without --yes")
    assert not (tmp_path / "av").exists()


def test_the_main_job_checks_its_frictions_against_its_screen_before_it_runs(tmp_path):
    out = tmp_path / "demo"
    one_line_error(invoke("run", "--study", out, "--mu", "1.5"), "mu = 1.5 is outside")
    toml = tmp_path / "narrow.toml"
    toml.write_text("[screen]\nD = [0.5, 2.0]\n")
    one_line_error(invoke("run", "--study", out, "--config", toml), "screen.D must be at least 1")
    assert not out.exists()


def test_out_is_the_old_name_of_study(tmp_path):
    res = invoke("screen", "--out", tmp_path / "s", "--D", "2", "--mu", "0.5", "--runs", 2)
    assert res.exit_code == 0, res.output
    assert "clog: note: --out is now --study; --out goes in the next release" in res.stderr
    assert (tmp_path / "s" / "screen.csv").is_file()
    res = invoke("screen", "--out", tmp_path / "s", "--study", tmp_path / "t")
    assert res.exit_code == 2 and "give --study only" in res.output
    assert not (tmp_path / "t").exists()


def test_a_study_file_and_the_options_set_what_the_study_would(studies, tmp_path):
    """Resuming a screen needs none of its options; options and a study file override what the
    study knows (a screen may be run again with another grid)."""
    study = tmp_path / "s"
    shutil.copytree(studies["cli"], study)
    cfg = api.load_config()
    known = api.known_screen(study)
    assert (known.D, known.mu, known.runs, known.seed) == (
        tuple(np.arange(1.0, 5.01, 0.5)), (0.25, 0.5), 20, 3,
    )  # fmt: skip
    s = api.screen_config(api.with_grains(cfg, None, known), known=known)
    assert (s.D, s.mu, s.runs, s.seed, s.ca["n_grains"]) == (known.D, known.mu, 20, 3, 40)
    s = api.screen_config(api.with_grains(cfg, 60, known), runs=5, known=known)
    assert (s.runs, s.seed, s.ca["n_grains"]) == (5, 3, 60)
    toml = tmp_path / "study.toml"
    toml.write_text("[screen]\nseed = 9\n[refine]\nseed = 8\n")
    given = api.load_config(toml)
    assert api.screen_config(given, known=known).seed == 9
    assert api.refine_config(given, known=known).refine.seed == 8
    assert api.refine_config(cfg, known=known).refine.mu == (0.25, 0.5)  # the default's within
