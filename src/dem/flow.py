"""A recirculating silo for intermittent flow: many avalanches per run (docs/avalanches.md).

The pile is placed and settled behind the shutter as in the reference protocol
(:mod:`dem.protocol`); then the shutter opens and the discharge runs for up to ``t_run``, with
three additions, done from Python between short chunks of time steps (the compiled loop is the
reference one):

* **Recirculation.** A grain whose centre falls below the exit height (protocol.Y_EXIT = -2 d)
  is removed by the kernel (alive = 0) and, at the end of the chunk, put back above the pile
  (:func:`reinsert`): at rest, at a uniformly random point of the band REINSERT_BAND d high just
  under the lid (its top REINSERT_CLEAR d below the lid's contact), across the silo's whole
  inner width (REINSERT_CLEAR d off the walls), at least REINSERT_CLEAR d from every live grain.
  Up to REINSERT_TRIES points are drawn per grain and check; a grain that finds none waits for
  the next chunk. Its wall shear histories are cleared; its pair histories need no clearing
  (the neighbour list dropped its pairs when it left), and the list is rebuilt at the next step.
  Its force F(t) is 0 (true at rest and out of contact, less the Brownian kick of that one
  step, which it misses).
  So the number of grains inside is n_grains less those that left during the current chunk.
* **Exit record.** The kernel writes the step of each exit (System.tout); every exit of the
  discharge is recorded exactly, in steps since the opening (the run's FlowRecord).
* **Agitation.** A clog is a time between consecutive exits longer than ``gap``
  (clog.flow.segment). Brownian forces (sigma > 0) act all the time. With tap > 0, a clog is
  tapped (:func:`tap_kick`, every live grain's velocity kicked) once ``gap`` has passed since
  the last exit (or the opening) with no live grain below the orifice (centre below y = 0: a
  grain on its way out, so the orifice is not blocked), and again every ``gap`` while no grain
  leaves. In steps: the first tap is due at t0 + P, t0 the last exit, P = floor(gap / dt) + 1
  (the first step at which the time since the exit exceeds gap), each next one P after the
  last; a tap due while a grain is below the orifice is put off to the first chunk's end at
  which none is (at the opening, the pile's first grains need ~2.2 tau from rest on the
  shutter to the exit height, longer than the default gap: without this rule every run would
  be tapped once as it opens). An arrest broken after k taps lasts more than k P steps.

The run stops when ``avalanches + 1`` arrests have ended (the first avalanche, from the settled
pile, is discarded by the statistics: Janda et al., EPL 84, 44002, 2008; Zuriguel et al.,
Sci. Rep. 4, 7324, 2014), at the end of the chunk of the exit that ended the last one (so its
avalanche is incomplete), or when t_run is reached. A run is a pure function of (scene, state):
the placement and the Brownian noise draw from the state as in the reference protocol, the
reinsertion points and the taps from a third stream derived from it (:func:`flow_stream`).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from clog import outcomes
from clog._jit import jit
from clog.dem import integrate as ig
from clog.dem.protocol import _check_state, build_system, open_shutter, steps_of
from clog.dem.scene import Scene, _positive
from clog.dem.walls import FLAT, FUNNEL, silo_of
from clog.flow import FlowRecord
from clog.rng import check_states, uniform, ziggurat_normal

CHUNK_TAU = 0.02
"""Time (tau) between two reinsertion checks (at most gap / 4): the reinsertion lag."""

REINSERT_BAND = 2.0
"""Height (d) of the band under the lid where grains are put back."""

REINSERT_CLEAR = 0.05
"""Clearance (d) of a reinserted grain from the lid, the walls and every live grain."""

REINSERT_TRIES = 32
"""Random points drawn for one grain at one check before it waits for the next."""

TAP_SPREAD = 0.5
"""Standard deviation of the tap's random component per axis, in units of the tap."""

_FLOW_TAG = 0x666C6F77  # "flow": the entropy word that sets the flow stream apart


@dataclass(frozen=True)
class FlowScene(Scene):
    """A recirculating silo, funnel or flat-bottomed (units d, m, g, tau; Scene's fields and:

    avalanches: avalanches to record after the first (which starts from the settled pile and is
        discarded): the run stops once avalanches + 1 arrests have ended.
    gap: a time between consecutive exits longer than gap (tau) is a clog (an arrest); it is
        also the tap's trigger and period.
    tap: tap strength (d/tau): when no grain has left for gap, every live grain's velocity jumps
        by tap (TAP_SPREAD xi_x, 1 + TAP_SPREAD xi_y), xi standard normal (:func:`tap_kick`);
        0: no tap.
    t_run: longest discharge (tau). The default 2000 tau holds of order a hundred avalanches
        where clogs are frequent (D ~ 3 d at mu = 0.5: tens of grains per avalanche at ~3
        grains/tau, plus the arrests); a wider orifice needs longer.
    n_grains: 1000 (the mode's minimum default); wall_height: 50 d, room for the placement
        lattice of 1000 grains at D >= 1 d (the pile settles about 38 d high at D = 5 d),
        leaving ~10 d above it for the reinserted grains to fall through.
    silo: "funnel" (the reference scene's, default) or "flat": a flat-bottomed silo, a floor
        along y = 0 with the orifice D in its middle and vertical side walls at x = -+width/2
        up to wall_height (dem.walls.Silo; wall_angle_deg is then unused).
    width: the flat silo's inner width (d; > D + 2: a grain's room on the floor on each side);
        the default 36 d holds the placement lattice of 1000 grains below wall_height = 50 d.
    mu_wall: grain-wall Coulomb friction (None: mu, bit for bit the same run).
    Unused in this mode: t_max, jam_window, t_remaining (the run lasts t_run; clogs are found
    by gap, not by the jam check). run_protocol accepts a FlowScene too (the reference protocol
    in a flat silo, or with its own wall friction).

    A clog must be breakable: sigma > 0 or tap > 0 (else ValueError).
    """

    n_grains: int = 1000
    wall_height: float = 50.0
    avalanches: int = 100
    gap: float = 2.0
    tap: float = 0.0
    t_run: float = 2000.0
    silo: str = FUNNEL
    width: float = 36.0
    mu_wall: float | None = None

    def __post_init__(self):
        super().__post_init__()
        a = self.avalanches
        if not isinstance(a, int) or isinstance(a, bool) or a < 1:
            raise ValueError(f"avalanches must be an integer >= 1, got {a!r}")
        _positive("gap", self.gap)
        _positive("tap", self.tap, allow_zero=True)
        _positive("t_run", self.t_run)
        if self.sigma == 0.0 and self.tap == 0.0:
            raise ValueError("a clog would never break: give sigma > 0 or tap > 0")
        if self.silo not in (FUNNEL, FLAT):
            raise ValueError(f"silo must be {FUNNEL!r} or {FLAT!r}, got {self.silo!r}")
        _positive("width", self.width)
        if self.silo == FLAT and not self.width > self.D + 2.0:
            raise ValueError(
                f"width must exceed D + 2 (room on the floor beside the orifice), got "
                f"width={self.width!r} with D={self.D!r}"
            )
        if self.mu_wall is not None:
            _positive("mu_wall", self.mu_wall, allow_zero=True)

    @property
    def gap_steps(self) -> float:
        """gap in time steps (float), the threshold of clog.flow.segment."""
        return self.gap / self.dt_eff

    @property
    def tap_period(self) -> int:
        """Steps P between a clog's last exit and its first tap, and between taps:
        floor(gap / dt) + 1, the first step at which the time since the exit exceeds gap."""
        return int(math.floor(self.gap_steps)) + 1


@dataclass(frozen=True)
class FlowEvent:
    """What a :func:`run_flow` observer is told after each chunk (read the system, never write).

    step: steps since the opening. inserted: grains put back at the end of this chunk (their
    state is as placed). pending: grains that left and wait to be put back. tapped: a tap was
    given at this step. exits: exits recorded so far.
    """

    step: int
    system: ig.System = field(repr=False)
    scene: FlowScene = field(repr=False)
    inserted: np.ndarray = field(repr=False)
    pending: np.ndarray = field(repr=False)
    tapped: bool
    exits: int


def flow_stream(state) -> np.ndarray:
    """The run's stream for the reinsertion points and the taps (uint64[4]): the words of
    ``SeedSequence(entropy=(tag, *state))``, independent of the placement and noise streams
    that dem.protocol draws from the same state."""
    st = _check_state(state)
    ss = np.random.SeedSequence(entropy=(_FLOW_TAG, *(int(v) for v in st)))
    out = ss.generate_state(4, dtype=np.uint64)
    if not out.any():
        out[0] = 1
    return out


@jit
def _reinsert(gr, alive, wsx, n_wmax, idx, y_top, band, a, b, c, clear, tries, rng, placed):
    """Put back each grain idx[k] at a free random point (module doc); placed[k] = 1 if done.

    gr rows as dem.integrate (x 0, y 1, vx 2, vy 3, w 4, fx 5, fy 6, tq 7, rad 8, vxp 12,
    vyp 13, wp 14). Returns the number placed.
    """
    n = gr.shape[1]
    x = gr[0]
    y = gr[1]
    rad = gr[8]
    m = 0
    for k in range(idx.size):
        i = idx[k]
        ri = rad[i]
        placed[k] = 0
        for _ in range(tries):
            yi = y_top - ri - band * uniform(rng)
            hw = a + b * yi - c * ri - clear
            xi = (2.0 * uniform(rng) - 1.0) * hw
            free = hw > 0.0
            for j in range(n):
                if alive[j] and j != i and free:
                    dx = xi - x[j]
                    dy = yi - y[j]
                    rc = ri + rad[j] + clear
                    if dx * dx + dy * dy < rc * rc:
                        free = False
            if free:
                x[i] = xi
                y[i] = yi
                for r in (2, 3, 4, 5, 6, 7, 12, 13, 14):
                    gr[r, i] = 0.0
                for w in range(n_wmax):
                    wsx[i * n_wmax + w] = 0.0
                alive[i] = 1
                placed[k] = 1
                m += 1
                break
    return m


def reinsert(s: ig.System, scene: Scene, idx, rng) -> np.ndarray:
    """Put the dead grains ``idx`` back under the lid (module doc), drawing from ``rng``
    (uint64[4], advanced in place); flags the neighbour list for a rebuild. Returns a bool
    array: which of them were placed (the others found no free point and stay dead)."""
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= s.alive.size or s.alive[idx].any()):
        raise ValueError("idx must hold indices of grains that have left (alive = 0)")
    placed = np.zeros(idx.size, np.uint8)
    if idx.size == 0:
        return placed.astype(bool)
    a, b, c = silo_of(scene).shape()
    y_top = scene.wall_height - REINSERT_CLEAR
    m = _reinsert(
        s.gr, s.alive, s.wsx, ig.N_WALLS_MAX, idx, y_top, REINSERT_BAND, a, b, c,
        REINSERT_CLEAR, REINSERT_TRIES, rng, placed,
    )  # fmt: skip
    if m:
        s.ctl[ig.C_NEED] = 1
    return placed.astype(bool)


@jit
def _tap(vx, vy, alive, tap, spread, rng):
    for i in range(vx.size):
        if alive[i]:
            vx[i] += tap * spread * ziggurat_normal(rng)
            vy[i] += tap * (1.0 + spread * ziggurat_normal(rng))


def tap_kick(s: ig.System, tap: float, rng) -> None:
    """A tap: every live grain's velocity jumps by tap (TAP_SPREAD xi_x, 1 + TAP_SPREAD xi_y)
    (d/tau), xi ~ N(0, 1) from ``rng`` (x before y, grain by grain).

    The idealised response of a pile to a sharp tap of its silo: the packing is launched
    upward at the tap's speed relative to the walls (it rises about tap^2 / 2 d and lands again,
    losing the walls' support for about 2 tap tau), with a random part of TAP_SPREAD x tap that
    stands for the contact network's uneven transmission of the blow; the random part is what
    shears the arch apart. Spins are left as they are.
    """
    _positive("tap", tap, allow_zero=True)
    _tap(s.vx, s.vy, s.alive, float(tap), TAP_SPREAD, rng)


class _Arrests:
    """Exit steps as they come, and the count of arrests (gaps longer than gap_steps) ended."""

    def __init__(self, gap_steps: float):
        self.gap = gap_steps
        self.parts: list[np.ndarray] = []
        self.last = -1
        self.n = 0
        self.count = 0

    def add(self, steps: np.ndarray) -> None:
        steps = np.sort(steps)
        prev = np.insert(steps[:-1], 0, self.last)
        d = steps - prev
        if self.last < 0:
            d = d[1:]
        self.count += int(np.count_nonzero(d > self.gap))
        self.last = int(steps[-1])
        self.n += steps.size
        self.parts.append(steps)

    def steps(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.empty(0, np.int64)


def _check_flow_scene(scene) -> None:
    if not isinstance(scene, FlowScene):
        raise ValueError(f"scene must be a dem.flow.FlowScene, got {type(scene).__name__}")


def run_flow(
    scene: FlowScene, state, observer: Callable[[FlowEvent], None] | None = None
) -> FlowRecord:
    """One recirculating run from the seed ``state`` (uint64[4], clog.rng; not consumed).

    Place and settle as the reference protocol, open, then discharge with recirculation, exit
    record and taps (module doc) until avalanches + 1 arrests have ended (FLOWED) or t_run has
    passed (TIMEOUT); a blow-up ends it UNSTABLE with the reason. ``observer(event)``, if given,
    is called with a :class:`FlowEvent` after each chunk; it never changes the run.
    Returns the clog.flow.FlowRecord (exit steps since the opening, exact).
    """
    _check_flow_scene(scene)
    if observer is not None and not callable(observer):
        raise ValueError(f"observer must be callable, got {type(observer).__name__}")
    c0 = time.thread_time()
    s = build_system(scene, state)
    rng = flow_stream(state)
    dt = scene.dt_eff
    rec = _Arrests(scene.gap_steps)
    taps: list[int] = []
    s_open = 0

    def finish(outcome, reason=""):
        end = s.steps - s_open if s_open else 0
        return FlowRecord(
            exit_steps=rec.steps(), end_step=int(end), dt=dt, outcome=int(outcome),
            tap_steps=np.asarray(taps, np.int64), reason=reason,
            cpu_s=time.thread_time() - c0, max_overlap_d=s.max_overlap, n_grains=scene.n_grains,
        )  # fmt: skip

    def unstable(status, where):
        who = int(s.counts[ig.K_WHO])
        return finish(
            outcomes.UNSTABLE,
            f"{ig.status_text(status)} (grain {who}, {where}, t={s.time:.4g} tau)",
        )

    if s.ctl[ig.C_STATUS]:
        return unstable(s.ctl[ig.C_STATUS], "placement")
    st = ig.step(s, steps_of(scene.t_settle, dt))
    if st:
        return unstable(st, "settling")
    open_shutter(s, scene)
    s_open = s.steps
    n_run = steps_of(scene.t_run, dt)
    n_chunk = max(1, min(steps_of(CHUNK_TAU, dt), int(scene.gap_steps // 4)))
    period = scene.tap_period
    next_tap = period
    pending = s.alive == 0  # none, unless grains left during settling (a leaky shutter)
    empty = np.empty(0, np.int64)
    done = 0
    while done < n_run:
        target = min(done + n_chunk, n_run)
        if scene.tap > 0.0:
            target = min(target, next_tap)
        st = ig.step(s, target - done)
        if st:
            return unstable(st, "discharge")
        done = s.steps - s_open
        left = (s.alive == 0) & ~pending
        if left.any():
            rec.add(s.tout[left].astype(np.int64) - s_open)
            pending |= left
            next_tap = rec.last + period
        if rec.count >= scene.avalanches + 1:
            return finish(outcomes.FLOWED)
        tapped = False
        if scene.tap > 0.0 and done == next_tap:
            if np.any((s.alive != 0) & (s.y < 0.0)):  # a grain on its way out: not clogged
                next_tap = done + n_chunk
            else:
                tap_kick(s, scene.tap, rng)
                taps.append(done)
                next_tap = done + period
                tapped = True
        inserted = empty
        if pending.any():
            idx = np.flatnonzero(pending)
            ok = reinsert(s, scene, idx, rng)
            inserted = idx[ok]
            pending[inserted] = False
        if observer is not None:
            observer(FlowEvent(done, s, scene, inserted, np.flatnonzero(pending), tapped, rec.n))
    return finish(outcomes.TIMEOUT)


def run_flow_batch(scene: FlowScene, states, n_threads: int | None = None) -> list[FlowRecord]:
    """:func:`run_flow` for each row of ``states`` ((n, 4) uint64), one run per thread
    (n_threads: None -> os.cpu_count()). Each run depends only on (scene, its state), so the
    records do not depend on n_threads; returned in the order of ``states``."""
    _check_flow_scene(scene)
    st = check_states(states)
    if n_threads is None:
        n_threads = os.cpu_count() or 1
    if not isinstance(n_threads, int) or isinstance(n_threads, bool) or n_threads < 1:
        raise ValueError(f"n_threads must be a positive integer, got {n_threads!r}")
    if st.shape[0] == 0:
        return []
    build_system(scene, st[0])  # compile (or load) the kernels once, before the threads start
    with ThreadPoolExecutor(max_workers=min(n_threads, st.shape[0])) as ex:
        return list(ex.map(lambda r: run_flow(scene, st[r]), range(st.shape[0])))
