"""One CA realization and batches of them.

Protocol (the reference scene's, on the lattice): random fill of N grains into the funnel with
the orifice closed (:func:`ca.lattice.fill_lattice`), settling by the same rules
(:func:`ca.rules.sweep`) until a step moves no grain, opening, discharge. Outcome codes are
:mod:`clog.outcomes`:

- FLOWED when the silo is empty;
- JAMMED when no grain has left for ``jam_window`` steps and a blocking arch spans the orifice
  (:func:`ca.arch.arch_sites`); the arch test runs every ``jam_window`` quiet steps;
- TIMEOUT after ``max_steps`` discharge steps otherwise.

With ``record``, a jammed run goes on (after its observables are fixed) until no grain moves,
so that its final lattice shows the pile come to rest on the arch.

A step that moves no grain leaves a state that no later step changes (every grain that could
fall is wedged and holds, and no resting grain can roll). The run then ends at once with the
outcome and step count that the window rule would give, so jammed runs cost no idle sweeps.

Per realization it records outcome, grains discharged, discharge steps (for a jam: the step at
which it is declared, last exit + a multiple of ``jam_window``; otherwise the steps run),
grains remaining, arch size (0 if none) and CPU seconds. ``cpu_s`` in :func:`run_batch` is the
measured thread CPU time of each chunk of realizations shared out in proportion to each
realization's grain updates (grain visits, settling included), since compiled code cannot read a
clock; :func:`run_realization` times its one realization directly.
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from clog._jit import jit
from clog.ca.arch import arch_sites
from clog.ca.lattice import (
    Geometry,
    build_lattice,
    fill_lattice,
    geometry_for,
    orifice_sites,
    set_exit,
)
from clog.ca.params import CAParams, row_hold_probabilities, row_hold_table
from clog.ca.rules import HOLD_SCALE, hold_threshold, row_thresholds, sweep
from clog.outcomes import Outcome
from clog.rng import check_states as _check_states
from clog.rng import uniform
from clog.threads import n_threads_of

FLOWED = int(Outcome.FLOWED)  # plain integers inside the compiled kernels
JAMMED = int(Outcome.JAMMED)
TIMEOUT = int(Outcome.TIMEOUT)


@jit
def realize(
    s, n_lo, frac, n_rows, n_cols, k0, n_grains, phi_thr, thr_row, window,
    max_steps, settle_steps, lat, pos, held, buf, stack, arch_out, frames, frame_steps, rec,
):  # fmt: skip
    """Run one realization from xoshiro state ``s`` (advanced in place) in the given buffers.

    Returns (outcome, n_out, steps, remaining, arch_size, grain_updates, n0, n_frames,
    last_exit), last_exit being the discharge step of the last grain's exit (0 if none left);
    the final state is left in ``lat`` and the arch's flat sites in ``arch_out``.
    With ``rec`` it stores subsampled lattice frames (doubling the interval when full).
    """
    n0 = n_lo + 1 if uniform(s) < frac else n_lo
    build_lattice(lat, n_rows, n_cols, k0, n0, True)
    n = fill_lattice(lat, n_rows, n_cols, k0, n0, n_grains, phi_thr, s, pos, buf)
    held[:] = 0
    work = np.int64(0)
    for _ in range(settle_steps):
        work += n
        n, ex, mv = sweep(lat, n_cols, pos, held, n, s, thr_row, thr_row)
        if mv == 0:
            break
    set_exit(lat, n_cols, k0, n0, False)
    n_frames = 0
    every = 1
    cap = frames.shape[0]
    if rec:
        frames[0, :] = lat
        frame_steps[0] = 0
        n_frames = 1
    outcome = TIMEOUT
    arch = 0
    step = 0
    last_exit = 0
    while step < max_steps:
        work += n
        n, ex, mv = sweep(lat, n_cols, pos, held, n, s, thr_row, thr_row)
        step += 1
        if ex > 0:
            last_exit = step
        if rec and mv > 0 and step % every == 0:  # a step that moved nothing adds no frame
            if n_frames == cap:
                for q in range(cap // 2):
                    frames[q, :] = frames[2 * q, :]
                    frame_steps[q] = frame_steps[2 * q]
                n_frames = cap // 2
                every *= 2
            if step % every == 0:
                frames[n_frames, :] = lat
                frame_steps[n_frames] = step
                n_frames += 1
        if n == 0:
            outcome = FLOWED
            break
        quiet = step - last_exit
        if mv == 0 or quiet % window == 0 and quiet > 0:
            k = arch_sites(lat, n_rows, n_cols, stack, arch_out)
            if k > 0:
                outcome = JAMMED
                arch = k
                if quiet % window != 0:
                    step += window - quiet % window
                break
            if mv == 0:
                step = max_steps
                break
    n_left = n
    if rec and outcome == JAMMED:
        # for the pictures only: let the grains still falling onto the arch come to rest (the
        # arch is held, so nothing leaves); the recorded observables are those above
        for _ in range(settle_steps):
            n, ex, mv = sweep(lat, n_cols, pos, held, n, s, thr_row, thr_row)
            if mv == 0:
                break
            if n_frames < cap:
                frames[n_frames, :] = lat
                frame_steps[n_frames] = frame_steps[n_frames - 1] + every
                n_frames += 1
    return outcome, n_grains - n_left, step, n_left, arch, work, n0, n_frames, last_exit


@jit
def realize_many(
    states, n_lo, frac, n_rows, n_cols, k0, n_grains, phi_thr, thr_row, window,
    max_steps, settle_steps, outcome, n_out, steps, remaining, arch_size, work, last_exit,
):  # fmt: skip
    """Run ``realize`` for every row of ``states``, writing the result arrays; buffers are
    allocated once per call, none inside the step loop."""
    n_cells = n_rows * n_cols
    lat = np.empty(n_cells, dtype=np.uint8)
    pos = np.empty(n_grains, dtype=np.int64)
    held = np.empty(n_cells, dtype=np.uint8)
    buf = np.empty(n_cols, dtype=np.int64)
    stack = np.empty(n_cells, dtype=np.int64)
    arch_out = np.empty(n_cells, dtype=np.int64)
    frames = np.empty((1, n_cells), dtype=np.uint8)
    frame_steps = np.empty(1, dtype=np.int64)
    s = np.empty(4, dtype=np.uint64)
    for i in range(states.shape[0]):
        s[:] = states[i]
        o, no, st, rem, ar, w, _, _, le = realize(
            s, n_lo, frac, n_rows, n_cols, k0, n_grains, phi_thr, thr_row, window,
            max_steps, settle_steps, lat, pos, held, buf, stack, arch_out, frames, frame_steps,
            False,
        )  # fmt: skip
        outcome[i] = o
        n_out[i] = no
        steps[i] = st
        remaining[i] = rem
        arch_size[i] = ar
        work[i] = w
        last_exit[i] = le


@jit
def realize_points(
    states, counts, iargs, fargs, thr, outcome, n_out, steps, remaining, arch_size, work,
    last_exit,
):  # fmt: skip
    """``realize`` for ``counts[p]`` consecutive rows of ``states`` at each point p in turn, the
    point's scalars in row p of ``iargs`` (the integers of :func:`kernel_args`, in order),
    ``fargs`` (its one float, frac) and ``thr`` (its row thresholds, thr_row, padded to the
    widest point): many points in one call, buffers sized once for the largest.
    """
    m = counts.size
    max_cells = 1
    max_cols = 1
    max_grains = 1
    for p in range(m):
        max_cells = max(max_cells, iargs[p, 1] * iargs[p, 2])
        max_cols = max(max_cols, iargs[p, 2])
        max_grains = max(max_grains, iargs[p, 4])
    lat_all = np.empty(max_cells, dtype=np.uint8)
    pos_all = np.empty(max_grains, dtype=np.int64)
    held_all = np.empty(max_cells, dtype=np.uint8)
    buf_all = np.empty(max_cols, dtype=np.int64)
    stack_all = np.empty(max_cells, dtype=np.int64)
    arch_all = np.empty(max_cells, dtype=np.int64)
    frame_steps = np.empty(1, dtype=np.int64)
    s = np.empty(4, dtype=np.uint64)
    i = 0
    for p in range(m):
        n_rows = iargs[p, 1]
        n_cols = iargs[p, 2]
        n_grains = iargs[p, 4]
        nc = n_rows * n_cols
        lat = lat_all[:nc]
        held = held_all[:nc]
        stack = stack_all[:nc]
        arch_out = arch_all[:nc]
        pos = pos_all[:n_grains]
        buf = buf_all[:n_cols]
        frames = np.empty((1, nc), dtype=np.uint8)
        for _ in range(counts[p]):
            s[:] = states[i]
            o, no, st, rem, ar, w, _, _, le = realize(
                s, iargs[p, 0], fargs[p], n_rows, n_cols, iargs[p, 3], n_grains, iargs[p, 5],
                thr[p], iargs[p, 6], iargs[p, 7], iargs[p, 8],
                lat, pos, held, buf, stack, arch_out, frames, frame_steps, False,
            )  # fmt: skip
            outcome[i] = o
            n_out[i] = no
            steps[i] = st
            remaining[i] = rem
            arch_size[i] = ar
            work[i] = w
            last_exit[i] = le
            i += 1


def kernel_args(params: CAParams) -> tuple:
    """Arguments the kernels take for ``params``: (n_lo, frac, n_rows, n_cols, k0, n_grains,
    phi_thr, thr_row, window, max_steps, settle_steps); ``thr_row[r]`` (int64 array) is the
    holding threshold of lattice row r (:func:`ca.params.row_hold_probabilities`)."""
    n_lo, _, frac = orifice_sites(params.D)
    g = geometry_for(params)
    thr_row = row_thresholds(row_hold_probabilities(params, g.n_rows))
    return (
        n_lo, float(frac), g.n_rows, g.n_cols, g.k0, params.n_grains,
        hold_threshold(params.fill_fraction), thr_row, params.jam_window,
        params.max_steps, params.settle_steps,
    )  # fmt: skip


N_INT_ARGS = 9
"""Integers of :func:`kernel_args` in a row of ``iargs``: n_lo, n_rows, n_cols, k0, n_grains,
phi_thr, window, max_steps, settle_steps."""


class GridArgs:
    """:func:`kernel_args` over a (D, mu) grid, as the arrays :func:`run_points` takes.

    The geometry is computed once per D of ``D_axis`` (it depends on D alone); the rows'
    holding thresholds of the points asked for, with :func:`ca.params.row_hold_table` (they
    depend on mu and, with the span limit, on D), so :meth:`rows` assembles any points' rows by
    index. ``base`` gives every other field; the grid's points must be valid CAParams.
    """

    def __init__(self, base: CAParams, D_axis, mu_axis):
        self.base = base
        self.D = np.asarray(D_axis, dtype=np.float64).reshape(-1)
        self.mu = np.asarray(mu_axis, dtype=np.float64).reshape(-1)
        by_D = [kernel_args(dataclasses.replace(base, D=float(d), mu=0.0)) for d in self.D]
        ints = [[a[0], a[2], a[3], a[4], a[5], a[6], a[8], a[9], a[10]] for a in by_D]
        self.ia_D = np.array(ints, dtype=np.int64).reshape(-1, N_INT_ARGS)
        self.fa_D = np.array([a[1] for a in by_D], dtype=np.float64)
        self.n_rows = int(self.ia_D[:, 1].max()) if self.D.size else 1

    def rows(self, iD, imu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(int64 (m, 9): the integers of :func:`kernel_args` in order, :data:`N_INT_ARGS`;
        float64 (m,): frac; int64 (m, rows): thr_row, padded) of the points (D_axis[iD[i]],
        mu_axis[imu[i]])."""
        iD = np.asarray(iD, dtype=np.intp)
        imu = np.asarray(imu, dtype=np.intp)
        p = row_hold_table(self.base, self.D[iD], self.mu[imu], self.n_rows)
        thr = (np.clip(p, 0.0, 1.0) * HOLD_SCALE).astype(np.int64)  # = hold_threshold, exactly
        return self.ia_D[iD], self.fa_D[iD], thr


def grid_kernel_args(base: CAParams, D, mu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`kernel_args` of ``replace(base, D=D[i], mu=mu[i])`` for every i (:class:`GridArgs`
    over the distinct values)."""
    uD, iD = np.unique(np.asarray(D, dtype=np.float64), return_inverse=True)
    umu, imu = np.unique(np.asarray(mu, dtype=np.float64), return_inverse=True)
    return GridArgs(base, uD, umu).rows(iD.reshape(-1), imu.reshape(-1))


def run_points(iargs, fargs, thr, counts, states: np.ndarray) -> dict[str, np.ndarray]:
    """Realizations of several points in one compiled call, on this thread: ``counts[p]``
    consecutive rows of ``states`` at the point whose :func:`kernel_args` are row p of
    (``iargs``, ``fargs``, ``thr``) (:func:`grid_kernel_args`). Returns the arrays of
    :func:`run_batch` (row order of ``states``); ``cpu_s`` is the call's thread CPU time
    shared out by grain updates. Each realization gives the same result as in :func:`run_batch`."""
    states = _check_states(states)
    counts = np.ascontiguousarray(counts, dtype=np.int64)
    iargs = np.ascontiguousarray(iargs, dtype=np.int64)
    fargs = np.ascontiguousarray(fargs, dtype=np.float64)
    thr = np.ascontiguousarray(thr, dtype=np.int64)
    n = states.shape[0]
    m = counts.size
    if iargs.shape != (m, N_INT_ARGS) or fargs.shape != (m,) or thr.ndim != 2 or len(thr) != m:
        raise ValueError(
            f"iargs must be (m, {N_INT_ARGS}), fargs (m,) and thr (m, rows), one row per entry"
            " of counts"
        )
    if m and (thr.shape[1] < iargs[:, 1]).any():
        raise ValueError("thr must have a threshold for every lattice row of each point")
    if counts.sum() != n or (counts < 0).any():
        raise ValueError(f"counts must be non-negative and sum to the {n} states")
    outcome = np.empty(n, dtype=np.int8)
    n_out = np.empty(n, dtype=np.int32)
    steps = np.empty(n, dtype=np.int64)
    remaining = np.empty(n, dtype=np.int32)
    arch_size = np.empty(n, dtype=np.int32)
    work = np.empty(n, dtype=np.int64)
    last_exit = np.empty(n, dtype=np.int64)
    t0 = time.thread_time()
    realize_points(
        states, counts, iargs, fargs, thr, outcome, n_out, steps, remaining, arch_size, work,
        last_exit,
    )  # fmt: skip
    dt = time.thread_time() - t0
    w = work.astype(np.float64)
    cpu_s = dt * w / w.sum() if n else np.zeros(0)
    return {
        "outcome": outcome,
        "n_out": n_out,
        "n_steps": steps,
        "t_jam_steps": np.where(outcome == JAMMED, last_exit, np.nan),
        "remaining": remaining,
        "arch_size": arch_size,
        "cpu_s": cpu_s,
    }


def _check_params(params) -> CAParams:
    if not isinstance(params, CAParams):
        raise ValueError(f"params must be a CAParams, got {type(params).__name__}")
    return params


RESULT_KEYS = ("outcome", "n_out", "n_steps", "t_jam_steps", "remaining", "arch_size", "cpu_s")


def run_batch(
    params: CAParams, states: np.ndarray, n_threads: int | None = None
) -> dict[str, np.ndarray]:
    """Run one realization per row of ``states`` (uint64 (n, 4) xoshiro states) at ``params``.

    Realizations run in chunks on a pool of ``n_threads`` threads (default: all cores) over the
    GIL-free kernel; each is a pure function of (params, its state), so every result but
    ``cpu_s`` is bit-identical whatever ``n_threads``. Returns arrays of length n: outcome (int8,
    :class:`clog.outcomes.Outcome`), n_out (int32), n_steps (int64: discharge steps run, for a
    jam the step it is declared), t_jam_steps (float64: the step of the last exit before a jam,
    NaN unless jammed), remaining (int32), arch_size (int32), cpu_s (float64; chunk CPU time
    apportioned by grain updates). The keys are those of :data:`clog.outcomes.RESULT_SCHEMA`
    that the CA has.
    """
    params = _check_params(params)
    states = _check_states(states)
    n_threads = n_threads_of(n_threads)
    n = states.shape[0]
    args = kernel_args(params)
    outcome = np.empty(n, dtype=np.int8)
    n_out = np.empty(n, dtype=np.int32)
    steps = np.empty(n, dtype=np.int64)
    remaining = np.empty(n, dtype=np.int32)
    arch_size = np.empty(n, dtype=np.int32)
    work = np.empty(n, dtype=np.int64)
    last_exit = np.empty(n, dtype=np.int64)
    cpu_s = np.zeros(n, dtype=np.float64)

    def chunk(bounds):
        a, b = bounds
        t0 = time.thread_time()
        realize_many(
            states[a:b], *args, outcome[a:b], n_out[a:b], steps[a:b], remaining[a:b],
            arch_size[a:b], work[a:b], last_exit[a:b],
        )  # fmt: skip
        dt = time.thread_time() - t0
        w = work[a:b].astype(np.float64)
        cpu_s[a:b] = dt * w / w.sum()

    if n:
        n_threads = min(n_threads, n)
        n_chunks = min(n, 4 * n_threads) if n_threads > 1 else 1
        edges = np.linspace(0, n, n_chunks + 1).round().astype(int)
        bounds = list(zip(edges[:-1], edges[1:], strict=True))
        if n_threads == 1:
            for bd in bounds:
                chunk(bd)
        else:
            with ThreadPoolExecutor(n_threads) as ex:
                list(ex.map(chunk, bounds))
    return {
        "outcome": outcome,
        "n_out": n_out,
        "n_steps": steps,
        "t_jam_steps": np.where(outcome == JAMMED, last_exit, np.nan),
        "remaining": remaining,
        "arch_size": arch_size,
        "cpu_s": cpu_s,
    }


@dataclass(frozen=True)
class CAResult:
    """One realization. Scalars as in :func:`run_batch`; with ``record``: ``frames`` (F, n_rows,
    n_cols) uint8 lattice states from the opening on (subsampled, interval doubling when the
    buffer fills), ``frame_steps`` (F,) their discharge steps, ``lattice`` the final state,
    ``arch`` its (k, 2) arch sites or None, ``geometry`` the lattice geometry (walls)."""

    outcome: int
    n_out: int
    n_steps: int
    t_jam_steps: float
    remaining: int
    arch_size: int
    cpu_s: float
    geometry: Geometry
    lattice: np.ndarray | None = field(default=None, repr=False)
    frames: np.ndarray | None = field(default=None, repr=False)
    frame_steps: np.ndarray | None = field(default=None, repr=False)
    arch: np.ndarray | None = field(default=None, repr=False)


def run_realization(
    params: CAParams, state: np.ndarray, record: bool = False, max_frames: int = 256
) -> CAResult:
    """Run one realization from the xoshiro state ``state`` (uint64 (4,)); the same state gives
    the same result as the matching row of :func:`run_batch`. ``record`` keeps up to
    ``max_frames`` lattice frames, the final lattice and the arch."""
    params = _check_params(params)
    states = _check_states(np.asarray(state).reshape(1, -1) if np.ndim(state) == 1 else state)
    if states.shape[0] != 1:
        raise ValueError(f"state must be one uint64 xoshiro state (4,), got {states.shape}")
    if not (isinstance(max_frames, int) and max_frames >= 2):
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    args = kernel_args(params)
    g = geometry_for(params)
    n_cells = g.n_rows * g.n_cols
    lat = np.empty(n_cells, dtype=np.uint8)
    pos = np.empty(params.n_grains, dtype=np.int64)
    held = np.empty(n_cells, dtype=np.uint8)
    buf = np.empty(g.n_cols, dtype=np.int64)
    stack = np.empty(n_cells, dtype=np.int64)
    arch_out = np.empty(n_cells, dtype=np.int64)
    n_fr = max_frames if record else 1
    frames = np.empty((n_fr, n_cells), dtype=np.uint8)
    frame_steps = np.empty(n_fr, dtype=np.int64)
    s = states[0].copy()
    t0 = time.thread_time()
    o, no, st, rem, ar, _, n0, nf, le = realize(
        s, *args, lat, pos, held, buf, stack, arch_out, frames, frame_steps, bool(record)
    )
    dt = time.thread_time() - t0
    geom = Geometry(n0=int(n0), n_rows=g.n_rows, n_cols=g.n_cols, k0=g.k0, D=params.D)
    extra = {}
    if record:
        shape = (g.n_rows, g.n_cols)
        arch = None
        if ar > 0:
            rows, cols = np.divmod(arch_out[:ar], g.n_cols)
            order = np.lexsort((rows, cols))
            arch = np.stack([rows[order], cols[order]], axis=1)
        extra = {
            "lattice": lat.reshape(shape).copy(),
            "frames": frames[:nf].reshape((nf, *shape)).copy(),
            "frame_steps": frame_steps[:nf].copy(),
            "arch": arch,
        }
    return CAResult(
        outcome=int(o), n_out=int(no), n_steps=int(st),
        t_jam_steps=float(le) if o == JAMMED else float("nan"), remaining=int(rem),
        arch_size=int(ar), cpu_s=float(dt), geometry=geom, **extra,
    )  # fmt: skip
