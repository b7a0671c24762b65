"""The two models as the sweep sees them: parameters in, arrays of realization records out."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from clog.outcomes import RESULT_COLUMNS


@dataclass(frozen=True)
class ModelSpec:
    name: str
    chunk: int  # realizations per task: large enough to hide scheduling, small enough to resume

    def params(self, **kw) -> Any:
        """The model's frozen parameters. For the DEM, giving ``e`` alone drops ``gamma_n``."""
        if self.name == "dem" and kw.get("e") is not None and "gamma_n" not in kw:
            kw["gamma_n"] = None
        return _params_cls(self.name)(**kw)

    def warm(self, params) -> None:
        """Compile (or load from Numba's cache) the kernels ``params`` needs, outside timing.

        Without it the first chunk of a sweep would carry the compile time in its CPU seconds.
        Runs one tiny realization with the same kernel-selecting flags, and records nothing.
        """
        state = np.array([[1, 2, 3, 4]], dtype=np.uint64)
        if self.name.endswith("_flow"):
            self.run(_tiny_flow(params), state)
            return
        if self.name == "ca":
            from clog import ca
            from clog.ca.run import grid_kernel_args, run_points

            ca.run_batch(params, state, n_threads=1)
            run_points(*grid_kernel_args(params, [params.D], [params.mu]), [1], state)
            return
        from clog import dem

        tiny = dataclasses.replace(
            params, n_grains=2, t_settle=0.01, t_max=0.01, jam_window=0.01, t_remaining=0.0
        )
        dem.run_batch(tiny, state, n_threads=1)

    def run(self, params, states: np.ndarray) -> dict[str, np.ndarray]:
        """Run realizations on one thread; returns the columns of
        :data:`clog.outcomes.RESULT_SCHEMA` (NaN where the model has no value), plus ``extra``
        (per-realization JSON-able dicts) when the model gives one. The recirculating
        experiments' (``*_flow``) records go into ``extra`` (:func:`flow_extra`)."""
        if self.name.endswith("_flow"):
            return _flow_columns(self.name, params, states)
        if self.name == "ca":
            from clog import ca

            res = ca.run_batch(params, states, n_threads=1)
        else:
            from clog import dem

            res = dem.run_batch(params, states, n_threads=1)
        n = states.shape[0]
        out = {k: np.asarray(res[k]) if k in res else np.full(n, math.nan) for k in RESULT_COLUMNS}
        if "extra" in res:
            out["extra"] = res["extra"]
        return out

    def grid_args(self, base, D_axis, mu_axis):
        """Kernel arguments over a (D, mu) grid for :meth:`run_points`: an object whose
        ``rows(iD, imu)`` gives those of the points (D_axis[iD[i]], mu_axis[imu[i]]) (the CA:
        :class:`clog.ca.run.GridArgs`; the DEM: the points' parameters). The grid's points
        must be valid."""
        if self.name == "ca":
            from clog.ca.run import GridArgs

            return GridArgs(base, D_axis, mu_axis)
        return _ParamsGrid(base, D_axis, mu_axis)

    def run_points(self, args: tuple, counts, states: np.ndarray) -> dict[str, np.ndarray]:
        """Realizations of several points on one thread: ``counts[p]`` consecutive rows of
        ``states`` at point p (``args``: ``rows`` of :meth:`grid_args`); the columns of
        :meth:`run`."""
        counts = np.asarray(counts, dtype=np.int64)
        if self.name == "ca":
            from clog.ca.run import run_points

            res = run_points(args[0], args[1], args[2], counts, states)
            return {k: np.asarray(res[k]) for k in RESULT_COLUMNS if k in res} | {
                k: np.full(states.shape[0], math.nan) for k in RESULT_COLUMNS if k not in res
            }
        parts, i = [], 0
        for p, c in zip(args, counts, strict=True):
            if c:
                parts.append(self.run(p, states[i : i + c]))
            i += int(c)
        out = {k: np.concatenate([q[k] for q in parts]) for k in RESULT_COLUMNS}
        if any("extra" in q for q in parts):
            out["extra"] = [e for q in parts for e in q.get("extra", [{}] * len(q["outcome"]))]
        return out


class _ParamsGrid:
    def __init__(self, base, D_axis, mu_axis):
        self.base, self.D, self.mu = base, list(D_axis), list(mu_axis)

    def rows(self, iD, imu) -> tuple:
        return tuple(
            dataclasses.replace(self.base, D=float(self.D[a]), mu=float(self.mu[b]))
            for a, b in zip(iD, imu, strict=True)
        )


def flow_extra(rec) -> dict:
    """The stored form of a :class:`clog.flow.FlowRecord`: exit and tap steps as
    :func:`clog.flow.encode_steps` texts, end_step, dt, n_grains, reason."""
    from clog.flow import encode_steps

    return {
        "exits": encode_steps(rec.exit_steps), "taps": encode_steps(rec.tap_steps),
        "end_step": int(rec.end_step), "dt": float(rec.dt), "n_grains": int(rec.n_grains),
        "reason": rec.reason,
    }  # fmt: skip


def _flow_columns(name: str, params, states: np.ndarray) -> dict:
    if name == "ca_flow":
        from clog.ca.flow import run_flow_batch
    else:
        from clog.dem.flow import run_flow_batch
    recs = run_flow_batch(params, states, n_threads=1)
    n = len(recs)
    out = {k: np.full(n, math.nan) for k in RESULT_COLUMNS}
    out["outcome"] = np.array([r.outcome for r in recs], np.int8)
    out["n_out"] = np.array([r.exit_steps.size for r in recs], np.int64)
    out["remaining"] = np.array([r.n_grains for r in recs], np.int64)
    out["arch_size"] = np.zeros(n, np.int64)
    out["n_steps"] = np.array([r.end_step for r in recs], np.int64)
    out["cpu_s"] = np.array([r.cpu_s for r in recs])
    out["extra"] = [flow_extra(r) for r in recs]
    return out


def _tiny_flow(params):
    """A run of the flow experiment's kernels that ends at once (to compile them)."""
    if isinstance(params, _params_cls("ca_flow")):
        return dataclasses.replace(params, n_grains=20, max_steps=5, settle_steps=5)
    return dataclasses.replace(params, n_grains=2, t_settle=0.01, t_run=0.01)


def _params_cls(name: str):
    if name == "ca_flow":
        from clog.ca.flow import CAFlowParams

        return CAFlowParams
    if name == "dem_flow":
        from clog.dem.flow import FlowScene

        return FlowScene
    if name == "ca":
        from clog.ca import CAParams

        return CAParams
    if name == "dem":
        from clog.dem import Scene

        return Scene
    raise KeyError(name)


def params_dict(params) -> dict:
    """The fields of a model's parameters as a dict (``dataclasses.asdict`` of a flat dataclass,
    without its deep copy: every field is a scalar)."""
    return {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}


MODELS = {
    # 1000 CA realizations (about 0.1 s): with 200 a task, the default screen took 1 s more wall
    # and 1.5 more CPU s on 2 cores (441 tasks, not 89), the CA's own CPU seconds included
    "ca": ModelSpec("ca", chunk=1000),
    "dem": ModelSpec("dem", chunk=1),
    "ca_flow": ModelSpec("ca_flow", chunk=1),
    "dem_flow": ModelSpec("dem_flow", chunk=1),
}
"""The models a study can hold: the single discharges (the screen's CA, the refine's DEM) and
the recirculating experiments of ``clog avalanche`` (one long run of many avalanches each)."""


def get_model(name: str) -> ModelSpec:
    from clog.pipeline.errors import ClogError

    try:
        return MODELS[name]
    except KeyError:
        raise ClogError(f"unknown model {name!r} (choose from: {', '.join(MODELS)})") from None
