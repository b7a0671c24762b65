"""The Python API: what the ``clog`` commands do, as functions (also ``clog.screen`` etc.).

Each takes the command's options as keyword arguments (``None``: the study file's value, else
the default) and returns what the command writes::

    import clog

    table = clog.screen("study", D="2:5:0.5", mu="0.25,0.5", runs=100, seed=1)
    dem = clog.refine("study", mu="0.5", points=3, target_ci=0.1, budget="5m")
    page = clog.report("study")

``config`` is a study TOML file or a :class:`clog.pipeline.config.StudyConfig`. ``workers`` is
the number of local threads (default: all cores); ``executor`` an entered executor of
:mod:`clog.pipeline.executors` (a Dask one, say) instead. Errors a user can cause raise
:class:`clog.pipeline.errors.ClogError` with one line.
"""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from clog.pipeline import config as _config
from clog.pipeline.config import MAX_RUNS, MAX_SEED, StudyConfig
from clog.pipeline.errors import ClogError

if TYPE_CHECKING:  # pandas loads off the start-up path (clog.pipeline.screen)
    import pandas as pd


def load_config(config=None) -> StudyConfig:
    """A :class:`StudyConfig` from a TOML path, a StudyConfig, or None (the defaults)."""
    if config is None:
        return StudyConfig()
    if isinstance(config, StudyConfig):
        return config
    return _config.load(config)


def with_grains(cfg: StudyConfig, grains) -> StudyConfig:
    """``cfg`` with the shared silo's grain count set (it reaches both models)."""
    if grains is None:
        return cfg
    silo = dataclasses.replace(cfg.silo, n_grains=_config._int("grains", grains, 1, 100_000))
    return dataclasses.replace(cfg, silo=silo)


def screen_config(cfg: StudyConfig, D=None, mu=None, runs=None, seed=None):
    """The screen's settings: ``cfg.screen`` with the options given, the silo folded in."""
    s = cfg.screen
    return dataclasses.replace(
        s,
        D=_config._range("D", D) if D is not None else s.D,
        mu=_config._range("mu", mu) if mu is not None else s.mu,
        runs=_config._int("runs", runs, 1, MAX_RUNS) if runs is not None else s.runs,
        seed=_config._int("seed", seed, 0, MAX_SEED) if seed is not None else s.seed,
        ca=cfg.ca_params(),
    )


def refine_config(
    cfg: StudyConfig,
    mu=None,
    points=None,
    target_ci=None,
    budget=None,
    min_runs=None,
    max_runs=None,
    seed=None,
    target_d50=None,
    design=None,
) -> StudyConfig:
    """``cfg`` with the refine's options given."""
    i, f = _config._int, _config._float
    kw = {}
    if mu is not None:
        kw["mu"] = _config._range("mu", mu)
    if points is not None:
        kw["points"] = i("points", points, 1, 100)
    if target_ci is not None:
        kw["target_ci"] = f("target-ci", target_ci, 0, 0.5, lo_open=True)
    if budget is not None:
        kw["budget"] = _config.parse_duration("budget", budget)
    if min_runs is not None:
        kw["min_runs"] = i("min-runs", min_runs, 1, MAX_RUNS)
    if max_runs is not None:
        kw["max_runs"] = i("max-runs", max_runs, 1, MAX_RUNS)
    if seed is not None:
        kw["seed"] = i("seed", seed, 0, MAX_SEED)
    if target_d50 is not None:
        kw["target_d50"] = f("target-d50", target_d50, 0, 5, lo_open=True)
    if design is not None:
        kw["design"] = _config._choice("design", design, _config.DESIGNS)
    r = dataclasses.replace(cfg.refine, **kw)
    if r.max_runs < r.min_runs:
        raise ClogError(f"max-runs ({r.max_runs}) is below min-runs ({r.min_runs})")
    return dataclasses.replace(cfg, refine=r)


@contextlib.contextmanager
def _local(executor, workers):
    if executor is not None:
        yield executor
        return
    from clog.pipeline.executors import LocalExecutor

    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise ClogError(f"workers must be at least 1, got {workers}")
    with LocalExecutor(workers) as ex:
        yield ex


def screen(
    out,
    D=None,
    mu=None,
    runs=None,
    seed=None,
    grains=None,
    config=None,
    workers=None,
    executor=None,
    progress=None,
    confirm=None,
    calibration=None,
) -> pd.DataFrame:
    """``clog screen``: the CA over the (D, mu) grid into the study ``out``; returns its table
    (one row per point: P_jam with its Wilson 95 % interval, mean N_out, remaining, CPU s) and
    writes ``screen.csv``, ``screen.parquet`` and ``screen_pjam.png``. ``D`` and ``mu`` are
    ranges ``"start:stop:step"`` (stop included), lists, or numbers. With ``calibration`` (a
    study folder with a calibration, ``out`` itself for instance) it runs the calibrated CA
    instead and writes ``screen_calibrated.*`` beside the raw screen."""
    from clog.pipeline.screen import run_screen

    cfg = with_grains(load_config(config), grains)
    spec, kind = screen_spec(screen_config(cfg, D, mu, runs, seed), calibration)
    with _local(executor, workers) as ex:
        return run_screen(Path(out), spec, ex, progress=progress, confirm=confirm, kind=kind)


def screen_spec(s, calibration=None):
    """The ScreenSpec of screen settings ``s`` and its kind: the raw CA, or the calibrated CA
    of the study ``calibration`` (its fitted fields replace the screen's)."""
    from clog.pipeline.screen import ScreenSpec

    if calibration is None:
        return ScreenSpec(D=s.D, mu=s.mu, runs=s.runs, seed=s.seed, ca=s.ca), "screen"
    from clog.pipeline.calibrate import calibrated_ca  # scipy.optimize: half a second to import

    cal = calibrated_ca(Path(calibration))
    if int(cal.get("n_grains", 200)) != int(s.ca.get("n_grains", 200)):
        raise ClogError(
            f"the calibration of {str(calibration)!r} is for {cal.get('n_grains', 200)} grains,"
            f" this screen has {s.ca.get('n_grains', 200)}"
        )
    ca = {**s.ca, **cal}
    return ScreenSpec(D=s.D, mu=s.mu, runs=s.runs, seed=s.seed, ca=ca), "screen_calibrated"


def calibrate(
    study,
    runs=None,
    seed=None,
    workers=None,
    cv=True,
    evaluations=None,
    cv_evaluations=None,
    progress=None,
    d50_runs=None,
):
    """``clog calibrate``: fit the CA's free parameters to the study's DEM realizations by
    maximum likelihood (:mod:`clog.pipeline.calibrate`), validate by leave-one-friction-out,
    and write ``calibration.csv`` (parameter, value, low, high) and ``calibration_cv.csv``.
    Returns (Calibration, cross-validation table or None)."""
    from clog.pipeline import calibrate as cb

    i = _config._int
    return cb.calibrate_study(
        Path(study),
        runs=i("runs", runs, 20, 100_000) if runs is not None else cb.DEFAULT_RUNS,
        seed=i("seed", seed, 0, MAX_SEED) if seed is not None else cb.DEFAULT_SEED,
        workers=workers, cv=cv,
        max_evaluations=i("evaluations", evaluations, 1, 100_000) if evaluations else 220,
        cv_evaluations=i("cv-evaluations", cv_evaluations, 1, 100_000) if cv_evaluations else 80,
        progress=progress,
        d50_runs=i("d50-runs", d50_runs, 20, 100_000) if d50_runs is not None else cb.D50_RUNS,
    )  # fmt: skip


def refine(
    study,
    mu=None,
    points=None,
    target_ci=None,
    budget=None,
    min_runs=None,
    max_runs=None,
    seed=None,
    target_d50=None,
    design=None,
    grains=None,
    config=None,
    workers=None,
    executor=None,
    progress=None,
) -> pd.DataFrame:
    """``clog refine``: the DEM finds its own transition at each friction (the CA's prediction
    its prior), in rounds until every D50 interval is within ``target_d50`` and bracketed, or
    ``budget`` is spent; returns the table it writes to ``refine.csv`` (``attrs["transition"]``:
    ``transition.csv``; ``attrs["budget_hit"]``: the budget cut it)."""
    from clog.pipeline.refine import run_refine

    cfg = with_grains(load_config(config), grains)
    cfg = refine_config(
        cfg, mu, points, target_ci, budget, min_runs, max_runs, seed, target_d50, design
    )
    with _local(executor, workers) as ex:
        return run_refine(Path(study), cfg, ex, progress=progress)


def report(study, out=None) -> Path:
    """``clog report``: the side-by-side CA and DEM report; returns the HTML file's path."""
    from clog.pipeline.report import build_report
    from clog.pipeline.store import Study

    Study.open(study).close()
    return build_report(Path(study), out)


def export(study, out=None) -> list[Path]:
    """``clog export``: every realization, point and summary as CSV and Parquet."""
    from clog.pipeline.export import export as _export

    return _export(Path(study), out)
