"""A screen's batched planning: many points per task, batches of points, resumption."""

import numpy as np
import pytest

from clog.ca import CAParams, run_batch
from clog.pipeline import screen as screen_mod
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.pipeline.store import Study
from clog.rng import grid_seeding_keys, seeds


class Bar:
    """A progress callback with ``skip``, as pipeline.progress.Progress."""

    def __init__(self):
        self.total = self.ran = self.skipped = 0

    def start(self, total, done):
        assert done == 0  # the bar starts at once; stored realizations are skipped on the way
        self.total = total
        return self

    def __call__(self, n):
        self.ran += n

    def skip(self, n):
        self.skipped += n


def test_points_in_batches_and_tasks_give_the_per_point_realizations(tmp_path, monkeypatch):
    monkeypatch.setattr(screen_mod, "BATCH_POINTS", 7)  # several batches, tasks across them
    spec = ScreenSpec(D=(0.75, 1.5, 2.25, 3.0, 4.5), mu=(0.0, 0.3, 0.9), runs=3, seed=4)
    with LocalExecutor(2) as ex:
        table = run_screen(tmp_path / "s", spec, ex).frame()
    assert len(table) == 15 and (table["runs"] == 3).all()
    with Study.open(tmp_path / "s") as st:
        rows = st.realizations("ca")
    assert len(rows) == 45
    for (D, mu), g in rows.groupby(["D", "mu"]):
        p = CAParams(D=D, mu=mu)
        ref = run_batch(p, seeds("ca", p, 4, 0, 3), n_threads=1)
        g = g.sort_values("r")
        assert g["r"].tolist() == [0, 1, 2]
        assert np.array_equal(g["outcome"].to_numpy(), ref["outcome"])
        assert np.array_equal(g["n_out"].to_numpy(), ref["n_out"])
        assert np.array_equal(g["n_steps"].to_numpy(), ref["n_steps"])


def test_a_resumed_screen_runs_only_what_is_missing_and_counts_the_rest_as_stored(tmp_path):
    base = dict(D=(1.5, 2.5, 3.5), mu=(0.2, 0.7), seed=9)
    with LocalExecutor(2) as ex:
        run_screen(tmp_path / "s", ScreenSpec(**base, runs=2), ex)
        bar = Bar()
        table = run_screen(
            tmp_path / "s", ScreenSpec(**base, runs=5), ex, progress=bar.start
        ).frame()
    assert bar.total == 30 and bar.skipped == 12 and bar.ran == 18
    assert (table["runs"] == 5).all()
    with Study.open(tmp_path / "s") as st:
        assert st.count("ca") == 30


def test_a_screen_found_stored_whole_loads_no_kernel(tmp_path, monkeypatch):
    """A resume loads the kernels only when a batch has realizations to run."""
    from clog.pipeline.models import get_model

    model = type(get_model("ca"))
    warm = model.warm
    loads = []

    def counted(self, params):
        loads.append(params)
        return warm(self, params)

    monkeypatch.setattr(model, "warm", counted)
    base = dict(D=(1.5, 2.5, 3.5), mu=(0.2, 0.7), seed=9)
    with LocalExecutor(2) as ex:
        first = run_screen(tmp_path / "s", ScreenSpec(**base, runs=4), ex).frame()
        assert len(loads) == 1
        again = run_screen(tmp_path / "s", ScreenSpec(**base, runs=4), ex).frame()
        assert len(loads) == 1  # all stored: nothing to run, no kernel loaded
        _assert_same_table(again, first)
        more = run_screen(tmp_path / "s", ScreenSpec(**base, runs=6), ex).frame()
        assert len(loads) == 2 and (more["runs"] == 6).all()


def test_a_kernel_that_fails_to_load_stops_the_screen_with_its_error(tmp_path, monkeypatch):
    """The kernels load on a thread of their own (``screen._Warm``); its error reaches the
    caller before any task runs, and nothing is recorded."""
    from clog.pipeline.models import get_model

    def broken(self, params):
        raise RuntimeError("no kernel")

    monkeypatch.setattr(type(get_model("ca")), "warm", broken)
    spec = ScreenSpec(D=(1.5, 2.5), mu=(0.2,), runs=2, seed=1)
    with LocalExecutor(2) as ex, pytest.raises(RuntimeError, match="^no kernel$"):
        run_screen(tmp_path / "s", spec, ex)
    with Study.open(tmp_path / "s") as st:
        assert st.count("ca") == 0


SCREEN_TABLE = screen_mod.screen_table


def _sql_table(out, spec):
    """The screen's table from the store's SQL sums alone (the path of a study read later)."""
    with Study.open(out) as st:
        ids = st.point_ids("ca", [screen_mod.params_dict(p) for p in spec.params()])
        return SCREEN_TABLE(st, ids, spec, screen_mod.params_dict(spec.params()[0]))


def _assert_same_table(a, b):
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    for c in a.columns:
        if c == "cpu_s":  # summed in another order: round-off
            np.testing.assert_allclose(a[c].to_numpy(), b[c].to_numpy(), rtol=1e-12)
        else:
            np.testing.assert_array_equal(a[c].to_numpy(), b[c].to_numpy(), err_msg=c)


def test_the_sums_kept_in_memory_give_the_table_of_the_sql_sums(tmp_path, monkeypatch):
    monkeypatch.setattr(screen_mod, "BATCH_POINTS", 5)
    out = tmp_path / "s"
    # a first screen, then one over a grid that overlaps it (old points, partly stored, and
    # new ones), with more runs than a task holds (a point's sums come in several chunks),
    # D and mu given out of order (the table is ordered by D, mu as the SQL sums are)
    first = ScreenSpec(D=(1.0, 2.0), mu=(0.0, 0.5), runs=3, seed=2)
    second = ScreenSpec(D=(3.0, 1.0, 2.0, 0.5), mu=(0.5, 0.0, 1.0), runs=1300, seed=2)
    calls = []

    def spy(study, point_ids, spec, base=None, fresh=None):
        calls.append((len(point_ids), None if fresh is None else len(fresh)))
        return SCREEN_TABLE(study, point_ids, spec, base, fresh)

    monkeypatch.setattr(screen_mod, "screen_table", spy)
    with LocalExecutor(2) as ex:
        t1 = run_screen(out, first, ex).frame()
        assert calls == []  # all four points from memory, as arrays (no frame is summed)
        _assert_same_table(t1, _sql_table(out, first))
        t2 = run_screen(out, second, ex).frame()
        assert calls[0] == (4, 8)  # the first screen's four points from SQL, eight from memory
        _assert_same_table(t2, _sql_table(out, second))
        assert (t2["runs"] == 1300).all() and len(t2) == 12
        assert t2["D"].is_monotonic_increasing
        # a grid with a repeated value has one point twice: its sums come from SQL
        rep = ScreenSpec(D=(1.0, 1.0), mu=(0.25,), runs=2, seed=2)
        t3 = run_screen(out, rep, ex).frame()
        assert calls[1] == (2, None) and len(t3) == 1 and int(t3["runs"].iloc[0]) == 2
        # new points, one run each, D out of order: the arrays' table, ordered as SQL's
        one = ScreenSpec(D=(5.0, 4.0, 7.0, 6.0), mu=(0.3, 0.1, 0.2), runs=1, seed=2)
        r4 = run_screen(out, one, ex)
        assert len(calls) == 2 and isinstance(r4.table, dict) and len(r4) == 12
        assert r4.other == {}
        t4 = r4.frame()
        assert (t4["runs"] == 1).all()
        assert t4["n_jammed"].sum() + t4["n_flowed"].sum() + t4["n_timeout"].sum() > 0
        _assert_same_table(t4, _sql_table(out, one))


def _greedy(items, chunk):
    """Tasks as the per-point loop groups them: items in order, a task flushed when the next
    item would take it past ``chunk`` realizations."""
    tasks, pending, size = [], [], 0
    for pid, n in items:
        if size + n > chunk and pending:
            tasks.append(pending)
            pending, size = [], 0
        pending.append(pid)
        size += n
    return tasks + ([pending] if pending else [])


@pytest.mark.parametrize(("runs", "chunk", "batch"), [(1, 4, 7), (3, 10, 5), (2, 4, 4), (5, 5, 3)])
def test_new_points_are_grouped_into_tasks_as_the_per_point_loop_groups_them(
    tmp_path, monkeypatch, runs, chunk, batch
):
    """New points are planned as arrays, batch by batch (no per-point Python loop): the tasks
    are the per-point loop's, also where a task spans two batches and after points that were
    registered before (planned one by one)."""
    monkeypatch.setattr(screen_mod, "BATCH_POINTS", batch)
    spec = ScreenSpec(D=(1.0, 1.5, 2.0, 2.5, 3.0), mu=(0.0, 0.25, 0.5, 0.75), runs=runs, seed=3)
    with Study.create(tmp_path / "s") as st:
        # a point registered before the screen: its batch is planned point by point
        st.point_ids("ca", [screen_mod.params_dict(p) for p in spec.params([(1.0, 0.25)])])
        plan = screen_mod._ScreenPlan(st, spec, chunk, lambda n: None)
        tasks = list(plan)
        assert plan.join_warm()  # a new study: the kernels load at once
        ids = plan.point_ids
    got = [t.point_ids.tolist() for t in tasks]
    assert got == _greedy([(p, runs) for p in ids], chunk)
    assert all(t.n <= chunk for t in tasks) and sum(t.n for t in tasks) == 20 * runs
    for t in tasks:  # each point's own id, key and grid position
        assert (t.r0 == 0).all() and (t.counts == runs).all()
        flat = t.where
        keys = grid_seeding_keys(
            "ca", plan.base, plan.D[flat // plan.mu.size], plan.mu[flat % plan.mu.size]
        )
        assert np.array_equal(t.keys, keys)
        assert [ids[f] for f in flat] == t.point_ids.tolist()


def test_the_parquet_file_of_a_tables_arrays_is_pandass_own(tmp_path):
    """write_outputs writes the Parquet file from the columns' arrays, NaN as null, with the
    values and types pandas's to_parquet stores (its index metadata apart)."""
    import pandas as pd
    import pyarrow.parquet as pq

    rng = np.random.default_rng(2)
    n = 1000
    table = pd.DataFrame(
        {
            "D": np.repeat(np.arange(10.0), 100),
            "mu": np.tile(np.linspace(0, 1, 100), 10),
            "runs": rng.integers(0, 5, n),
            "p_jam": np.where(rng.random(n) < 0.3, np.nan, rng.random(n)),
            "n_out_sem": np.full(n, np.nan),
            "flag": rng.random(n) < 0.5,  # not a NumPy number: pyarrow's own conversion
        }
    )
    screen_mod.write_outputs(tmp_path, {c: table[c].to_numpy() for c in table}, "screen")
    table.to_parquet(tmp_path / "pandas.parquet", index=False)
    ours = pq.read_table(tmp_path / "screen.parquet")
    theirs = pq.read_table(tmp_path / "pandas.parquet").replace_schema_metadata(None)
    assert ours.equals(theirs) and ours.column("p_jam").null_count == int(
        table["p_jam"].isna().sum()
    )
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "screen.parquet"), table)


def test_a_screen_of_new_points_loads_no_pandas(tmp_path):
    """``clog screen`` on a new study makes its table, CSV, Parquet file and map from arrays:
    pandas (0.3-0.5 CPU s to import) is never loaded."""
    import subprocess
    import sys

    out = str(tmp_path / "s")
    code = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('pandas' in sys.modules, 'matplotlib' in sys.modules))\n"
        "from clog.pipeline import cli\n"
        "cli.main(['screen', '--D', '1:2:0.5', '--mu', '0:1:0.5', '--runs', '3',"
        f" '--study', {out!r}])"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.split()[-2:] == ["False", "True"]
    assert (tmp_path / "s" / "screen.parquet").exists() and (
        tmp_path / "s" / "screen_pjam.png"
    ).exists()
