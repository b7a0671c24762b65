"""The Python API: what the ``clog`` commands do, as functions (also ``clog.screen`` etc.).

Each takes the command's options as keyword arguments (``None``: the study file's value, else
the default) and returns what the command writes::

    import clog

    screen = clog.screen("study", D="2:5:0.5", mu="0.25,0.5", runs=100, seed=1)
    refine = clog.refine("study", mu="0.5", budget="5m")
    page = clog.report("study")

Each stage returns its typed result (:mod:`clog.pipeline.results`): ``screen.frame()`` is the
table of ``screen.csv``, ``refine.transition`` the DEM's rows of ``transition.csv``.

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

if TYPE_CHECKING:  # the stages load off the start-up path
    from clog.pipeline.job import JobResult
    from clog.pipeline.results import RefineResult, ScreenResult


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
) -> ScreenResult:
    """``clog screen``: the CA over the (D, mu) grid into the study ``out``; returns its
    :class:`~clog.pipeline.results.ScreenResult` (``.frame()``: one row per point, P_jam with
    its Wilson 95 % interval, mean N_out, remaining, CPU s; ``.transition``: its D50 per
    friction) and writes ``screen.csv``, ``screen.parquet``, ``screen_pjam.png`` and the
    study's ``transition.csv``. ``D`` and ``mu`` are ranges ``"start:stop:step"`` (stop
    included), lists, or numbers. With ``calibration`` (a study folder with a calibration,
    ``out`` itself for instance) it runs the calibrated CA instead and writes
    ``screen_calibrated.*`` beside the raw screen."""
    from clog.pipeline.screen import run_screen

    cfg = with_grains(load_config(config), grains)
    spec, kind, cal_id = screen_spec(screen_config(cfg, D, mu, runs, seed), calibration)
    with _local(executor, workers) as ex:
        return run_screen(
            Path(out), spec, ex, progress=progress, confirm=confirm, kind=kind,
            calibration_id=cal_id,
        )  # fmt: skip


def screen_spec(s, calibration=None):
    """(ScreenSpec, kind, calibration id) of screen settings ``s``: the raw CA ("screen", ""),
    or the calibrated CA of the study ``calibration`` (its fitted fields replace the
    screen's: "screen_calibrated" and the calibration's id)."""
    from clog.pipeline.screen import ScreenSpec

    if calibration is None:
        return ScreenSpec(D=s.D, mu=s.mu, runs=s.runs, seed=s.seed, ca=s.ca), "screen", ""
    from clog.pipeline.calibrate import calibrated_ca  # scipy.optimize: half a second to import

    cal, cal_id = calibrated_ca(Path(calibration))
    if int(cal.get("n_grains", 200)) != int(s.ca.get("n_grains", 200)):
        raise ClogError(
            f"the calibration of {str(calibration)!r} is for {cal.get('n_grains', 200)} grains,"
            f" this screen has {s.ca.get('n_grains', 200)}"
        )
    ca = {**s.ca, **cal}
    spec = ScreenSpec(D=s.D, mu=s.mu, runs=s.runs, seed=s.seed, ca=ca)
    return spec, "screen_calibrated", cal_id


def calibrate(
    study,
    runs=None,
    seed=None,
    workers=None,
    cv=True,
    evaluations=None,
    progress=None,
    d50_runs=None,
):
    """``clog calibrate``: fit the CA's free parameters to the study's DEM realizations by
    maximum likelihood (:mod:`clog.pipeline.calibrate`), validate by leave-one-friction-out,
    and write ``calibration.csv`` (parameter, value, low, high, free, converged) and
    ``calibration_cv.csv``. Returns the
    :class:`~clog.pipeline.results.CalibrationResult`."""
    from clog.pipeline import calibrate as cb

    i = _config._int
    return cb.calibrate_study(
        Path(study),
        runs=i("runs", runs, 20, 100_000) if runs is not None else cb.DEFAULT_RUNS,
        seed=i("seed", seed, 0, MAX_SEED) if seed is not None else cb.DEFAULT_SEED,
        workers=workers, cv=cv,
        max_evaluations=i("evaluations", evaluations, 1, 100_000) if evaluations else 220,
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
) -> RefineResult:
    """``clog refine``: the DEM finds its own transition at each friction (the CA's prediction
    its prior), in rounds until every D50 interval is within ``target_d50`` and bracketed, or
    ``budget`` is spent; returns the :class:`~clog.pipeline.results.RefineResult` (``.points``:
    ``refine.csv``; ``.transition``: the DEM's rows of ``transition.csv``; ``.stopped_by``:
    whether the budget cut it)."""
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


def run(
    out="demo",
    runs=None,
    mu=None,
    target_d50=None,
    target_ci=None,
    budget=None,
    max_runs=None,
    deadline="7.5m",
    grains=None,
    config=None,
    workers=None,
    executor=None,
    events=None,
) -> JobResult:
    """``clog run``: the main job (:func:`clog.pipeline.job.run`: screen, refine, calibrate,
    the calibrated screen, report) on the study ``out``; without ``config``, the main job's
    default study (:func:`clog.pipeline.job.main_job_config`). ``deadline``: the job's
    wall-clock limit; ``events``: a :class:`clog.pipeline.job.Events` told of progress and of
    each stage's result. Returns the :class:`clog.pipeline.job.JobResult`."""
    from clog.pipeline import job

    seconds = _config.parse_duration("deadline", deadline)
    cfg = with_grains(load_config(config), grains)
    if config is None:
        cfg = job.main_job_config(cfg)
    spec, _, _ = screen_spec(screen_config(cfg, None, None, runs, None))
    cfg = refine_config(cfg, mu, None, target_ci, budget, None, max_runs, None, target_d50, None)
    with _local(executor, workers) as ex:
        return job.run(Path(out), cfg, spec, ex, workers=workers, deadline_s=seconds,
                       events=events)  # fmt: skip
