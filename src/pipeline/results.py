"""The typed results of the pipeline's stages, and how the study store keeps them.

Each stage returns one frozen result, and the next stage, the report, ``clog export`` and the
command line read that object, never a re-parsed meta record or a table's attributes:

* :class:`ScreenResult`: a CA screen (``clog screen``: the raw CA; ``clog screen
  --calibration``: the calibrated CA), its point table and its transition rows;
* :class:`RefineResult`: the DEM refine, its points, its lines with their transition rows, its
  rounds and the D50 of every line round by round;
* :class:`CalibrationResult`: the CA fitted to the DEM and its cross-validation;
* :class:`AvalancheResult` and :class:`ConvergenceResult`.

The store writes a result whole and reads it back whole (:meth:`Study.put_result`,
:meth:`Study.result`): its scalar fields as one JSON record, each table as Parquet, in one
transaction, so a result is never half-written. A table is either a pandas DataFrame or a mapping
of column names to NumPy arrays (a screen's table, which is made and written without pandas);
each comes back as the kind it was.

A stored result carries :data:`VERSION`; one written by another layout of these classes is not
read (the stage is run again: every realization it needs is still in the store).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

VERSION = 2
"""The layout of the result classes; a stored result of another layout is not read back."""


# -- tables --------------------------------------------------------------------------------------
def _bits(mask: np.ndarray):
    import pyarrow as pa

    return pa.py_buffer(np.packbits(np.asarray(mask, bool), bitorder="little"))


def _arrow(v: np.ndarray):
    """An Arrow array of a NumPy column, made from its buffers: ``pa.array`` would import
    pandas to look for its types (a screen's result is written without pandas). Numbers (NaN
    as null), booleans, and object columns of text, booleans or numbers with None."""
    import pyarrow as pa

    v = np.asarray(v)
    n = len(v)
    if v.dtype.kind == "b":
        return pa.Array.from_buffers(pa.bool_(), n, [None, _bits(v)])
    if v.dtype.kind in "fiu":
        v = np.ascontiguousarray(v, dtype=v.dtype.newbyteorder("="))
        valid, nulls = None, 0
        if v.dtype.kind == "f":
            missing = np.isnan(v)
            nulls = int(missing.sum())
            valid = _bits(~missing) if nulls else None
        return pa.Array.from_buffers(pa.from_numpy_dtype(v.dtype), n, [valid, pa.py_buffer(v)],
                                     null_count=nulls)  # fmt: skip
    if v.dtype.kind == "U":
        v = v.astype(object)
    present = np.array([x is not None and not (isinstance(x, float) and x != x) for x in v],
                       dtype=bool)  # fmt: skip
    nulls = int((~present).sum())
    valid = _bits(present) if nulls else None
    kept = [x for x, p in zip(v, present, strict=True) if p]
    if kept and all(isinstance(x, bool | np.bool_) for x in kept):
        bits = np.array([bool(x) if p else False for x, p in zip(v, present, strict=True)])
        return pa.Array.from_buffers(pa.bool_(), n, [valid, _bits(bits)], null_count=nulls)
    if kept and all(isinstance(x, int | float | np.number) for x in kept):
        f = np.array([float(x) if p else np.nan for x, p in zip(v, present, strict=True)])
        return _arrow(f)
    data = [str(x).encode() if p else b"" for x, p in zip(v, present, strict=True)]
    offsets = np.zeros(n + 1, dtype=np.int32)
    offsets[1:] = np.cumsum([len(d) for d in data])
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(b"".join(data)),
                                       valid, null_count=nulls)  # fmt: skip


def _numpy(col) -> np.ndarray:
    """A NumPy column of an Arrow column, read from its buffers (``to_numpy`` imports pandas):
    numbers (null as NaN, or an object column where the integers have nulls), booleans, text
    (null as None)."""
    import pyarrow as pa

    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    n, off, typ = len(arr), arr.offset, arr.type
    bufs = arr.buffers()
    valid = np.ones(n, bool)
    if bufs[0] is not None:
        bits = np.unpackbits(np.frombuffer(bufs[0], np.uint8), bitorder="little")
        valid = bits[off : off + n].astype(bool)
    if pa.types.is_boolean(typ):
        bits = np.unpackbits(np.frombuffer(bufs[1], np.uint8), bitorder="little")
        out = bits[off : off + n].astype(bool)
        if valid.all():
            return out
        return np.array([bool(x) if ok else None for x, ok in zip(out, valid, strict=True)],
                        dtype=object)  # fmt: skip
    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        width = np.int64 if pa.types.is_large_string(typ) else np.int32
        offsets = np.frombuffer(bufs[1], width)[off : off + n + 1]
        data = bytes(bufs[2]) if bufs[2] is not None else b""
        return np.array([data[offsets[i] : offsets[i + 1]].decode() if valid[i] else None
                         for i in range(n)], dtype=object)  # fmt: skip
    if pa.types.is_null(typ):
        return np.full(n, None, dtype=object)
    dtype = np.dtype(typ.to_pandas_dtype())
    out = np.frombuffer(bufs[1], dtype)[off : off + n].copy()
    if not valid.all():
        if out.dtype.kind == "f":
            out[~valid] = np.nan
        else:
            out = out.astype(float)
            out[~valid] = np.nan
    return out


def encode_table(table) -> bytes:
    """A DataFrame or a mapping of equal-length columns as Parquet bytes."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if hasattr(table, "to_parquet"):  # a DataFrame
        t = pa.Table.from_pandas(table, preserve_index=False)
    else:
        t = pa.table({str(k): _arrow(v) for k, v in table.items()})
    buf = io.BytesIO()
    pq.write_table(t, buf)
    return buf.getvalue()


def decode_table(data: bytes, kind: str):
    """The table of :func:`encode_table`: ``kind`` "frame" (a DataFrame) or "columns" (a dict
    of NumPy arrays, read without pandas)."""
    import pyarrow.parquet as pq

    if kind == "frame":
        return pq.read_table(io.BytesIO(data)).to_pandas()
    t = pq.ParquetFile(io.BytesIO(data)).read(use_pandas_metadata=False)
    return {name: _numpy(t.column(name)) for name in t.column_names}


# -- records ---------------------------------------------------------------------------------------
def _jsonable(v):
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return {"__float__": repr(v)}
    return v


def _unjson(v):
    if isinstance(v, dict):
        if set(v) == {"__float__"}:
            return float(v["__float__"])
        return {k: _unjson(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_unjson(x) for x in v]
    return v


def _resolve(c):
    """A class, or "module:Class" imported (a nested class of a module that imports this one)."""
    if isinstance(c, str):
        import importlib

        module, name = c.split(":")
        return getattr(importlib.import_module(module), name)
    return c


def rebuild(cls, data: dict):
    """A frozen dataclass ``cls`` from its JSON record: lists become tuples where the field is
    a tuple, and nested dataclasses named in ``cls.NESTED`` are rebuilt in turn."""
    nested = {k: _resolve(c) for k, c in getattr(cls, "NESTED", {}).items()}
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        v = data[f.name]
        if f.name in nested and v is not None:
            sub = nested[f.name]
            v = tuple(rebuild(sub, x) for x in v) if isinstance(v, list) else rebuild(sub, v)
        elif isinstance(v, list) and str(f.type).startswith("tuple"):
            v = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        kw[f.name] = v
    return cls(**kw)


class Stored:
    """A result the store keeps: ``KIND`` names its class in the store; ``TABLES`` maps each
    table field to "frame" (DataFrame) or "columns" (dict of arrays); ``NESTED`` maps fields
    holding frozen dataclasses to their class."""

    KIND: ClassVar[str] = ""
    TABLES: ClassVar[dict[str, str]] = {}
    NESTED: ClassVar[dict[str, type | str]] = {}

    def parts(self) -> tuple[str, dict[str, bytes]]:
        """The JSON record of the scalar fields and the Parquet bytes of each table (None
        tables are left out)."""
        record, tables = {}, {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in self.TABLES:
                if v is not None:
                    tables[f.name] = encode_table(v)
                continue
            record[f.name] = _jsonable(v)
        text = json.dumps({"kind": self.KIND, "version": VERSION, "fields": record})
        return text, tables

    @classmethod
    def from_parts(cls, record: dict, tables: dict[str, bytes]):
        data = _unjson(record["fields"])
        for name, kind in cls.TABLES.items():
            data[name] = decode_table(tables[name], kind) if name in tables else None
        obj = rebuild(cls, {k: v for k, v in data.items() if k not in cls.TABLES})
        extra = {k: data[k] for k in cls.TABLES}
        return dataclasses.replace(obj, **extra) if extra else obj


def read_record(text: str) -> dict | None:
    """The record of a stored result, or None when it is of another layout."""
    try:
        rec = json.loads(text)
    except json.JSONDecodeError:
        return None
    if not isinstance(rec, dict) or rec.get("version") != VERSION:
        return None
    return rec


# -- the results -----------------------------------------------------------------------------------
def _frame(columns) -> pd.DataFrame:
    import pandas as pd

    return columns if hasattr(columns, "to_parquet") else pd.DataFrame(dict(columns))


@dataclasses.dataclass(frozen=True)
class ScreenResult(Stored):
    """A CA screen. ``kind``: "screen" (the raw CA) or "screen_calibrated" (the calibrated CA
    of ``calibration_id``'s calibration). ``table``: one row per grid point (the columns of
    ``screen.csv`` with ``point_id`` first), as arrays; ``transition``: its rows of
    ``transition.csv`` (:mod:`clog.pipeline.transition`), one per friction; ``other`` counts
    stored realizations of these points made by other CA code (kept apart, not pooled)."""

    KIND: ClassVar[str] = "screen"
    TABLES: ClassVar[dict[str, str]] = {"table": "columns", "transition": "columns"}
    NESTED: ClassVar[dict[str, type | str]] = {"spec": "clog.pipeline.screen:ScreenSpec"}

    kind: str
    spec: Any
    fingerprint: str
    table: dict | None = None
    transition: dict | None = None
    other: dict = dataclasses.field(default_factory=dict)
    calibration_id: str = ""
    d50_note: str = ""

    def frame(self) -> pd.DataFrame:
        """The point table as a DataFrame: ``point_id``, then the columns of screen.csv."""
        return _frame(self.table)

    def transition_frame(self) -> pd.DataFrame:
        return _frame(self.transition)

    @property
    def cpu_s(self) -> float:
        return float(np.sum(self.table["cpu_s"])) if self.table is not None else 0.0

    def __len__(self) -> int:
        return 0 if self.table is None else len(self.table["D"])


@dataclasses.dataclass(frozen=True)
class RefineResult(Stored):
    """The DEM refine of a study.

    ``points``: one row per DEM point (``refine.csv``: variant, role, mu, D, point_id, the
    runs it was asked for and its statistics); ``lines``: one row per (variant, friction) with
    its prior (the CA's D50 there and which CA gave it); ``transition``: the lines' rows of
    ``transition.csv``; ``history``: every line's D50 estimate after each round (round, runs,
    CPU s so far, D50 and its interval); ``curves``: each line's P_jam(D) from its logistic
    posterior on all its runs (median and 95 % band on a grid of widths, the slice widths among
    them). ``stopped_by``: "budget", "deadline" or "" (every line met its target or the design
    had nothing left to run)."""

    KIND: ClassVar[str] = "refine"
    TABLES: ClassVar[dict[str, str]] = {
        "points": "frame", "lines": "frame", "transition": "frame", "history": "frame",
        "curves": "frame",
    }  # fmt: skip

    config: dict
    silo: dict
    dem: dict
    variants: tuple
    fingerprint: str
    seed: int
    rounds: int
    stopped_by: str = ""
    points: Any = None
    lines: Any = None
    transition: Any = None
    history: Any = None
    curves: Any = None

    @property
    def budget_hit(self) -> bool:
        return bool(self.stopped_by)


@dataclasses.dataclass(frozen=True)
class CalibrationFit:
    """Fitted CA parameters (:mod:`clog.pipeline.calibrate`): ``values`` (every calibratable
    field), ``free`` (the fitted ones), ``low``/``high`` (their 95 % intervals; NaN where the
    data do not pin a parameter down), the negative log-likelihood at the start and at the
    optimum, the data (points, realizations, frictions), the CA emulator's runs and seed, the
    likelihood evaluations, their CPU seconds, whether the optimiser converged (False: it
    stopped at its evaluation limit), and ``unpinned``: the free parameters the data do not pin
    down where the information matrix is not positive definite (every interval is NaN then)."""

    values: dict
    free: tuple
    low: dict
    high: dict
    nll: float
    nll_start: float
    n_points: int
    n_realizations: int
    frictions: tuple
    runs: int
    seed: int
    evaluations: int
    cpu_s: float
    converged: bool = True
    max_evaluations: int = 0
    unpinned: tuple = ()

    def ca(self) -> dict:
        """The CAParams fields of the calibrated CA."""
        return {k: float(v) for k, v in self.values.items()}

    def table(self) -> pd.DataFrame:
        """``calibration.csv``: parameter, value, low, high, free, converged."""
        import pandas as pd

        rows = [
            (k, float(v), self.low.get(k, math.nan), self.high.get(k, math.nan), k in self.free,
             self.converged)
            for k, v in self.values.items()
        ]  # fmt: skip
        cols = ["parameter", "value", "low", "high", "free", "converged"]
        return pd.DataFrame(rows, columns=cols)


@dataclasses.dataclass(frozen=True)
class CalibrationResult(Stored):
    """A study's calibration: the fit, the CA it started from (``base``: the CAParams fields it
    does not fit; ``screened``: the raw screen's values of those it fits), the DEM counts it was
    fitted to (``dem_counts``: mu, D, k jammed of n), its settings, the leave-one-friction-out
    table (``cv``) with its per-point predictions (``cv_points``), and how its transition
    follows the span limit (``span``: :func:`clog.pipeline.crossval.span_table`).
    ``ca_fingerprint`` and ``dem_fingerprint`` name the code it was fitted for; ``id`` names
    this calibration (a calibrated screen records the id it ran)."""

    KIND: ClassVar[str] = "calibration"
    TABLES: ClassVar[dict[str, str]] = {
        "dem_counts": "frame", "cv": "frame", "cv_points": "frame", "span": "frame",
    }  # fmt: skip
    NESTED: ClassVar[dict[str, type | str]] = {"fit": CalibrationFit}

    fit: CalibrationFit
    base: dict
    screened: dict
    ca_fingerprint: str
    dem_fingerprint: str
    id: str
    cross_validated: bool = False
    d50_runs: int = 0
    dem_counts: Any = None
    cv: Any = None
    cv_points: Any = None
    span: Any = None

    def ca(self) -> dict:
        """The CAParams fields of the calibrated CA (its base and its fitted values)."""
        return {**self.base, **self.fit.ca()}


@dataclasses.dataclass(frozen=True)
class AvalancheResult(Stored):
    """A recirculating-silo sweep (``clog avalanche``): its settings (``spec``: the
    AvalancheSpec's fields), every avalanche (``avalanches.csv``) and the per-point summary
    (``avalanche_summary.csv``)."""

    KIND: ClassVar[str] = "avalanche"
    TABLES: ClassVar[dict[str, str]] = {"avalanches": "frame", "summary": "frame"}

    spec: dict
    fingerprint: str
    avalanches: Any = None
    summary: Any = None


@dataclasses.dataclass(frozen=True)
class ConvergenceResult(Stored):
    """A DEM work-precision ladder (``clog convergence``) at one (D, mu): its settings, the
    table of rungs (``convergence.csv``) and the scheme's order check."""

    KIND: ClassVar[str] = "convergence"
    TABLES: ClassVar[dict[str, str]] = {"table": "frame"}

    D: float
    mu: float
    runs: int
    seed: int
    fingerprint: str
    order: dict = dataclasses.field(default_factory=dict)
    table: Any = None


CLASSES = {c.KIND: c for c in (ScreenResult, RefineResult, CalibrationResult, AvalancheResult,
                               ConvergenceResult)}  # fmt: skip
"""The stored result classes by kind."""
