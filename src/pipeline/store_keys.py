"""How the study store keys a point: its model, its parameters as canonical text, and the
physics fingerprint of the code (:mod:`clog.pipeline.store`).

A point's *family* is the model, the fingerprint and the canonical text of every parameter but
D and mu (:func:`_split`: the text with D and mu left as ``str.format`` fields); its row is
its (D, mu) within the family. :func:`params_hash` is the SHA-256 of the whole point, by which
the report and the identity checks compare points.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import sqlite3
from collections.abc import Mapping

import numpy as np

from clog.fingerprint import fingerprint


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
