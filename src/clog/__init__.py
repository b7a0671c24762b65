"""clog: jam probability of granular flow through a bottleneck.

The distribution ``clog`` is one import package:

* :mod:`clog`           shared low-level pieces (version, the jit decorator, random streams,
  outcomes, physics fingerprints)
* :mod:`clog.ca`        the lattice cellular automaton used for fast screens (folder ``src/ca``)
* :mod:`clog.dem`       the Numba discrete element engine used for refinement (``src/dem``)
* :mod:`clog.pipeline`  the study store, sweeps, statistics, reports and the ``clog`` CLI
  (``src/pipeline``)

The version below is the only place it is written (pyproject.toml reads it).

Every command is a function too (:mod:`clog.pipeline.api`), with the command's options as
keyword arguments: ``clog.screen``, ``clog.refine``, ``clog.calibrate``, ``clog.report``,
``clog.export``, ``clog.run`` (the main job), ``clog.show``, ``clog.avalanche`` and
``clog.convergence``, imported on first use.
"""

__version__ = "0.3.0"

# clog.pipeline.api.COMMANDS, written out so that importing clog imports nothing else
_API = (
    "screen", "refine", "calibrate", "report", "export", "run", "show", "avalanche", "convergence",
)  # fmt: skip


def __getattr__(name):
    if name in _API:
        from clog.pipeline import api

        return getattr(api, name)
    raise AttributeError(f"module 'clog' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])
