"""The study database's schema (version :data:`SCHEMA_VERSION`) and the migrations that bring an
older study to it, each in one transaction (:mod:`clog.pipeline.store`)."""

from __future__ import annotations

import contextlib
import json
import sqlite3
from pathlib import Path

from clog.outcomes import RESULT_COLUMNS
from clog.pipeline.errors import ClogError
from clog.pipeline.store_keys import _family_id, _split

SCHEMA_VERSION = 5
_HEADER = b"SQLite format 3\x00"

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
