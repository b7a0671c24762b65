"""Intermittent flow in the CA: a recirculating silo, clogs broken by agitation or taps.

Protocol. Fill and settle as the reference protocol (:mod:`ca.run`), in the silo of
:func:`flow_geometry` (the 60 degree funnel, or a flat-bottomed silo: a floor with the
orifice and vertical side walls), then open and run until ``avalanches + 1`` clogs have ended
(the first avalanche starts from the settled pile; the statistics discard it) or
``max_steps``. Every step (one random-sequential sweep, :func:`ca.rules.sweep`):

1. **Recirculation.** Each grain that left is put back on a uniformly random empty site of the
   silo's top row (``headroom`` rows above the fill, so the pile's height, the head, stays
   steady); a grain that finds the top row full waits for the next step.
2. **Agitation** (``sigma`` > 0, always on): every held grain loses its hold with probability
   ``sigma`` per step, and must hold again by a fresh draw (:mod:`ca.rules`, rule 3). This is
   the lattice's counterpart of the DEM's Brownian force: noise that shakes wedged grains loose
   one at a time.
3. **Tap** (``tap`` > 0): when no grain has left for more than ``gap`` steps (a clog), every
   held grain loses its hold with probability ``tap``, and again every ``gap`` steps while the
   clog lasts, as in experiments that tap (or blow air at) a clogged silo (Janda et al., EPL 84,
   44002, 2008; Lozano et al., PRL 109, 068001, 2012). tap = 1 makes every arch re-form by fresh
   draws.

A run draws its lattice registry once (:mod:`ca.lattice`: floor(D) or floor(D) + 1 orifice
sites, with P = frac(D)), so a fractional D is the mix of its two orifices only over many runs.
A clog that neither breaks lasts for ever, so one of sigma or tap must be positive. The record
is the step of every exit (:class:`clog.flow.FlowRecord`, time in CA steps, dt = 1); a clog is a
time between exits longer than ``gap`` steps (:func:`clog.flow.segment`). Idle steps (nothing
moves, no agitation) are skipped to the next tap: they cannot change the lattice.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from clog._jit import jit
from clog.ca.lattice import build_rows, fill_rows, orifice_sites, set_exit
from clog.ca.params import CAParams, _finite, _integer, row_hold_probabilities
from clog.ca.rules import hold_threshold, row_thresholds, sweep
from clog.flow import FlowRecord
from clog.outcomes import Outcome
from clog.rng import check_states, next_u64, uniform
from clog.threads import n_threads_of

SILOS = ("funnel", "flat")
"""Silo shapes: the reference funnel (walls at 60 degrees from the orifice's edges) and the
flat-bottomed silo (a floor with the orifice in its middle, vertical side walls ``width`` apart)."""

# ctl slots of the kernel (kept between calls)
S_STEP, S_N, S_LAST, S_ANY, S_ARRESTS, S_OWED, S_STATUS, S_NEXITS, S_NTAPS, S_WORK = range(10)
RUNNING, DONE, OUT_OF_TIME, BUFFER_FULL = 0, 1, 2, 3


@dataclass(frozen=True)
class CAFlowParams(CAParams):
    """The recirculating CA experiment: every field of :class:`ca.CAParams` (the rules), and

    n_grains:
        grains in the silo (1000 by default: a steady head over many avalanches).
    max_steps:
        the longest run after opening [steps].
    avalanches:
        avalanches to record after the first (the run stops when ``avalanches + 1`` clogs have
        ended), >= 1.
    gap:
        a time between exits longer than this many steps is a clog [steps], >= 1; also the
        period of the taps.
    tap:
        probability that a tap releases a held grain, in [0, 1]; 0: no taps.
    sigma:
        agitation: probability per step that a held grain loses its hold, in [0, 1]; 0: none.
    silo:
        "funnel" or "flat" (:data:`SILOS`).
    width:
        the flat silo's width [d], at least D + 2; 0 for the funnel (its rows widen to the top).
    headroom:
        rows above the fill, the top one of which receives the recirculated grains, >= 2.
    mu_wall:
        the walls' friction coefficient, >= 0 (None: the grains' mu). A grain wedged against a
        wall (the orifice's edge, a side wall, or hanging between a grain and a wall) holds
        with the friction law at mu_wall, p_hold(mu_wall) g(S_r), instead of at mu.
    """

    n_grains: int = 1000
    max_steps: int = 2_000_000
    avalanches: int = 1000
    gap: int = 20
    tap: float = 1.0
    sigma: float = 0.0
    silo: str = "funnel"
    width: float = 0.0
    headroom: int = 6
    mu_wall: float | None = None

    def __post_init__(self):
        super().__post_init__()  # its last check, _check_fits, validates this class's fields

    def _check_fits(self) -> None:
        _integer("avalanches", self.avalanches, 1)
        _integer("gap", self.gap, 1)
        _finite("tap", self.tap, lo=0.0, hi=1.0)
        _finite("sigma", self.sigma, lo=0.0, hi=1.0)
        _integer("headroom", self.headroom, 2)
        if self.mu_wall is not None:
            _finite("mu_wall", self.mu_wall, lo=0.0)
        if self.tap == 0.0 and self.sigma == 0.0:
            raise ValueError("a clog would never break: give sigma > 0 or tap > 0")
        if self.silo not in SILOS:
            raise ValueError(f"silo must be one of {', '.join(SILOS)}, got {self.silo!r}")
        _finite("width", self.width, lo=0.0)
        if self.silo == "flat" and self.width < self.D + 2.0:
            raise ValueError(
                f"the flat silo's width must be at least D + 2 = {self.D + 2:g} d,"
                f" got {self.width!r}"
            )
        if self.silo == "funnel" and self.width != 0.0:
            raise ValueError("width is the flat silo's; the funnel takes width = 0")
        flow_geometry(self, orifice_sites(self.D)[1])  # the flow's silo grows with n_grains


@dataclass(frozen=True)
class FlowGeometry:
    """The recirculating silo's lattice for an orifice of n0 sites: array shape, the orifice's
    column k0, and each row's first column ``kl[r]`` and site count ``m[r]`` (row 0: the exit
    row; the top row receives the recirculated grains)."""

    n0: int
    n_rows: int
    n_cols: int
    k0: int
    kl: np.ndarray
    m: np.ndarray


def _row_sites(params: CAFlowParams, n0: int, r: int) -> int:
    """Sites of row r >= 1: n0 in the orifice row; above it the funnel's n0 + r - 1, or the
    flat silo's full width (the most sites of the row's parity within ``width``)."""
    if r == 1 or params.silo == "funnel":
        return n0 + r - 1
    w = int(math.floor(params.width))
    return w if (w - (n0 + r - 1)) % 2 == 0 else w - 1


def flow_geometry(params: CAFlowParams, n0: int) -> FlowGeometry:
    """The silo holding ``n_grains`` at the fill fraction (with 4 sqrt(N) spare sites), plus
    ``headroom`` rows. Rows stay centred on the orifice: row r starts at column k0 + n0 - m[r]
    (k0 - (r - 1) in the funnel), which has the row's parity since m[r] = n0 + r - 1 mod 2."""
    need = params.n_grains / params.fill_fraction + 4.0 * math.sqrt(params.n_grains)
    ms, cap = [0], 0
    while cap < need:
        ms.append(_row_sites(params, n0, len(ms)))
        cap += ms[-1]
    for _ in range(params.headroom):
        ms.append(_row_sites(params, n0, len(ms)))
    n_rows = len(ms)
    m = np.array(ms, dtype=np.int64)
    k0 = int(max(m.max() - n0 + 2, 2))
    kl = k0 + n0 - m
    kl[0] = k0
    n_cols = int((kl + 2 * m).max() + 1)
    return FlowGeometry(n0, n_rows, n_cols, k0, kl.astype(np.int64), m)


@jit
def _release(pos, n, held, thr, s):
    """Each held grain of ``pos[:n]`` loses its hold when a 31-bit uniform < thr."""
    for i in range(n):
        p = pos[i]
        if held[p] != 0:
            if np.int64((next_u64(s) & np.uint64(0xFFFFFFFF)) >> np.uint64(1)) < thr:
                held[p] = 0


@jit
def _flow_steps(
    s, lat, n_cols, top, kl_top, m_top, pos, held, thr_row, thr_wall, sig_thr, tap_thr, gap,
    max_steps, max_arrests, ctl, exits, taps,
):  # fmt: skip
    """Run the recirculating discharge from the state in ``ctl`` until it is done, out of time,
    or ``exits``/``taps`` have no room for another step's entries (status BUFFER_FULL: the
    caller empties them and calls again). Entries of this call go from 0 in both buffers."""
    step = ctl[S_STEP]
    n = ctl[S_N]
    last = ctl[S_LAST]
    anyx = ctl[S_ANY]
    arrests = ctl[S_ARRESTS]
    owed = ctl[S_OWED]
    work = ctl[S_WORK]
    ne = 0
    nt = 0
    status = RUNNING
    room = exits.size - (n + owed + 1)
    while True:
        if step >= max_steps:
            status = OUT_OF_TIME
            break
        if ne > room or nt >= taps.size:
            status = BUFFER_FULL
            break
        work += n
        n, ex, mv = sweep(lat, n_cols, pos, held, n, s, thr_row, thr_wall)
        step += 1
        if ex > 0:
            for _ in range(ex):
                exits[ne] = step
                ne += 1
            if anyx != 0 and step - last > gap:
                arrests += 1
            anyx = 1
            last = step
            owed += ex
            if arrests >= max_arrests:
                status = DONE
                break
        tries = 0
        while owed > 0 and tries < 2 * m_top:
            q = np.int64(((next_u64(s) >> np.uint64(32)) * np.uint64(m_top)) >> np.uint64(32))
            c = top * n_cols + kl_top + 2 * q
            tries += 1
            if lat[c] == 0:
                lat[c] = 1
                pos[n] = c
                n += 1
                owed -= 1
        if sig_thr > 0:
            _release(pos, n, held, sig_thr, s)
        quiet = step - last
        if tap_thr > 0 and quiet > gap:
            if mv == 0 and sig_thr == 0 and owed == 0 and (quiet - 1) % gap != 0:
                # nothing can move before the next tap: go straight to it
                nxt = step + gap - (quiet - 1) % gap
                step = min(nxt, max_steps)
                quiet = step - last
            if (quiet - 1) % gap == 0:
                taps[nt] = step
                nt += 1
                _release(pos, n, held, tap_thr, s)
    ctl[S_STEP] = step
    ctl[S_N] = n
    ctl[S_LAST] = last
    ctl[S_ANY] = anyx
    ctl[S_ARRESTS] = arrests
    ctl[S_OWED] = owed
    ctl[S_STATUS] = status
    ctl[S_NEXITS] = ne
    ctl[S_NTAPS] = nt
    ctl[S_WORK] = work


@jit
def _fill_and_settle(s, lat, n_rows, n_cols, k0, n0, kl, m, n_grains, phi_thr, settle_steps,
                     pos, held, buf, thr_row, thr_wall):  # fmt: skip
    """The closed silo filled and settled (until a step moves nothing); returns the grains."""
    build_rows(lat, n_rows, n_cols, k0, n0, kl, m, True)
    n = fill_rows(lat, n_rows, n_cols, kl, m, n_grains, phi_thr, s, pos, buf)
    held[:] = 0
    for _ in range(settle_steps):
        n, ex, mv = sweep(lat, n_cols, pos, held, n, s, thr_row, thr_wall)
        if mv == 0:
            break
    set_exit(lat, n_cols, k0, n0, False)
    return n


def flow_thresholds(params: CAFlowParams, n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The rows' holding thresholds of a grain wedged between grains (the grains' mu) and of
    one wedged against a wall (the friction law at ``mu_wall``; the same array when it is None).
    A wedge against a wall has a grain-wall contact, which slips first when mu_wall < mu."""
    thr_row = row_thresholds(row_hold_probabilities(params, n_rows))
    if params.mu_wall is None or params.mu_wall == params.mu:
        return thr_row, thr_row
    wall = dataclasses.replace(params, mu=float(params.mu_wall))
    return thr_row, row_thresholds(row_hold_probabilities(wall, n_rows))


def _buffers(g: FlowGeometry, n_grains: int):
    lat = np.empty(g.n_rows * g.n_cols, np.uint8)
    pos = np.empty(n_grains + 1, np.int64)
    held = np.zeros(g.n_rows * g.n_cols, np.uint8)
    buf = np.empty(int(g.m.max()) + 1, np.int64)
    return lat, pos, held, buf


def run_flow(params: CAFlowParams, state, chunk: int = 1 << 16) -> FlowRecord:
    """One recirculating realization from the xoshiro ``state`` (uint64[4], copied): the
    module's protocol. ``chunk``: exits buffered per kernel call (the result does not depend
    on it)."""
    if not isinstance(params, CAFlowParams):
        raise ValueError(f"params must be a ca.CAFlowParams, got {type(params).__name__}")
    st = np.asarray(state)
    if st.dtype != np.uint64 or st.shape != (4,) or not st.any():
        raise ValueError("state must be a nonzero uint64 array of shape (4,)")
    s = st.copy()
    c0 = time.thread_time()
    n_lo, n_hi, frac = orifice_sites(params.D)
    n0 = n_hi if uniform(s) < frac else n_lo
    g = flow_geometry(params, n0)
    thr_row, thr_wall = flow_thresholds(params, g.n_rows)
    lat, pos, held, buf = _buffers(g, params.n_grains)
    n = _fill_and_settle(
        s, lat, g.n_rows, g.n_cols, g.k0, n0, g.kl, g.m, params.n_grains,
        hold_threshold(params.fill_fraction), params.settle_steps, pos, held, buf, thr_row,
        thr_wall,
    )  # fmt: skip
    ctl = np.zeros(10, np.int64)
    ctl[S_N] = n
    top = g.n_rows - 1
    exits = np.empty(chunk + params.n_grains + 2, np.int64)
    taps = np.empty(max(16, chunk // 16), np.int64)
    got_e, got_t = [], []
    while True:
        _flow_steps(
            s, lat, g.n_cols, top, int(g.kl[top]), int(g.m[top]), pos, held, thr_row, thr_wall,
            hold_threshold(params.sigma), hold_threshold(params.tap), params.gap,
            params.max_steps, params.avalanches + 1, ctl, exits, taps,
        )  # fmt: skip
        got_e.append(exits[: ctl[S_NEXITS]].copy())
        got_t.append(taps[: ctl[S_NTAPS]].copy())
        if ctl[S_STATUS] != BUFFER_FULL:
            break
    outcome = Outcome.FLOWED if ctl[S_STATUS] == DONE else Outcome.TIMEOUT
    return FlowRecord(
        exit_steps=np.concatenate(got_e),
        end_step=int(ctl[S_STEP]),
        dt=1.0,
        outcome=int(outcome),
        tap_steps=np.concatenate(got_t),
        cpu_s=time.thread_time() - c0,
        n_grains=params.n_grains,
    )


def run_flow_batch(params: CAFlowParams, states, n_threads: int | None = 1) -> list[FlowRecord]:
    """:func:`run_flow` for each row of ``states`` ((n, 4) uint64) on ``n_threads`` threads
    (None: all cores); the records do not depend on the number of threads."""
    st = check_states(states)
    n_threads = n_threads_of(n_threads)
    if n_threads == 1 or st.shape[0] < 2:
        return [run_flow(params, row) for row in st]
    with ThreadPoolExecutor(max_workers=min(n_threads, st.shape[0])) as ex:
        return list(ex.map(lambda row: run_flow(params, row), st))
