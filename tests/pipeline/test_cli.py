"""The CLI as a user types it (click's CliRunner): results, files, and one-line errors."""

import gc
import io
import os
import subprocess
import sys

import pandas as pd
import pytest

from cli_helpers import invoke, one_line_error
from clog import __version__
from clog.pipeline.cli import GC_THRESHOLDS, main
from clog.pipeline.store import DB_NAME, Study

SMALL = ["--D", "1:3:1", "--mu", "0,0.5", "--runs", 60, "--seed", 4]


def test_version_and_help():
    assert __version__ in invoke("--version").output
    res = invoke("--help")
    assert res.exit_code == 0
    for cmd in ("screen", "refine", "report", "show", "run"):
        assert cmd in res.output


NO_DEFAULT = {"--config", "--calibration", "--scheduler-file"}
"""Options with no default: a setting that is absent unless given."""


@pytest.mark.parametrize("command", sorted(main.commands))
def test_every_option_says_its_default_in_the_help(command):
    """Each option's help ends in its default ("[default: ...]", click's show_default or the
    words for a default the study or the model decides), except a flag that is off and the
    options that have none.
    """
    import click

    res = invoke(command, "--help")
    assert res.exit_code == 0, res.output
    ctx = click.Context(main.commands[command], info_name=command)
    for param in main.commands[command].get_params(ctx):
        if param.hidden or "--help" in param.opts or (param.is_flag and not param.secondary_opts):
            continue
        names, text = param.get_help_record(ctx)
        if set(param.opts) & NO_DEFAULT:
            assert "[default:" not in text, (command, names)
            continue
        assert "[default: " in text, (command, names, text)
        assert param.help, (command, names)


def test_the_refines_help_says_what_each_design_uses():
    text = " ".join(invoke("refine", "--help").output.split())
    assert "[default: adaptive]" in text and "the fixed design's DEM points per friction" in text
    for command in ("refine", "run"):  # one config field, one meaning
        text = " ".join(invoke(command, "--help").output.split())
        assert (
            "--target-ci FLOAT Wilson 95 % half-width of P_jam to reach at every slice point and,"
            " in the fixed design, at every point (refine.target_ci)"
        ) in text
    assert "--study PATH study folder to report on [default: study]" in " ".join(
        invoke("report", "--help").output.split()
    )


def test_the_script_tunes_the_collector_and_main_in_process_does_not(tmp_path):
    """The clog script's entry raises the collector's thresholds and freezes the survivors at
    exit, after the command's output and its study are complete; main leaves the collector of
    the process that calls it as it was."""
    before = gc.get_threshold()
    assert invoke("--version").exit_code == 0
    assert gc.get_threshold() == before != GC_THRESHOLDS
    code = (
        "import atexit, gc\n"  # registered before the entry's handler, so it runs after it
        "atexit.register(lambda: print('at exit', gc.get_threshold(), gc.get_freeze_count() > 0))\n"
        "from clog.pipeline.cli import entry\n"
        "entry()\n"
    )
    out = tmp_path / "study"
    args = ["screen", "--D", "1:2:1", "--mu", "0,0.5", "--runs", "30", "--study", str(out)]
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[-1] == f"at exit {GC_THRESHOLDS} True"
    with Study.open(out) as study:
        assert study.count("ca") == 4 * 30
    assert len(pd.read_csv(out / "screen.csv")) == 4


@pytest.mark.parametrize(
    ("name", "user"),
    [("OPENBLAS_NUM_THREADS", None), ("OPENBLAS_NUM_THREADS", "3"),
     ("ARROW_DEFAULT_MEMORY_POOL", None), ("ARROW_DEFAULT_MEMORY_POOL", "jemalloc")],
)  # fmt: skip
def test_the_script_sets_its_environment_unless_the_user_says(name, user):
    """The entry sets OPENBLAS_NUM_THREADS (1) and ARROW_DEFAULT_MEMORY_POOL (system) before
    NumPy is imported (importing the CLI does not import it) and keeps a value the user set."""
    from clog.pipeline.cli import ENV_DEFAULTS

    code = (
        "import os, sys\n"
        "import clog.pipeline.cli as cli\n"
        "assert 'numpy' not in sys.modules\n"
        "import atexit\n"
        f"atexit.register(lambda: print('env', os.environ[{name!r}]))\n"
        "cli.entry(['--version'])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != name}
    if user is not None:
        env[name] = user
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[-1] == f"env {user or ENV_DEFAULTS[name]}"


def test_pyarrow_takes_the_system_allocator_from_the_environment():
    """The variable the entry sets is the one pyarrow reads: its default pool is the system's."""
    code = "import pyarrow as pa; print(pa.default_memory_pool().backend_name)"
    env = os.environ | {"ARROW_DEFAULT_MEMORY_POOL": "system"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["system"]


@pytest.fixture(scope="module")
def small_screen(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "study"
    res = invoke(
        "screen",
        *SMALL,
        "--study",
        out,
        "--workers",
        2,
    )
    assert res.exit_code == 0, res.output
    return out


def test_screen_writes_the_table_and_the_map(small_screen):
    t = pd.read_csv(small_screen / "screen.csv")
    assert sorted(t["D"].unique()) == [1.0, 2.0, 3.0] and sorted(t["mu"].unique()) == [0.0, 0.5]
    assert (t["runs"] == 60).all()
    assert ((t["p_jam_low"] <= t["p_jam"]) & (t["p_jam"] <= t["p_jam_high"])).all()
    assert (t["cpu_s"] > 0).all() and t["n_out_sem"].notna().all()
    pq = pd.read_parquet(small_screen / "screen.parquet")
    pd.testing.assert_frame_equal(pq, t, check_dtype=False, check_exact=False, rtol=1e-5)
    assert (small_screen / "screen_pjam.png").stat().st_size > 10_000
    with Study.open(small_screen) as st:
        assert st.count("ca") == 6 * 60


def test_same_seed_same_table_whatever_the_workers(small_screen, tmp_path):
    res = invoke(
        "screen",
        *SMALL,
        "--study",
        tmp_path / "one",
        "--workers",
        1,
    )
    assert res.exit_code == 0
    a = pd.read_csv(small_screen / "screen.csv").drop(columns="cpu_s")
    b = pd.read_csv(tmp_path / "one" / "screen.csv").drop(columns="cpu_s")
    pd.testing.assert_frame_equal(a, b)


def test_rerun_resumes_without_running_anything_twice(small_screen):
    with Study.open(small_screen) as st:
        before = st.realizations("ca")
    more = ["--D", "1:3:1", "--mu", "0,0.5", "--runs", 80, "--seed", 4]
    res = invoke("screen", *more, "--study", small_screen)
    assert res.exit_code == 0
    with Study.open(small_screen) as st:
        after = st.realizations("ca")
    assert len(after) == 6 * 80
    kept = after.merge(before[["point_id", "r", "created"]], on=["point_id", "r"])
    assert len(kept) == len(before) and (kept["created_x"] == kept["created_y"]).all()


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--D", "-1"], ["D must be"]),
        (["--D", "0"], ["D must be"]),
        (["--D", "nan"], ["D", "finite"]),
        (["--mu", "-0.1"], ["mu"]),
        (["--mu", "nan"], ["mu", "finite"]),
        (["--D", "3:1:0.5"], ["D", "empty range"]),
        (["--mu", ""], ["mu", "empty range"]),
        (["--runs", "0"], ["runs"]),
        (["--runs", "many"], ["--runs"]),
        (["--workers", "0"], ["workers"]),
        (["--D", "1:2:0"], ["step must be positive"]),
        (["--runs", "99999999999999999999"], ["runs must be in"]),
        (["--seed", "99999999999999999999"], ["seed must be in"]),
        (["--seed", "-1"], ["seed must be in"]),
        (["--grains", "0"], ["grains"]),
    ],
)
def test_screen_bad_input_is_one_clear_line(tmp_path, args, needles):
    out = tmp_path / "s"
    res = invoke("screen", "--runs", 5, *args, "--study", out)  # the last --runs wins
    one_line_error(res, *needles)
    assert not (out / DB_NAME).exists()


def test_screen_refuses_a_folder_that_is_not_a_study(tmp_path):
    (tmp_path / "thesis.tex").write_text("precious")
    res = invoke("screen", "--D", "2", "--mu", "0.5", "--runs", 5, "--study", tmp_path)
    one_line_error(res, "not a clog study")
    assert [p.name for p in tmp_path.iterdir()] == ["thesis.tex"]


def test_refine_and_report_of_a_missing_study(tmp_path):
    one_line_error(invoke("refine", "--study", tmp_path / "nope"), "no clog study")
    one_line_error(invoke("report", "--study", tmp_path / "nope"), "no clog study")


def test_refine_of_a_study_without_a_ca_map(tmp_path):
    Study.create(tmp_path / "empty").close()
    one_line_error(invoke("refine", "--study", tmp_path / "empty"), "no CA screen")


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--budget", "0"], ["budget", "positive"]),
        (["--budget", "soon"], ["budget"]),
        (["--target-ci", "0"], ["target-ci"]),
        (["--target-ci", "nan"], ["target-ci", "finite"]),
        (["--max-runs", "0"], ["max-runs"]),
        (["--points", "-2"], ["points"]),
        (["--target-d50", "0"], ["target-d50", "> 0"]),
        (["--target-d50", "nan"], ["target-d50", "finite"]),
        (["--design", "greedy"], ["--design", "greedy"]),
        (["--grains", "-5"], ["grains"]),
    ],
)
def test_refine_bad_options(small_screen, args, needles):
    one_line_error(invoke("refine", "--study", small_screen, *args), *needles)


def test_malformed_toml_and_unknown_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[screen\n")
    one_line_error(invoke("screen", "--config", bad, "--study", tmp_path / "s"), "malformed TOML")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[screen]\nrunz = 3\n")
    one_line_error(
        invoke("screen", "--config", unknown, "--study", tmp_path / "s"), "unknown key screen.runz"
    )
    ranged = tmp_path / "ranged.toml"
    ranged.write_text("[refine]\ntarget_ci = 3\n")
    one_line_error(invoke("refine", "--config", ranged, "--study", tmp_path), "refine.target_ci")


def test_unknown_model_for_show(tmp_path):
    res = invoke("show", "--model", "lbm", "--out", tmp_path)
    one_line_error(res, "lbm")


def test_corrupt_and_newer_studies_are_refused_untouched(small_screen, tmp_path):
    import shutil
    import sqlite3

    bad = tmp_path / "corrupt"
    bad.mkdir()
    (bad / DB_NAME).write_bytes(b"\x00garbage" * 100)
    for cmd in (
        ["report", "--study", bad],
        ["refine", "--study", bad],
        ["screen", "--D", "2", "--mu", "0.5", "--runs", 2, "--study", bad],
    ):
        one_line_error(invoke(*cmd), "corrupt")
    assert (bad / DB_NAME).read_bytes() == b"\x00garbage" * 100

    newer = tmp_path / "newer"
    shutil.copytree(small_screen, newer)
    conn = sqlite3.connect(newer / DB_NAME)
    conn.execute("UPDATE meta SET value = '999' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()
    before = (newer / DB_NAME).read_bytes()
    one_line_error(invoke("report", "--study", newer), "newer clog")
    one_line_error(
        invoke("screen", "--D", "2", "--mu", "0.5", "--runs", 2, "--study", newer), "newer clog"
    )
    assert (newer / DB_NAME).read_bytes() == before


def test_export_round_trips_through_pandas(small_screen, tmp_path):
    res = invoke("export", "--study", small_screen, "--out", tmp_path / "x")
    assert res.exit_code == 0, res.output
    real = pd.read_parquet(tmp_path / "x" / "realizations.parquet")
    assert len(real) == len(pd.read_csv(tmp_path / "x" / "realizations.csv"))
    with Study.open(small_screen) as st:
        assert len(real) == st.count()
        stored = st.realizations()
    assert set(real["outcome"]) <= {"jammed", "flowed", "timeout", "unstable"}  # by name
    pd.testing.assert_series_equal(
        real["outcome_code"], stored["outcome"], check_names=False, check_dtype=False
    )
    assert (real["jammed"] == (stored["outcome"] == 0)).all()
    pd.testing.assert_frame_equal(
        real.drop(columns=["outcome", "outcome_code", "jammed"]), stored.drop(columns=["outcome"])
    )
    summ = pd.read_csv(tmp_path / "x" / "ca_points_summary.csv")
    assert (summ["runs"] >= 60).all() and set(summ["D"]) == {1.0, 2.0, 3.0}
    one_line_error(invoke("export", "--study", tmp_path / "none"), "no clog study")


def test_unstable_time_step_is_refused_with_its_limit(small_screen, tmp_path):
    cfg = tmp_path / "stiff.toml"
    cfg.write_text("[dem]\nk_n = 1e7\ndt = 0.01\n")
    res = invoke("refine", "--study", small_screen, "--config", cfg)
    one_line_error(res, "dem:", "stability limit")


def test_time_step_past_a_tenth_of_the_contact_time_warns_in_one_line(small_screen, tmp_path):
    import shutil
    import subprocess
    import sys

    study = shutil.copytree(small_screen, tmp_path / "study")
    cfg = tmp_path / "coarse.toml"
    cfg.write_text("[dem]\ndt = 0.0008\n[refine]\nbudget = 0.001\nmu = [0.5]\npoints = 1\n")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "clog",
            "refine",
            "--study",
            str(study),
            "--config",
            str(cfg),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    warn = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert warn, p.stderr
    assert all(ln.startswith("clog: warning: dt=0.0008 tau exceeds t_c/10") for ln in warn)
    assert "Traceback" not in p.stderr


def test_the_main_job_asks_for_the_seed_studys_figures():
    from clog.pipeline.config import StudyConfig
    from clog.pipeline.design import LATTICE
    from clog.pipeline.job import main_job_config

    cfg = main_job_config(StudyConfig())
    refine, variants = cfg.refine, cfg.variants
    assert refine.design == "adaptive" and refine.mu == (0.0, 0.25, 0.5, 0.6, 0.75, 1.0)
    assert len(refine.slice_D) >= 3 and all(d % LATTICE == 0 for d in refine.slice_D)
    assert [(v.overrides, v.mu) for v in variants] == [({"radius_noise": 0.1}, (0.6,))]
    assert refine.budget <= 360  # the main job stays within 10 minutes on 2 cores


@pytest.mark.parametrize("deadline", ["-1", "0", "soon", "nan"])
def test_the_main_jobs_bad_deadline_is_one_clear_line_before_any_work(tmp_path, deadline):
    out = tmp_path / "demo"
    one_line_error(invoke("run", "--study", out, "--deadline", deadline), "deadline")
    assert not out.exists()


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_on_a_terminal_a_refine_cut_by_its_budget_ends_its_line_once(tmp_path, monkeypatch):
    """On a terminal the refine's line is rewritten in place ("\\r"), through its rounds; cut
    by its budget (a clock that ticks once per realization started) it says "done" once, and
    the line is ended before anything else can print."""
    import itertools
    import types

    import clog
    from clog.pipeline import api
    from clog.pipeline import refine as rf
    from clog.pipeline.executors import LocalExecutor
    from clog.pipeline.progress import for_stage
    from standin import StandIn

    study = tmp_path / "study"
    clog.screen(study, D="1:5:0.5", mu="0.25,0.5", runs=20, seed=3, grains=40, workers=1)
    monkeypatch.setattr(rf, "get_model", lambda name: StandIn(D50=2.0, w=0.2, slope=1.2))
    tick = itertools.count()
    monkeypatch.setattr(rf, "time", types.SimpleNamespace(monotonic=lambda: next(tick)))
    cfg = api.with_grains(api.load_config(), 40)
    cfg = api.refine_config(cfg, mu="0.3,0.5", min_runs=4, max_runs=400, budget=40)
    tty = Terminal()
    with LocalExecutor(1) as ex:  # 16 realizations a round: the third round is cut
        result = rf.run_refine(study, cfg, ex, progress=for_stage("refine", stream=tty))
    text = tty.getvalue()
    assert result.stopped_by == "budget" and result.rounds == 2
    assert text.endswith(" | done (budget spent)\n") and text.count("done") == 1
    assert text.count("\n") == 1 and text.count("\r") > 3  # one line, rewritten in place
    rounds = [seg.split(" |")[0] for seg in text.split("\r") if seg]
    assert sorted(set(rounds)) == ["refine round 0", "refine round 1", "refine round 2"]
    assert rounds == sorted(rounds)
    widest = result.history.loc[result.history["round"] == 2, "halfwidth"].max()
    assert f"widest D50 +-{widest:.2f} d (target 0.10)" in text.split("\r")[-1]
