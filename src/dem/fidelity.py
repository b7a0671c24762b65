"""The DEM against another code on the reference scene: per-run records, rates, and the tests.

Used by bench/bench_fidelity.py (which also runs LAMMPS) and by the ``validate`` test
tests/dem/test_fidelity.py (which reads stored LAMMPS records from tests/data/). Both codes run
the protocol of docs/reference-scene.md and are reduced to the same record per realization:

* ``outcome``: jammed, flowed or timeout (clog.outcomes codes), from the same jam test,
  :func:`dem.jam.classify_window` on the positions at the start and end of a 5 tau window;
* ``n_out``: grains that left before the end;
* ``rate``: the discharge rate (grains/tau) while 170 -> 50 grains remain,
  rate = (n(t_170) - n(t_50)) / (t_50 - t_170), t_k the first sample (every
  :data:`EXIT_EVERY` steps after the opening) with at most k grains inside; NaN when the run
  ended before 50 remained;
* ``end_contacts``: of a jam's two arch end grains, how many touch their wall at its end point
  (the closest point of the segment is the end: the projection falls below the orifice), which
  a wall without end contacts (LAMMPS region walls) cannot hold.

P_jam of a point = jammed / (jammed + flowed + timeout), with a Wilson interval
(pipeline.stats.wilson). The pooled likelihood-ratio test compares k_a / n_a with k_b / n_b at
every point: G = 2 sum_points [l(p_a) + l(p_b) - l(p_0)], l the binomial log-likelihood at the
point's own fraction (p_a, p_b) or the pooled one p_0 = (k_a + k_b) / (n_a + n_b); under equal
P_jam, G ~ chi^2 with one degree of freedom per point (Wilks, Ann. Math. Stat. 9, 60, 1938).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import stats

from clog import outcomes
from clog.dem.protocol import (
    DISCHARGE,
    END,
    FRAME,
    OPENED,
    SETTLED,
    WINDOW,
    build_system,
    run_protocol,
)  # fmt: skip
from clog.dem.scene import Scene
from clog.rng import seeds

EXIT_EVERY = 500
"""Steps (0.05 tau at dt = 1e-4) between samples of the grains inside, for the rate."""

RATE_FROM, RATE_TO = 170, 50
"""The rate is measured while RATE_FROM -> RATE_TO grains remain inside."""

ROOT_SEED = 20260
"""Root seed of our DEM's realizations in the fidelity comparison (clog.rng.seeds)."""


def rate_between(t, nin, hi: int = RATE_FROM, lo: int = RATE_TO) -> float:
    """Discharge rate (grains/tau) while hi -> lo grains remain, from samples (t, nin).

    t: sample times (tau since the opening), increasing; nin: grains inside. The first samples
    with nin <= hi and nin <= lo give (nin_hi - nin_lo) / (t_lo - t_hi); NaN if nin never
    reaches lo.
    """
    t = np.asarray(t, dtype=float)
    nin = np.asarray(nin)
    a = np.flatnonzero(nin <= hi)
    b = np.flatnonzero(nin <= lo)
    if a.size == 0 or b.size == 0 or t[b[0]] <= t[a[0]]:
        return math.nan
    return float((nin[a[0]] - nin[b[0]]) / (t[b[0]] - t[a[0]]))


def count_only(t, nin, window: float = 5.0, aligned: bool = True, t_max: float = 100.0) -> str:
    """The count-only jam test on samples (t, nin) of a run (t in tau since the opening).

    aligned: 'jammed' if some window [k w, (k + 1) w] (k = 0, 1, ...) within the samples sees no
    exit while grains remain (the protocol's windows, without the arch test); otherwise
    (aligned=False) 'jammed' if any stretch of w without an exit while grains remain fits in the
    samples (a sliding window: it sees every stall the aligned one sees, and stalls of w to 2 w
    that straddle a window boundary). 'flowed' if the silo emptied, else 'timeout'. A run that
    stopped at a jam keeps its history to the jam, so both tests apply to it.
    """
    t = np.asarray(t, dtype=float)
    nin = np.asarray(nin)
    if aligned:
        k = 1
        while k * window <= min(t[-1], t_max) + 1e-9:
            a = np.searchsorted(t, (k - 1) * window - 1e-9)
            b = np.searchsorted(t, k * window - 1e-9)
            if b < t.size and nin[a] == nin[b] and nin[b] > 0:
                return "jammed"
            if b < t.size and nin[b] == 0:
                return "flowed"
            k += 1
    else:
        change = np.flatnonzero(np.diff(nin) != 0) + 1
        marks = np.concatenate([[0], change, [t.size - 1]])
        for a, b in zip(marks[:-1], marks[1:], strict=True):
            if nin[a] > 0 and t[b] - t[a] >= window - 1e-9 and t[a] + window <= t_max + 1e-9:
                return "jammed"
    return "flowed" if nin[-1] == 0 else "timeout"


def end_contacts(pos, arch, D: float, wall_angle_deg: float = 60.0) -> int:
    """How many of the arch's two end grains (arch[0] on the left wall, arch[-1] on the right)
    have the wall's end point as their closest wall point, i.e. their centre projects onto the
    wall line below the orifice: (x - a) . e <= 0, a = (-+D/2, 0), e the wall's upward direction.
    """
    arch = np.asarray(arch, dtype=np.int64)
    if arch.size == 0:
        return 0
    c, s = math.cos(math.radians(wall_angle_deg)), math.sin(math.radians(wall_angle_deg))
    pos = np.asarray(pos, dtype=float)
    xl, yl = pos[arch[0]]
    xr, yr = pos[arch[-1]]
    left = (xl + 0.5 * D) * (-c) + yl * s <= 0.0
    right = (xr - 0.5 * D) * c + yr * s <= 0.0
    return int(left) + int(right)


class ExitRecorder:
    """Observer: the grains inside every :data:`EXIT_EVERY` steps of the discharge, and at the
    END the jam's end contacts (:func:`end_contacts`). ``t`` (tau since the opening), ``nin``;
    ``settled_y``: the mean grain height (d) at the end of settling. The jam windows' ends are
    sampled apart (``t_win``, ``nin_win``): they are the count-only test's window ends, and they
    leave the rate's regular samples alone."""

    every = EXIT_EVERY

    def __init__(self, scene: Scene):
        self.scene = scene
        self.t: list[float] = [0.0]
        self.nin: list[int] = [scene.n_grains]
        self.t_open = math.nan
        self.end_contacts = 0
        self.settled_y = math.nan
        self.t_win: list[float] = []
        self.nin_win: list[int] = []

    def __call__(self, ev) -> None:
        if ev.kind == SETTLED:
            self.settled_y = float(np.mean(ev.system.y))
        elif ev.kind == OPENED:
            self.t_open = ev.time
        elif ev.kind == FRAME and ev.phase == DISCHARGE:
            self.t.append(ev.time - self.t_open)
            self.nin.append(int(ev.system.alive.sum()))
        elif ev.kind == WINDOW:
            self.t_win.append(ev.time - self.t_open)
            self.nin_win.append(int(ev.system.alive.sum()))
        elif ev.kind == END and ev.result.outcome == outcomes.JAMMED:
            pos = np.stack([ev.system.x, ev.system.y], axis=1)
            self.end_contacts = end_contacts(pos, ev.result.arch, self.scene.D)


@dataclass(frozen=True)
class CandidateScene(Scene):
    """The reference scene with the dampers of LAMMPS (``damper_predict=False``: they see
    v(t + dt/2), not the predicted full-step velocity; dem.integrate.Params), for the candidate
    causes of docs/dem.md. Not a user option: the default is the second-order choice."""

    damper_predict: bool = True


def our_point(D: float, mu: float, runs: int, start: int = 0, n_threads: int | None = None,
              root: int = ROOT_SEED, damper_predict: bool = True,
              **scene_kw) -> list[dict]:  # fmt: skip
    """Realizations start .. start+runs-1 of Scene(D, mu, **scene_kw) with root seed ``root``,
    one record each (module doc), realizations spread over n_threads (None: os.cpu_count()).

    The states are clog.rng.seeds("dem", scene, root, start, start + runs); a record is a pure
    function of (scene, root, realization index), whatever the threads. ``damper_predict=False``
    runs the :class:`CandidateScene` from the same states as the scene itself, so that its runs
    pair with the reference ones (same placement and noise streams).
    """
    base = Scene(D=D, mu=mu, **scene_kw)
    states = seeds("dem", base, root, start, start + runs)
    scene = base if damper_predict else CandidateScene(D=D, mu=mu, damper_predict=False, **scene_kw)
    n_threads = n_threads or os.cpu_count() or 1

    def one(r):
        rec = ExitRecorder(scene)
        res = run_protocol(scene, states[r], [rec])
        tw = np.concatenate([rec.t, rec.t_win])
        o = np.argsort(tw, kind="stable")
        nw = np.concatenate([rec.nin, rec.nin_win])[o]
        tw = tw[o]
        return {
            "D": D, "mu": mu, "run": start + r, "seed": f"{root}:{start + r}",
            "outcome": outcomes.NAMES[res.outcome], "n_out": res.n_out,
            "rate": rate_between(rec.t, rec.nin), "arch_size": res.arch_size,
            "count_outcome": count_only(tw, nw),
            "slide_outcome": count_only(tw, nw, aligned=False),
            "end_contacts": rec.end_contacts, "settled_y": rec.settled_y, "cpu_s": res.cpu_s,
        }  # fmt: skip

    if runs == 0:
        return []
    build_system(scene, states[0])  # compile (or load) the kernels before the threads start
    with ThreadPoolExecutor(max_workers=max(1, min(n_threads, runs))) as ex:
        return list(ex.map(one, range(runs)))


def point_summary(records: list[dict]) -> dict:
    """P_jam (k of n classified, Wilson 95 % interval), mean n_out with its standard error, mean
    rate 170 -> 50 with its standard error and the number of runs that measured it, unstable
    runs, and the mean end contacts per jam."""
    from clog.pipeline.stats import wilson

    oc = [r["outcome"] for r in records]
    k = sum(o == "jammed" for o in oc)
    n = sum(o in ("jammed", "flowed", "timeout", "leftover") for o in oc)
    lo, hi = wilson(k, n)
    nout = np.array([r["n_out"] for r in records], dtype=float)
    rate = np.array([r["rate"] for r in records], dtype=float)
    rate = rate[np.isfinite(rate)]
    ends = [int(r["end_contacts"]) for r in records if r["outcome"] == "jammed"]

    def se(v):
        return float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan

    return {
        "k": k, "n": n, "p": k / n if n else math.nan, "low": lo, "high": hi,
        "unstable": sum(o == "unstable" for o in oc),
        "n_out": float(nout.mean()) if nout.size else math.nan, "n_out_se": se(nout),
        "rate": float(rate.mean()) if rate.size else math.nan, "rate_se": se(rate),
        "rate_n": int(rate.size), "end_contacts": float(np.mean(ends)) if ends else 0.0,
    }  # fmt: skip


def _loglik(k: float, n: float, p: float) -> float:
    out = 0.0
    if k > 0:
        out += k * math.log(p)
    if n - k > 0:
        out += (n - k) * math.log(1.0 - p)
    return out


def pooled_lr_test(pairs) -> tuple[float, int, float]:
    """Pooled likelihood-ratio test of equal P_jam at every point (module doc).

    pairs: iterable of (k_a, n_a, k_b, n_b). Points where either side has n = 0 are skipped.
    Returns (G, degrees of freedom, p-value = chi2.sf(G, df)).
    """
    g, df = 0.0, 0
    for ka, na, kb, nb in pairs:
        if na == 0 or nb == 0:
            continue
        p0 = (ka + kb) / (na + nb)
        g += 2.0 * (_loglik(ka, na, ka / na) + _loglik(kb, nb, kb / nb)
                    - _loglik(ka + kb, na + nb, p0))  # fmt: skip
        df += 1
    return g, df, float(stats.chi2.sf(g, df)) if df else math.nan


def intervals_overlap(a: dict, b: dict) -> bool:
    """Whether two :func:`point_summary` Wilson intervals overlap."""
    return a["low"] <= b["high"] and b["low"] <= a["high"]


THREE_SIGMA = float(2.0 * stats.norm.sf(3.0))
"""The two-sided tail of three standard deviations (0.0027): a point's tests fail below it."""


def rate_welch(a: dict, b: dict) -> tuple[float, float, float]:
    """Welch's t test of equal mean rates at one point: (t, its Welch-Satterthwaite degrees of
    freedom, the two-sided p), from two :func:`point_summary` dicts (NaN where a side has fewer
    than two rates). With the few flowing runs of a point that mostly jams (3-5), a rate's
    standard error is itself uncertain, so t is read against Student's distribution, not the
    normal one (Welch, Biometrika 34, 28, 1947): t = (r_a - r_b) / sqrt(se_a^2 + se_b^2) on
    df = (se_a^2 + se_b^2)^2 / (se_a^4 / (n_a - 1) + se_b^4 / (n_b - 1)), as
    ``scipy.stats.ttest_ind_from_stats(..., equal_var=False)``."""
    if a["rate_n"] < 2 or b["rate_n"] < 2:
        return math.nan, math.nan, math.nan
    va, vb = a["rate_se"] ** 2, b["rate_se"] ** 2
    if not va + vb > 0:
        return math.nan, math.nan, math.nan
    t = (a["rate"] - b["rate"]) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a["rate_n"] - 1) + vb**2 / (b["rate_n"] - 1))
    return t, df, float(2.0 * stats.t.sf(abs(t), df))


def rate_test(summaries, min_runs: int = 3) -> tuple[float, int, float, float, float]:
    """Pooled test of equal discharge rates: z_i = (r_a - r_b) / sqrt(se_a^2 + se_b^2) at every
    point where both sides measured the rate in at least ``min_runs`` runs, X = sum z_i^2 ~
    chi^2 with one degree of freedom per point under equal rates.

    summaries: iterable of (a, b) :func:`point_summary` pairs. Returns (X, df, p, the
    inverse-variance weighted mean of r_a - r_b, its standard error); NaN where no point counts.
    """
    x, df, sw, swd = 0.0, 0, 0.0, 0.0
    for a, b in summaries:
        if a["rate_n"] < min_runs or b["rate_n"] < min_runs:
            continue
        var = a["rate_se"] ** 2 + b["rate_se"] ** 2
        if not var > 0:
            continue
        d = a["rate"] - b["rate"]
        x += d * d / var
        df += 1
        sw += 1.0 / var
        swd += d / var
    if not df:
        return math.nan, 0, math.nan, math.nan, math.nan
    return x, df, float(stats.chi2.sf(x, df)), swd / sw, 1.0 / math.sqrt(sw)
