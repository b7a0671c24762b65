"""Numba discrete element engine: discs in a 2D funnel silo (units d, m, g, tau = sqrt(d/g)).

Public API: :class:`Scene` (the scene and its contact parameters), :func:`run_realization`
(one realization of the protocol), :func:`run_batch` (many, one per thread) and
:class:`DEMResult`. Lower levels: :mod:`dem.integrate` (System, init, step),
:func:`dem.run.settle_only` (the settling phase alone, for benchmarks). See docs/dem.md.
"""

from dem.run import DEMResult, run_batch, run_realization, settle_only
from dem.scene import Scene

__all__ = ["DEMResult", "Scene", "run_batch", "run_realization", "settle_only"]
