"""CSV files of numeric tables, as pandas writes them, at a fraction of its cost.

``DataFrame.to_csv(float_format="%.6g")`` formats every float through Python objects of its
own: a 200,000-point screen's table (17 columns) takes it about 10 s. :func:`write_csv` writes
the same bytes in one of two ways:

* a small table (under :data:`KERNEL_ROWS` rows), row by row with one ``%`` format string;
* a large one, :data:`BLOCK_ROWS` rows at a time, from each column's *distinct* values in the
  block, formatted once with the same ``%`` format (told apart by their bits, so -0.0 keeps its
  sign); a compiled kernel lays the rows out from them. The fine screen's table (192,001 rows)
  takes 0.24-0.27 CPU s this way, against 0.9-1.1 s row by row, and 5 MiB of peak memory
  beyond the table's, against 55 MiB for the table in one block. The kernel's first call in a
  process that has loaded no other kernel costs about 0.4 s (Numba's start), hence the small
  tables' way.

A NaN is an empty field, as pandas writes it.
"""

from __future__ import annotations

import numpy as np

from clog._jit import jit

COMMA, NEWLINE = ord(","), ord("\n")
KERNEL_ROWS = 16384
"""Tables of at least this many rows are laid out by the compiled kernel..."""
BLOCK_ROWS = 32768
"""... this many rows at a time."""


def write_csv(path, table, float_format: str = "%.6g") -> None:
    """``table.to_csv(path, index=False, float_format=float_format)``, byte for byte, for
    tables of NumPy numeric columns with plain names (any other goes to pandas). ``table`` is a
    DataFrame or a mapping of column names to equal-length 1-D arrays (written without
    importing pandas, unless a column is not numeric)."""
    names, arrays = _columns(table)
    plain = all(isinstance(a, np.ndarray) and a.dtype.kind in "fiu" for a in arrays)
    awkward = any(any(ch in n for ch in ',"\n\r') for n in names)
    if not names or not plain or awkward:
        if not hasattr(table, "to_csv"):
            import pandas as pd

            table = pd.DataFrame(dict(table))
        table.to_csv(path, index=False, float_format=float_format)
        return
    n = len(arrays[0])
    with open(path, "wb") as f:
        f.write((",".join(names) + "\n").encode())
        if n < KERNEL_ROWS:
            _write_rows(f, arrays, float_format)
            return
        for a in range(0, n, BLOCK_ROWS):  # the memory of a block, not of the table
            block = [arr[a : a + BLOCK_ROWS] for arr in arrays]
            f.write(memoryview(_laid_out(block, float_format)))


def _columns(table) -> tuple[list[str], list]:
    """The names and arrays of a DataFrame's or a mapping's columns (NumPy arrays where the
    column is a NumPy dtype; pandas's extension arrays are left as they are)."""
    if hasattr(table, "to_csv"):  # a DataFrame
        names = [str(c) for c in table.columns]
        arrays = [
            table[c].to_numpy() if isinstance(table[c].dtype, np.dtype) else table[c].array
            for c in table.columns
        ]
        return names, arrays
    names = [str(c) for c in table]
    arrays = [
        np.asarray(v) if isinstance(v, np.ndarray | list | tuple) else v for v in table.values()
    ]
    if len({len(a) for a in arrays}) > 1 or any(getattr(a, "ndim", 1) != 1 for a in arrays):
        raise ValueError("a table's columns must be 1-D and of one length")
    return names, arrays


def _write_rows(f, arrays: list[np.ndarray], float_format: str) -> None:
    """The rows, formatted row by row with one ``%`` string, 8192 rows at a time."""
    kinds = [(arr, arr.dtype.kind == "f") for arr in arrays]
    row = ",".join(float_format if is_float else "%d" for _, is_float in kinds) + "\n"
    floats = [arr for arr, is_float in kinds if is_float]
    for a in range(0, len(arrays[0]), 8192):
        values = [arr[a : a + 8192].tolist() for arr in arrays]
        text = "".join([row % r for r in zip(*values, strict=True)])
        if any(np.isnan(arr[a : a + 8192]).any() for arr in floats):
            # a NaN field is empty ('%g' gives 'nan'; no number starts with n, so a field that
            # starts with it is one)
            text = ("\n" + text).replace(",nan", ",").replace("\nnan", "\n")[1:]
        f.write(text.encode())


def _laid_out(arrays: list[np.ndarray], float_format: str) -> np.ndarray:
    """The rows, from each column's distinct values' texts, laid out by :func:`_rows`."""
    texts, codes = _distinct_texts(arrays, float_format)
    encoded = [t.encode() for t in texts]
    length = np.fromiter(map(len, encoded), np.int64, len(encoded))
    start = np.zeros(len(encoded), np.int64)
    np.cumsum(length[:-1], out=start[1:])
    blob = np.frombuffer(b"".join(encoded) or b"\0", np.uint8).copy()  # writable: one signature
    return _rows(codes, blob, start, length)


def _distinct_texts(arrays: list[np.ndarray], float_format: str) -> tuple[list[str], np.ndarray]:
    """The texts of every column's distinct values (one list, column after column) and
    ``codes[j, i]``: the index in it of row i's value in column j."""
    texts: list[str] = []
    codes = np.empty((len(arrays), len(arrays[0])), np.int64)
    for j, a in enumerate(arrays):
        is_float = a.dtype.kind == "f"
        distinct, code = np.unique(a.view(f"u{a.itemsize}") if is_float else a, return_inverse=True)
        if is_float:
            values = distinct.view(a.dtype).tolist()
            texts_j = ["" if v != v else float_format % v for v in values]
        else:
            texts_j = [str(v) for v in distinct.tolist()]  # as "%d" writes an integer
        codes[j] = code.reshape(-1) + len(texts)
        texts.extend(texts_j)
    return texts, codes


@jit
def _rows(codes, blob, start, length):
    """The CSV rows: row i is the texts ``codes[:, i]`` (bytes ``blob[start[k]:start[k] +
    length[k]]`` of text k) joined by commas, with a newline."""
    n_cols, n = codes.shape
    size = n * n_cols
    for i in range(n):
        for j in range(n_cols):
            size += length[codes[j, i]]
    out = np.empty(size, np.uint8)
    p = 0
    for i in range(n):
        for j in range(n_cols):
            k = codes[j, i]
            s = start[k]
            for q in range(length[k]):
                out[p + q] = blob[s + q]
            p += length[k]
            out[p] = COMMA if j < n_cols - 1 else NEWLINE
            p += 1
    return out
