"""Outcomes shared by both models, and the one result schema of a realization.

An outcome is an :class:`Outcome` (an ``IntEnum``, stored as its small integer code and exported
by name). Compare with the names, never with bare integers: ``Outcome.JAMMED`` is 0, so
``outcome == 1`` is the *flowed* fraction.
"""

from __future__ import annotations

import enum

import numpy as np


class Outcome(enum.IntEnum):
    """How a realization ended."""

    JAMMED = 0
    """No grain left for a jam window while grains remain and a stable arch spans the orifice."""
    FLOWED = 1
    """The silo emptied."""
    TIMEOUT = 2
    """Neither within the longest discharge the model allows."""
    UNSTABLE = 3
    """The integration blew up (DEM only: NaN, overlap > 10 % of d, a grain outside the silo)."""

    @property
    def label(self) -> str:
        return self.name.lower()


JAMMED = Outcome.JAMMED
FLOWED = Outcome.FLOWED
TIMEOUT = Outcome.TIMEOUT
UNSTABLE = Outcome.UNSTABLE

NAMES = {o.value: o.label for o in Outcome}
CODES = {o.label: o.value for o in Outcome}


def names(codes) -> np.ndarray:
    """Outcome names (``"jammed"``, ...) for an array of codes."""
    table = np.array([o.label for o in Outcome], dtype=object)
    return table[np.asarray(codes, dtype=np.int64)]


RESULT_SCHEMA: dict[str, tuple[str, str]] = {
    "outcome": ("int8", "Outcome code (exported by name)"),
    "n_out": ("int32", "grains that left the silo before the end of the run"),
    "remaining": (
        "int32",
        "grains inside: CA at the end of its run; DEM at t_remaining of discharge (20 tau)",
    ),
    "arch_size": ("int32", "grains (DEM) or sites (CA) of the blocking arch; 0 if none"),
    "n_steps": ("int64", "model steps run: CA lattice sweeps of the discharge; DEM time steps"),
    "t_jam_steps": (
        "float64",
        "discharge steps to the last exit before a jam (NaN unless jammed)",
    ),
    "t_jam_tau": (
        "float64",
        "DEM: discharge time of the last exit before a jam, tau = sqrt(d/g) (NaN: CA, not jammed)",
    ),
    "flow_rate_per_tau": (
        "float64",
        "DEM: grains out / time of the last exit, per tau (NaN for the CA, whose time is in steps)",
    ),
    "cpu_s": ("float64", "CPU seconds of the realization"),
}
"""The columns every realization of either model has, with their units in their names and here.
A model that has no value for a column (the CA's time in tau) stores NaN."""

RESULT_COLUMNS = tuple(RESULT_SCHEMA)
