"""The study store: one folder, one SQLite database (WAL mode) recording every realization.

A study folder holds ``study.sqlite`` and the figures and tables derived from it. Each realization
of either model is one row keyed by (point, seed, realization index); rows are inserted as their
chunk finishes, with ``INSERT OR IGNORE`` inside a short transaction, so

* rerunning a command continues where it stopped and never stores a realization twice;
* a killed process loses at most the realizations in flight;
* two processes may write the same study at once (SQLite's locking, ``busy_timeout``).

A point is (model, full parameters, physics fingerprint), so realizations of different
parameters or of different code versions are never pooled (:mod:`clog.pipeline.identity`). It is
stored in two parts (schema 3): its *family*, the model, the fingerprint and the canonical text
of every parameter but D and mu (one row for a whole screen's grid), and its (D, mu), one small
row per point, unique within the family. The ``points`` view joins them; :meth:`Study.points`
gives each point's full parameter text back, character for character. A realization is made by
the code that registered its point, so its row's ``code_version`` is NULL, read as the point's
fingerprint; only rows of schema-1 studies name another (the clog version that made them).
Realizations are a ``WITHOUT ROWID`` table (schema 4): one B-tree keyed by (point, seed, r),
not a row table beside an index of its key.

Only the client process writes the store; workers return plain arrays.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import itertools
import json
import math
import os
import sqlite3
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from clog import __version__
from clog.fingerprint import fingerprint
from clog.outcomes import RESULT_COLUMNS
from clog.pipeline.errors import ClogError

if TYPE_CHECKING:  # pandas loads off the start-up path (clog.pipeline.screen)
    import pandas as pd

DB_NAME = "study.sqlite"
SCHEMA_VERSION = 5
_HEADER = b"SQLite format 3\x00"
CACHE_KIB = 2048
"""SQLite's page cache per connection, KiB (its default, 2 MiB): a cap, not a reservation.
Schema 2 keyed points by a hash, whose index a screen filled in random order, and needed 16 MiB
(with 2 MiB each insert read pages back). Since schema 3 a screen appends: its points' ids and
(D, mu) keys and its realizations' keys all grow, so an insert touches the right-hand edge of
each B-tree. The fine screen (192,001 points) inserts as fast with 2 MiB as with 16 and peaks
16 MiB lower; the SQL sums and the done look-ups of its study take the same time."""

_FAMILIES = """
CREATE TABLE IF NOT EXISTS families (
    family_id INTEGER PRIMARY KEY,
    model TEXT NOT NULL,
    fingerprint TEXT NOT NULL,
    template TEXT NOT NULL,
    family_hash TEXT NOT NULL UNIQUE
);
CREATE TABLE IF NOT EXISTS point_rows (
    point_id INTEGER PRIMARY KEY,
    family_id INTEGER NOT NULL REFERENCES families(family_id),
    D REAL NOT NULL,
    mu REAL NOT NULL,
    variant TEXT NOT NULL DEFAULT '',
    UNIQUE (family_id, D, mu)
)
"""
"""A point's two parts (schema 3). ``template`` is the canonical parameter text
(:func:`params_json`) with D and mu left as ``str.format`` fields (:func:`_split`);
``family_hash`` is the SHA-256 of (model, fingerprint, template)."""

_POINTS_VIEW = """
CREATE VIEW IF NOT EXISTS points AS
    SELECT p.point_id, f.model, p.D, p.mu, p.variant, f.fingerprint, p.family_id
    FROM point_rows p JOIN families f USING (family_id)
"""
"""The points as one table for readers: model, D, mu, variant, fingerprint by point_id."""

_REALIZATIONS = """
CREATE TABLE IF NOT EXISTS {name} (
    point_id INTEGER NOT NULL REFERENCES point_rows(point_id),
    seed INTEGER NOT NULL,
    r INTEGER NOT NULL,
    outcome INTEGER NOT NULL,
    n_out INTEGER NOT NULL,
    remaining INTEGER NOT NULL,
    arch_size INTEGER NOT NULL,
    n_steps INTEGER,
    t_jam_steps REAL,
    t_jam_tau REAL,
    flow_rate_per_tau REAL,
    cpu_s REAL NOT NULL,
    extra TEXT NOT NULL DEFAULT '{{}}',
    code_version TEXT,
    created REAL NOT NULL,
    PRIMARY KEY (point_id, seed, r)
) WITHOUT ROWID
"""
"""The realizations table (schema 4). ``code_version``: NULL for the point's own fingerprint
(every row clog writes)."""

_RESULTS = """
CREATE TABLE IF NOT EXISTS results (
    name TEXT PRIMARY KEY,
    record TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS result_tables (
    name TEXT NOT NULL REFERENCES results(name),
    part TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (name, part)
) WITHOUT ROWID
"""
"""The stages' typed results (schema 5, :mod:`clog.pipeline.results`): one row per result
(its JSON record), one per table of it (Parquet bytes)."""

_SCHEMA = (
    """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"""
    + _FAMILIES
    + ";"
    + _POINTS_VIEW
    + ";"
    + _REALIZATIONS.format(name="realizations")
    + ";"
    + _RESULTS
)

COLUMNS = RESULT_COLUMNS
"""The result columns of a realization row (:data:`clog.outcomes.RESULT_SCHEMA`)."""
_REALIZATION_COLUMNS = ("point_id", "seed", "r", *COLUMNS, "extra", "code_version", "created")

LEGACY_FINGERPRINT = "0.1.0 (schema 1, no fingerprint)"
"""The fingerprint given to points of a schema-1 study when it is upgraded."""

_MIGRATE_1_2 = f"""
ALTER TABLE points ADD COLUMN fingerprint TEXT NOT NULL DEFAULT '{LEGACY_FINGERPRINT}';
ALTER TABLE realizations RENAME COLUMN flow_rate TO flow_rate_per_tau;
ALTER TABLE realizations RENAME COLUMN t_jam TO t_jam_tau;
ALTER TABLE realizations ADD COLUMN t_jam_steps REAL;
UPDATE realizations SET t_jam_tau = NULL
    WHERE point_id IN (SELECT point_id FROM points WHERE model = 'ca');
UPDATE meta SET value = '2' WHERE key = 'schema_version'
"""
"""Schema 1 -> 2, in one transaction: result columns with units; points get a fingerprint. The
CA's schema-1 t_jam (the step its jam was declared) is the row's n_steps already, so it goes."""


def _upgrade(conn: sqlite3.Connection, db: Path) -> None:
    """Bring an older study to this schema, in one transaction (all steps or none)."""
    with _transaction(conn):
        now = _existing_schema(conn, db)  # another process may have upgraded it meanwhile
        if now == 1:
            for stmt in _MIGRATE_1_2.split(";"):
                if stmt.strip():
                    conn.execute(stmt)
            now = 2
        if now == 2:
            _migrate_2_3(conn, db)
            now = 3
        if now == 3:
            _migrate_3_4(conn)
            now = 4
        if now == 4:
            _migrate_4_5(conn)


def _migrate_2_3(conn: sqlite3.Connection, db: Path) -> None:
    """Schema 2 -> 3, inside the caller's transaction: each point's row (its full parameter
    text and hash) becomes its family's and its (D, mu) row, under the same point id; the
    realizations are not touched. Points that schema 3 cannot tell apart (the same numbers
    once written 2, once 2.0: never by clog) are refused with the database left as it was."""
    for stmt in _FAMILIES.split(";"):
        if stmt.strip():
            conn.execute(stmt)
    families: dict[tuple[str, str, str], int] = {}
    rows = []
    old = conn.execute(
        "SELECT point_id, model, params, variant, fingerprint FROM points ORDER BY point_id"
    )
    for pid, model, params, variant, fp in old.fetchall():
        try:
            template, D, mu = _split(json.loads(params))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:  # never written by clog
            raise ClogError(
                f"{db}: point {pid} has parameters schema 3 cannot store ({exc}); the study was"
                " left as it was"
            ) from None
        key = (model, fp, template)
        if key not in families:
            families[key] = _family_id(conn, model, fp, template)
        rows.append((pid, families[key], D, mu, variant))
    try:
        conn.executemany(
            "INSERT INTO point_rows (point_id, family_id, D, mu, variant) VALUES (?, ?, ?, ?, ?)",
            rows,
        )
    except sqlite3.IntegrityError:
        raise ClogError(
            f"{db}: two points differ only in how D or mu was written; schema 3 cannot keep"
            " them apart, and the study was left as it was"
        ) from None
    conn.execute("DROP TABLE points")
    conn.execute(_POINTS_VIEW)
    conn.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")


def _migrate_3_4(conn: sqlite3.Connection) -> None:
    """Schema 3 -> 4, inside the caller's transaction: the realizations are copied, row for
    row, into a ``WITHOUT ROWID`` table, each ``code_version`` equal to its point's fingerprint
    as NULL (a row whose point is missing keeps its own)."""
    conn.execute(_REALIZATIONS.format(name="realizations_4"))
    cols = ", ".join(_REALIZATION_COLUMNS)
    conn.execute(
        f"INSERT INTO realizations_4 ({cols}) SELECT "
        + ", ".join(
            "NULLIF(r.code_version, f.fingerprint)" if c == "code_version" else f"r.{c}"
            for c in _REALIZATION_COLUMNS
        )
        + " FROM realizations r LEFT JOIN point_rows p USING (point_id)"
        " LEFT JOIN families f USING (family_id)"
    )
    conn.execute("DROP TABLE realizations")
    conn.execute("ALTER TABLE realizations_4 RENAME TO realizations")
    conn.execute("UPDATE meta SET value = '4' WHERE key = 'schema_version'")


def _migrate_4_5(conn: sqlite3.Connection) -> None:
    """Schema 4 -> 5, inside the caller's transaction: the tables of the stages' typed results
    (empty: results an older clog kept in its meta records are not read; rerunning a stage
    rebuilds its result from the stored realizations)."""
    for stmt in _RESULTS.split(";"):
        if stmt.strip():
            conn.execute(stmt)
    conn.execute("UPDATE meta SET value = '5' WHERE key = 'schema_version'")


def params_hash(model: str, params: Mapping, fp: str | None = None) -> str:
    """SHA-256 of the model name, its canonical (sorted-key JSON) parameters and the physics
    fingerprint of the code (default: this code's, :func:`clog.fingerprint.fingerprint`): a
    point's identity as one text (the store keys points by family and (D, mu) instead)."""
    fp = fingerprint(model) if fp is None else fp
    text = f"{_hash_head(fp, model)}{params_json(params)}}}"
    return hashlib.sha256(text.encode()).hexdigest()


def params_json(params: Mapping) -> str:
    """The canonical text of a point's parameters (sorted-key JSON), as the store keeps it."""
    return json.dumps(_jsonable(params), sort_keys=True)


@functools.cache
def _hash_head(fp: str, model: str) -> str:
    # the text json.dumps({"model", "params", "fingerprint"}, sort_keys=True) begins with
    return f'{{"fingerprint": {json.dumps(fp)}, "model": {json.dumps(model)}, "params": '


_SLOTS = {"D": ("{0}", "{2}"), "mu": ("{1}", "{3}")}
"""The ``str.format`` fields of a template for D and mu: as floats (``repr``), as integers."""


def _split(params: Mapping) -> tuple[str, float, float]:
    """A point's family template and its D and mu.

    The template is :func:`params_json` of ``params`` with D and mu replaced by format fields,
    so that ``_text(template, D, mu) == params_json(params)``: an integer D (or mu) has a field
    of its own, so 2 and 2.0 stay different points, as their different seeding keys need. A
    negative zero is written into the template itself, with 0.0 as its key (the (D, mu) key
    compares numbers, and -0.0 == 0.0): -0.0 and 0.0 are two families, so two points, as their
    texts and random streams are two. D and mu must be finite numbers.
    """
    d = dict(params)
    values, fields = [], {}
    for name in ("D", "mu"):
        v = d[name]
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            raise ValueError(f"{name} must be a number, got {v!r}")
        x = float(v)
        if not math.isfinite(x):
            raise ValueError(f"{name} must be finite, got {v!r}")
        if x == 0.0 and math.copysign(1.0, x) < 0:
            fields[name], x = "-0.0", 0.0
        else:
            fields[name] = _SLOTS[name][isinstance(v, int | np.integer)]
        values.append(x)
        d[name] = f"\0{name}\0"
    template = params_json(d).replace("{", "{{").replace("}", "}}")
    for name in ("D", "mu"):
        template = template.replace(f'"\\u0000{name}\\u0000"', fields[name])
    return template, values[0], values[1]


def _grid_template(base: Mapping) -> str:
    """The family template of a grid's points: ``base`` with float D and mu fields."""
    return _split({**base, "D": 0.0, "mu": 0.0})[0]


def _text(template: str, D: float, mu: float) -> str:
    """A point's :func:`params_json` text from its family's template and its D and mu."""
    return template.format(repr(D), repr(mu), str(int(D)), str(int(mu)))


def _family_hash(model: str, fp: str, template: str) -> str:
    return hashlib.sha256(json.dumps([model, fp, template]).encode()).hexdigest()


def _family_id(conn: sqlite3.Connection, model: str, fp: str, template: str) -> int:
    """The id of the family (model, fingerprint, template), registered on first use (inside
    the caller's write transaction)."""
    h = _family_hash(model, fp, template)
    conn.execute(
        "INSERT OR IGNORE INTO families (model, fingerprint, template, family_hash)"
        " VALUES (?, ?, ?, ?)",
        (model, fp, template, h),
    )
    return int(
        conn.execute("SELECT family_id FROM families WHERE family_hash = ?", (h,)).fetchone()[0]
    )


def _check_axis(name: str, values: np.ndarray) -> None:
    """A grid's D or mu values: finite, and no negative zero (a grid's points share one
    template, whose fields are floats' repr, and -0.0 would take 0.0's key)."""
    if np.any((values == 0.0) & np.signbit(values)):
        raise ValueError(f"{name} holds -0.0; give 0.0")
    if not np.isfinite(values).all():
        raise ValueError(f"{name} must be finite")


_SCALARS = (str, int, float, bool, type(None))


def _jsonable(v):
    if isinstance(v, dict) and all(type(x) in _SCALARS for x in v.values()):
        return v  # the common case (a flat parameter dict): nothing to convert
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def is_study(path: Path) -> bool:
    return (Path(path) / DB_NAME).is_file()


def no_screen(study: Study) -> ClogError:
    """The error of a study read as a screen that has none: one line, naming what it is when it
    holds the recirculating runs of ``clog avalanche``."""
    where = repr(str(study.path))
    if study.get_meta("avalanche"):
        return ClogError(
            f"study {where} is an avalanche study (clog avalanche), not a screen: its tables are"
            " avalanches.csv and avalanche_summary.csv, and clog report draws them"
        )
    return ClogError(f"study {where} has no CA screen; run clog screen first")


def is_being_created(path: Path) -> bool:
    """Whether the study database at ``path`` is one another process has just begun to create:
    an empty file, or an SQLite database without tables yet (its schema not yet committed)."""
    db = Path(path) / DB_NAME
    try:
        with open(db, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return False
    if head == b"":
        return True
    if head != _HEADER:
        return False
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=60.0)
        try:
            n = conn.execute("SELECT COUNT(*) FROM sqlite_master WHERE type = 'table'").fetchone()
        finally:
            conn.close()
    except sqlite3.Error:
        return False
    return n[0] == 0


class Study:
    """A study folder. Open with :meth:`open` (must exist) or :meth:`create` (new or existing)."""

    def __init__(self, path: Path, conn: sqlite3.Connection):
        self.path = Path(path)
        self._conn = conn
        self._fp: dict[int, str] = {}

    # -- opening ---------------------------------------------------------------------------
    @classmethod
    def create(cls, path) -> Study:
        """Open the study at ``path``, creating it if the folder is absent or empty.

        An existing folder that holds files but no study is refused, so that nothing of the
        user's is overwritten.
        """
        path = Path(path)
        cls.check_target(path)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ClogError(f"cannot create study folder {str(path)!r}: {exc.strerror}") from None
        if not os.access(path, os.W_OK):
            raise ClogError(f"study folder {str(path)!r} is not writable")
        return cls._connect(path, create=True)

    @staticmethod
    def check_target(path) -> None:
        """Refuse (ClogError) a path that is a file, or a folder of files that is no study."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise ClogError(f"output {str(path)!r} exists and is not a folder")
        if path.is_dir() and not is_study(path) and any(path.iterdir()):
            raise ClogError(f"output {str(path)!r} exists and is not a clog study (no {DB_NAME})")

    @classmethod
    def open(cls, path) -> Study:
        """Open an existing study; a missing one is a clear error."""
        path = Path(path)
        if not is_study(path):
            raise ClogError(f"no clog study at {str(path)!r} (expected {DB_NAME} inside)")
        return cls._connect(path, create=False)

    @classmethod
    def _connect(cls, path: Path, create: bool) -> Study:
        db = path / DB_NAME
        if db.exists():
            _check_header(db)
        try:
            conn = sqlite3.connect(db, timeout=60.0, isolation_level=None)
            conn.execute("PRAGMA busy_timeout = 60000")
            existing = _existing_schema(conn, db)
            if existing is None:
                if not create:
                    raise ClogError(f"{db} is not a clog study database")
                conn.execute("PRAGMA journal_mode = WAL")
                with _transaction(conn):
                    for stmt in _SCHEMA.split(";"):
                        if stmt.strip():
                            conn.execute(stmt)
                    conn.execute(
                        "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?), "
                        "('created_by', ?), ('created', ?)",
                        (str(SCHEMA_VERSION), f"clog {__version__}", str(time.time())),
                    )
            else:
                if existing > SCHEMA_VERSION:
                    conn.close()
                    raise ClogError(
                        f"{db} was written by a newer clog (schema {existing} > {SCHEMA_VERSION});"
                        " upgrade clog to read it"
                    )
                conn.execute("PRAGMA journal_mode = WAL")
                if existing < SCHEMA_VERSION:
                    try:
                        _upgrade(conn, db)
                    except ClogError:
                        conn.close()
                        raise
            conn.execute("PRAGMA synchronous = NORMAL")
            conn.execute(f"PRAGMA cache_size = -{CACHE_KIB}")
        except sqlite3.DatabaseError as exc:
            raise ClogError(f"{db} is corrupt or not a clog study: {exc}") from None
        return cls(path, conn)

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Study:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- meta --------------------------------------------------------------------------------
    def set_meta(self, key: str, value) -> None:
        with _transaction(self._conn):
            self._conn.execute(
                "INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(_jsonable(value)))
            )

    def get_meta(self, key: str, default=None):
        row = self._conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            return default
        try:
            return json.loads(row[0])
        except json.JSONDecodeError:
            return row[0]

    # -- typed results --------------------------------------------------------------------------
    def put_result(self, name: str, result) -> None:
        """Store a stage's result (:mod:`clog.pipeline.results`) under ``name``, replacing the
        one stored there, record and tables in one transaction."""
        record, tables = result.parts()
        with _transaction(self._conn):
            self._conn.execute("DELETE FROM result_tables WHERE name = ?", (name,))
            self._conn.execute(
                "INSERT OR REPLACE INTO results VALUES (?, ?, ?)", (name, record, time.time())
            )
            self._conn.executemany(
                "INSERT INTO result_tables VALUES (?, ?, ?)",
                [(name, part, sqlite3.Binary(data)) for part, data in tables.items()],
            )

    def result(self, name: str, cls=None):
        """The result stored under ``name`` as its class (``cls``, if given, must be it), or
        None when there is none or it was written by another layout of the result classes."""
        from clog.pipeline import results

        row = self._conn.execute("SELECT record FROM results WHERE name = ?", (name,)).fetchone()
        if row is None:
            return None
        rec = results.read_record(row[0])
        if rec is None or rec.get("kind") not in results.CLASSES:
            return None
        kind = results.CLASSES[rec["kind"]]
        if cls is not None and kind is not cls:
            return None
        parts = self._conn.execute(
            "SELECT part, data FROM result_tables WHERE name = ?", (name,)
        ).fetchall()
        return kind.from_parts(rec, {p: bytes(d) for p, d in parts})

    def result_names(self) -> list[str]:
        """The names of the stored results."""
        return [r[0] for r in self._conn.execute("SELECT name FROM results ORDER BY name")]

    # -- points and realizations ---------------------------------------------------------------
    def point_id(self, model: str, params: Mapping, variant: str = "") -> int:
        """The id of the point (model, params, this code's fingerprint), registering it on first
        use. ``variant`` labels a point when it is registered; it is not part of its identity."""
        fp = fingerprint(model)
        template, D, mu = _split(params)
        row = self._conn.execute(
            "SELECT p.point_id FROM point_rows p JOIN families f USING (family_id)"
            " WHERE f.family_hash = ? AND p.D = ? AND p.mu = ?",
            (_family_hash(model, fp, template), D, mu),
        ).fetchone()
        if row:
            return int(row[0])
        return self._register(model, fp, [template], [D], [mu], variant)[0]

    def point_ids(self, model: str, params_list: Iterable, variant: str = "") -> list[int]:
        """:meth:`point_id` of many points, registered in one transaction."""
        split = [_split(p) for p in params_list]
        templates = [t for t, _, _ in split]
        D = [d for _, d, _ in split]
        mu = [m for _, _, m in split]
        return self._register(model, fingerprint(model), templates, D, mu, variant)

    def grid_point_ids(self, model: str, base: Mapping, D, mu, variant: str = "") -> list[int]:
        """:meth:`point_ids` of the points ``base`` with D = D[i], mu = mu[i] (arrays of finite
        floats, a grid's): one family, so no per-point parameter text or hash is made."""
        template = _grid_template(base)
        D = np.asarray(D, dtype=np.float64)
        mu = np.asarray(mu, dtype=np.float64)
        _check_axis("D", D)
        _check_axis("mu", mu)
        return self._register(model, fingerprint(model), template, D.tolist(), mu.tolist(), variant)

    def grid_block_ids(
        self, model: str, base: Mapping, D, mu, start: int, stop: int, variant: str = ""
    ) -> np.ndarray:
        """:meth:`grid_point_ids` of the points ``start .. stop-1`` of the grid ``D x mu`` (flat
        index ``i * len(mu) + j``, D outer), as int64: only the axes are bound, and SQLite makes
        the points' rows itself, in the grid's order (one transaction)."""
        D = np.asarray(D, dtype=np.float64)
        mu = np.asarray(mu, dtype=np.float64)
        n_mu, start, stop = mu.size, int(start), int(stop)
        if not 0 <= start <= stop <= D.size * n_mu:
            raise ValueError(f"points {start}..{stop} are outside a {D.size} x {n_mu} grid")
        if start == stop:
            return np.zeros(0, dtype=np.int64)
        i0, i1 = start // n_mu, (stop - 1) // n_mu + 1
        _check_axis("D", D[i0:i1])
        _check_axis("mu", mu)
        c, fp, n = self._conn, fingerprint(model), stop - start
        pairs = " FROM _grid_D d JOIN _grid_mu m ON d.i * ? + m.j BETWEEN ? AND ?"
        order, span = " ORDER BY d.i, m.j", (n_mu, start, stop - 1)
        with _transaction(c):
            fid = _family_id(c, model, fp, _grid_template(base))
            for name, key, first, values in (
                ("_grid_D", "i", i0, D[i0:i1]),
                ("_grid_mu", "j", 0, mu),
            ):
                c.execute(
                    f"CREATE TEMP TABLE IF NOT EXISTS {name} ({key} INTEGER PRIMARY KEY, v REAL)"
                )
                c.execute(f"DELETE FROM {name}")
                c.executemany(
                    f"INSERT INTO {name} VALUES (?, ?)", enumerate(values.tolist(), first)
                )
            before = c.total_changes
            c.execute(
                "INSERT OR IGNORE INTO point_rows (family_id, D, mu, variant) SELECT ?, d.v, m.v, ?"
                + pairs
                + order,
                (fid, variant, *span),
            )
            if c.total_changes - before == n:
                # all new, in one write transaction: SQLite gave them consecutive rowids
                last = c.execute("SELECT last_insert_rowid()").fetchone()[0]
                return np.arange(last - n + 1, last + 1, dtype=np.int64)
            rows = c.execute(
                "SELECT p.point_id" + pairs + " JOIN point_rows p ON p.family_id = ? AND p.D = d.v"
                " AND p.mu = m.v" + order,
                (*span, fid),
            )
            return np.fromiter((r[0] for r in rows), dtype=np.int64, count=n)

    def _register(self, model: str, fp: str, templates, D: list, mu: list, variant: str) -> list:
        """Point ids of (family ``templates[i]``, D[i], mu[i]), ``templates`` one template for
        all or a list; those not yet in the study are registered (one transaction)."""
        n = len(D)
        if n == 0:
            return []
        with _transaction(self._conn):
            if isinstance(templates, str):
                fid = [_family_id(self._conn, model, fp, templates)] * n
            else:
                ids_of = {t: _family_id(self._conn, model, fp, t) for t in set(templates)}
                fid = [ids_of[t] for t in templates]
            before = self._conn.total_changes
            self._conn.executemany(
                "INSERT OR IGNORE INTO point_rows (family_id, D, mu, variant) VALUES (?, ?, ?, ?)",
                zip(fid, D, mu, [variant] * n, strict=True),
            )
            if self._conn.total_changes - before == n:
                # all new, in one write transaction: SQLite gave them consecutive rowids
                last = self._conn.execute("SELECT last_insert_rowid()").fetchone()[0]
                return list(range(last - n + 1, last + 1))
            known: dict[tuple, int] = {}
            for f in set(fid):  # the family's points in the D range asked for (its index)
                Ds = [d for d, g in zip(D, fid, strict=True) if g == f]
                rows = self._conn.execute(
                    "SELECT D, mu, point_id FROM point_rows WHERE family_id = ? AND D BETWEEN ?"
                    " AND ?",
                    (f, min(Ds), max(Ds)),
                )
                known.update(((f, d, m), pid) for d, m, pid in rows)
            return [int(known[k]) for k in zip(fid, D, mu, strict=True)]

    def max_point_id(self) -> int:
        """The largest point id (0 in a study without points): ids above it are points
        registered later, which hold no realizations yet (unless another process registers
        and runs them in between: then INSERT OR IGNORE keeps the first copy)."""
        row = self._conn.execute("SELECT COALESCE(MAX(point_id), 0) FROM point_rows").fetchone()
        return int(row[0])

    def other_fingerprints(
        self, model: str, params_list: Iterable = (), grid=None
    ) -> dict[str, int]:
        """Among points with these exact parameters (``params_list``, and the points of
        ``grid = (base, D, mu)`` as in :meth:`grid_point_ids`), how many realizations each
        *other* code fingerprint holds (kept, never pooled with this code's)."""
        fp = fingerprint(model)
        if not self.has_other_fingerprints(model):
            return {}
        want: dict[str, set] = {}
        for p in params_list:
            template, D, mu = _split(p)
            want.setdefault(template, set()).add((D, mu))
        if grid is not None:
            base, D, mu = grid
            template = _grid_template(base)
            pairs = zip(np.asarray(D, float).tolist(), np.asarray(mu, float).tolist(), strict=True)
            want.setdefault(template, set()).update(pairs)
        out: dict[str, int] = {}
        for template, pairs in want.items():
            rows = self._conn.execute(
                "SELECT p.D, p.mu, f.fingerprint, COUNT(r.r) FROM families f"
                " JOIN point_rows p USING (family_id) LEFT JOIN realizations r USING (point_id)"
                " WHERE f.model = ? AND f.fingerprint != ? AND f.template = ?"
                " GROUP BY p.point_id",
                (model, fp, template),
            )
            for D, mu, other, n in rows:
                if n and (D, mu) in pairs:
                    out[other] = out.get(other, 0) + int(n)
        return out

    def has_other_fingerprints(self, model: str) -> bool:
        """Whether any point of ``model`` was registered by other code (another physics
        fingerprint): one look at the families, so a sweep asks once, not per batch."""
        row = self._conn.execute(
            "SELECT 1 FROM families WHERE model = ? AND fingerprint != ? LIMIT 1",
            (model, fingerprint(model)),
        ).fetchone()
        return row is not None

    def done_all(self, point_ids: Iterable[int], seed: int) -> dict[int, set[int]]:
        """:meth:`done` for many points in one query: point_id -> stored realization indices."""
        out: dict[int, set[int]] = {int(p): set() for p in point_ids}
        if not out:
            return out
        self._want(out)
        rows = self._conn.execute(
            "SELECT r.point_id, r.r FROM realizations r JOIN _want USING (point_id)"
            " WHERE r.seed = ?",
            (int(seed),),
        )
        for pid, r in rows:
            out[int(pid)].add(int(r))
        return out

    def _want(self, point_ids: Iterable[int]) -> None:
        """Fill the connection's temporary table ``_want`` with ``point_ids`` (for joins)."""
        c = self._conn
        c.execute("CREATE TEMP TABLE IF NOT EXISTS _want (point_id INTEGER PRIMARY KEY)")
        c.execute("BEGIN")  # deferred: only the temporary database is written
        try:
            c.execute("DELETE FROM _want")
            c.executemany("INSERT OR IGNORE INTO _want VALUES (?)", ((int(p),) for p in point_ids))
        except BaseException:
            c.execute("ROLLBACK")
            raise
        c.execute("COMMIT")

    def done(self, point_id: int, seed: int) -> set[int]:
        """Indices of the realizations of (point, seed) already stored."""
        rows = self._conn.execute(
            "SELECT r FROM realizations WHERE point_id = ? AND seed = ?", (point_id, seed)
        )
        return {int(r) for (r,) in rows}

    def record(self, point_id: int, seed: int, r: Iterable[int], results: Mapping) -> int:
        """Store a chunk of realizations (arrays keyed as :data:`COLUMNS`); returns rows added.

        ``results`` may also hold ``extra``: a list of per-realization JSON-able dicts.
        """
        r = [int(x) for x in r]
        self.fingerprint_of(point_id)  # KeyError for a point that is not in the study
        return self._insert(len(r), [point_id] * len(r), int(seed), r, results)

    def record_points(self, point_ids, seed: int, r0, counts, results: Mapping) -> int:
        """Store the realizations of several points at once (one transaction): point
        ``point_ids[i]`` gets realizations ``r0[i] .. r0[i] + counts[i] - 1``, the consecutive
        rows of ``results`` (arrays keyed as :data:`COLUMNS`, as in :meth:`record`)."""
        pids = np.repeat(np.asarray(point_ids, dtype=np.int64), counts)
        starts = np.repeat(np.asarray(r0, dtype=np.int64) - np.cumsum(counts) + counts, counts)
        rs = starts + np.arange(pids.size)
        return self._insert(pids.size, pids.tolist(), int(seed), rs.tolist(), results)

    def _insert(self, n: int, pids: list, seed: int, rs: list, results: Mapping) -> int:
        """Insert n realization rows (one transaction); returns rows added. A result column
        that is absent or NULL in every row (a float column all NaN) and an absent ``extra``
        are left to the columns' defaults (NULL, '{}'): the same rows, fewer values to bind.
        ``code_version`` is left NULL: the rows are the code's that registered their points."""
        names, cols = [], []
        for c in COLUMNS:
            if c in results:
                a = np.asarray(results[c])
                if a.dtype.kind == "f" and a.shape == (n,) and n and np.isnan(a).all():
                    continue
                names.append(c)
                cols.append(_column(a, n))
        extra = results.get("extra")
        if extra:
            names.append("extra")
            cols.append([json.dumps(_jsonable(e)) for e in extra])
        rows = zip(pids, [seed] * n, rs, *cols, [time.time()] * n, strict=True)
        width = len(names) + 4
        per = _MAX_VARIABLES // width
        values = list(itertools.chain.from_iterable(rows))
        with _transaction(self._conn):
            before = self._conn.total_changes
            for a in range(0, n, per):
                b = min(a + per, n)
                self._conn.execute(_insert_sql(tuple(names), b - a), values[a * width : b * width])
            return self._conn.total_changes - before

    def fingerprint_of(self, point_id: int) -> str:
        """The physics fingerprint of a point (that of the code that made its realizations)."""
        if point_id not in self._fp:
            row = self._conn.execute(
                "SELECT f.fingerprint FROM point_rows p JOIN families f USING (family_id)"
                " WHERE p.point_id = ?",
                (int(point_id),),
            ).fetchone()
            if row is None:
                raise KeyError(f"no point {point_id}")
            self._fp[point_id] = row[0]
        return self._fp[point_id]

    def points(self, model: str | None = None) -> pd.DataFrame:
        """Every point: point_id, model, D, mu, variant, params (JSON), fingerprint."""
        import pandas as pd

        q = (
            "SELECT p.point_id, f.model, p.D, p.mu, p.variant, f.template, f.fingerprint"
            " FROM point_rows p JOIN families f USING (family_id)"
        )
        args: tuple = ()
        if model:
            q += " WHERE f.model = ?"
            args = (model,)
        df = pd.read_sql_query(q + " ORDER BY p.point_id", self._conn, params=args)
        text = [_text(t, d, m) for t, d, m in zip(df["template"], df["D"], df["mu"], strict=True)]
        df.insert(df.columns.get_loc("template"), "params", pd.Series(text, dtype=object))
        return df.drop(columns=["template"])

    def realizations(self, model: str | None = None) -> pd.DataFrame:
        """All stored realizations, joined with their point's model, D, mu and variant."""
        import pandas as pd

        q = (
            "SELECT p.model, p.D, p.mu, p.variant, p.fingerprint, r.point_id, r.seed, r.r, "
            + ", ".join(f"r.{c}" for c in COLUMNS)
            + ", r.extra, COALESCE(r.code_version, p.fingerprint) AS code_version, r.created"
            " FROM realizations r "
            "JOIN points p USING (point_id)"
        )
        args: tuple = ()
        if model:
            q += " WHERE p.model = ?"
            args = (model,)
        return pd.read_sql_query(q + " ORDER BY r.point_id, r.seed, r.r", self._conn, params=args)

    def summaries(
        self,
        model: str,
        seed: int | None = None,
        r_max: int | None = None,
        point_ids: Iterable[int] | None = None,
    ) -> pd.DataFrame:
        """Per-point sums computed inside SQLite (memory does not grow with the realizations).

        ``point_ids`` restricts them to those points. Columns: point_id, D, mu, variant, runs,
        n_jammed, n_flowed, n_timeout, n_unstable, and
        over the non-unstable realizations n_ok, sums and sums of squares of n_out and
        remaining, and the CPU seconds of all of them.
        """
        import pandas as pd

        where, args = ["p.model = ?"], [model]
        if seed is not None:
            where.append("r.seed = ?")
            args.append(int(seed))
        if r_max is not None:
            where.append("r.r < ?")
            args.append(int(r_max))
        join = ""
        if point_ids is not None:
            self._want(point_ids)
            join = "JOIN _want w ON w.point_id = p.point_id"
        q = f"""
            SELECT p.point_id, p.D, p.mu, p.variant, COUNT(*) AS runs,
                SUM(r.outcome = 0) AS n_jammed, SUM(r.outcome = 1) AS n_flowed,
                SUM(r.outcome = 2) AS n_timeout, SUM(r.outcome = 3) AS n_unstable,
                SUM(r.outcome != 3) AS n_ok,
                SUM(CASE WHEN r.outcome != 3 THEN r.n_out END) AS s_n_out,
                SUM(CASE WHEN r.outcome != 3 THEN r.n_out * r.n_out END) AS ss_n_out,
                SUM(CASE WHEN r.outcome != 3 THEN r.remaining END) AS s_remaining,
                SUM(CASE WHEN r.outcome != 3 THEN r.remaining * r.remaining END) AS ss_remaining,
                SUM(r.cpu_s) AS cpu_s
            FROM realizations r JOIN points p USING (point_id) {join}
            WHERE {" AND ".join(where)}
            GROUP BY p.point_id ORDER BY p.D, p.mu, p.variant"""
        # in chunks: pandas holds a chunk's rows as Python tuples, the frame as arrays
        parts = list(pd.read_sql_query(q, self._conn, params=args, chunksize=16384))
        if len(parts) <= 1:
            return parts[0] if parts else pd.read_sql_query(q, self._conn, params=args)
        for part in parts:  # a chunk whose sums are all NULL reads as objects
            for c in part.columns:
                if c != "variant" and part[c].dtype == object:
                    part[c] = pd.to_numeric(part[c])
        return pd.concat(parts, ignore_index=True)

    def mean_cpu_s(self, model: str) -> float | None:
        """Mean CPU seconds of a realization of ``model`` in this study (None if it has none)."""
        row = self._conn.execute(
            "SELECT AVG(r.cpu_s) FROM realizations r JOIN points p USING (point_id)"
            " WHERE p.model = ?",
            (model,),
        ).fetchone()
        return None if row[0] is None else float(row[0])

    def count(self, model: str | None = None) -> int:
        q = "SELECT COUNT(*) FROM realizations r JOIN points p USING (point_id)"
        if model:
            return int(self._conn.execute(q + " WHERE p.model = ?", (model,)).fetchone()[0])
        return int(self._conn.execute(q).fetchone()[0])


_MAX_VARIABLES = 999
"""Values bound to one statement at most: SQLite's limit before 3.32 (32766 since)."""


@functools.lru_cache(maxsize=64)
def _insert_sql(names: tuple[str, ...], rows: int) -> str:
    """``INSERT OR IGNORE`` of ``rows`` realization rows in one statement: about 0.6x the time
    of ``executemany`` row by row (its per-row statement step and reset, and the rows'
    tuples), the same rows."""
    one = f"({', '.join('?' * (len(names) + 4))})"
    return (
        f"INSERT OR IGNORE INTO realizations (point_id, seed, r, {', '.join(names)}"
        f"{', ' if names else ''}created) VALUES {', '.join([one] * rows)}"
    )


def _column(values, n: int) -> list:
    """A result column as Python scalars, non-finite floats as NULL."""
    a = np.asarray(values)
    if a.shape != (n,):
        raise ValueError(f"result column has shape {a.shape}, expected ({n},)")
    out = a.tolist()
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a))
        for i in bad:
            out[i] = None
    return out


def _check_header(db: Path) -> None:
    try:
        with open(db, "rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise ClogError(f"cannot read {db}: {exc.strerror}") from None
    if head == b"":  # a study another process has just begun to create (SQLite's empty file)
        return
    if head != _HEADER:
        raise ClogError(f"{db} is corrupt or not an SQLite database; it was left untouched")


def _existing_schema(conn: sqlite3.Connection, db: Path) -> int | None:
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if not tables:
        return None
    if "meta" not in tables:
        raise ClogError(f"{db} is an SQLite database but not a clog study; it was left untouched")
    row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    if row is None:
        raise ClogError(f"{db} has no schema version; it was left untouched")
    try:
        return int(row[0])
    except ValueError:
        raise ClogError(f"{db} has a malformed schema version {row[0]!r}") from None


@contextlib.contextmanager
def _transaction(conn: sqlite3.Connection):
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    else:
        conn.execute("COMMIT")


def write_atomic(path: Path, write) -> Path:
    """Write a file through ``write(tmp_path)`` then rename it into place (never half-written)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
