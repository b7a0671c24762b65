"""The project's one jit decorator.

Every compiled kernel in ``ca`` and ``dem`` uses :func:`jit` so that all of them share the
same options: cached on disk (compile once per machine, not once per process), released GIL
(realizations run on a thread pool), no fastmath (kernels must match the pure-NumPy references
in ``tests/naive.py`` bit for bit or to round-off), and NumPy's error model (no ZeroDivisionError
checks in hot loops).
"""

from __future__ import annotations

import functools

import numba

JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}

jit = functools.partial(numba.njit, **JIT_OPTIONS)
"""``numba.njit`` with the project's options; use as ``@jit`` or ``@jit(inline="always")``."""
