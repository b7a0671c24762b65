"""clog: jam probability of granular flow through a bottleneck.

The distribution ``clog`` is one import package:

* :mod:`clog`           shared low-level pieces (version, the jit decorator, random streams,
  outcomes, physics fingerprints)
* :mod:`clog.ca`        the lattice cellular automaton used for fast screens (folder ``src/ca``)
* :mod:`clog.dem`       the Numba discrete element engine used for refinement (``src/dem``)
* :mod:`clog.pipeline`  the study store, sweeps, statistics, reports and the ``clog`` CLI
  (``src/pipeline``)

The version below is the only place it is written (pyproject.toml reads it).

The commands are functions too (:mod:`clog.pipeline.api`): ``clog.screen``, ``clog.refine``,
``clog.calibrate``, ``clog.report``, ``clog.export`` and ``clog.run`` (the main job), imported
on first use.
"""

__version__ = "0.3.0"

_API = ("screen", "refine", "calibrate", "report", "export", "run")


def __getattr__(name):
    if name in _API:
        from clog.pipeline import api

        return getattr(api, name)
    raise AttributeError(f"module 'clog' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API])
