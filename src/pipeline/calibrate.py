"""Calibration of the CA on the DEM: maximum likelihood over the CA's free parameters.

Data: per DEM point (mu, D), k jammed realizations out of n (unstable ones left out). Model:
the CA's P_jam at that point, estimated from ``runs`` CA realizations with common random
numbers (the same seeds, those of the raw CA point, for every parameter trial), so the
objective changes smoothly with the parameters (a realization's outcome flips only where a
holding threshold crosses its draw) and an optimiser can follow it. The likelihood is binomial:

    -log L(theta) = -sum_i [k_i log P_i(theta) + (n_i - k_i) log(1 - P_i(theta))],

with P_i = (j_i + 1/2) / (runs + 1) for j_i CA jams (a CA estimate of 0 or 1 from finitely many
runs is not a certainty). It is minimised by Nelder-Mead (scipy.optimize) in unbounded
coordinates (logit of the probabilities, log of the positive parameters), and each parameter's
95 % interval is the quadratic approximation of its profile likelihood: theta_j +- 1.96 s_j
with s_j from the inverse of the observed information (the Hessian of -log L by central
differences), computed in the unbounded coordinates and mapped back, so it respects the bounds.

Which parameters are free follows the data: the frictionless ones (``p_geo``, ``span_max0``)
only when the DEM has frictionless points (mu = 0), since no other friction constrains them;
the shape of the friction law (``mu_shape``) only with four or more frictions above 0; the rest
(``p_rough``, ``mu_c``, ``span_gain``, ``span_width``) always. A fixed parameter keeps
its start value (the raw CA's, or a previous calibration's) and has no interval.

Validation (:func:`clog.pipeline.crossval.cross_validate`): leave one DEM friction out, fit on
the others, predict the held-out friction's D50 and its per-point P_jam, for the raw and the
calibrated CA.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
from scipy import optimize

from clog.ca import CAParams
from clog.ca.run import RESULT_KEYS, grid_kernel_args, run_points
from clog.outcomes import Outcome
from clog.pipeline.errors import ClogError
from clog.pipeline.progress import close as close_progress
from clog.pipeline.results import CalibrationFit, CalibrationResult
from clog.rng import seeds
from clog.threads import n_threads_of

#: Every CA parameter the calibration may fit, with its transform to an unbounded coordinate.
PARAMETERS = {
    "p_geo": "logit",
    "p_rough": "logit",
    "mu_c": "log",
    "mu_shape": "log",
    "span_width": "log",
    "span_max0": "log",
    "span_gain": "log",
}
FRICTIONLESS = ("p_geo", "span_max0")
ALWAYS = ("p_rough", "mu_c", "span_gain", "span_width")
#: Start of a first calibration: the raw CA's friction law, with the span limit switched on at
#: a width of 0.25 d and the frictionless limit of two discs (S_max(0) = 2 d). This keeps the
#: raw CA's frictionless D50 (1.84 d against 1.83 d, set by p_geo, the literature's value;
#: checked by a test): without frictionless DEM data nothing else could tell where it goes.
START = {"span_width": 0.25, "span_max0": 2.0, "span_gain": 2.0}
Z95 = 1.959963984540054
DEFAULT_RUNS = 300
DEFAULT_SEED = 11
D50_RUNS = 400
"""CA realizations per D of a held-out friction's D50 (:func:`clog.pipeline.crossval.ca_d50`)."""
D50_COARSE = np.arange(1.0, 7.01, 0.125)
"""The widths of a CA's D50 search: the first stage of :func:`clog.pipeline.crossval.ca_d50`."""
D50_FINE = np.arange(-0.75, 0.76, 1 / 16)
"""The second stage's widths about the first stage's D50."""


def _to_x(name: str, v: float) -> float:
    v = float(v)
    if PARAMETERS[name] == "logit":
        v = min(max(v, 1e-9), 1 - 1e-9)
        return math.log(v / (1 - v))
    return math.log(max(v, 1e-12))


def _from_x(name: str, x: float) -> float:
    x = float(np.clip(x, -700, 700))
    return 1 / (1 + math.exp(-x)) if PARAMETERS[name] == "logit" else math.exp(x)


def dem_counts(real: pd.DataFrame) -> pd.DataFrame:
    """Per (mu, D) DEM counts from realization rows with columns mu, D, outcome (codes or
    names): k jammed out of n non-unstable realizations."""
    out = real["outcome"]
    if not pd.api.types.is_numeric_dtype(out):
        out = out.map(lambda s: int(Outcome[str(s)]))
    ok = out != int(Outcome.UNSTABLE)
    df = pd.DataFrame(
        {
            "mu": real["mu"].astype(float),
            "D": real["D"].astype(float),
            "k": (out == int(Outcome.JAMMED)).astype(int),
            "n": ok.astype(int),
        }
    )
    g = df.groupby(["mu", "D"], as_index=False)[["k", "n"]].sum()
    return g[g["n"] > 0].reset_index(drop=True)


def check_counts(counts: pd.DataFrame) -> None:
    """One clear error for data a calibration cannot use."""
    if counts is None or len(counts) == 0:
        raise ClogError(
            "the calibration needs DEM realizations; the study has none (run clog refine)"
        )
    per = counts.groupby("mu")["D"].nunique()
    thin = per[per < 2]
    if len(thin):
        mus = ", ".join(f"{m:g}" for m in thin.index)
        raise ClogError(
            f"the calibration needs at least two DEM points (orifice widths) per friction;"
            f" mu = {mus} has one"
        )


Calibration = CalibrationFit
"""The fitted parameters (:class:`clog.pipeline.results.CalibrationFit`)."""


class Emulator:
    """The CA's P_jam at fixed points with common random numbers.

    ``base``: the CAParams fields shared by every point (the silo: n_grains). The seeds of a
    point are those of its raw CA point, ``clog.rng.seeds("ca", CAParams(D, mu, **base), seed,
    0, runs)``, whatever the parameters tried. An evaluation runs every point's realizations
    in one thread pool (:func:`run_points_parallel`), not one pool per point.
    """

    def __init__(
        self,
        mu,
        D,
        base: dict | None = None,
        runs: int = DEFAULT_RUNS,
        seed: int = DEFAULT_SEED,
        workers: int | None = None,
    ):
        self.mu = np.asarray(mu, float)
        self.D = np.asarray(D, float)
        self.base = dict(base or {})
        self.runs, self.seed, self.workers = int(runs), int(seed), workers
        # point p's states are rows first[p] : first[p] + runs
        self.states = np.concatenate([np.zeros((0, 4), np.uint64)] + [
            seeds("ca", CAParams(D=float(d), mu=float(m), **self.base), self.seed, 0, self.runs)
            for m, d in zip(self.mu, self.D, strict=True)
        ])  # fmt: skip
        self.counts = np.full(self.mu.size, self.runs, dtype=np.int64)
        self.first = np.arange(self.mu.size, dtype=np.int64) * self.runs
        self.evaluations = 0

    def jams(self, values: dict) -> np.ndarray:
        """Jammed CA realizations out of ``runs`` at every point, for CA parameters ``values``."""
        self.evaluations += 1
        if not self.mu.size:
            return np.zeros(0, dtype=np.int64)
        points = [
            CAParams(D=float(d), mu=float(m), **self.base, **values)
            for m, d in zip(self.mu, self.D, strict=True)
        ]  # each point checked, as CAParams checks
        args = grid_kernel_args(points[0], self.D, self.mu)
        res = run_points_parallel(*args, self.counts, self.states, n_threads=self.workers)
        jammed = (res["outcome"] == int(Outcome.JAMMED)).astype(np.int64)
        return np.add.reduceat(jammed, self.first) if jammed.size else np.zeros_like(self.counts)

    def p_jam(self, values: dict) -> np.ndarray:
        """The smoothed estimate (j + 1/2) / (runs + 1) used by the likelihood."""
        return (self.jams(values) + 0.5) / (self.runs + 1)


def run_points_parallel(
    iargs, fargs, thr, counts, states: np.ndarray, n_threads: int | None = None
) -> dict[str, np.ndarray]:
    """:func:`clog.ca.run.run_points` with its realizations cut into about 4 ``n_threads``
    equal ranges (a point's runs may be split between two) run on a pool of ``n_threads``
    threads (default: all cores): one pool, and one compiled call per range, however many
    points.

    Every result but ``cpu_s`` is that of ``run_points``, bit for bit, whatever ``n_threads``
    (a realization is a pure function of its point and its state); ``cpu_s`` is each range's
    thread CPU time shared out by grain updates.
    """
    n_threads = n_threads_of(n_threads)
    counts = np.asarray(counts, dtype=np.int64)
    n = len(states)
    if counts.sum() != n or (counts < 0).any():
        raise ValueError(f"counts must be non-negative and sum to the {n} states")
    n_threads = min(n_threads, max(n, 1))
    if n_threads == 1:
        return run_points(iargs, fargs, thr, counts, states)
    starts = np.concatenate(([0], np.cumsum(counts)))  # point p: rows starts[p]:starts[p + 1]
    edges = np.linspace(0, n, min(n, 4 * n_threads) + 1).round().astype(np.int64)

    def one(k):
        a, b = int(edges[k]), int(edges[k + 1])
        p0 = int(np.searchsorted(starts, a, side="right")) - 1
        p1 = int(np.searchsorted(starts, b, side="left"))  # points p0 .. p1 - 1 overlap [a, b)
        c = np.minimum(starts[p0 + 1 : p1 + 1], b) - np.maximum(starts[p0:p1], a)
        return run_points(iargs[p0:p1], fargs[p0:p1], thr[p0:p1], c, states[a:b])

    with ThreadPoolExecutor(n_threads) as ex:
        parts = list(ex.map(one, range(len(edges) - 1)))
    return {k: np.concatenate([p[k] for p in parts]) for k in RESULT_KEYS}


def neg_log_likelihood(p: np.ndarray, k: np.ndarray, n: np.ndarray) -> float:
    """Binomial -log L of counts (k of n) given model probabilities p (constants dropped)."""
    p = np.clip(np.asarray(p, float), 1e-12, 1 - 1e-12)
    return float(-np.sum(k * np.log(p) + (n - k) * np.log(1 - p)))


def free_parameters(counts: pd.DataFrame) -> tuple[str, ...]:
    """The parameters these DEM data constrain (module docstring)."""
    frictionless = bool((counts["mu"] == 0).any())
    shape = ("mu_shape",) if counts.loc[counts["mu"] > 0, "mu"].nunique() >= 4 else ()
    return (FRICTIONLESS if frictionless else ()) + ALWAYS + shape


def start_values(previous: dict | None = None, base: dict | None = None) -> dict:
    """Every calibratable field's start: the raw CA defaults with :data:`START`, or a previous
    calibration's values."""
    raw = CAParams(D=3.0, mu=0.5, **(base or {}))
    vals = {k: float(getattr(raw, k)) for k in PARAMETERS}
    vals.update(START)
    if previous:
        vals.update({k: float(v) for k, v in previous.items() if k in PARAMETERS})
    return vals


def _valid(values: dict) -> bool:
    return values["p_rough"] >= values["p_geo"] and 0 < values["mu_shape"] <= 20


def fit(
    counts: pd.DataFrame,
    predict: Callable[[dict], np.ndarray] | None = None,
    start: dict | None = None,
    free: Sequence[str] | None = None,
    base: dict | None = None,
    runs: int = DEFAULT_RUNS,
    seed: int = DEFAULT_SEED,
    workers: int | None = None,
    max_evaluations: int = 220,
    intervals: bool = True,
    step: float = 0.3,
    on_evaluation: Callable[[int], None] | None = None,
) -> Calibration:
    """Maximum-likelihood CA parameters for the DEM ``counts`` (columns mu, D, k, n).

    ``predict(values)`` gives the model's P_jam at the rows of ``counts`` (default: an
    :class:`Emulator` of the CA with ``runs`` realizations per point and ``seed``); ``start``
    the start values (default :func:`start_values`); ``free`` the fitted names (default
    :func:`free_parameters`). Intervals: module docstring. ``on_evaluation(1)`` is called after
    each likelihood evaluation (at most ``max_evaluations`` + :func:`hessian_evaluations`), after
    its ``nll(value)`` method, where it has one, is told the evaluation's -log L.
    """
    check_counts(counts)
    t0 = time.process_time()
    emu = None
    if predict is None:
        emu = Emulator(counts["mu"], counts["D"], base, runs, seed, workers)
        predict = emu.p_jam
    values0 = (
        start_values(start, base)
        if start is None or set(PARAMETERS) - set(start)
        else {k: float(start[k]) for k in PARAMETERS}
    )
    free = tuple(free) if free is not None else free_parameters(counts)
    unknown = set(free) - set(PARAMETERS)
    if unknown:
        raise ClogError(
            f"cannot calibrate {', '.join(sorted(unknown))}: the CA's calibratable"
            f" parameters are {', '.join(PARAMETERS)}"
        )
    k = counts["k"].to_numpy(float)
    n = counts["n"].to_numpy(float)
    evals = [0]
    note_nll = getattr(on_evaluation, "nll", None)

    def values_of(x) -> dict:
        v = dict(values0)
        v.update({name: _from_x(name, xi) for name, xi in zip(free, x, strict=True)})
        return v

    def objective(x) -> float:
        v = values_of(x)
        if not _valid(v):
            return 1e12
        evals[0] += 1
        out = neg_log_likelihood(predict(v), k, n)
        if on_evaluation is not None:
            if note_nll is not None:
                note_nll(out)
            on_evaluation(1)
        return out

    x0 = np.array([_to_x(name, values0[name]) for name in free])
    nll_start = objective(x0)
    simplex = np.vstack([x0] + [x0 + step * np.eye(len(free))[i] for i in range(len(free))])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = optimize.minimize(
            objective, x0, method="Nelder-Mead",
            options={"maxfev": max_evaluations, "initial_simplex": simplex, "xatol": 0.01,
                     "fatol": 0.05},
        )  # fmt: skip
    x = res.x if res.fun <= nll_start else x0
    best = values_of(x)
    low, high = {}, {}
    unpinned: tuple = ()
    if intervals:
        se, loose = _standard_errors(objective, x, h=0.1)
        unpinned = tuple(free[i] for i in loose)
        for name, xi, s in zip(free, x, se, strict=True):
            if math.isfinite(s):
                low[name] = _from_x(name, xi - Z95 * s)
                high[name] = _from_x(name, xi + Z95 * s)
            else:
                low[name] = high[name] = math.nan
    return CalibrationFit(
        values=best,
        free=free,
        low=low,
        high=high,
        nll=float(min(res.fun, nll_start)),
        nll_start=float(nll_start),
        n_points=len(counts),
        n_realizations=int(n.sum()),
        frictions=tuple(float(m) for m in sorted(counts["mu"].unique())),
        runs=int(runs),
        seed=int(seed),
        evaluations=evals[0],
        cpu_s=float(time.process_time() - t0),
        converged=bool(res.success),
        max_evaluations=int(max_evaluations),
        unpinned=unpinned,
    )


def hessian_evaluations(m: int) -> int:
    """Likelihood evaluations of the intervals of m free parameters."""
    return 1 + 2 * m + m * (m - 1)


def calibration_realizations(
    mu: Sequence[float],
    runs: int = DEFAULT_RUNS,
    max_evaluations: int = 220,
    cv: bool = True,
    d50_runs: int = D50_RUNS,
) -> int:
    """An upper bound on the CA realizations :func:`calibrate_study` runs for DEM points at
    frictions ``mu`` (one entry per point): the fit's likelihood evaluations (the start, at
    most ``max_evaluations`` of Nelder-Mead and :func:`hessian_evaluations`), each of ``runs``
    per point; the span table (one :func:`clog.pipeline.crossval.ca_d50` per friction, its
    two-stage grid at ``d50_runs`` per fine width); then, per held-out friction, the fit on the
    others (the start and at most ``max_evaluations``, as the full fit), the two predictions at
    the held-out points and the raw and calibrated D50. The bound is reached where every fit
    stops at its evaluation limit."""
    mus = np.asarray(mu, float)
    n = mus.size
    if n == 0:
        return 0
    counts = pd.DataFrame({"mu": mus})
    m = len(free_parameters(counts))
    total = (1 + max_evaluations + hessian_evaluations(m)) * runs * n
    folds = np.unique(mus)
    per_d50 = D50_COARSE.size * max(d50_runs // 4, 20) + D50_FINE.size * d50_runs
    total += folds.size * per_d50
    if cv and folds.size >= 2:
        for f in folds:
            held = int((mus == f).sum())
            total += (1 + max_evaluations) * runs * (n - held)
            total += 2 * runs * held + 2 * per_d50
    return int(total)


def _standard_errors(f: Callable, x: np.ndarray, h: float) -> tuple[np.ndarray, list[int]]:
    """(sqrt(diag(H^-1)) of f at x, H by central differences of step h; the parameters the data
    do not pin down). Where H is not positive definite every error is NaN (an inverse of an
    indefinite H is no covariance), and the parameters named are those that carry most of each
    eigenvector of H whose eigenvalue is not positive (|component| >= 1/2, or the largest)."""
    m = x.size
    f0 = f(x)
    H = np.zeros((m, m))
    E = np.eye(m) * h
    fp = np.array([f(x + E[i]) for i in range(m)])
    fm = np.array([f(x - E[i]) for i in range(m)])
    for i in range(m):
        H[i, i] = (fp[i] - 2 * f0 + fm[i]) / h**2
        for j in range(i + 1, m):
            fpp = f(x + E[i] + E[j])
            fmm = f(x - E[i] - E[j])
            # f(x+ei+ej) + f(x-ei-ej) - f(x+ei) - f(x-ei) - f(x+ej) - f(x-ej) + 2 f(x)
            H[i, j] = H[j, i] = (fpp + fmm - fp[i] - fm[i] - fp[j] - fm[j] + 2 * f0) / (2 * h**2)
    nan = np.full(m, math.nan)
    if not np.all(np.isfinite(H)):
        return nan, list(range(m))
    try:
        w, v = np.linalg.eigh(H)
    except np.linalg.LinAlgError:
        return nan, list(range(m))
    if w.min() > 0:
        return np.sqrt(np.diag(np.linalg.inv(H))), []
    loose = set()
    for j in np.flatnonzero(w <= 0):
        comp = np.abs(v[:, j])
        loose |= {int(i) for i in np.flatnonzero(comp >= 0.5)} | {int(np.argmax(comp))}
    return nan, sorted(loose)


# -- a study's calibration ----------------------------------------------------------------------


def study_dem_counts(study) -> tuple[pd.DataFrame, dict]:
    """The DEM counts a study's calibration uses, and the DEM parameters they share.

    Realizations of the current DEM code (physics fingerprint) at the study's base physics (no
    variant, such as radius noise) only; DEM points whose other parameters differ from one
    another are refused, since one CA cannot be fitted to two physics at once.
    """
    import json

    from clog.fingerprint import fingerprint

    real = study.realizations("dem")
    if len(real):
        real = real[
            (real["variant"].fillna("") == "") & (real["fingerprint"] == fingerprint("dem"))
        ]
    if len(real) == 0:
        raise ClogError(
            f"study {str(study.path)!r} has no DEM realizations of this DEM code to calibrate on;"
            " run clog refine first"
        )
    pts = study.points("dem").set_index("point_id").loc[real["point_id"].unique()]
    others = {json.dumps({k: v for k, v in json.loads(p).items() if k not in ("D", "mu")},
                         sort_keys=True) for p in pts["params"]}  # fmt: skip
    if len(others) > 1:
        raise ClogError(
            f"the DEM points of {str(study.path)!r} differ in more than D and mu; the calibration"
            " fits one DEM physics at a time"
        )
    return dem_counts(real), json.loads(others.pop())


def ca_base(screen) -> tuple[dict, dict]:
    """(base, start) of a screen result: the CAParams fields that stay as screened, and the
    screened values of the calibratable ones."""
    ca = dict(screen.spec.ca)
    base = {k: v for k, v in ca.items() if k not in PARAMETERS}
    return base, {k: v for k, v in ca.items() if k in PARAMETERS}


def calibration_id(fit: CalibrationFit, base: dict, counts: pd.DataFrame) -> str:
    """A name of a calibration by its content: the SHA-256 (first 16 hex digits) of its fitted
    values, its base and the DEM counts it was fitted to. A calibrated screen records the id of
    the calibration it ran."""
    import hashlib
    import json

    data = counts[["mu", "D", "k", "n"]].to_dict("list")
    text = json.dumps({"values": fit.values, "base": base, "counts": data}, sort_keys=True,
                      default=float)  # fmt: skip
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _reference(results):
    """``reference(mu)`` of :func:`clog.pipeline.crossval.cross_validate` from a study's
    current results: (the DEM's D50, the raw CA's D50) as ``transition.csv`` has them, or None
    where the study lacks them (no refine line at a friction: both are estimated there)."""
    from clog.pipeline import transition as tr

    dem = results.refine.transition if results.refine is not None else None
    raw = results.screen.transition

    def ref(mu: float):
        if dem is None:
            return None
        rows = dem[(dem["variant"] == "") & np.isclose(dem["mu"].to_numpy(float), mu)]
        if rows.empty:
            return None
        try:
            d_raw = tr.at_friction(raw, mu)
        except ClogError:
            return None
        return float(rows["D50"].iloc[0]), d_raw

    return ref


def calibrate_study(
    path,
    runs: int = DEFAULT_RUNS,
    seed: int = DEFAULT_SEED,
    workers: int | None = None,
    cv: bool = True,
    max_evaluations: int = 220,
    progress: Callable[[str, int], Callable[[int], None]] | None = None,
    d50_runs: int = D50_RUNS,
) -> CalibrationResult:
    """``clog calibrate``: fit the study's CA to its DEM realizations, validate by
    leave-one-friction-out, store the result in the study and write ``calibration.csv``,
    ``calibration_cv.csv`` and the study's ``transition.csv`` (whose calibrated-CA rows stay
    only while the calibrated screen is of this calibration). Starts from the study's previous
    calibration when it has a current one. ``d50_runs``: CA realizations per D of a held-out
    friction's D50 (:data:`D50_RUNS`).

    ``progress(label, total)`` may return a callback told of each likelihood evaluation (the
    fit, then the cross-validation; totals are upper bounds, reached at the end of each), the
    fit's -log L through its ``nll`` method and the end of each through its ``close`` method,
    where it has them (:mod:`clog.pipeline.progress`)."""
    from pathlib import Path

    from clog.fingerprint import fingerprint
    from clog.pipeline import crossval
    from clog.pipeline.identity import check_comparable
    from clog.pipeline.store import Study, write_atomic
    from clog.pipeline.study_results import load, write_transition

    path = Path(path)
    with Study.open(path) as study:
        results = load(study)
        if results.screen is None:
            raise ClogError(f"cannot calibrate study {str(path)!r}: {results.notes['screen']}")
        base, screened = ca_base(results.screen)
        counts, dem_params = study_dem_counts(study)
        check_counts(counts)
        check_comparable(
            dataclasses.asdict(CAParams(D=3.0, mu=0.5, **base)), dem_params, "calibrate"
        )
        previous = results.calibration
    start = start_values({**screened, **(previous.fit.values if previous else {})}, base)
    n_free = len(free_parameters(counts))
    total = max_evaluations + hessian_evaluations(n_free) + 1
    bar = progress(f"fit ({len(counts)} DEM points)", total) if progress else None
    fitted = fit(
        counts, start=start, base=base, runs=runs, seed=seed, workers=workers,
        max_evaluations=max_evaluations, on_evaluation=bar,
    )  # fmt: skip
    close_progress(bar)  # at the evaluations made: the limit is only an upper bound
    table = points = None
    n_mu = counts["mu"].nunique()
    if cv and n_mu >= 2:
        total_cv = n_mu * (max_evaluations + 1)
        bar = progress("leave-one-friction-out", total_cv) if progress else None
        counted = (lambda n: bar(n)) if bar is not None else None  # each fold's own -log L
        table, points = crossval.cross_validate(
            counts, fitted, base, runs, seed, workers, max_evaluations, on_evaluation=counted,
            raw=screened, d50_runs=d50_runs, reference=_reference(results),
        )  # fmt: skip
        close_progress(bar)
    span = crossval.span_table(fitted.ca(), base, sorted(counts["mu"].unique()), runs=d50_runs,
                               seed=seed, workers=workers)  # fmt: skip
    result = CalibrationResult(
        fit=fitted, base=base, screened=screened, ca_fingerprint=fingerprint("ca"),
        dem_fingerprint=fingerprint("dem"), id=calibration_id(fitted, base, counts),
        cross_validated=bool(cv and table is not None), d50_runs=d50_runs,
        dem_counts=counts, cv=table, cv_points=points, span=span,
    )  # fmt: skip
    with Study.open(path) as study:
        study.put_result("calibration", result)
    write_atomic(
        path / "calibration.csv",
        lambda tmp: fitted.table().to_csv(tmp, index=False, float_format="%.6g"),
    )
    if table is not None:
        write_atomic(
            path / "calibration_cv.csv",
            lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"),
        )
    write_transition(path)
    return result


def calibrated_ca(path) -> tuple[dict, str]:
    """The CAParams fields of the current calibrated CA of the study at ``path`` and the
    calibration's id (one clear error if it has none, or if it was fitted for other code)."""
    from pathlib import Path

    from clog.pipeline.store import Study
    from clog.pipeline.study_results import load

    with Study.open(Path(path)) as study:
        results = load(study)
    if results.calibration is None:
        why = results.notes.get("calibration", "it has no calibration; run clog calibrate first")
        raise ClogError(f"study {str(path)!r} has no calibration to screen: {why}")
    return results.calibration.ca(), results.calibration.id
