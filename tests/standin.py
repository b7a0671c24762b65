"""A stand-in for the DEM with a known transition, for tests of the refine and the report.

A realization at width D and friction mu jams with probability
1 / (1 + exp((D - D50 - slope mu) / w)), drawn from the realization's own xoshiro state, so a
study of it is as deterministic as a DEM one and costs milliseconds. It has the DEM's parameters
(``clog.dem.Scene``) and the result schema of ``clog.outcomes``.
"""

import dataclasses

import numpy as np

from clog.outcomes import FLOWED, JAMMED, RESULT_COLUMNS
from clog.pipeline.models import MODELS


@dataclasses.dataclass(frozen=True)
class StandIn:
    D50: float = 3.0
    w: float = 0.15
    slope: float = 0.2  # dD50/dmu
    name: str = "dem"
    chunk: int = 1

    def params(self, **kw):
        return MODELS["dem"].params(**kw)

    def warm(self, params):
        pass

    def p_jam(self, D, mu):
        return 1.0 / (1.0 + np.exp((D - (self.D50 + self.slope * mu)) / self.w))

    def run(self, params, states):
        u = (states[:, 0] >> np.uint64(11)).astype(float) / 2.0**53  # the state's own draw
        jam = u < self.p_jam(params.D, params.mu)
        n = len(states)
        out = {k: np.full(n, np.nan) for k in RESULT_COLUMNS}
        out.update(
            outcome=np.where(jam, JAMMED, FLOWED), n_out=np.where(jam, 50, 200),
            remaining=np.where(jam, 150, 0), arch_size=np.where(jam, 4, 0),
            n_steps=np.full(n, 1000), cpu_s=0.01 + 0.001 * params.D * np.arange(1, n + 1) / n,
        )  # fmt: skip
        return out
