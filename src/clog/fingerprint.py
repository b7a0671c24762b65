"""Physics fingerprints: which code produced a realization.

A model's fingerprint is the package version plus a SHA-256 of the syntax trees of the modules
that compute its realizations (the model's package and the shared kernels: the jit options, the
random streams, the outcome codes) and of its parameters' schema, which lives in those modules.
Docstrings, comments and formatting do not enter (the trees are taken without them), so a
change of wording keeps the fingerprint, while any change to a rule, a kernel or a default
changes it. The store keys each point by (model, parameters, fingerprint), so realizations of
two code versions are never pooled.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.resources

from clog import __version__

CORE = ("_jit.py", "rng.py", "outcomes.py")
"""Modules of :mod:`clog` itself that both models' kernels use."""

NOT_PHYSICS = {
    "ca": {"plot.py", "flow.py"},
    "dem": {"validation.py", "flow.py"},
    "ca_flow": {"plot.py"},
    "dem_flow": {"validation.py"},
}
"""Modules of a model's package that do not change its realizations (pictures, checks; the
recirculating experiment's module for the single discharge)."""

PACKAGE = {"ca": "ca", "dem": "dem", "ca_flow": "ca", "dem_flow": "dem"}
"""The package of each model: the recirculating experiments (``*_flow``, :mod:`clog.flow`) run
their model's rules and kernels."""

FLOW_CORE = ("flow.py",)
"""Modules of :mod:`clog` that the recirculating experiments use besides :data:`CORE`."""


def _tree_text(source: str) -> str:
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(body, list)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, include_attributes=False)


def _sources(model: str) -> list[tuple[str, str]]:
    core = importlib.resources.files("clog")
    pkg = importlib.resources.files(f"clog.{PACKAGE[model]}")
    names = CORE + (FLOW_CORE if model.endswith("_flow") else ())
    files = [(f"clog/{name}", core / name) for name in names]
    skip = NOT_PHYSICS[model]
    files += sorted(
        (f"clog/{PACKAGE[model]}/{f.name}", f)
        for f in pkg.iterdir()
        if f.name.endswith(".py") and f.name not in skip
    )
    return [(name, f.read_text(encoding="utf-8")) for name, f in files]


@functools.cache
def fingerprint(model: str) -> str:
    """``"<version>+<model>.<12 hex digits>"``, e.g. ``"0.2.0+dem.3f1c0a9b2e47"``."""
    if model not in NOT_PHYSICS:
        raise ValueError(f"unknown model {model!r}")
    h = hashlib.sha256()
    for name, text in _sources(model):
        h.update(name.encode())
        h.update(b"\0")
        h.update(_tree_text(text).encode())
        h.update(b"\0")
    return f"{__version__}+{model}.{h.hexdigest()[:12]}"
