"""The code passes the linter (ruff, pinned in the test extra; rules in pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not (ROOT / "pyproject.toml").exists(), reason="not run from a checkout")
def test_ruff_check_is_clean():
    pytest.importorskip("ruff")
    ruff = shutil.which("ruff") or sys.executable
    cmd = [ruff, "check", "src", "tests", "bench"]
    if ruff == sys.executable:
        cmd = [sys.executable, "-m", "ruff", "check", "src", "tests", "bench"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
