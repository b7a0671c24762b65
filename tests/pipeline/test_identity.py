"""Study integrity: a point is its full parameters and its code; shared physics is one setting.

Each test here failed on the code before 1ada2d3 (2026-12-16: pooled N, silent N mismatch,
pooled code versions, an unbounded sweep, generic import names, outcome codes in exports).
"""

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from cli_helpers import invoke, one_line_error
from clog import fingerprint as fpmod
from clog.pipeline.config import StudyConfig, from_dict
from clog.pipeline.errors import ClogError
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.export import tables
from clog.pipeline.identity import check_comparable, shared_physics, varying_columns
from clog.pipeline.refine import check_screen, run_refine
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.pipeline.store import DB_NAME, Study

GRID = dict(D=(2.0, 3.0, 4.0), mu=(0.5,), runs=40, seed=3)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """One study screened at N = 120, then at N = 60, on the same (D, mu) grid."""
    out = tmp_path_factory.mktemp("mixed") / "study"
    with LocalExecutor(2) as ex:
        big = run_screen(out, ScreenSpec(**GRID, ca={"n_grains": 120}), ex).frame()
        small = run_screen(out, ScreenSpec(**GRID, ca={"n_grains": 60}), ex).frame()
    return out, big, small


def test_screens_of_different_grain_counts_are_kept_apart(mixed):
    out, big, small = mixed
    for t, n in ((big, 120), (small, 60)):
        assert len(t) == 3 and (t["n_grains"] == n).all() and (t["runs"] == 40).all()
        assert not t.duplicated(["D", "mu"]).any()
    assert (big["remaining_mean"] > small["remaining_mean"] + 20).all()  # they are not one point
    csv = pd.read_csv(out / "screen.csv")  # the latest screen's table, with its N
    assert len(csv) == 3 and (csv["n_grains"] == 60).all()
    with Study.open(out) as st:
        summary = tables(st)["ca_points_summary"]
        assert len(st.get_meta("screens")) == 2
    assert len(summary) == 6 and "n_grains" in summary
    assert summary.groupby("n_grains")["runs"].sum().to_dict() == {60: 120, 120: 120}


def test_the_refine_reads_only_the_screen_whose_silo_it_shares(mixed):
    from clog.pipeline.study_results import load

    out, big, small = mixed
    with Study.open(out) as st:
        results = load(st)
        screen = check_screen(results, st, from_dict({"silo": {"n_grains": 60}}))
        pd.testing.assert_series_equal(
            screen.frame()["p_jam"].reset_index(drop=True), small["p_jam"].reset_index(drop=True)
        )
        with pytest.raises(ClogError, match="n_grains=60.*n_grains=200"):
            check_screen(results, st, StudyConfig())


def test_refine_refuses_a_dem_whose_shared_physics_differs_in_one_line(mixed, tmp_path):
    """The refine takes the latest screen's silo (60 grains); a grain count given that
    contradicts it, by option or study file, is refused in one line and writes nothing."""
    out, _, _ = mixed
    before = (out / DB_NAME).read_bytes()
    res = invoke("refine", "--study", out, "--budget", "5s", "--grains", 200)
    one_line_error(res, "grains = 200 contradicts the study", "60 grains")
    cfg = tmp_path / "silo.toml"
    cfg.write_text("[silo]\nn_grains = 120\n")
    res = invoke("refine", "--study", out, "--budget", "5s", "--config", cfg)
    one_line_error(res, "silo.n_grains = 120 contradicts the study", "60 grains")
    with Study.open(out) as st:
        assert st.count("dem") == 0 and st.points("dem").empty
    assert (out / DB_NAME).read_bytes() == before


def test_grains_reach_both_models():
    cfg = from_dict({"silo": {"n_grains": 77, "wall_height": 50.0}})
    assert cfg.ca_params()["n_grains"] == 77
    assert cfg.dem_params()["n_grains"] == 77 and cfg.dem_params()["wall_height"] == 50.0
    with pytest.raises(ClogError, match=r"dem.n_grains: .*set it once in \[silo\]"):
        from_dict({"dem": {"n_grains": 40}})
    with pytest.raises(ClogError, match=r"screen.ca.n_grains"):
        from_dict({"screen": {"ca": {"n_grains": 40}}})
    with pytest.raises(ClogError, match="60 degrees only"):
        from_dict({"silo": {"wall_angle_deg": 45.0}}).ca_params()


def test_check_comparable_and_varying_columns():
    from clog.ca import CAParams
    from clog.dem import Scene

    check_comparable(CAParams(D=3.0, mu=0.5), Scene(D=3.0, mu=0.4))
    assert shared_physics("dem", Scene(wall_angle_deg=50.0))["wall_angle_deg"] == 50.0
    with pytest.raises(ClogError, match="wall_angle_deg=60.*wall_angle_deg=50"):
        check_comparable(CAParams(D=3.0, mu=0.5), Scene(wall_angle_deg=50.0))
    pts = pd.DataFrame(
        {"params": ['{"D": 1, "mu": 0, "n_grains": 5, "k": 1}', '{"D": 2, "mu": 0, "n_grains": 6}']}
    )
    assert list(varying_columns(pts).columns) == ["n_grains", "k"]  # k: 1, then absent


def test_a_resumed_screen_under_other_code_is_not_pooled(tmp_path, monkeypatch):
    out = tmp_path / "s"
    spec = ScreenSpec(D=(2.0, 3.0), mu=(0.5,), runs=30, seed=1)
    with LocalExecutor(1) as ex:
        first = run_screen(out, spec, ex)
        assert first.other == {}
        old = fpmod.fingerprint("ca")
        fake = {"ca": "9.9+ca.changed", "dem": fpmod.fingerprint("dem")}
        for where in ("clog.pipeline.store", "clog.pipeline.screen", "clog.pipeline.refine"):
            monkeypatch.setattr(f"{where}.fingerprint", fake.get)
        again = run_screen(out, spec, ex)
    assert (again.frame()["runs"] == 30).all()  # 30 new realizations, not 30 old + 30 new
    assert again.other == {old: 60}
    with Study.open(out) as st:
        fps = st.points("ca")["fingerprint"].value_counts().to_dict()
        versions = set(st.realizations("ca")["code_version"])
    assert fps == {old: 2, "9.9+ca.changed": 2} and versions == {old, "9.9+ca.changed"}


def test_refine_of_a_screen_made_by_other_code_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "s"
    with LocalExecutor(1) as ex:
        run_screen(out, ScreenSpec(D=(2.0, 3.0), mu=(0.5,), runs=10, seed=1), ex)
    monkeypatch.setattr("clog.pipeline.store.fingerprint", lambda m: f"{m}-new")
    monkeypatch.setattr("clog.pipeline.refine.fingerprint", lambda m: f"{m}-new")
    monkeypatch.setattr("clog.pipeline.study_results.fingerprint", lambda m: f"{m}-new")
    with pytest.raises(ClogError, match="run by other CA code.*rerun clog screen"):
        with LocalExecutor(1) as ex:
            run_refine(out, StudyConfig(), ex)


def test_a_sweep_over_the_size_threshold_is_refused_without_yes(tmp_path):
    out = tmp_path / "huge"
    res = invoke("screen", "--D", "1:6:0.0001", "--mu", "0:1:0.05", "--study", out)
    one_line_error(res, "without --yes", "1,050,021 points", "210,004,200 realizations", "CPU")
    assert not out.exists()
    res = invoke("screen", "--D", "1:6:0.5", "--mu", "0.5", "--runs", "10000000", "--study", out)
    one_line_error(res, "without --yes", "h of CPU")  # 11 points, but 1.1e8 realizations
    assert not out.exists()


def test_a_sweep_under_the_threshold_prints_its_size_and_runs(tmp_path, monkeypatch):
    out = tmp_path / "s"
    res = invoke("screen", "--D", "2,3", "--mu", "0.5", "--runs", 10, "--study", out)
    assert res.exit_code == 0, res.output
    assert "screen: 2 points x 10 runs = 20 realizations (20 to run), about" in res.output
    monkeypatch.setattr("clog.pipeline.sweep.CONFIRM_CPU_S", 0.0)
    res = invoke("screen", "--D", "2,4", "--mu", "0.5", "--runs", 10, "--study", out)
    one_line_error(res, "without --yes", "measured in this study")
    res = invoke("screen", "--D", "2,4", "--mu", "0.5", "--runs", 10, "--study", out, "--yes")
    assert res.exit_code == 0, res.output


def test_exports_name_the_outcomes(mixed):
    out, _, _ = mixed
    with Study.open(out) as st:
        real = tables(st)["realizations"]
    assert set(real["outcome"]) <= {"jammed", "flowed", "timeout", "unstable"}
    assert (real["jammed"] == (real["outcome"] == "jammed")).all()
    assert (real["jammed"] == (real["outcome_code"] == 0)).all()


def _clean_env():
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    return env


def test_generic_names_are_not_installed_and_a_local_pipeline_py_breaks_nothing(tmp_path):
    for name in ("pipeline", "ca", "dem"):
        (tmp_path / f"{name}.py").write_text("raise SystemExit('the user module was imported')\n")
    code = (
        "import importlib.util, clog.pipeline.cli, clog.ca, clog.dem;"
        "import pipeline"  # the user's own file, found first in the working folder
    )
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=_clean_env()
    )
    assert "the user module was imported" in p.stderr  # only the explicit import reached it
    p = subprocess.run(
        [sys.executable, "-m", "clog", "--version"],
        cwd=tmp_path, capture_output=True, text=True, env=_clean_env(),
    )  # fmt: skip
    assert p.returncode == 0 and "clog" in p.stdout, p.stderr
    script = Path(sys.executable).with_name("clog")
    if script.exists():
        p = subprocess.run(
            [str(script), "--help"], cwd=tmp_path, capture_output=True, text=True, env=_clean_env()
        )
        assert p.returncode == 0 and "screen" in p.stdout, p.stderr
    p = subprocess.run(
        [sys.executable, "-c", "import importlib.util as u; print(u.find_spec('pipeline'))"],
        cwd="/", capture_output=True, text=True, env=_clean_env(),
    )  # fmt: skip
    assert p.stdout.strip() == "None"  # nothing named pipeline is installed


def test_params_hash_is_the_sha256_of_the_sorted_json_of_model_params_and_fingerprint():
    import dataclasses
    import hashlib
    import json

    import numpy as np

    from clog.ca import CAParams
    from clog.dem import Scene
    from clog.pipeline.store import params_hash

    cases = [
        ("ca", dataclasses.asdict(CAParams(D=2.75, mu=0.1))),
        ("dem", dataclasses.asdict(Scene(D=3.5, mu=0.0, e=0.9, gamma_n=None))),
        ("ca", {"D": np.float64(1.5), "mu": 0.3, "nested": {"a": [1, np.int64(2)]}}),
    ]
    for model, p in cases:
        plain = json.loads(json.dumps(p, default=lambda v: v.item()))
        text = json.dumps(
            {"model": model, "params": plain, "fingerprint": fpmod.fingerprint(model)},
            sort_keys=True,
        )
        assert params_hash(model, p) == hashlib.sha256(text.encode()).hexdigest()
