"""clog refine: transition band, adaptive rounds, resume after a budget stop or SIGKILL."""

import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pandas as pd
import pytest

from clog.outcomes import UNSTABLE
from clog.pipeline.config import load
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.refine import run_refine
from clog.pipeline.results import RefineResult
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.pipeline.stats import wilson
from clog.pipeline.store import DB_NAME, Study

CONFIG = """
[refine]
mu = [0.5]
target_ci = 0.2
target_d50 = 0.25
slice_D = [3.0]
min_runs = 4
max_runs = 8
budget = "10m"
seed = 2
[silo]
n_grains = 40
[dem]
t_settle = 4.0
t_max = 15.0
jam_window = 2.0
t_remaining = 4.0
"""
COLS = "p.D, p.mu, p.variant, r.seed, r.r, r.outcome, r.n_out, r.remaining, r.arch_size, r.n_steps"


def dem_rows(study):
    conn = sqlite3.connect(study / DB_NAME)
    try:
        return conn.execute(
            f"SELECT {COLS} FROM realizations r JOIN points p USING (point_id)"
            " WHERE p.model = 'dem' ORDER BY p.D, p.mu, p.variant, r.seed, r.r"
        ).fetchall()
    finally:
        conn.close()


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "study.toml"
    p.write_text(CONFIG)
    return p


@pytest.fixture(scope="module")
def screened(tmp_path_factory):
    out = tmp_path_factory.mktemp("screen") / "study"
    with LocalExecutor(2) as ex:
        run_screen(
            out,
            ScreenSpec(
                D=tuple(np.arange(1.0, 6.01, 0.5)), mu=(0.25, 0.5), runs=60, seed=1,
                ca={"n_grains": 40},  # the [silo] of CONFIG
            ),
            ex,
        )  # fmt: skip
    return out


@pytest.fixture(scope="module")
def refined(screened, config, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "study"
    shutil.copytree(screened, out)
    with LocalExecutor(2) as ex:
        result = run_refine(out, load(config), ex)
    return out, result


def test_the_dem_finds_its_own_transition_on_the_lattice(refined):
    out, result = refined
    table = result.points
    with Study.open(out) as st:
        stored = st.result("refine", RefineResult)
        df = st.realizations("dem")
    pd.testing.assert_frame_equal(stored.points, table)  # the store gives the result back whole
    pd.testing.assert_frame_equal(stored.transition, result.transition)
    assert (table["mu"] == 0.5).all() and len(table) >= 4
    assert np.allclose(table["D"] * 8, np.round(table["D"] * 8))  # the 1/8 d lattice
    for row in table.itertuples():
        g = df[df["D"] == row.D]
        ok = g["outcome"] != UNSTABLE
        lo, hi = wilson(int((g["outcome"] == 0).sum()), int(ok.sum()))
        assert row.runs == len(g) and 4 <= row.runs <= 8
        assert (row.p_jam_low, row.p_jam_high) == pytest.approx((lo, hi))
    assert (table["cpu_s"] > 0).all()
    assert table.loc[table.role == "slice", "D"].tolist() == [3.0]
    trans = pd.read_csv(out / "transition.csv", keep_default_na=False)
    dem = trans[trans.model == "dem"].iloc[0]
    ca = trans[(trans.model == "ca_raw") & (trans.mu == 0.5)].iloc[0]
    # the DEM's transition is its own: bracketed by measured points, inside its interval
    assert dem.bracketed and dem.halfwidth <= 0.25 and dem.target_met
    jam = table[table.p_jam > 0.5].D.min()
    flow = table[table.p_jam < 0.5].D.max()
    assert jam < dem.D50 < flow and dem.D50 < ca.D50  # the 40-grain DEM clogs below the CA
    # its prior was the raw CA's D50 there, the value of transition.csv
    line = result.lines.iloc[0]
    assert line.prior == "raw CA" and line.prior_D50 == pytest.approx(ca.D50, rel=1e-5)
    # every round's estimate of the line, ending with the row of transition.csv
    h = result.history
    assert (np.diff(h["round"]) == 1).all() and (np.diff(h["runs"]) > 0).all()
    assert h["D50"].iloc[-1] == pytest.approx(dem.D50, rel=1e-5)
    assert h["runs"].iloc[-1] == dem.runs
    # transition.csv is written with 6 significant digits
    assert dem.runs == table.runs.sum() and dem.cpu_s == pytest.approx(table.cpu_s.sum(), rel=1e-5)


def test_budget_stop_then_rerun_equals_an_uninterrupted_refine(screened, config, refined, tmp_path):
    out = tmp_path / "study"
    shutil.copytree(screened, out)
    cfg = load(config)
    import dataclasses

    short = dataclasses.replace(cfg, refine=dataclasses.replace(cfg.refine, budget=0.3))
    with LocalExecutor(2) as ex:
        partial = run_refine(out, short, ex)
    assert partial.budget_hit and partial.stopped_by == "budget"
    assert len(dem_rows(out)) < len(dem_rows(refined[0]))
    with LocalExecutor(1) as ex:
        final = run_refine(out, cfg, ex)
    assert dem_rows(out) == dem_rows(refined[0])
    cols = ["D", "runs", "n_jammed", "p_jam", "p_jam_low", "p_jam_high", "n_out_mean"]
    pd.testing.assert_frame_equal(final.points[cols], refined[1].points[cols])
    for name in ("transition", "history"):  # all but the CPU seconds, which vary run to run
        a, b = getattr(final, name), getattr(refined[1], name)
        pd.testing.assert_frame_equal(a.drop(columns="cpu_s"), b.drop(columns="cpu_s"))


@pytest.mark.slow
def test_sigkill_during_refine_then_resume(screened, config, refined, tmp_path):
    out = tmp_path / "study"
    shutil.copytree(screened, out)
    cmd = [
        sys.executable,
        "-m",
        "clog",
        "refine",
        "--study",
        str(out),
        "--config",
        str(config),
        "--workers",
        "2",
    ]
    rng = np.random.default_rng(7)
    seen = []
    for _ in range(2):
        before = len(dem_rows(out))
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while len(dem_rows(out)) == before and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(float(rng.uniform(0.0, 0.1)))  # a DEM realization here takes ~0.1 s
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=60)
        seen.append(len(dem_rows(out)))
    assert seen == sorted(seen) and seen[-1] < len(dem_rows(refined[0]))
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert dem_rows(out) == dem_rows(refined[0])


def test_a_deadline_stops_the_refine_and_a_rerun_finishes_it(screened, config, refined, tmp_path):
    """``stop_at`` is asked with the points that have realizations and the one about to get its
    first; a deadline already past starts nothing more, and the rerun ends with the table of a
    refine that never stopped."""
    import math

    out = tmp_path / "study"
    shutil.copytree(screened, out)
    asked = []

    def stop_at(points):
        asked.append([(p.scene.D, p.scene.mu) for p in points])
        return -math.inf if len(points) > 2 else math.inf  # no third point

    with LocalExecutor(2) as ex:
        partial = run_refine(out, load(config), ex, stop_at=stop_at)
    assert partial.stopped_by == "deadline" and partial.budget_hit
    assert [len(a) for a in asked] == [1, 2, 3]
    assert set(asked[0]) < set(asked[1]) < set(asked[2])
    rows = dem_rows(out)
    assert len(rows) == 2 and {(r[0], r[1]) for r in rows} == set(asked[1])
    with LocalExecutor(2) as ex:
        final = run_refine(out, load(config), ex)
    assert final.stopped_by == "" and not final.budget_hit
    assert dem_rows(out) == dem_rows(refined[0])


def test_a_cut_round_leaves_its_points_evenly_measured(screened, config, tmp_path, monkeypatch):
    """A round starts every point's r-th realization before any point's (r + 1)-th: cut after
    five of the first round's tasks (a clock that ticks once per task started), each of its
    points has one or two realizations, not the first points all and the last none."""
    import itertools
    import types

    from clog.pipeline import refine

    out = tmp_path / "study"
    shutil.copytree(screened, out)
    tick = itertools.count()
    monkeypatch.setattr(refine, "time", types.SimpleNamespace(monotonic=lambda: next(tick)))
    deadline = []

    def stop_at(points):
        if not deadline:  # fixed at the first task: the clock reads it - 5 .. it - 1 at the next
            deadline.append(next(tick) + 6)
        return deadline[0]

    with LocalExecutor(2) as ex:
        partial = run_refine(out, load(config), ex, stop_at=stop_at)
    assert partial.stopped_by == "deadline"
    assert len(partial.points) >= 3  # two design points and the slice
    per_point = Counter((r[0], r[1]) for r in dem_rows(out))
    assert sum(per_point.values()) == 5 and len(per_point) == 3
    assert max(per_point.values()) - min(per_point.values()) <= 1
