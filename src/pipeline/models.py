"""The two models as the sweep sees them: parameters in, arrays of realization records out."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from clog.outcomes import JAMMED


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
            import ca

            ca.run_batch(params, state, n_threads=1)
            return
        import dem

        tiny = dataclasses.replace(
            params, n_grains=2, t_settle=0.01, t_max=0.01, jam_window=0.01, t_remaining=0.0
        )
        dem.run_batch(tiny, state, n_threads=1)

    def run(self, params, states: np.ndarray) -> dict[str, np.ndarray]:
        """Run realizations on one thread and return the store's columns."""
        if self.name == "ca":
            import ca

            res = ca.run_batch(params, states, n_threads=1)
            steps = np.asarray(res["steps"], dtype=np.int64)
            jam = np.asarray(res["outcome"]) == JAMMED
            return {
                "outcome": np.asarray(res["outcome"], dtype=np.int64),
                "n_out": res["n_out"],
                "remaining": res["remaining"],
                "arch_size": res["arch_size"],
                "t_jam": np.where(jam, steps.astype(float), math.nan),
                "flow_rate": np.full(steps.size, math.nan),
                "n_steps": steps,
                "cpu_s": res["cpu_s"],
            }
        import dem

        res = dem.run_batch(params, states, n_threads=1)
        out = {
            k: res[k]
            for k in (
                "outcome",
                "n_out",
                "remaining",
                "arch_size",
                "t_jam",
                "flow_rate",
                "n_steps",
                "cpu_s",
            )
        }
        if "extra" in res:
            out["extra"] = res["extra"]
        return out


def _params_cls(name: str):
    if name == "ca":
        from ca import CAParams

        return CAParams
    if name == "dem":
        from dem import Scene

        return Scene
    raise KeyError(name)


def params_dict(params) -> dict:
    return dataclasses.asdict(params)


MODELS = {"ca": ModelSpec("ca", chunk=200), "dem": ModelSpec("dem", chunk=1)}


def get_model(name: str) -> ModelSpec:
    from pipeline.errors import ClogError

    try:
        return MODELS[name]
    except KeyError:
        raise ClogError(f"unknown model {name!r} (choose from: {', '.join(MODELS)})") from None
