"""Property-based: the CLI meets random and hostile values with one clear line or a valid run."""

import os
import stat
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clog.pipeline.cli import main
from clog.pipeline.store import DB_NAME, Study

numbers = st.sampled_from(
    [
        "2",
        "1.5",
        "0",
        "-1",
        "nan",
        "inf",
        "-inf",
        "1e999",
        "abc",
        "",
        " ",
        "1,,2",
        "2:1:1",
        "1:2:0",
        "1:2",
        "1:3:1",
        "0.5:1:0.25",
        "1e-300",
        "3,nan",
        "None",
        "[1]",
        "0x10",
        "2,3",
    ]
)
counts = st.sampled_from(["1", "2", "0", "-3", "nan", "2.5", "abc", "", "99999999999999999999"])
paths = st.sampled_from(["fresh", "file", "readonly", "nested/deeper", "notastudy"])


def _out(kind: str, root: Path) -> Path:
    if kind == "file":
        p = root / "a_file"
        p.write_text("x")
        return p
    if kind == "readonly":
        p = root / "ro"
        p.mkdir()
        os.chmod(p, stat.S_IRUSR | stat.S_IXUSR)
        return p / "study"
    if kind == "notastudy":
        (root / "mine.txt").write_text("keep")
        return root
    return root / kind


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permissions")
def test_readonly_folder_is_a_clear_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, stat.S_IRUSR | stat.S_IXUSR)
    res = CliRunner().invoke(
        main, ["screen", "--D", "2", "--mu", "0.5", "--runs", "1", "--study", str(ro / "s")]
    )
    assert res.exit_code == 2 and "cannot create" in res.output


VALID = {"D": "1.5,2", "mu": "0.5", "runs": "2", "seed": "1", "workers": "1"}


@st.composite
def screen_args(draw):
    """Valid values with zero, one or several fields replaced by hostile ones."""
    args = dict(VALID)
    for name in draw(st.sets(st.sampled_from(sorted(VALID)), max_size=3)):
        args[name] = draw(numbers if name in ("D", "mu") else counts)
    return args


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a=screen_args(), out=paths)
def test_screen_with_hostile_values(a, out):
    D, mu, runs, seed, workers = a["D"], a["mu"], a["runs"], a["seed"], a["workers"]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        target = _out(out, root)
        args = [
            "screen",
            "--D",
            D,
            "--mu",
            mu,
            "--runs",
            runs,
            "--seed",
            seed,
            "--workers",
            workers,
            "--study",
            str(target),
        ]
        res = CliRunner().invoke(main, args)
        os.chmod(root, 0o700)
        for p in root.rglob("*"):
            if p.is_dir():
                os.chmod(p, 0o700)
        assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
        assert "Traceback" not in res.output
        if res.exit_code == 0:
            with Study.open(target) as st_:
                n_points = len(st_.points("ca"))
                assert st_.count("ca") == n_points * int(runs)
        else:
            assert res.exit_code == 2
            lines = [ln for ln in res.output.splitlines() if ln.strip()]
            assert len(lines) == 1 and "error" in lines[0], res.output
            if out in ("fresh", "nested/deeper"):
                assert not (target / DB_NAME).exists()  # no partly written study
            if out == "notastudy":
                assert sorted(p.name for p in root.iterdir()) == ["mine.txt"]


@settings(max_examples=40, deadline=None)
@given(
    budget=st.sampled_from(["0", "-1m", "soon", "1d", "nan", "inf", "", "5x"]),
    target=st.sampled_from(["0", "-0.1", "0.6", "nan", "inf", "abc"]),
)
def test_refine_hostile_budgets_and_targets(tmp_path_factory, budget, target):
    study = tmp_path_factory.mktemp("r") / "s"
    Study.create(study).close()
    res = CliRunner().invoke(
        main, ["refine", "--study", str(study), "--budget", budget, "--target-ci", target]
    )
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert len([ln for ln in res.output.splitlines() if ln.strip()]) == 1
