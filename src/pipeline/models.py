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
        if self.name == "ca":
            from clog import ca

            ca.run_batch(params, state, n_threads=1)
            return
        from clog import dem

        tiny = dataclasses.replace(
            params, n_grains=2, t_settle=0.01, t_max=0.01, jam_window=0.01, t_remaining=0.0
        )
        dem.run_batch(tiny, state, n_threads=1)

    def run(self, params, states: np.ndarray) -> dict[str, np.ndarray]:
        """Run realizations on one thread; returns the columns of
        :data:`clog.outcomes.RESULT_SCHEMA` (NaN where the model has no value), plus ``extra``
        (per-realization JSON-able dicts) when the model gives one."""
        if self.name == "ca":
            from clog import ca

            res = ca.run_batch(params, states, n_threads=1)
        else:
            from clog import dem

            res = dem.run_batch(params, states, n_threads=1)
        n = states.shape[0]
        out = {
            k: np.asarray(res[k]) if k in res else np.full(n, math.nan) for k in RESULT_COLUMNS
        }
        if "extra" in res:
            out["extra"] = res["extra"]
        return out


def _params_cls(name: str):
    if name == "ca":
        from clog.ca import CAParams

        return CAParams
    if name == "dem":
        from clog.dem import Scene

        return Scene
    raise KeyError(name)


def params_dict(params) -> dict:
    return dataclasses.asdict(params)


MODELS = {"ca": ModelSpec("ca", chunk=200), "dem": ModelSpec("dem", chunk=1)}


def get_model(name: str) -> ModelSpec:
    from clog.pipeline.errors import ClogError

    try:
        return MODELS[name]
    except KeyError:
        raise ClogError(f"unknown model {name!r} (choose from: {', '.join(MODELS)})") from None
