"""The project's one jit decorator.

Every compiled kernel in ``ca`` and ``dem`` uses :func:`jit` so that all of them share the
same options: cached on disk (compile once per machine, not once per process), released GIL
(realizations run on a thread pool), NumPy's error model (no ZeroDivisionError checks in hot
loops), and of the fast-math flags only ``contract``: LLVM may fuse a product and a sum into
one fused multiply-add (FMA), rounded once instead of twice, where the CPU has the instruction
(x86-64 since 2013, every ARM64). No reassociation, no approximate division, square root or
transcendental, NaN and infinities kept: every operation stays IEEE, only some a * b + c round
once. The DEM settles in 0.72-0.91x the time with it (docs/dem.md, "Fused multiply-add").

What it changes: results agree with the pure-NumPy references of ``tests/naive.py`` to
round-off, not bit for bit; a DEM trajectory, being chaotic, then departs from the unfused one
after some tau, while its statistics (P_jam, discharge rates, against LAMMPS) do not move. A run
stays bit-identical for any number of threads or workers on one machine (each realization runs
its one compiled code). Across machines it is bit-identical where both fuse alike (the same
Numba, both with FMA); a CPU without FMA gives other, equally valid, trajectories. Code that
must decide exactly must not rely on ``a * b - b * a == 0`` (a fused product keeps the other's
rounding error): :mod:`clog.dem.jam` takes the arch walk's way back as 2 pi by index, not from
the sign of a cross product.
"""

from __future__ import annotations

import functools

import numba

JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": {"contract"}, "error_model": "numpy"}

jit = functools.partial(numba.njit, **JIT_OPTIONS)
"""``numba.njit`` with the project's options; use as ``@jit`` or ``@jit(inline="always")``."""
