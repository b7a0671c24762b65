"""Lattice cellular automaton of a 2D funnel silo: fast screens of the jam probability.

Public API::

    CAParams(D, mu, ...)                     model parameters (ca.params)
    run_batch(params, states, n_threads)     many realizations -> dict of arrays (ca.run)
    run_realization(params, state, record)   one realization -> CAResult (ca.run)
    find_arch(lattice, geometry)             blocking arch sites or None (ca.arch)
    plot_state(result_or_lattice, ax)        matplotlib drawing (ca.plot)

The rules and their physics are in docs/ca.md and in the docstrings of ca.rules and ca.lattice.
"""

from clog.ca.arch import find_arch
from clog.ca.lattice import EMPTY, GRAIN, VOID, WALL, Geometry, geometry_for
from clog.ca.params import CAParams, hold_probability
from clog.ca.plot import plot_state
from clog.ca.run import RESULT_KEYS, CAResult, run_batch, run_realization

__all__ = [
    "CAParams",
    "CAResult",
    "EMPTY",
    "GRAIN",
    "Geometry",
    "RESULT_KEYS",
    "VOID",
    "WALL",
    "find_arch",
    "geometry_for",
    "hold_probability",
    "plot_state",
    "run_batch",
    "run_realization",
]
