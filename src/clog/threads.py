"""The thread count of a batch of independent realizations (each a pure function of its state,
so the results do not depend on it)."""

from __future__ import annotations

import os


def n_threads_of(n_threads: int | None) -> int:
    """``n_threads`` checked: a positive integer, or None for every core (``os.cpu_count()``).

    ValueError for anything else (0, a negative number, a float, a bool, a string).
    """
    if n_threads is None:
        return os.cpu_count() or 1
    if isinstance(n_threads, bool) or not isinstance(n_threads, int) or n_threads < 1:
        raise ValueError(f"n_threads must be a positive integer or None, got {n_threads!r}")
    return n_threads
