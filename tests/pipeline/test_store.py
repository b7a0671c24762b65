import sqlite3

import numpy as np
import pytest

from clog.outcomes import FLOWED, JAMMED
from pipeline.errors import ClogError
from pipeline.store import DB_NAME, SCHEMA_VERSION, Study, params_hash, write_atomic


def _chunk(n, base=0):
    return {
        "outcome": np.array([JAMMED if i % 2 else FLOWED for i in range(n)]),
        "n_out": np.arange(base, base + n),
        "remaining": np.full(n, 3),
        "arch_size": np.full(n, 4),
        "t_jam": np.full(n, np.nan),
        "flow_rate": np.full(n, 1.5),
        "n_steps": np.full(n, 100),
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
    assert df["t_jam"].isna().all()  # NaN stored as NULL
    assert (df["D"] == 2.0).all() and (df["mu"] == 0.3).all()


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
    from pipeline.stats import from_sums, point_table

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
        fast = from_sums(st.summaries("ca", seed=1, r_max=30))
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
