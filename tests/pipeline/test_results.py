"""The stages' typed results round-trip through the study store whole (clog.pipeline.results)."""

import dataclasses
import math
import sqlite3

import numpy as np
import pandas as pd
import pytest

from clog.pipeline import results as rs
from clog.pipeline.screen import ScreenSpec
from clog.pipeline.store import DB_NAME, Study

COLUMNS = {
    "point_id": np.array([3, 4, 5], np.int64),
    "D": np.array([1.0, 1.5, 2.0]),
    "p_jam": np.array([1.0, np.nan, 0.25]),
    "flag": np.array([True, False, True]),
    "model": np.array(["ca_raw", "dem", ""], dtype=object),
    "target_met": np.array([None, True, False], dtype=object),
}


def _frame():
    return pd.DataFrame({
        "variant": ["", "noise <&>"], "mu": [0.5, 0.75], "D50": [3.5, math.nan],
        "bracketed": [True, False], "runs": np.array([12, 0], np.int64),
    })  # fmt: skip


def _same_columns(a: dict, b: dict):
    assert list(a) == list(b)
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x, y)  # NaN at the same places
        else:
            assert x.tolist() == y.tolist() and x.dtype.kind == y.dtype.kind, k


def test_columns_round_trip_without_pandas_and_keep_their_kinds():
    import subprocess
    import sys

    _same_columns(rs.decode_table(rs.encode_table(COLUMNS), "columns"), COLUMNS)
    code = (
        "import sys, numpy as np\n"
        "from clog.pipeline import results as rs\n"
        "c = {'a': np.array([1.0, np.nan]), 's': np.array(['x', None], dtype=object)}\n"
        "d = rs.decode_table(rs.encode_table(c), 'columns')\n"
        "print('pandas' in sys.modules, d['s'].tolist())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "['x',", "None]"]


def test_every_result_comes_back_whole_from_the_store(tmp_path):
    spec = ScreenSpec(D=(1.0, 1.5, 2.0), mu=(0.5,), runs=7, seed=3, ca={"n_grains": 40})
    fit = rs.CalibrationFit(
        values={"p_geo": 0.06, "mu_c": 0.3}, free=("mu_c",), low={"mu_c": 0.2},
        high={"mu_c": math.nan}, nll=10.5, nll_start=20.0, n_points=6, n_realizations=48,
        frictions=(0.25, 0.5), runs=40, seed=11, evaluations=120, cpu_s=3.5, converged=False,
        max_evaluations=100,
    )  # fmt: skip
    stored = {
        "screen": rs.ScreenResult(kind="screen", spec=spec, fingerprint="fp", table=COLUMNS,
                                  transition=COLUMNS, other={"old": 4}, d50_note="n"),
        "refine": rs.RefineResult(config={"mu": [0.5], "slice_D": [3.0]}, silo={"n_grains": 40},
                                  dem={"t_settle": 2.0}, variants=({"name": "v"},),
                                  fingerprint="fd", seed=1, rounds=3, stopped_by="budget",
                                  points=_frame(), lines=_frame(), transition=_frame(),
                                  history=_frame(), curves=None),
        "calibration": rs.CalibrationResult(fit=fit, base={"n_grains": 40}, screened={},
                                            ca_fingerprint="a", dem_fingerprint="b", id="x1",
                                            dem_counts=_frame()),
        "avalanche:ca_flow": rs.AvalancheResult(spec={"model": "ca"}, fingerprint="f",
                                                avalanches=_frame(), summary=_frame()),
        "convergence:x": rs.ConvergenceResult(D=3.0, mu=0.5, runs=2, seed=1, fingerprint="f",
                                              order={"order": 2.01}, table=_frame()),
    }  # fmt: skip
    with Study.create(tmp_path / "s") as st:
        for name, r in stored.items():
            st.put_result(name, r)
        back = {name: st.result(name) for name in stored}
        assert st.result_names() == sorted(stored)
        assert st.result("screen", rs.RefineResult) is None  # not the class asked for
        assert st.result("nothing") is None
    for name, r in stored.items():
        b = back[name]
        assert type(b) is type(r)
        for f in dataclasses.fields(r):
            x, y = getattr(r, f.name), getattr(b, f.name)
            if isinstance(x, pd.DataFrame):
                pd.testing.assert_frame_equal(x, y)
            elif isinstance(x, dict) and f.name in type(r).TABLES:
                _same_columns(x, y)
            elif f.name == "fit":
                assert {k: v for k, v in dataclasses.asdict(y).items() if k != "high"} == {
                    k: v for k, v in dataclasses.asdict(x).items() if k != "high"}  # fmt: skip
                assert math.isnan(y.high["mu_c"]) and isinstance(y.frictions, tuple)
            else:
                assert y == x, (name, f.name)
    assert back["screen"].spec == spec and isinstance(back["screen"].spec.D, tuple)


def test_a_result_is_replaced_whole_and_one_of_another_layout_is_not_read(tmp_path):
    a = rs.AvalancheResult(spec={"k": 1}, fingerprint="f", avalanches=_frame(), summary=_frame())
    b = rs.AvalancheResult(spec={"k": 2}, fingerprint="f", avalanches=None, summary=None)
    with Study.create(tmp_path / "s") as st:
        st.put_result("av", a)
        st.put_result("av", b)  # its tables are gone with the record it replaced
        got = st.result("av")
    assert got.spec == {"k": 2} and got.avalanches is None and got.summary is None
    con = sqlite3.connect(tmp_path / "s" / DB_NAME)
    try:
        assert con.execute("SELECT COUNT(*) FROM result_tables").fetchone()[0] == 0
        con.execute("UPDATE results SET record = replace(record, ?, '\"version\": 99')",
                    (f'"version": {rs.VERSION}',))  # fmt: skip
        con.commit()
    finally:
        con.close()
    with Study.open(tmp_path / "s") as st:
        assert st.result("av") is None  # written by another layout: the stage is run again


def test_a_failed_write_leaves_the_stored_result_as_it_was(tmp_path, monkeypatch):
    good = rs.AvalancheResult(spec={"k": 1}, fingerprint="f", avalanches=_frame(), summary=None)
    with Study.create(tmp_path / "s") as st:
        st.put_result("av", good)

        def broken(table):
            raise RuntimeError("disk full")

        bad = rs.AvalancheResult(spec={"k": 2}, fingerprint="f", avalanches=_frame(),
                                 summary=_frame())  # fmt: skip
        real = rs.encode_table
        calls = []

        def second_fails(table):
            calls.append(1)
            if len(calls) == 2:
                broken(table)
            return real(table)

        monkeypatch.setattr(rs, "encode_table", second_fails)
        with pytest.raises(RuntimeError, match="disk full"):
            st.put_result("av", bad)
        got = st.result("av")
    assert got.spec == {"k": 1}
    pd.testing.assert_frame_equal(got.avalanches, _frame())
