"""The convergence study: the ladder run into a study folder, its table and figure, and
extreme scenes end to end into a study (the numerics: tests/dem/test_validation.py)."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from clog import outcomes
from clog.dem.validation import convergence_rungs
from clog.pipeline import convergence as cv
from clog.pipeline.errors import ClogError
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.models import MODELS, params_dict
from clog.pipeline.store import COLUMNS, Study
from clog.rng import point_key, realization_seeds

TINY = dict(n_grains=30, t_settle=2.5, t_max=8.0, t_remaining=4.0)
LADDER = dict(dt_fractions=(20, 50), k_ns=(2e4, 2e5), t_energy=1.0, **TINY)


# -- bad input ---------------------------------------------------------------------------------
def test_bad_input_is_refused_in_one_line_before_anything_runs():
    with pytest.raises(ValueError, match="runs"):
        cv.run_convergence("unused", 3.0, 0.5, 0, 1)
    with pytest.raises(ClogError, match=r"^dt_fractions: t_c/1\.5 .*stability limit"):
        cv.run_convergence("unused", 3.0, 0.5, 2, 1, dt_fractions=(1.5,))  # the CLI's one line
    assert not Path("unused").exists()


# -- the table's statistics (no DEM) ---------------------------------------------------------------
def _summary(p, n_out, sem, flow=2.0, cpu=1.0, unstable=0, runs=40):
    from clog.pipeline.stats import wilson

    lo, hi = wilson(round(p * runs), runs)
    return {
        "runs": runs, "n_jammed": round(p * runs), "n_flowed": runs - round(p * runs),
        "n_timeout": 0, "n_unstable": unstable, "p_jam": p, "p_jam_low": lo, "p_jam_high": hi,
        "p_jam_halfwidth": (hi - lo) / 2, "n_out_mean": n_out, "n_out_sem": sem,
        "flow_rate_mean": flow, "flow_rate_sem": 0.1, "n_flowing": runs,
        "max_overlap_mean": 0.01, "max_overlap_sem": 0.001, "max_overlap_max": 0.02,
        "energy_error": 1e-4, "cpu_s_mean": cpu, "cpu_s_total": cpu * runs,
    }  # fmt: skip


def test_acceptance_uses_the_finest_interval_and_marks_the_cheapest():
    rungs = convergence_rungs(3.0, 0.5, dt_fractions=(10, 20, 50, 100), k_ns=(2e5,))
    fine = {
        10: _summary(0.9, 30.0, 1.0, cpu=0.2),
        20: _summary(0.5, 30.5, 1.0, cpu=0.4),
        50: _summary(0.52, 29.0, 1.0, cpu=1.0),
        100: _summary(0.5, 30.0, 1.0, cpu=2.0),
    }
    per = {r.scene: fine[int(r.dt_fraction)] for r in rungs if r.ladder == "dt"}
    t = cv.convergence_table(rungs, per).set_index(["ladder", "dt_fraction"])
    d = t.loc["dt"]
    assert d["finest"].tolist() == [False, False, False, True]
    assert d.loc[10, "d_p_jam"] == pytest.approx(0.4)
    assert d.loc[50, "d_n_out"] == pytest.approx(-1.0)
    assert d.loc[50, "d_n_out_err"] == pytest.approx(1.96 * math.sqrt(2), rel=1e-3)
    assert d["acceptable"].tolist() == [False, True, True, True]  # t_c/10: P_jam way off
    assert d["cheapest"].tolist() == [False, True, False, False]
    # the one-rung k_n ladder is its own finest and cheapest
    assert bool(t.loc[("k_n", 50), "cheapest"]) and bool(t.loc[("k_n", 50), "finest"])
    # an unstable realization disqualifies a rung however close its numbers
    per[rungs[1].scene] = _summary(0.5, 30.0, 1.0, cpu=0.4, unstable=1)
    t2 = cv.convergence_table(rungs, per).set_index(["ladder", "dt_fraction"]).loc["dt"]
    assert t2["acceptable"].tolist() == [False, False, True, True]
    assert t2["cheapest"].tolist() == [False, False, True, False]


# -- the ladder end to end ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def ladder(tmp_path_factory):
    out = tmp_path_factory.mktemp("conv")
    calls = []

    def progress(total, done):
        calls.append((total, done))
        return calls.append

    with LocalExecutor(2) as ex:
        result = cv.run_convergence(out, 3.0, 0.5, 3, 5, executor=ex, progress=progress, **LADDER)
    return out, result.table, calls


def test_ladder_writes_its_table_figure_and_study(ladder):
    out, t, calls = ladder
    assert (out / cv.TABLE_NAME).is_file() and (out / cv.FIGURE_NAME).stat().st_size > 10_000
    assert (out / cv.FIGURE_NAME).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    back = pd.read_csv(out / cv.TABLE_NAME)
    assert len(back) == len(t) == 4 and list(back.columns) == list(t.columns)
    assert calls[0] == (9, 0) and sum(calls[1:]) == 9  # three distinct scenes x three runs
    with Study.open(out) as st:
        rows = st.realizations("dem")
        assert len(rows) == 9 and set(rows["variant"]) == {"convergence"}
        over = [json.loads(x)["max_overlap_d"] for x in rows["extra"]]
    assert all(0.0 < o < 0.1 for o in over)  # the kernel's running maximum, below the blow-up
    assert set(t["ladder"]) == {"dt", "k_n"} and t["finest"].sum() == 2
    for _, r in t.iterrows():
        assert r["n_jammed"] + r["n_flowed"] + r["n_timeout"] + r["n_unstable"] == r["runs"] == 3
        assert r["cpu_s_mean"] > 0 and r["energy_error"] >= 0
        assert r["p_jam_low"] - 1e-12 <= r["p_jam"] <= r["p_jam_high"] + 1e-12
    fine = t[t["finest"]]
    assert np.all(fine[["d_p_jam", "d_n_out", "d_flow_rate", "d_max_overlap"]].to_numpy() == 0)
    assert t["cheapest"].sum() <= 2
    # softer grains overlap more: k_n = 2e4 against 2e5 at the same restitution
    kn = t[t["ladder"] == "k_n"].set_index("k_n")
    assert kn.loc[2e4, "max_overlap_mean"] > 2 * kn.loc[2e5, "max_overlap_mean"]


def test_ladder_resumes_from_its_study_and_does_not_depend_on_workers(ladder, tmp_path):
    out, t, _ = ladder
    calls = []
    again = cv.run_convergence(out, 3.0, 0.5, 3, 5, progress=lambda *a: calls.append(a), **LADDER)
    assert calls == []  # everything was stored: nothing to run, no progress bar
    pd.testing.assert_frame_equal(again.table, t)
    assert abs(again.order["order"] - 2.0) < 0.3 and not again.order["contacts_changed"]
    from clog.pipeline.results import ConvergenceResult
    from clog.pipeline.store import Study

    with Study.open(out) as st:  # the store gives the result back whole
        stored = st.result("convergence:D=3.0:mu=0.5", ConvergenceResult)
    pd.testing.assert_frame_equal(stored.table, t)
    assert stored.order == again.order
    with LocalExecutor(1) as ex:
        one = cv.run_convergence(tmp_path / "w1", 3.0, 0.5, 3, 5, executor=ex, **LADDER).table
    keep = ["runs", "n_jammed", "n_flowed", "p_jam", "n_out_mean", "flow_rate_mean",
            "max_overlap_mean", "energy_error"]  # fmt: skip
    pd.testing.assert_frame_equal(one[keep], t[keep])


# -- extreme scenes, end to end through the public API into a study --------------------------------
SHORT = dict(t_settle=1.0, t_max=2.0, jam_window=1.0, t_remaining=1.0)
BRIEF = dict(t_max=0.2, jam_window=0.2, t_remaining=0.1)
EXTREME = [
    ("stiff", dict(k_n=1e7, n_grains=60, **SHORT)),
    ("soft", dict(k_n=1e3, n_grains=60, t_settle=8.0, t_max=20.0)),
    ("frictionless", dict(mu=0.0, n_grains=60, t_settle=6.0, t_max=10.0)),
    ("mu10", dict(mu=10.0, n_grains=60, t_settle=6.0, t_max=20.0)),
    ("sigma0", dict(sigma=0.0, n_grains=40, **SHORT)),
    ("sigma1", dict(sigma=1.0, n_grains=40, t_settle=6.0, t_max=10.0)),
    ("sigma_large", dict(sigma=300.0, n_grains=40, **SHORT)),
    ("narrow", dict(D=0.6, n_grains=30, t_settle=5.0, t_max=10.0)),
    ("wide", dict(D=40.0, n_grains=60, t_settle=0.5, t_max=20.0)),
    ("one", dict(n_grains=1, t_settle=5.0, t_max=10.0)),
    ("two_thousand", dict(n_grains=2000, wall_height=65.0, t_settle=0.2, **BRIEF)),
]
FULL = [
    ("stiff_full", dict(k_n=1e7)),
    ("soft_full", dict(k_n=1e3)),
    ("mu0_full", dict(mu=0.0)),
    ("mu10_full", dict(mu=10.0)),
    ("sigma_large_full", dict(sigma=20.0)),
    ("two_thousand_full", dict(n_grains=2000, wall_height=65.0, t_max=40.0)),
]


def _record_cases(path, cases, runs, threads=1):
    """Each case's ``runs`` realizations (``dem.run``, one thread each; ``threads`` of them at a
    time: the kernels release the GIL), recorded in the study case by case."""
    from concurrent.futures import ThreadPoolExecutor

    dem = MODELS["dem"]
    todo = [(dem.params(**kw), realization_seeds(3, point_key(case=name), 0, runs))
            for name, kw in cases]  # fmt: skip
    jobs = [(p, states[r : r + 1]) for p, states in todo for r in range(runs)]
    with ThreadPoolExecutor(threads) as ex:
        done = list(ex.map(lambda job: dem.run(*job), jobs))
    with Study.create(path) as st:
        for k, ((name, _), (p, _)) in enumerate(zip(cases, todo, strict=True)):
            part = done[k * runs : (k + 1) * runs]
            res = {c: (sum((d[c] for d in part), []) if c == "extra" else
                       np.concatenate([d[c] for d in part])) for c in part[0]}  # fmt: skip
            pid = st.point_id("dem", params_dict(p), variant=name)
            st.record(pid, 3, range(runs), res)
        return st.realizations("dem")


def _check_study(rows, n_cases, runs):
    assert len(rows) == n_cases * runs
    assert set(rows["outcome"]) <= {0, 1, 2, 3}
    for c in COLUMNS:
        v = rows[c].to_numpy(float)
        if c in ("t_jam_tau", "t_jam_steps"):  # documented NULL: only jammed ones have one
            assert np.all(np.isnan(v) == (rows["outcome"] != outcomes.JAMMED))
            assert np.all(v[np.isfinite(v)] >= 0)
        else:
            assert np.all(np.isfinite(v)), c
    return rows.groupby("variant")["outcome"].apply(list).to_dict()


def test_extreme_scenes_end_classified_with_no_nan_in_the_study(tmp_path):
    rows = _record_cases(tmp_path / "extreme", EXTREME, 1)
    got = _check_study(rows, len(EXTREME), 1)
    assert got["narrow"] == [outcomes.JAMMED]  # D < d: nothing gets out
    assert got["wide"] == [outcomes.FLOWED] and got["one"] == [outcomes.FLOWED]
    assert got["sigma_large"] == [outcomes.UNSTABLE]  # kicked into overlaps > 0.1 d, said so
    assert got["soft"] == [outcomes.UNSTABLE]  # k_n = 1e3: the drop's impact overlaps > 0.1 d
    assert got["stiff"] == [outcomes.TIMEOUT] and got["mu10"] == [outcomes.FLOWED]
    assert got["two_thousand"] == [outcomes.TIMEOUT]
    by = rows.set_index("variant")
    assert by.loc["wide", "n_out"] == 60 and by.loc["narrow", "n_out"] == 0
    assert by.loc["two_thousand", "remaining"] == 2000


@pytest.mark.validate
def test_extreme_full_protocols_end_classified_with_no_nan_in_the_study(tmp_path):
    rows = _record_cases(tmp_path / "extreme_full", FULL, 2, threads=2)
    got = _check_study(rows, len(FULL), 2)
    for name in ("stiff_full", "mu10_full", "two_thousand_full"):
        assert outcomes.UNSTABLE not in got[name], name
    # k_n = 1e3 grains dropped from the lattice (~5 d/tau) overlap more than 10 % of d on
    # impact (v / omega_0 = 0.11 d): the engine says so rather than running on
    assert got["soft_full"] == [outcomes.UNSTABLE] * 2
