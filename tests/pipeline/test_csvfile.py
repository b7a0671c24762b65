"""The CSV writer (clog.pipeline.csvfile) against pandas, byte for byte."""

import numpy as np
import pytest

from clog.pipeline import csvfile


@pytest.mark.parametrize(
    ("kernel_rows", "block_rows"),
    [(0, 10**9), (0, 7000), (10**9, 10**9)],
    ids=["kernel", "kernel in blocks", "row by row"],
)
def test_write_csv_writes_what_pandas_writes_byte_for_byte(
    tmp_path, monkeypatch, kernel_rows, block_rows
):
    """The CSV writer, all ways, against ``DataFrame.to_csv``: NaN (an empty field,
    also in the first and last columns), infinities, -0, tiny and huge floats, integers,
    unsigned, more rows than one slice of 8192, blocks with a shorter last one, and tables of
    no rows and of one; each given as a DataFrame and as a mapping of NumPy columns."""
    import pandas as pd

    monkeypatch.setattr(csvfile, "KERNEL_ROWS", kernel_rows)
    monkeypatch.setattr(csvfile, "BLOCK_ROWS", block_rows)

    rng = np.random.default_rng(5)
    n = 20_000
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-300, 1e300, 123456.5, 1e-5, 0.1])
    table = pd.DataFrame(
        {
            "D": np.where(rng.random(n) < 0.05, np.nan, rng.random(n) * 20),
            "mu": rng.choice(special, n),
            "runs": rng.integers(-5, 10**12, n),
            "n": rng.integers(0, 2**63, n, dtype=np.uint64),
            "p": rng.random(n) ** 9,
            "last": np.where(rng.random(n) < 0.3, np.nan, rng.normal(size=n) * 1e7),
        }
    )
    for t in (table, table.iloc[:0], table.iloc[:1]):
        csvfile.write_csv(tmp_path / "ours.csv", t)
        t.to_csv(tmp_path / "pandas.csv", index=False, float_format="%.6g")
        assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()
        csvfile.write_csv(tmp_path / "columns.csv", {c: t[c].to_numpy() for c in t.columns})
        assert (tmp_path / "columns.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()


def test_write_csv_leaves_other_tables_to_pandas(tmp_path):
    """A text column, a nullable integer, or a name that needs quoting is written by pandas
    itself."""
    import pandas as pd

    for t in (
        pd.DataFrame({"D": [1.5, np.nan], "label": ["a", "b,c"]}),
        pd.DataFrame({"n": pd.array([1, None], dtype="Int64"), "D": [1.5, 2.0]}),
        pd.DataFrame({"a,b": [1.0, 2.0]}),
    ):
        csvfile.write_csv(tmp_path / "ours.csv", t)
        t.to_csv(tmp_path / "pandas.csv", index=False, float_format="%.6g")
        assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()
    # a mapping with a text column: pandas too, the same bytes as the DataFrame's
    t = pd.DataFrame({"D": [1.5, np.nan], "label": ["a", "b,c"]})
    csvfile.write_csv(
        tmp_path / "ours.csv", {"D": t["D"].to_numpy(), "label": t["label"].to_numpy()}
    )
    t.to_csv(tmp_path / "pandas.csv", index=False, float_format="%.6g")
    assert (tmp_path / "ours.csv").read_bytes() == (tmp_path / "pandas.csv").read_bytes()
    with pytest.raises(ValueError, match="one length"):
        csvfile.write_csv(tmp_path / "bad.csv", {"D": np.zeros(2), "mu": np.zeros(3)})
