import sqlite3

import numpy as np
import pytest

from clog import fingerprint as fpmod
from clog.fingerprint import fingerprint
from clog.outcomes import FLOWED, JAMMED, RESULT_COLUMNS
from clog.pipeline.errors import ClogError
from clog.pipeline.store import (
    DB_NAME,
    LEGACY_FINGERPRINT,
    SCHEMA_VERSION,
    Study,
    params_hash,
    write_atomic,
)


def _chunk(n, base=0):
    return {
        "outcome": np.array([JAMMED if i % 2 else FLOWED for i in range(n)]),
        "n_out": np.arange(base, base + n),
        "remaining": np.full(n, 3),
        "arch_size": np.full(n, 4),
        "n_steps": np.full(n, 100),
        "t_jam_steps": np.full(n, np.nan),
        "t_jam_tau": np.full(n, np.nan),
        "flow_rate_per_tau": np.full(n, 1.5),
        "cpu_s": np.full(n, 0.01),
    }


def test_records_are_stored_once_and_read_back(tmp_path):
    with Study.create(tmp_path / "s") as st:
        pid = st.point_id("ca", {"D": 2.0, "mu": 0.3})
        assert st.point_id("ca", {"mu": 0.3, "D": 2.0}) == pid
        assert st.record(pid, 1, range(5), _chunk(5)) == 5
        assert st.record(pid, 1, range(3, 8), _chunk(5, 3)) == 3  # 3, 4 already there
        assert st.done(pid, 1) == set(range(8))
        assert st.done(pid, 2) == set()
        df = st.realizations("ca")
    assert len(df) == 8
    assert df["r"].tolist() == list(range(8))
    assert df["n_out"].tolist() == list(range(8))
    assert df["t_jam_tau"].isna().all()  # NaN stored as NULL
    assert (df["code_version"] == fingerprint("ca")).all()
    assert (df["D"] == 2.0).all() and (df["mu"] == 0.3).all()


def test_a_row_stores_no_fingerprint_of_its_own_and_the_table_has_no_rowid(tmp_path):
    """A realization row leaves code_version NULL (read back as its point's fingerprint), and
    the table is one B-tree keyed by (point, seed, r) (schema 4)."""
    with Study.create(tmp_path / "s") as st:
        pid = st.point_id("ca", {"D": 2.0, "mu": 0.3})
        st.record(pid, 1, range(3), _chunk(3))
        assert st._conn.execute("SELECT code_version FROM realizations").fetchall() == [(None,)] * 3
        (sql,) = st._conn.execute(
            "SELECT sql FROM sqlite_master WHERE name = 'realizations'"
        ).fetchone()
        assert sql.rstrip().endswith("WITHOUT ROWID")
        with pytest.raises(sqlite3.OperationalError, match="rowid"):
            st._conn.execute("SELECT rowid FROM realizations")


def test_record_points_stores_the_rows_that_record_stores(tmp_path):
    # all-NaN columns and an absent extra are left to the defaults (NULL, '{}'): the same rows
    res = _chunk(6) | {"t_jam_steps": np.array([np.nan, 5.0, np.nan, np.inf, 7.0, np.nan])}
    del res["n_steps"]  # absent: NULL
    with Study.create(tmp_path / "s") as st:
        a, b = st.point_id("ca", {"D": 2.0, "mu": 0.3}), st.point_id("ca", {"D": 3.0, "mu": 0.3})
        assert st.record(a, 1, range(2), {k: v[:2] for k, v in res.items()}) == 2
        assert st.record(b, 1, range(4), {k: v[2:] for k, v in res.items()}) == 4
        assert st.record_points([a, b], 2, [0, 0], [2, 4], res) == 6
        flow = {k: v[:2] for k, v in res.items()} | {"extra": [{"exits": "1,2"}, {}]}
        assert st.record(a, 3, range(2), flow) == 2
        df = st.realizations("ca")
        q = "SELECT DISTINCT typeof(t_jam_tau), typeof(n_steps) FROM realizations"
        raw = st._conn.execute(q)
        assert raw.fetchall() == [("null", "null")]
    cols = ["point_id", "r", *RESULT_COLUMNS, "extra", "code_version"]
    one, many = df[df["seed"] == 1][cols], df[df["seed"] == 2][cols]
    assert one.reset_index(drop=True).equals(many.reset_index(drop=True))
    assert one["t_jam_steps"].isna().tolist() == [True, False, True, True, False, True]  # inf too
    assert (one["extra"] == "{}").all()
    assert df[df["seed"] == 3]["extra"].tolist() == ['{"exits": "1,2"}', "{}"]


def test_a_chunk_of_many_statements_stores_the_rows_of_one_insert_a_row(tmp_path):
    """A chunk is inserted some rows a statement (SQLite's 999 bound values at most): the rows
    of a plain INSERT a row, every value, its types, NULLs, and the count of rows added when
    some were stored before (INSERT OR IGNORE across statement boundaries)."""
    from clog.pipeline.store import _MAX_VARIABLES

    n = 3 * _MAX_VARIABLES // 10 + 7  # 13 values a row: four statements and a bit
    rng = np.random.default_rng(5)
    res = _chunk(n) | {
        "n_out": rng.integers(0, 2**40, n),
        "t_jam_steps": np.where(rng.random(n) < 0.3, np.nan, rng.random(n) * 1e3),
        "cpu_s": rng.random(n) / 3,
    }
    with Study.create(tmp_path / "s") as st:
        a, b = st.point_id("ca", {"D": 2.0, "mu": 0.3}), st.point_id("ca", {"D": 3.0, "mu": 0.3})
        assert st.record(a, 1, range(40, 45), {k: v[40:45] for k, v in res.items()}) == 5
        assert st.record_points([a, b], 1, [0, 0], [n - 100, 100], res) == n - 5
        got = st._conn.execute(
            "SELECT point_id, seed, r, outcome, n_out, remaining, arch_size, n_steps,"
            " t_jam_steps, t_jam_tau, flow_rate_per_tau, cpu_s, typeof(t_jam_steps)"
            " FROM realizations ORDER BY point_id, seed, r"
        ).fetchall()
    ref = sqlite3.connect(":memory:")
    ref.execute(
        "CREATE TABLE t (point_id, seed, r, outcome, n_out, remaining, arch_size, n_steps,"
        " t_jam_steps, t_jam_tau, flow_rate_per_tau, cpu_s)"
    )
    pid = [a] * (n - 100) + [b] * 100
    rs = list(range(n - 100)) + list(range(100))
    for i in range(n):
        tj = res["t_jam_steps"][i]
        ref.execute(
            "INSERT INTO t VALUES (?, 1, ?, ?, ?, ?, ?, ?, ?, NULL, ?, ?)",
            (pid[i], rs[i], int(res["outcome"][i]), int(res["n_out"][i]),
             int(res["remaining"][i]), int(res["arch_size"][i]), int(res["n_steps"][i]),
             None if np.isnan(tj) else float(tj), float(res["flow_rate_per_tau"][i]),
             float(res["cpu_s"][i])),
        )  # fmt: skip
    want = ref.execute("SELECT *, typeof(t_jam_steps) FROM t ORDER BY point_id, seed, r").fetchall()
    assert len(got) == n and got == want


def test_reopen_keeps_everything(tmp_path):
    with Study.create(tmp_path / "s") as st:
        pid = st.point_id("dem", {"D": 3.0, "mu": 0.5})
        st.record(pid, 7, [0, 1], _chunk(2))
        st.set_meta("mapping", {"a": 1})
    with Study.open(tmp_path / "s") as st:
        assert st.count("dem") == 2 and st.count("ca") == 0
        assert st.get_meta("mapping") == {"a": 1}
        assert st.get_meta("schema_version") == SCHEMA_VERSION


def test_params_hash_is_canonical():
    assert params_hash("ca", {"D": 1.0, "mu": 0.1}) == params_hash("ca", {"mu": 0.1, "D": 1.0})
    assert params_hash("ca", {"D": 1.0, "mu": 0.1}) != params_hash("dem", {"D": 1.0, "mu": 0.1})


def test_missing_study_is_a_clear_error(tmp_path):
    with pytest.raises(ClogError, match="no clog study"):
        Study.open(tmp_path / "nowhere")


def test_foreign_folder_is_refused_and_untouched(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ClogError, match="not a clog study"):
        Study.create(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_corrupt_database_is_refused_and_left_untouched(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    garbage = b"this is not sqlite" * 10
    (d / DB_NAME).write_bytes(garbage)
    with pytest.raises(ClogError, match="corrupt"):
        Study.open(d)
    assert (d / DB_NAME).read_bytes() == garbage


def test_truncated_database_is_refused(tmp_path):
    with Study.create(tmp_path / "s") as st:
        pid = st.point_id("ca", {"D": 2.0, "mu": 0.3})
        st.record(pid, 1, range(500), _chunk(500))
    db = tmp_path / "s" / DB_NAME
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 3])
    before = db.read_bytes()
    with pytest.raises(ClogError):
        with Study.open(tmp_path / "s") as st:
            st.realizations()
    assert db.read_bytes() == before


def test_newer_schema_is_refused(tmp_path):
    with Study.create(tmp_path / "s"):
        pass
    conn = sqlite3.connect(tmp_path / "s" / DB_NAME)
    conn.execute(
        "UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),)
    )
    conn.commit()
    conn.close()
    with pytest.raises(ClogError, match="newer clog"):
        Study.open(tmp_path / "s")


def test_write_atomic_keeps_the_old_file_when_writing_fails(tmp_path):
    p = tmp_path / "table.csv"
    p.write_text("good")

    def broken(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_atomic(p, broken)
    assert p.read_text() == "good"
    assert [x.name for x in tmp_path.iterdir()] == ["table.csv"]


def test_sql_summaries_equal_the_pandas_summary(tmp_path):
    from clog.pipeline.stats import from_sums, point_table

    rng = np.random.default_rng(2)
    with Study.create(tmp_path / "s") as st:
        for D in (1.0, 2.0):
            pid = st.point_id("ca", {"D": D, "mu": 0.2})
            n = 40
            chunk = {
                "outcome": rng.integers(0, 4, n),
                "n_out": rng.integers(0, 200, n),
                "remaining": rng.integers(0, 200, n),
                "arch_size": rng.integers(0, 5, n),
                "cpu_s": rng.random(n),
            }
            st.record(pid, 1, range(n), chunk)
            st.record(pid, 2, range(5), {k: v[:5] for k, v in chunk.items()})
        sums = st.summaries("ca", seed=1, r_max=30)
        kept = sums.copy()
        fast = from_sums(sums)
        assert sums.equals(kept)  # read, not changed
        df = st.realizations("ca")
    slow = point_table(df[(df.seed == 1) & (df.r < 30)], ["D", "mu"])
    for col in (
        "runs",
        "n_jammed",
        "n_unstable",
        "p_jam",
        "p_jam_low",
        "n_out_mean",
        "n_out_sem",
        "remaining_mean",
        "remaining_sem",
        "cpu_s",
    ):
        np.testing.assert_allclose(
            fast[col].to_numpy(float), slow[col].to_numpy(float), rtol=1e-9, err_msg=col
        )


def test_the_store_has_one_result_schema_with_units():
    from clog.pipeline.store import COLUMNS

    assert COLUMNS == RESULT_COLUMNS
    assert {"t_jam_tau", "t_jam_steps", "flow_rate_per_tau", "n_steps"} <= set(COLUMNS)


def test_a_point_of_other_code_is_a_new_point_never_pooled(tmp_path, monkeypatch):
    params = {"D": 2.0, "mu": 0.3}
    with Study.create(tmp_path / "s") as st:
        old = st.point_id("ca", params)
        st.record(old, 1, range(4), _chunk(4))
        # the CA's code changes: another physics fingerprint
        monkeypatch.setattr(fpmod, "fingerprint", lambda model: f"{model}-changed")
        monkeypatch.setattr("clog.pipeline.store.fingerprint", fpmod.fingerprint)
        new = st.point_id("ca", params)
        assert new != old
        assert st.done(new, 1) == set()  # a resumed sweep runs it anew
        assert st.other_fingerprints("ca", [params]) == {fingerprint("ca"): 4}
        st.record(new, 1, range(2), _chunk(2))
        sums = st.summaries("ca", point_ids=[new])
        assert sums["runs"].tolist() == [2]  # the four old rows are not pooled
        pts = st.points("ca").set_index("point_id")
        assert pts.loc[old, "fingerprint"] == fingerprint("ca")
        assert pts.loc[new, "fingerprint"] == "ca-changed"
        df = st.realizations("ca")
        assert set(df.loc[df.point_id == new, "code_version"]) == {"ca-changed"}


def test_batched_point_ids_and_done_equal_the_one_by_one_calls(tmp_path):
    plist = [{"D": 1.0 + 0.5 * i, "mu": 0.1} for i in range(7)]
    with Study.create(tmp_path / "s") as st:
        one = [st.point_id("ca", p) for p in plist[:3]]
        ids = st.point_ids("ca", plist)
        assert ids[:3] == one and len(set(ids)) == 7
        assert ids == [st.point_id("ca", p) for p in plist]
        st.record(ids[4], 3, [0, 2, 5], _chunk(3))
        done = st.done_all(ids, 3)
        assert done == {i: st.done(i, 3) for i in ids} and done[ids[4]] == {0, 2, 5}


def test_a_schema_1_study_is_upgraded_in_place_and_kept_apart(tmp_path):
    """A study written by clog 0.1 (schema 1) opens: its rows are kept, with units in the
    column names, under a legacy fingerprint that no new point shares."""
    folder = tmp_path / "old"
    folder.mkdir()
    con = sqlite3.connect(folder / DB_NAME)
    con.executescript(
        """
        CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE points (point_id INTEGER PRIMARY KEY, model TEXT NOT NULL,
            params_hash TEXT NOT NULL UNIQUE, params TEXT NOT NULL, D REAL NOT NULL,
            mu REAL NOT NULL, variant TEXT NOT NULL DEFAULT '');
        CREATE TABLE realizations (point_id INTEGER NOT NULL, seed INTEGER NOT NULL,
            r INTEGER NOT NULL, outcome INTEGER NOT NULL, n_out INTEGER NOT NULL,
            remaining INTEGER NOT NULL, arch_size INTEGER NOT NULL, t_jam REAL,
            flow_rate REAL, n_steps INTEGER, cpu_s REAL NOT NULL,
            extra TEXT NOT NULL DEFAULT '{}', code_version TEXT NOT NULL,
            created REAL NOT NULL, PRIMARY KEY (point_id, seed, r));
        INSERT INTO meta VALUES ('schema_version', '1');
        INSERT INTO points VALUES (1, 'ca', 'h1', '{"D": 2.0, "mu": 0.3}', 2.0, 0.3, '');
        INSERT INTO points VALUES (2, 'dem', 'h2', '{"D": 3.0, "mu": 0.5}', 3.0, 0.5, '');
        INSERT INTO realizations VALUES (1, 1, 0, 0, 10, 5, 3, 40.0, NULL, 40, 0.1, '{}',
            '0.1.0', 0);
        INSERT INTO realizations VALUES (2, 1, 0, 0, 12, 8, 4, 6.5, 2.0, 9000, 1.0, '{}',
            '0.1.0', 0);
        """
    )
    con.commit()
    con.close()
    with Study.open(folder) as st:
        assert st.get_meta("schema_version") == SCHEMA_VERSION
        df = st.realizations().set_index("model")
        assert df.loc["dem", "t_jam_tau"] == 6.5 and df.loc["dem", "flow_rate_per_tau"] == 2.0
        assert np.isnan(df.loc["ca", "t_jam_tau"]) and df.loc["ca", "n_steps"] == 40
        assert st.points()["fingerprint"].eq(LEGACY_FINGERPRINT).all()
        assert st.point_id("ca", {"D": 2.0, "mu": 0.3}) not in (1, 2)
    with Study.open(folder) as st:  # opening again changes nothing
        assert st.count() == 2


OLD_REALIZATIONS = """
    seed INTEGER NOT NULL, r INTEGER NOT NULL, outcome INTEGER NOT NULL, n_out INTEGER NOT NULL,
    remaining INTEGER NOT NULL, arch_size INTEGER NOT NULL, n_steps INTEGER, t_jam_steps REAL,
    t_jam_tau REAL, flow_rate_per_tau REAL, cpu_s REAL NOT NULL, extra TEXT NOT NULL DEFAULT '{}',
    code_version TEXT NOT NULL, created REAL NOT NULL, PRIMARY KEY (point_id, seed, r));
"""
"""The realizations' columns after point_id in schemas 2 and 3 (a table with a rowid)."""

SCHEMA_2 = (
    """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE points (point_id INTEGER PRIMARY KEY, model TEXT NOT NULL,
    params_hash TEXT NOT NULL UNIQUE, params TEXT NOT NULL, D REAL NOT NULL, mu REAL NOT NULL,
    variant TEXT NOT NULL DEFAULT '', fingerprint TEXT NOT NULL);
CREATE TABLE realizations (point_id INTEGER NOT NULL REFERENCES points(point_id),"""
    + OLD_REALIZATIONS
    + """INSERT INTO meta VALUES ('schema_version', '2');
"""
)
"""The schema clog wrote before points were split into families (clog 0.3, schema 2)."""

AWKWARD = [
    {"D": 2.0, "mu": 0.3},
    {"D": 2, "mu": 0.3},  # an integer D: another point (its seeding key differs)
    {"D": np.float64(2.0), "mu": np.int64(1), "n": np.int64(7)},
    {"D": 2.0 / 3.0, "mu": 0.30000000000000004, "label": "{0} {D} }{", "gamma_n": None},
    {"D": 1e-7, "mu": 5e300, "nested": {"a": [1, 2.5, {"b": None}]}, "flag": True},
    {"D": 2.0, "mu": 0.0},
    {"D": 2.0, "mu": -0.0},  # another text, another seeding key: another point
    {"D": -0.0, "mu": -0.0},
]


def _schema_2_study(folder, points):
    """A schema-2 study holding ``points`` ((point_id, model, params text, fingerprint)), each
    with three realizations of seed 1."""
    folder.mkdir()
    con = sqlite3.connect(folder / DB_NAME)
    con.executescript(SCHEMA_2)
    for pid, model, text, fp in points:
        p = __import__("json").loads(text)
        con.execute(
            "INSERT INTO points VALUES (?, ?, ?, ?, ?, ?, '', ?)",
            (pid, model, f"h{pid}", text, float(p["D"]), float(p["mu"]), fp),
        )
        for r in range(3):
            con.execute(
                "INSERT INTO realizations (point_id, seed, r, outcome, n_out, remaining,"
                " arch_size, cpu_s, code_version, created) VALUES (?, 1, ?, ?, ?, 5, 1, 0.5, ?, 0)",
                (pid, r, r % 2, 10 * pid + r, fp),
            )
    con.commit()
    con.close()


SCHEMA_3 = (
    """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE families (family_id INTEGER PRIMARY KEY, model TEXT NOT NULL,
    fingerprint TEXT NOT NULL, template TEXT NOT NULL, family_hash TEXT NOT NULL UNIQUE);
CREATE TABLE point_rows (point_id INTEGER PRIMARY KEY,
    family_id INTEGER NOT NULL REFERENCES families(family_id), D REAL NOT NULL, mu REAL NOT NULL,
    variant TEXT NOT NULL DEFAULT '', UNIQUE (family_id, D, mu));
CREATE VIEW points AS SELECT p.point_id, f.model, p.D, p.mu, p.variant, f.fingerprint,
    p.family_id FROM point_rows p JOIN families f USING (family_id);
CREATE TABLE realizations (point_id INTEGER NOT NULL REFERENCES point_rows(point_id),"""
    + OLD_REALIZATIONS
    + """INSERT INTO meta VALUES ('schema_version', '3');
INSERT INTO families VALUES (1, 'ca', 'fp-ca', '{{"D": {D}, "mu": {mu}}}', 'h1');
INSERT INTO families VALUES (2, 'dem', 'fp-dem', '{{"D": {D}, "mu": {mu}}}', 'h2');
INSERT INTO point_rows VALUES (1, 1, 2.0, 0.3, ''), (2, 2, 3.0, 0.5, 'x'), (3, 1, 2.5, 0.3, '');
"""
)
"""The schema clog wrote before the realizations lost their rowid (clog 0.3, schema 3)."""


def test_a_schema_3_study_keeps_every_row_and_value_when_upgraded(tmp_path):
    """Schema 3 -> 4: every realization, with every value, comes back as before; a row's
    code_version equal to its point's fingerprint is stored as NULL, another is kept, and a row
    whose point is missing survives the copy."""
    folder = tmp_path / "s3"
    folder.mkdir()
    con = sqlite3.connect(folder / DB_NAME)
    con.executescript(SCHEMA_3)
    rows = []
    for pid, version in [(1, "fp-ca"), (2, "fp-dem"), (3, "0.1.0"), (99, "lost")]:
        for r in range(4):
            rows.append((pid, 7, r, r % 3, 10 * pid + r, 5 - r, r, 100 + r, None if r else 2.5,
                         1.25 * r, None, 0.01 * r, f'{{"k": {r}}}', version, 1e9 + r))  # fmt: skip
    con.executemany(f"INSERT INTO realizations VALUES ({', '.join('?' * 15)})", rows)
    con.commit()
    before = con.execute("SELECT * FROM realizations ORDER BY point_id, seed, r").fetchall()
    con.close()
    with Study.open(folder) as st:
        assert st.get_meta("schema_version") == SCHEMA_VERSION == 5
        assert st.result_names() == []  # the stages' results: none kept by the older clog
        raw = st._conn.execute("SELECT * FROM realizations ORDER BY point_id, seed, r").fetchall()
        df = st.realizations()
        assert st.done(1, 7) == {0, 1, 2, 3} and st.count() == 12
    kept = [row[:13] + (None if row[13] in ("fp-ca", "fp-dem") else row[13],) + row[14:]
            for row in before]  # fmt: skip
    assert raw == kept
    assert df.groupby("point_id")["code_version"].first().to_dict() == {
        1: "fp-ca",
        2: "fp-dem",
        3: "0.1.0",
    }
    assert df["n_out"].tolist() == [10 * p + r for p in (1, 2, 3) for r in range(4)]
    with Study.open(folder) as st:  # opening again changes nothing
        again = st._conn.execute("SELECT * FROM realizations ORDER BY point_id, seed, r")
        assert again.fetchall() == raw


def test_a_points_parameters_come_back_character_for_character(tmp_path):
    """A point is stored as its family's template and its (D, mu): points() gives back the
    canonical text the caller's parameters have (integers, NumPy scalars, braces in strings,
    nesting, floats of many digits), and each is its own point."""
    from clog.pipeline.store import params_json

    with Study.create(tmp_path / "s") as st:
        ids = st.point_ids("ca", AWKWARD)
        assert len(set(ids)) == len(AWKWARD)
        assert [st.point_id("ca", p) for p in AWKWARD] == ids
        assert st.point_ids("ca", AWKWARD[::-1]) == ids[::-1]  # registered: looked up
        pts = st.points("ca").set_index("point_id")
        assert [pts.loc[i, "params"] for i in ids] == [params_json(p) for p in AWKWARD]
        assert st.point_id("dem", AWKWARD[0]) not in ids  # another model, another point
        # the same grid through the grid path: the same ids, in the grid's order
        base = {"n_grains": 50, "p_geo": 0.1}
        D, mu = np.array([1.0, 1.0, 1.5, 1.5]), np.array([0.0, 0.5, 0.0, 0.5])
        grid = st.grid_point_ids("ca", base, D[:2], mu[:2])
        more = st.grid_point_ids("ca", base, D, mu)  # half known, half new
        assert more[:2] == grid and len(set(more)) == 4
        dicts = [base | {"D": d, "mu": m} for d, m in zip(D.tolist(), mu.tolist(), strict=True)]
        assert st.point_ids("ca", dicts) == more
        for bad, match in (({"D": float("nan"), "mu": 0.1}, "finite"),
                           ({"D": "2", "mu": 0.1}, "number")):  # fmt: skip
            with pytest.raises(ValueError, match=match):
                st.point_id("ca", bad)
        with pytest.raises(ValueError, match="-0.0"):
            st.grid_point_ids("ca", base, np.array([1.0]), np.array([-0.0]))
        assert st.max_point_id() == max(more)


def test_a_grids_block_of_points_is_registered_in_sql_with_the_ids_of_the_point_path(tmp_path):
    """grid_block_ids makes a block's rows in SQLite from the axes: the same points (ids,
    parameter texts) as the per-point path, in the grid's order (D outer), whether the block
    is all new, partly registered before (those keep their ids) or spans rows of the grid."""
    base = {"n_grains": 50, "p_geo": 0.1}
    D = np.array([1.0, 1.25, 2.0, 0.1 + 0.2])
    mu = np.array([0.0, 0.3, 1e-17])
    flat = np.arange(D.size * mu.size)
    Dp, mup = D[flat // mu.size], mu[flat % mu.size]
    with Study.create(tmp_path / "a") as a, Study.create(tmp_path / "b") as b:
        want = a.grid_point_ids("ca", base, Dp, mup)
        known = b.grid_point_ids("ca", base, Dp[4:6], mup[4:6])  # two points before the blocks
        blocks = [b.grid_block_ids("ca", base, D, mu, s, e) for s, e in ((0, 5), (5, 12))]
        got = np.concatenate(blocks)
        assert got.dtype == np.int64 and len(set(got.tolist())) == D.size * mu.size
        assert got[4:6].tolist() == known  # found again, not registered twice
        new = np.delete(got, [4, 5])
        assert np.array_equal(new, np.arange(3, 3 + new.size))  # the others in the grid's order
        texts_a = a.points("ca").set_index("point_id")["params"]
        texts_b = b.points("ca").set_index("point_id")["params"]
        assert [texts_b[i] for i in got] == [texts_a[i] for i in want]
        assert np.array_equal(b.grid_block_ids("ca", base, D, mu, 2, 9), got[2:9])  # looked up
        assert b.max_point_id() == D.size * mu.size and len(b.points()) == D.size * mu.size
        # a repeated value is one point, at each of its places
        rep = b.grid_block_ids("ca", base, np.array([7.0, 7.0]), np.array([0.5]), 0, 2)
        assert rep[0] == rep[1] and b.max_point_id() == D.size * mu.size + 1
        assert b.grid_block_ids("ca", base, D, mu, 3, 3).size == 0
        with pytest.raises(ValueError, match="-0.0"):
            b.grid_block_ids("ca", base, np.array([1.0]), np.array([-0.0]), 0, 1)
        with pytest.raises(ValueError, match="finite"):
            b.grid_block_ids("ca", base, np.array([np.nan]), np.array([0.0]), 0, 1)
        with pytest.raises(ValueError, match="outside"):
            b.grid_block_ids("ca", base, D, mu, 0, 13)
        assert b.max_point_id() == D.size * mu.size + 1  # a refused block registers nothing


def test_a_schema_2_study_is_upgraded_to_families_keeping_ids_and_texts(tmp_path):
    from clog.pipeline.store import params_json

    folder = tmp_path / "old"
    fp = fingerprint("ca")
    texts = [params_json(p) for p in AWKWARD]
    rows = [(3 * i + 2, "ca", t, fp) for i, t in enumerate(texts)] + [
        (40, "dem", texts[0], "dem-old"),
        (41, "ca", texts[0], "ca-old"),  # the same parameters under older code: kept apart
    ]
    _schema_2_study(folder, rows)
    with Study.open(folder) as st:
        assert st.get_meta("schema_version") == SCHEMA_VERSION
        pts = st.points().set_index("point_id")
        assert sorted(pts.index) == sorted(r[0] for r in rows)
        for pid, model, text, f in rows:
            assert (pts.loc[pid, "model"], pts.loc[pid, "params"]) == (model, text)
            assert pts.loc[pid, "fingerprint"] == f and st.done(pid, 1) == {0, 1, 2}
        # this code's points are found again; the older code's are not pooled with them
        assert st.point_ids("ca", AWKWARD) == [r[0] for r in rows[: len(AWKWARD)]]
        assert st.other_fingerprints("ca", [AWKWARD[0]]) == {"ca-old": 3}
        sums = st.summaries("ca", seed=1).set_index("point_id")
        assert sums.loc[2, "runs"] == 3 and sums.loc[2, "s_n_out"] == 20 + 21 + 22
        assert st.count() == 3 * len(rows)
        new = st.point_id("ca", {"D": 9.0, "mu": 0.1})
        assert new == 42  # after the largest id
    with Study.open(folder) as st:  # opening again changes nothing
        assert st.count() == 3 * len(rows) and len(st.points()) == len(rows) + 1


def test_an_upgrade_that_would_merge_two_points_is_refused_and_changes_nothing(tmp_path):
    folder = tmp_path / "old"
    fp = fingerprint("ca")
    # two texts of the same numbers (never written by clog: its text is canonical)
    _schema_2_study(folder, [(1, "ca", '{"D": 2.0, "mu": 0.3}', fp),
                             (2, "ca", '{"D": 2.00, "mu": 0.3}', fp)])  # fmt: skip

    def dump():
        con = sqlite3.connect(folder / DB_NAME)
        try:
            return list(con.iterdump())
        finally:
            con.close()

    before = dump()
    with pytest.raises(ClogError, match="cannot keep"):
        Study.open(folder)
    assert dump() == before  # rolled back: schema 2, its tables and rows as they were
    assert any("('schema_version','2')" in line for line in before)
    # a point schema 3 cannot store at all (a D that is no number: never written by clog)
    bad = tmp_path / "bad"
    _schema_2_study(bad, [(1, "ca", '{"D": 2.0, "mu": 0.3}', fp)])
    con = sqlite3.connect(bad / DB_NAME)
    con.execute("""UPDATE points SET params = '{"D": "wide", "mu": 0.3}'""")
    con.commit()
    con.close()
    with pytest.raises(ClogError, match="point 1 has parameters schema 3 cannot store"):
        Study.open(bad)
    with pytest.raises(ClogError, match="point 1"):  # still schema 2, refused again
        Study.open(bad)
