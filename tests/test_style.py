"""The code passes the linter and the formatter (ruff, pinned in the test extra; rules in
pyproject.toml)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    pytest.importorskip("ruff")  # the pinned one, of this interpreter: not another on the PATH
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args, "src", "tests", "bench"], cwd=ROOT,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


@pytest.mark.skipif(not (ROOT / "pyproject.toml").exists(), reason="not run from a checkout")
def test_ruff_check_is_clean():
    res = _ruff("check")
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.skipif(not (ROOT / "pyproject.toml").exists(), reason="not run from a checkout")
def test_ruff_format_is_clean():
    res = _ruff("format", "--check")
    assert res.returncode == 0, res.stdout + res.stderr
