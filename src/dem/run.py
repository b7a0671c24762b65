"""Runs of the reference protocol (:mod:`dem.protocol`): one realization, a batch, the settling
phase alone for benchmarks.

The protocol itself (placement, settling, opening, discharge, the jam checks, observers) is
:func:`dem.protocol.run_protocol`; the names below it that earlier code imported from here
(``build_system``, ``open_shutter``, ``snapshot``, ``lattice_sites``, ``DEMResult``, ``Y_EXIT``,
``run_realization``) are re-exported.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from clog.dem import integrate as ig
from clog.dem.protocol import (
    Y_EXIT,
    DEMResult,
    build_system,
    lattice_sites,
    open_shutter,
    run_protocol,
    run_realization,
    snapshot,
    steps_of,
)
from clog.dem.scene import Scene
from clog.outcomes import RESULT_SCHEMA
from clog.rng import check_states

__all__ = [
    "BATCH_KEYS", "DEMResult", "Y_EXIT", "build_system", "lattice_sites", "open_shutter",
    "run_batch", "run_protocol", "run_realization", "settle_only", "snapshot",
]  # fmt: skip

BATCH_KEYS = {
    **{k: np.dtype(t) for k, (t, _) in RESULT_SCHEMA.items()},
    "max_overlap_d": np.dtype(np.float64),
}
"""Columns of :func:`run_batch` and their dtypes: the result schema of clog.outcomes, then the
DEM's max_overlap_d (d). Each is the :class:`DEMResult` field of the same name."""


def settle_only(scene: Scene, state) -> tuple[int, float]:
    """Place and settle for scene.t_settle behind the shutter; returns (n_steps, seconds).

    The seconds are the wall time of the compiled time loop alone (placement, list building and
    compilation excluded): the figure bench/bench_dem.py turns into particle-steps per second.
    """
    s = build_system(scene, state)
    ig.kernel_for(s)
    n = steps_of(scene.t_settle, scene.dt_eff)
    t0 = time.perf_counter()
    ig.step(s, n)
    return s.steps, time.perf_counter() - t0


def run_batch(
    scene: Scene, states, n_threads: int | None = None, settle_ke: float | None = None
) -> dict[str, np.ndarray]:
    """Independent realizations, one per thread (coarse-grained), one per row of ``states``.

    states: (n, 4) uint64, one clog.rng state per realization. n_threads: None -> os.cpu_count().
    settle_ke: the early end of settling of :func:`dem.protocol.run_protocol` (None: off).
    Each realization depends only on (scene, its state), so results do not depend on n_threads.
    Returns a dict of arrays (keys and dtypes of :data:`BATCH_KEYS`), row r for states[r].
    """
    st = check_states(states)
    if n_threads is None:
        n_threads = os.cpu_count() or 1
    if not isinstance(n_threads, int) or n_threads < 1:
        raise ValueError(f"n_threads must be a positive integer, got {n_threads!r}")
    n = st.shape[0]
    out = {k: np.zeros(n, dtype=t) for k, t in BATCH_KEYS.items()}
    if n == 0:
        return out
    build_system(scene, st[0])  # compile (or load) the kernels once, before the threads start

    def one(r):
        return r, run_protocol(scene, st[r], settle_ke=settle_ke)

    with ThreadPoolExecutor(max_workers=min(n_threads, n)) as ex:
        for r, res in ex.map(one, range(n)):
            for k in BATCH_KEYS:
                out[k][r] = getattr(res, k)
    return out
