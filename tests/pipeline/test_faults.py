"""Faults: SIGKILL at random moments, Ctrl-C, two writers at once. Each asserts the store's rows."""

import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from clog.pipeline.store import DB_NAME

pytestmark = pytest.mark.slow

GRID = ["--D", "1.5:3:0.5", "--mu", "0.2,0.6"]
RUNS = "6000"
COLS = "p.D, p.mu, r.seed, r.r, r.outcome, r.n_out, r.remaining, r.arch_size, r.n_steps"


def _default_sigint():
    # A shell starts background jobs with SIGINT ignored, and a child inherits that (Python then
    # leaves Ctrl-C off): give the screen the SIGINT of a terminal, however pytest was started.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def clog(*args, **kw):
    cmd = [sys.executable, "-m", "clog", *args]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_default_sigint, **kw,
    )  # fmt: skip


def rows(study):
    conn = sqlite3.connect(study / DB_NAME)
    try:
        return conn.execute(
            f"SELECT {COLS} FROM realizations r JOIN points p USING (point_id)"
            " ORDER BY p.D, p.mu, r.seed, r.r"
        ).fetchall()
    finally:
        conn.close()


def count(study):
    """Rows stored so far (a cheap query, polled while a screen writes)."""
    if not (study / DB_NAME).exists():
        return 0
    conn = sqlite3.connect(study / DB_NAME, timeout=5.0)  # a busy moment must not hide rows
    try:
        return conn.execute("SELECT COUNT(*) FROM realizations").fetchone()[0]
    finally:
        conn.close()


def wait_for_rows(study, before, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if count(study) > before:
                return
        except sqlite3.OperationalError:  # the schema is being created
            pass
        time.sleep(0.05)
    raise AssertionError("the screen wrote no rows")


def run_to_end(*args):
    p = clog(*args)
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    return out, err


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    study = tmp_path_factory.mktemp("ref") / "study"
    run_to_end("screen", *GRID, "--runs", RUNS, "--study", str(study), "--workers", "2")
    ref = rows(study)
    assert len(ref) == 8 * int(RUNS)  # 48,000 realizations: several seconds of work
    return ref


def test_sigkill_at_random_moments_then_resume_equals_an_uninterrupted_run(tmp_path, reference):
    study = tmp_path / "study"
    rng = np.random.default_rng(42)
    counts = []
    for _ in range(3):
        before = count(study)
        p = clog("screen", *GRID, "--runs", RUNS, "--study", str(study), "--workers", "2")
        wait_for_rows(study, before, p)  # the run is under way and writing
        time.sleep(float(rng.uniform(0.0, 0.4)))  # a random moment inside it
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=60)
        counts.append(count(study))
    assert counts == sorted(counts)  # nothing already saved was lost
    assert counts[-1] < len(reference)  # the kills did interrupt real work
    run_to_end("screen", *GRID, "--runs", RUNS, "--study", str(study), "--workers", "1")
    assert rows(study) == reference  # same rows, none twice, none missing
    assert (study / "screen.csv").stat().st_size > 0


@pytest.mark.parametrize(
    ("sig", "code", "word"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
    ids=["ctrl-c", "sigterm"],
)
def test_ctrl_c_or_sigterm_saves_finished_work(tmp_path, reference, sig, code, word):
    """Ctrl-C exits 130 and SIGTERM (a batch scheduler's time limit) 143, each after saving
    what finished. Ten times the reference's runs, so that the screen is still running when
    the signal comes; the rows saved of the reference's realizations are the reference's."""
    study = tmp_path / "study"
    runs = 10 * int(RUNS)
    p = clog("screen", *GRID, "--runs", str(runs), "--study", str(study), "--workers", "2")
    wait_for_rows(study, 0, p)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    last = [line for line in err.strip().splitlines() if line.strip()][-1]
    assert last.startswith(f"clog: {word}")
    assert "Traceback" not in err
    saved = rows(study)
    assert 0 < len(saved) < 8 * runs
    ours = {row for row in saved if row[3] < int(RUNS)}  # r < RUNS: the reference's
    assert ours and ours <= set(reference)


def test_two_writers_at_once_lose_and_corrupt_nothing(tmp_path, reference):
    study = tmp_path / "study"
    a = clog("screen", *GRID, "--runs", RUNS, "--study", str(study), "--workers", "1")
    b = clog(
        "screen",
        *GRID[:2],
        "--mu",
        "0.6,0.2",
        "--runs",
        RUNS,
        "--study",
        str(study),
        "--workers",
        "1",
    )
    for p in (a, b):
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    assert rows(study) == reference
    conn = sqlite3.connect(study / DB_NAME)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()


class _Landmine:
    """An object whose finaliser receives Ctrl-C: CPython drops the exception raised there."""

    def __del__(self):
        from clog.pipeline import cli

        cli._on_signal(signal.SIGINT, None)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_dropped_in_a_finaliser_still_stops_the_screen(tmp_path, monkeypatch):
    """A Ctrl-C whose KeyboardInterrupt lands in a __del__ is dropped by CPython ("Exception
    ignored in"); the run stops anyway at the next finished chunk, saves what finished and
    exits 130."""
    from cli_helpers import invoke
    from clog.pipeline import errors, sweep

    real = sweep.run_task
    fired = []

    def run_task(task):
        if not fired:
            fired.append(True)
            _Landmine()  # collected at once: its KeyboardInterrupt is dropped
        return real(task)

    monkeypatch.setattr(sweep, "run_task", run_task)
    study = tmp_path / "study"
    res = invoke("screen", *GRID, "--runs", RUNS, "--study", study, "--workers", "1")
    assert fired and res.exit_code == 130, res.output
    assert res.output.strip().splitlines()[-1].startswith("clog: interrupted")
    assert 0 < count(study) < 8 * int(RUNS)  # stopped early, with the finished chunks saved
    assert errors.stop_signal() is None  # forgotten when the command ended
    res = invoke("screen", *GRID, "--runs", RUNS, "--study", study, "--workers", "1")
    assert res.exit_code == 0 and count(study) == 8 * int(RUNS)  # the rerun resumes
