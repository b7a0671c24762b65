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

import functools
import itertools
import json
import os
import sqlite3
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from clog import __version__
from clog.fingerprint import fingerprint
from clog.pipeline.errors import ClogError
from clog.pipeline.store_keys import (  # noqa: F401 (the keys are the store's API too)
    _check_axis,
    _family_hash,
    _family_id,
    _grid_template,
    _jsonable,
    _split,
    _text,
    params_hash,
    params_json,
)
from clog.pipeline.store_schema import (  # noqa: F401 (the schema is the store's API too)
    _HEADER,
    _SCHEMA,
    COLUMNS,
    LEGACY_FINGERPRINT,
    SCHEMA_VERSION,
    _check_header,
    _existing_schema,
    _transaction,
    _upgrade,
)

if TYPE_CHECKING:  # pandas loads off the start-up path (clog.pipeline.screen)
    import pandas as pd

DB_NAME = "study.sqlite"
CACHE_KIB = 2048
"""SQLite's page cache per connection, KiB (its default, 2 MiB): a cap, not a reservation.
Schema 2 keyed points by a hash, whose index a screen filled in random order, and needed 16 MiB
(with 2 MiB each insert read pages back). Since schema 3 a screen appends: its points' ids and
(D, mu) keys and its realizations' keys all grow, so an insert touches the right-hand edge of
each B-tree. The fine screen (192,001 points) inserts as fast with 2 MiB as with 16 and peaks
16 MiB lower; the SQL sums and the done look-ups of its study take the same time."""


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
