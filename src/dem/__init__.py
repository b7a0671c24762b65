"""Numba discrete element engine: discs in a 2D funnel silo (units d, m, g, tau = sqrt(d/g)).

Public API: :class:`Scene` (the scene and its contact parameters), :func:`run_realization`
(one realization of the protocol), :func:`run_batch` (many, one per thread), :class:`DEMResult`,
the recirculating silo (:class:`FlowScene`, :func:`run_flow`, :func:`run_flow_batch`;
:mod:`dem.flow`), and the protocol with observers (:func:`run_protocol`, :class:`Event`,
:class:`FrameRecorder`; :mod:`dem.protocol`). Lower levels: :mod:`dem.integrate` (System,
init, step), :func:`dem.run.settle_only` (the settling phase alone, for benchmarks),
:mod:`dem.validation` (the numerical checks: dt and k_n ladders, order of the scheme, energy).
See docs/dem.md.
"""

from clog.dem.flow import FlowScene, run_flow, run_flow_batch
from clog.dem.protocol import DEMResult, Event, FrameRecorder, run_protocol, run_realization
from clog.dem.run import BATCH_KEYS, run_batch, settle_only
from clog.dem.scene import Scene

__all__ = [
    "BATCH_KEYS", "DEMResult", "Event", "FlowScene", "FrameRecorder", "Scene", "run_batch",
    "run_flow", "run_flow_batch", "run_protocol", "run_realization", "settle_only",
]  # fmt: skip
