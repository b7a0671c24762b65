"""The calibrated CA's predictions and their leave-one-friction-out validation.

Every D50 here is :func:`clog.pipeline.transition.estimate`, the estimator of
``transition.csv``: the DEM's D50 at a friction is its refine line's row where the study has
one (the same number as ``transition.csv``), the raw CA's is the raw screen's row there, and a
held-out calibrated CA's is the estimate of that CA's P_jam(D) measured finely around its
transition (:func:`ca_d50`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from clog.pipeline import transition as tr
from clog.pipeline.calibrate import (
    D50_COARSE,
    D50_FINE,
    D50_RUNS,
    DEFAULT_RUNS,
    DEFAULT_SEED,
    Emulator,
    fit,
    free_parameters,
)
from clog.pipeline.results import CalibrationFit


def d50(D, k, n, prior: float | None = None) -> float:
    """D50 of counts against D (:func:`clog.pipeline.transition.estimate`; ``prior``: its prior
    centre, None for a CA's own)."""
    return float(tr.estimate(D, k, n, prior=prior).D50)


def ca_d50(
    values: dict,
    mu: float,
    base: dict | None = None,
    runs: int = 200,
    seed: int = DEFAULT_SEED,
    workers: int | None = None,
    grid: Sequence[float] | None = None,
) -> tr.Estimate:
    """The CA's D50 at friction ``mu`` for parameters ``values`` ({} is the raw CA): the
    transition estimate of its P_jam from ``runs`` realizations per D on ``grid``. The default
    grid is two-stage: :data:`D50_COARSE` with runs/4 realizations to find the transition, then
    :data:`D50_FINE` about it."""
    if grid is None:
        coarse = D50_COARSE
        emu = Emulator(np.full(coarse.size, mu), coarse, base, max(runs // 4, 20), seed, workers)
        first = tr.estimate(coarse, emu.jams(values), np.full(coarse.size, emu.runs))
        if not math.isfinite(first.D50):
            return first
        grid = D50_FINE + first.D50
        grid = grid[grid >= 0.25]
    Ds = np.asarray(grid, float)
    emu = Emulator(np.full(Ds.size, mu), Ds, base, runs, seed, workers)
    return tr.estimate(Ds, emu.jams(values), np.full(Ds.size, runs))


def ca_d50_runs(runs: int) -> int:
    """CA realizations of one :func:`ca_d50` with its default grid."""
    return D50_COARSE.size * max(runs // 4, 20) + D50_FINE.size * runs


CV_POINT_COLUMNS = ("mu", "D", "k", "n", "p_raw", "p_cal")
CV_COLUMNS = (
    "mu", "points", "predictable", "converged", "D50_dem", "D50_raw", "D50_cal", "D50_cal_low",
    "D50_cal_high", "err_D50_raw", "err_D50_cal", "points_inside", "mae_pjam_raw",
    "mae_pjam_cal", "within_015_raw", "within_015_cal", "note",
)  # fmt: skip


def cross_validate(
    counts: pd.DataFrame,
    full: CalibrationFit,
    base: dict | None = None,
    runs: int = DEFAULT_RUNS,
    seed: int = DEFAULT_SEED,
    workers: int | None = None,
    max_evaluations: int = 220,
    held_out: Sequence[float] | None = None,
    on_evaluation: Callable[[int], None] | None = None,
    raw: dict | None = None,
    d50_runs: int = D50_RUNS,
    reference: Callable[[float], tuple[float, float]] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Leave-one-friction-out validation. For each DEM friction, the CA is fitted to the other
    frictions alone, as the full fit ``full`` was to all of them: from the screen's CA (``raw``,
    its calibratable values, with :data:`clog.pipeline.calibrate.START`; never from a fit that
    saw the held-out friction), with the same evaluation allowance ``max_evaluations`` and the
    same convergence rule, its free parameters those the remaining data constrain; then the
    held-out friction is predicted with the raw and with that calibrated CA.

    A friction whose parameters only its own data constrain (those free in ``full`` that the
    remaining frictions leave fixed: ``p_geo`` and ``span_max0`` for mu = 0, where no other
    friction fits them) is *not predictable*: the fold would fix them at the raw CA's values,
    so its D50 is not a prediction of the calibrated CA; its row has ``predictable`` False, no
    calibrated prediction, and a note naming them.

    ``reference(mu)`` gives (the DEM's D50, the raw CA's D50) at a friction: the study's
    ``transition.csv`` values; without it both are estimated here (the DEM's with the raw CA's
    D50 as prior centre, as the refine's line starts). Returns the table (:data:`CV_COLUMNS`:
    per friction the D50s, the errors CA - DEM in d, and over the held-out DEM points whose
    P_jam lies in (0.05, 0.95), "inside": the mean |P_CA - P_DEM| and the share within 0.15)
    and the per-point predictions (:data:`CV_POINT_COLUMNS`).
    """
    from clog.pipeline.calibrate import start_values

    mus = sorted(counts["mu"].unique()) if held_out is None else list(held_out)
    start = start_values(raw or {}, base)
    rows, per_point = [], []
    for mu in mus:
        train = counts[counts["mu"] != mu]
        test = counts[counts["mu"] == mu]
        if train["mu"].nunique() < 1 or test.empty:
            continue
        free = free_parameters(train)
        lost = [f for f in full.free if f not in free]
        ref = reference(float(mu)) if reference is not None else None
        if lost:
            note = (f"not predictable: {', '.join(lost)} are fitted to this friction's data"
                    " alone (no other friction constrains them)")  # fmt: skip
            rows.append(predict_row(mu, test, None, base, runs, seed, workers, raw, per_point,
                                    d50_runs, ref, note=note))  # fmt: skip
            continue
        cal = fit(
            train, start=start, free=tuple(f for f in full.free if f in free), base=base,
            runs=runs, seed=seed, workers=workers, max_evaluations=max_evaluations,
            intervals=False, on_evaluation=on_evaluation,
        )  # fmt: skip
        rows.append(predict_row(mu, test, cal.values, base, runs, seed, workers, raw, per_point,
                                d50_runs, ref, converged=cal.converged))  # fmt: skip
    return (pd.DataFrame(rows, columns=list(CV_COLUMNS)),
            pd.DataFrame(per_point, columns=list(CV_POINT_COLUMNS)))  # fmt: skip


def predict_row(
    mu, test, values, base, runs, seed, workers, raw=None, per_point=None, d50_runs=D50_RUNS,
    reference: tuple[float, float] | None = None, converged: bool = True, note: str = "",
) -> dict:  # fmt: skip
    """One row of :data:`CV_COLUMNS`: the raw and calibrated (``values``; None: not
    predictable) CA at the DEM points ``test`` of friction ``mu``; ``reference``: (the DEM's
    D50, the raw CA's D50) there."""
    D, k, n = (test[c].to_numpy(float) for c in ("D", "k", "n"))
    p_dem = k / n
    emu = Emulator(np.full(D.size, mu), D, base, runs, seed, workers)
    raw = dict(raw or {})
    p_raw = emu.jams(raw) / runs
    p_cal = emu.jams(values) / runs if values is not None else np.full(D.size, math.nan)
    inside = (p_dem > 0.05) & (p_dem < 0.95)
    if reference is not None:
        d_dem, d_raw = reference
    else:
        d_raw = ca_d50(raw, mu, base, runs=d50_runs, workers=workers, seed=seed).D50
        d_dem = d50(D, k, n, prior=d_raw if math.isfinite(d_raw) else None)
    cal = (ca_d50(values, mu, base, runs=d50_runs, workers=workers, seed=seed)
           if values is not None else None)  # fmt: skip
    if per_point is not None:
        per_point.extend(zip(np.full(D.size, float(mu)), D, k, n, p_raw, p_cal, strict=True))

    def mae(p):
        return float(np.abs(p - p_dem)[inside].mean()) if inside.any() else math.nan

    def within(p):
        if not inside.any() or np.isnan(p).all():
            return math.nan
        return float((np.abs(p - p_dem)[inside] <= 0.15).mean())

    d_cal = (cal.D50, cal.D50_low, cal.D50_high) if cal is not None else (math.nan,) * 3
    return {
        "mu": float(mu), "points": int(D.size), "predictable": values is not None,
        "converged": bool(converged) if values is not None else False, "D50_dem": d_dem,
        "D50_raw": d_raw, "D50_cal": d_cal[0], "D50_cal_low": d_cal[1],
        "D50_cal_high": d_cal[2], "err_D50_raw": d_raw - d_dem, "err_D50_cal": d_cal[0] - d_dem,
        "points_inside": int(inside.sum()), "mae_pjam_raw": mae(p_raw),
        "mae_pjam_cal": mae(p_cal), "within_015_raw": within(p_raw),
        "within_015_cal": within(p_cal), "note": note,
    }  # fmt: skip


def predict_held_out(
    train: pd.DataFrame,
    test: pd.DataFrame,
    base: dict | None = None,
    runs: int = DEFAULT_RUNS,
    seed: int = DEFAULT_SEED,
    workers: int | None = None,
    max_evaluations: int = 220,
) -> tuple[CalibrationFit, pd.DataFrame, pd.DataFrame]:
    """Fit on ``train`` and predict every friction of ``test`` (the bench's split): the
    calibration, a table of :data:`CV_COLUMNS` rows and the per-point predictions. A test
    friction that would free parameters the training data leave fixed (mu = 0, when the
    training data have none) is not predictable, as in :func:`cross_validate`."""
    cal = fit(
        train, base=base, runs=runs, seed=seed, workers=workers, max_evaluations=max_evaluations
    )
    per_point: list = []
    rows = []
    for mu, g in test.groupby("mu"):
        lost = [f for f in free_parameters(pd.concat([train, g])) if f not in cal.free]
        note = (f"not predictable: {', '.join(lost)} are fitted to this friction's data alone"
                if lost else "")  # fmt: skip
        values = None if lost else cal.values
        rows.append(predict_row(mu, g, values, base, runs, seed, workers, per_point=per_point,
                                converged=cal.converged, note=note))  # fmt: skip
    return (cal, pd.DataFrame(rows, columns=list(CV_COLUMNS)),
            pd.DataFrame(per_point, columns=list(CV_POINT_COLUMNS)))  # fmt: skip


def cv_summary(cv: pd.DataFrame) -> dict:
    """What a leave-one-friction-out table says in a few numbers, over its predictable
    frictions (``n``; ``not_predictable``: the others): the RMS D50 error of the raw and the
    calibrated CA (``rms_raw``, ``rms_cal``, d), at how many the
    calibrated CA is the closer (``closer`` of ``n``), the held-out DEM points inside
    (0.05, 0.95) (``inside``), and over them the mean |P_CA - P_DEM| (``bias_raw``,
    ``bias_cal``) and the share within 0.15 (``within_raw``, ``within_cal``), each pooled over
    the frictions by their points inside."""

    def rms(x):
        x = np.asarray(x, float)
        x = x[np.isfinite(x)]
        return float(np.sqrt(np.mean(x**2))) if x.size else math.nan

    unpredictable = cv[~cv["predictable"].astype(bool)] if "predictable" in cv else cv.iloc[0:0]
    cv = cv[cv["predictable"].astype(bool)] if "predictable" in cv else cv
    w = cv["points_inside"].to_numpy(float)

    def pooled(col):
        v = cv[col].to_numpy(float)
        ok = np.isfinite(v) & (w > 0)
        return float(np.sum(v[ok] * w[ok]) / np.sum(w[ok])) if ok.any() else math.nan

    err_raw, err_cal = cv["err_D50_raw"].to_numpy(float), cv["err_D50_cal"].to_numpy(float)
    return {
        "n": int(len(cv)), "not_predictable": [float(m) for m in unpredictable["mu"]],
        "rms_raw": rms(err_raw), "rms_cal": rms(err_cal),
        "closer": int((np.abs(err_cal) < np.abs(err_raw)).sum()), "inside": int(w.sum()),
        "bias_raw": pooled("mae_pjam_raw"), "bias_cal": pooled("mae_pjam_cal"),
        "within_raw": pooled("within_015_raw"), "within_cal": pooled("within_015_cal"),
    }  # fmt: skip


SPAN_COLUMNS = ("mu", "S_max", "D50_free", "D50_free_low", "D50_free_high")


def span_table(values: dict, base: dict | None, mus, runs: int = D50_RUNS,
               seed: int = DEFAULT_SEED, workers: int | None = None) -> pd.DataFrame:  # fmt: skip
    """How the calibrated CA's transition follows its span limit: per friction the largest
    stable span S_max(mu) = span_max0 + span_gain F(mu) (docs/ca.md) and the D50, with its
    interval, of the same CA with the span limit switched off (``span_width`` = 0). Beside the
    calibrated CA's own D50 (transition.csv) it says whether the span limit sets the
    transition: where D50 sits a fixed distance below S_max and the D50 without the limit is far
    above it, a held-out friction mostly tests how well F(mu) interpolates S_max."""
    from clog.ca.params import CAParams, friction_share

    rows = []
    off = {**values, "span_width": 0.0}
    for mu in mus:
        p = CAParams(D=3.0, mu=float(mu), **(base or {}), **values)
        s_max = p.span_max0 + p.span_gain * friction_share(float(mu), p.mu_c, p.mu_shape)
        free = ca_d50(off, float(mu), base, runs=runs, seed=seed, workers=workers)
        rows.append((float(mu), float(s_max), free.D50, free.D50_low, free.D50_high))
    return pd.DataFrame(rows, columns=list(SPAN_COLUMNS))
