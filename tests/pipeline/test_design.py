"""The sequential design on a stand-in model with a known logistic P(D) (no DEM).

The stand-in: a realization at width D jams with probability 1 / (1 + exp((D - D50) / w)),
drawn from the realization's own xoshiro state, so it is as deterministic as the DEM.
"""

import math

import numpy as np
import pandas as pd
import pytest

from clog.pipeline import design as dz
from clog.pipeline import refine as rf
from clog.pipeline.config import from_dict
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.pipeline.store import Study
from standin import StandIn


def simulate(seed, D50, w, prior, target=0.1, m=4, max_runs=200, max_rounds=60, check=None):
    """The design's loop (as clog refine runs it) on draws of the known logistic."""
    rng = np.random.default_rng(seed)
    data: dict[float, list[int]] = {}

    def run(D, k):
        p = 1.0 / (1.0 + math.exp(min(700.0, (D - D50) / w)))
        data.setdefault(D, []).extend((rng.random(k) < p).astype(int).tolist())

    for D in dz.initial_points(prior):
        run(D, m)
    for _ in range(max_rounds):
        Ds = sorted(data)
        counts = dz.Counts.of(Ds, [sum(data[d]) for d in Ds], [len(data[d]) for d in Ds])
        post = dz.posterior(prior, counts)
        state = dz.line_state(post, counts)
        if state.bracketed and state.halfwidth <= target:
            break
        nxt = dz.next_points(post, counts, {d: len(data[d]) for d in Ds}, m, max_runs)
        if check is not None:
            check(counts, nxt)
        if not nxt:
            break
        for D in nxt:
            run(D, m)
    return state, data


def test_the_d50_interval_covers_the_truth_in_90_percent_of_50_trials():
    hits, widths = 0, []
    for s in range(50):
        D50, w = 2.0 + 0.04 * s, (0.04, 0.15, 0.35)[s % 3]
        prior = D50 + (0.8 if s % 2 else -0.5)  # the CA's prediction is off, either way
        state, _ = simulate(s, D50, w, prior)
        hits += state.D50_low <= D50 <= state.D50_high
        widths.append(state.halfwidth)
    assert hits >= 45, hits  # 90 % of 50
    assert np.median(widths) <= 0.1


def test_a_step_like_transition_is_bracketed_by_bisection():
    state, data = simulate(3, D50=3.31, w=1e-4, prior=4.3)
    assert state.bracketed
    jam = [d for d, v in data.items() if np.mean(v) > 0.5]
    flow = [d for d, v in data.items() if np.mean(v) < 0.5]
    assert max(jam) == 3.25 and min(flow) == 3.375  # the lattice cell that holds the step
    assert 3.25 - 0.01 <= state.D50_low <= 3.31 <= state.D50_high <= 3.375 + 0.01


def test_no_round_is_spent_on_a_settled_point():
    spent = []

    def check(counts, nxt):
        settled = {float(d) for d, s in zip(counts.D, counts.settled(), strict=True) if s}
        spent.extend(d for d in nxt if d in settled)

    for s in range(6):
        simulate(100 + s, D50=3.0, w=0.2, prior=3.8, check=check)
    assert spent == []


def test_most_realizations_go_where_the_answer_is_open():
    inside = total = 0
    for s in range(12):
        D50, w = 3.0 + 0.05 * s, 0.2
        _, data = simulate(200 + s, D50, w, prior=D50 + 0.8)
        for d, v in data.items():
            p = 1.0 / (1.0 + math.exp((d - D50) / w))
            total += len(v)
            inside += len(v) * (0.05 < p < 0.95)
    assert inside / total >= 0.6


def test_the_posterior_of_known_counts():
    counts = dz.Counts.of([2.0, 3.0, 4.0], [80, 10, 0], [80, 20, 80])
    post = dz.posterior(3.5, counts)
    assert post.weights.sum() == pytest.approx(1.0)
    s = post.summary()
    assert 2.8 < s["D50"] < 3.2 and s["D50_low"] < 3.0 < s["D50_high"]
    assert counts.bracket() == (True, True)
    assert list(counts.settled()) == [True, False, True]  # 80 of 80: Wilson [0.954, 1]
    assert not dz.Counts.of([2.0], [20], [20]).settled()[0]  # 20 of 20: [0.839, 1], open
    # a point of 0 classified runs is no data
    assert dz.Counts.of([1.0, 2.0], [0, 3], [0, 5]).D.tolist() == [2.0]


def test_points_snap_to_the_shared_lattice():
    assert dz.snap(3.31) == 3.25 and dz.snap(0.01) == dz.LATTICE
    assert all(d / dz.LATTICE == round(d / dz.LATTICE) for d in dz.initial_points(3.77))


# -- the whole refine with the stand-in in place of the DEM ------------------------------------


@pytest.fixture(scope="module")
def screened(tmp_path_factory):
    out = tmp_path_factory.mktemp("design") / "study"
    with LocalExecutor(2) as ex:
        run_screen(out, ScreenSpec(D=tuple(np.arange(1.0, 6.01, 0.5)), mu=(0.25, 0.75), runs=40,
                                   seed=1), ex)  # fmt: skip
    return out


def _refine(study, monkeypatch, **refine):
    monkeypatch.setattr(rf, "get_model", lambda name: StandIn(D50=3.0, w=0.15))
    cfg = from_dict({"refine": {"mu": [0.25, 0.75], "min_runs": 4, "max_runs": 80,
                                "budget": "10m", **refine}})  # fmt: skip
    with LocalExecutor(2) as ex:
        return rf.run_refine(study, cfg, ex)


def test_the_refine_finds_each_frictions_own_transition(screened, tmp_path, monkeypatch):
    import shutil

    from clog.pipeline import transition as tr
    from clog.pipeline.results import RefineResult

    study = shutil.copytree(screened, tmp_path / "s")
    result = _refine(study, monkeypatch, slice_D=[3.0])
    table = result.points
    trans = pd.read_csv(study / "transition.csv", keep_default_na=False, na_values=[""])
    trans["variant"] = trans["variant"].fillna("")
    assert list(trans.columns) == list(tr.COLUMNS)
    dem = trans[trans.model == "dem"].set_index("mu")
    for mu in (0.25, 0.75):
        truth = 3.0 + 0.2 * mu
        row = dem.loc[mu]
        assert row.bracketed and row.D50_low <= truth <= row.D50_high
        assert row.halfwidth <= 0.1 + 1e-9 and row.target_met
    assert (
        set(trans.model) == {"ca_raw", "dem"} and (trans[trans.model == "ca_raw"].bracketed).all()
    )
    assert all(d / dz.LATTICE == round(d / dz.LATTICE) for d in table.D)
    sl = table[table.role == "slice"]
    assert sorted(sl.mu) == [0.25, 0.75] and (sl.D == 3.0).all()  # both frictions
    got = result.transition.reset_index(drop=True)
    pd.testing.assert_frame_equal(
        got.drop(columns="target_met"), trans[trans.model == "dem"].reset_index(drop=True)
        .drop(columns="target_met"), check_dtype=False, atol=1e-6,
    )  # fmt: skip
    with Study.open(study) as st:
        stored = st.result("refine", RefineResult)
    assert stored.rounds == result.rounds > 1 and len(stored.transition) == 2


def test_a_rerun_replays_the_rounds_and_adds_nothing(screened, tmp_path, monkeypatch):
    import shutil

    study = shutil.copytree(screened, tmp_path / "s")
    first = _refine(study, monkeypatch)
    with Study.open(study) as st:
        n = st.count("dem")
    again = _refine(study, monkeypatch)
    with Study.open(study) as st:
        assert st.count("dem") == n
    pd.testing.assert_frame_equal(first.points, again.points)
    pd.testing.assert_frame_equal(first.history, again.history)


def test_the_fixed_design_spreads_points_across_the_ca_band(screened, tmp_path, monkeypatch):
    import shutil

    study = shutil.copytree(screened, tmp_path / "s")
    table = _refine(study, monkeypatch, design="fixed", points=3, target_ci=0.2, max_runs=20)
    table = table.points
    assert len(table) == 6 and (table.role == "design").all()
    for _, g in table.groupby("mu"):
        gaps = np.diff(np.sort(g.D))
        assert len(g) == 3 and np.allclose(gaps, gaps[0], atol=2e-3)  # evenly (3 d.p.)
