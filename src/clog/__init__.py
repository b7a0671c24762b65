"""clog: jam probability of granular flow through a bottleneck.

The distribution ``clog`` ships four import packages:

* :mod:`clog`      shared low-level pieces (version, the project's jit decorator, random streams)
* :mod:`ca`        the lattice cellular automaton used for fast screens
* :mod:`dem`       the Numba discrete element engine used for refinement
* :mod:`pipeline`  the study store, sweeps, statistics, reports and the ``clog`` CLI
"""

__version__ = "0.1.0"
