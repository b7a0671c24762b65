"""The Python API: every ``clog`` command as a function (also ``clog.screen`` etc.).

Each takes the command's options as keyword arguments, with the command's defaults, and returns
what the command writes::

    import clog

    screen = clog.screen("study", D="2:5:0.5", mu="0.25,0.5", runs=100, seed=1)
    refine = clog.refine("study", mu="0.5", budget="5m")
    page = clog.report("study")

Each stage returns its typed result (:mod:`clog.pipeline.results`): ``screen.frame()`` is the
table of ``screen.csv``, ``refine.transition`` the DEM's rows of ``transition.csv``.

An option left at ``None`` takes, in this order, what the study already knows (the settings of
its CA screen: the grid, runs, seed and silo, read by :func:`known_screen`), the study file's
value (``config``), and the default. A command that reads a study refuses, in one line, a
setting that contradicts it (a refine's ``grains`` other than its screen's).

``config`` is a study TOML file or a :class:`clog.pipeline.config.StudyConfig`. ``workers`` is
the number of local threads (default: all cores); ``executor`` is "local" (threads), "dask" (a
cluster at ``scheduler`` or ``scheduler_file``) or an entered executor of
:mod:`clog.pipeline.executors`. ``progress`` is a progress factory
(:mod:`clog.pipeline.progress`), ``confirm(size)`` the size guard of a sweep, called before
anything runs (it refuses by raising). Errors a user can cause raise
:class:`clog.pipeline.errors.ClogError` with one line, before anything is written.
"""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from clog.pipeline import config as _config
from clog.pipeline.config import (
    MAX_RUNS,
    MAX_SEED,
    StudyConfig,
    check_choice,
    check_float,
    check_int,
    check_range,
    check_widths,
)
from clog.pipeline.errors import ClogError

if TYPE_CHECKING:  # the stages load off the start-up path
    from clog.pipeline.job import Events, JobResult
    from clog.pipeline.results import (
        AvalancheResult,
        CalibrationResult,
        ConvergenceResult,
        RefineResult,
        ScreenResult,
    )
    from clog.pipeline.screen import ScreenSpec
    from clog.pipeline.show import ShowResult

COMMANDS = (
    "screen", "refine", "calibrate", "report", "export", "run", "show", "avalanche", "convergence",
)  # fmt: skip
"""The commands, each a function of this module of the same name."""


# -- settings ------------------------------------------------------------------------------------
def load_config(config=None) -> StudyConfig:
    """A :class:`StudyConfig` from a TOML path, a StudyConfig, or None (the defaults)."""
    if config is None:
        return StudyConfig()
    if isinstance(config, StudyConfig):
        return config
    return _config.load(config)


def known_screen(study) -> ScreenSpec | None:
    """The settings of the study's CA screen (its grid, runs, seed and silo), or None where
    ``study`` is not a study (or one that another process is creating) or has no screen."""
    from clog.pipeline.results import ScreenResult
    from clog.pipeline.store import Study, is_being_created, is_study

    if study is None or not is_study(Path(study)):
        return None
    try:
        with Study.open(study) as st:
            result = st.result("screen", ScreenResult)
    except ClogError:
        if is_being_created(Path(study)):  # another process has just begun to create it
            return None
        raise
    return None if result is None else result.spec


def with_grains(cfg: StudyConfig, grains=None, known=None, strict: bool = False) -> StudyConfig:
    """``cfg`` with the shared silo's grain count (it reaches both models): ``grains``, else the
    study file's, else the study's screen's (``known``, a ScreenSpec), else the default. With
    ``strict`` (a command that reads the study), a count given that differs from the screen's is
    refused in one line."""
    n_known = None if known is None else int(known.ca.get("n_grains", _config.Silo.n_grains))
    if grains is not None:
        n = check_int("grains", grains, 1, 100_000)
        given = f"grains = {n}"
    elif "silo.n_grains" in cfg.given:
        n, given = cfg.silo.n_grains, f"the study file's silo.n_grains = {cfg.silo.n_grains}"
    else:
        n, given = (cfg.silo.n_grains if n_known is None else n_known), ""
    if strict and given and n_known is not None and n != n_known:
        raise ClogError(
            f"{given} contradicts the study, whose CA screen has {n_known} grains; leave it out"
            " to take the study's"
        )
    return dataclasses.replace(cfg, silo=dataclasses.replace(cfg.silo, n_grains=n))


def screen_config(cfg: StudyConfig, *, D=None, mu=None, runs=None, seed=None, known=None):
    """The screen's settings: each option given, else the study file's, else the study's
    screen's (``known``), else the default; the silo folded into ``ca``."""
    s = cfg.screen

    def pick(name, value, check):
        if value is not None:
            return check(value)
        if known is None or f"screen.{name}" in cfg.given:
            return getattr(s, name)
        return getattr(known, name)

    return dataclasses.replace(
        s,
        D=pick("D", D, lambda v: check_widths("D", check_range("D", v))),
        mu=pick("mu", mu, lambda v: check_range("mu", v)),
        runs=pick("runs", runs, lambda v: check_int("runs", v, 1, MAX_RUNS)),
        seed=pick("seed", seed, lambda v: check_int("seed", v, 0, MAX_SEED)),
        ca=cfg.ca_params(),
    )


def refine_config(
    cfg: StudyConfig,
    *,
    mu=None,
    points=None,
    target_ci=None,
    budget=None,
    min_runs=None,
    max_runs=None,
    seed=None,
    target_d50=None,
    design=None,
    known=None,
) -> StudyConfig:
    """``cfg`` with the refine's options given. Where neither an option nor the study file sets
    them, the seed is the study's screen's (``known``) and the frictions are the default ones
    within the screen's (or its middle friction where none is). A friction outside the screen's
    is refused in one line."""
    i, f = check_int, check_float
    r = cfg.refine
    kw = {}
    if mu is not None:
        kw["mu"] = check_range("mu", mu)
    elif known is not None and "refine.mu" not in cfg.given:
        lo, hi = min(known.mu), max(known.mu)
        inside = tuple(m for m in r.mu if lo - 1e-9 <= m <= hi + 1e-9)
        kw["mu"] = inside or (sorted(known.mu)[len(known.mu) // 2],)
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
    elif known is not None and "refine.seed" not in cfg.given:
        kw["seed"] = known.seed
    if target_d50 is not None:
        kw["target_d50"] = f("target-d50", target_d50, 0, 5, lo_open=True)
    if design is not None:
        kw["design"] = check_choice("design", design, _config.DESIGNS)
    r = dataclasses.replace(r, **kw)
    if min(r.mu) < 0:
        raise ClogError(f"mu must be >= 0, got {min(r.mu):g}")
    if r.max_runs < r.min_runs:
        raise ClogError(f"max-runs ({r.max_runs}) is below min-runs ({r.min_runs})")
    cfg = dataclasses.replace(cfg, refine=r)
    if known is not None:
        check_frictions(cfg, known.mu)
    return cfg


def check_frictions(cfg: StudyConfig, screened) -> None:
    """Refuse, in one line, a friction of the refine (or of a variant) outside the frictions
    ``screened``: the CA gives no prior there (within them, a friction off the grid takes the
    CA's D50 interpolated in mu)."""
    lo, hi = min(screened), max(screened)
    for v in [None, *cfg.variants]:
        mus = cfg.refine.mu if v is None or v.mu is None else v.mu
        for m in mus:
            if not lo - 1e-9 <= m <= hi + 1e-9:
                where = f" (variant {v.name!r})" if v is not None else ""
                raise ClogError(
                    f"mu = {m:g}{where} is outside the CA screen's frictions ({lo:g}..{hi:g});"
                    " widen the screen's mu range first"
                )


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


def _workers(workers) -> int | None:
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ClogError(f"workers must be at least 1, got {workers}")
    return workers


@contextlib.contextmanager
def _executor(executor=None, workers=None, scheduler=None, scheduler_file=None):
    """An entered executor: ``executor`` itself where it is one; "local" (default): threads,
    ``workers`` of them (all cores); "dask": the cluster at ``scheduler`` or
    ``scheduler_file`` (a local one without)."""
    workers = _workers(workers)
    if executor is not None and not isinstance(executor, str):
        yield executor
        return
    from clog.pipeline.executors import DaskExecutor, LocalExecutor

    if check_choice("executor", executor or "local", ("local", "dask")) == "dask":
        ex = DaskExecutor(scheduler, scheduler_file)
    elif scheduler or scheduler_file:
        raise ClogError("--scheduler and --scheduler-file go with --executor dask")
    else:
        ex = LocalExecutor(workers)
    with ex as entered:
        yield entered


def _study_path(study) -> Path:
    if study is None or (isinstance(study, str) and not study.strip()):
        raise ClogError("give a study folder")
    return Path(study)


# -- the commands --------------------------------------------------------------------------------
def screen(study="study", *, D=None, mu=None, runs=None, seed=None, calibration=None, grains=None,
           config=None, workers=None, executor="local", scheduler=None, scheduler_file=None,
           progress=None, confirm=None) -> ScreenResult:  # fmt: skip
    """``clog screen``: the CA over the (D, mu) grid into the study ``study``; returns its
    :class:`~clog.pipeline.results.ScreenResult` (``.frame()``: one row per point, P_jam with
    its Wilson 95 % interval, mean N_out, remaining, CPU s; ``.transition``: its D50 per
    friction) and writes ``screen.csv``, ``screen.parquet``, ``screen_pjam.png`` and the
    study's ``transition.csv``. ``D`` (each at least 1) and ``mu`` are ranges
    ``"start:stop:step"`` (stop included), lists, or numbers; the defaults are the study's
    screen's (a rerun resumes it), else 1:6:0.25, 0:1:0.05, 200 runs, seed 1 and 200 grains.
    With ``calibration`` (a study folder with a calibration, ``study`` itself for instance) it
    runs the calibrated CA instead and writes ``screen_calibrated.*`` beside the raw screen."""
    from clog.pipeline.screen import run_screen

    out = _study_path(study)
    cfg = load_config(config)
    known = known_screen(out)
    cfg = with_grains(cfg, grains, known)
    s = screen_config(cfg, D=D, mu=mu, runs=runs, seed=seed, known=known)
    spec, kind, cal_id = screen_spec(s, calibration)
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        return run_screen(
            out, spec, ex, progress=progress, confirm=confirm, kind=kind, calibration_id=cal_id
        )


def refine(study="study", *, mu=None, points=None, target_ci=None, budget=None, min_runs=None,
           max_runs=None, seed=None, target_d50=None, design=None, grains=None, config=None,
           workers=None, executor="local", scheduler=None, scheduler_file=None,
           progress=None) -> RefineResult:  # fmt: skip
    """``clog refine``: the DEM finds its own transition at each friction ``mu`` (the CA's
    prediction its prior, interpolated in mu off the screen's grid), in rounds until every D50
    interval is within ``target_d50`` and bracketed, or ``budget`` is spent; returns the
    :class:`~clog.pipeline.results.RefineResult` (``.points``: ``refine.csv``;
    ``.transition``: the DEM's rows of ``transition.csv``; ``.stopped_by``: whether the budget
    cut it). The silo and the seed are the study's screen's; ``design`` "adaptive" (default) or
    "fixed" (``points`` widths across the CA's band, each to the Wilson half-width
    ``target_ci``, which is also every slice point's)."""
    from clog.pipeline.refine import run_refine

    path = _study_path(study)
    known = known_screen(path)
    cfg = with_grains(load_config(config), grains, known, strict=True)
    cfg = refine_config(
        cfg, mu=mu, points=points, target_ci=target_ci, budget=budget, min_runs=min_runs,
        max_runs=max_runs, seed=seed, target_d50=target_d50, design=design, known=known,
    )  # fmt: skip
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        return run_refine(path, cfg, ex, progress=progress)


def calibrate(study="study", *, runs=None, seed=None, evaluations=None, cv=True, d50_runs=None,
              workers=None, progress=None) -> CalibrationResult:  # fmt: skip
    """``clog calibrate``: fit the CA's free parameters to the study's DEM realizations by
    maximum likelihood (:mod:`clog.pipeline.calibrate`), validate by leave-one-friction-out
    (``cv``), and write ``calibration.csv`` (parameter, value, low, high, free, converged) and
    ``calibration_cv.csv``. ``runs``: CA realizations per DEM point and evaluation (300);
    ``seed``: of the CA's common random numbers (11); ``evaluations``: the most likelihood
    evaluations (220); ``d50_runs``: CA realizations per width of a held-out friction's D50
    (400). Returns the :class:`~clog.pipeline.results.CalibrationResult`."""
    from clog.pipeline import calibrate as cb

    path = _study_path(study)
    i = check_int
    runs = i("runs", runs, 20, 100_000) if runs is not None else cb.DEFAULT_RUNS
    seed = i("seed", seed, 0, MAX_SEED) if seed is not None else cb.DEFAULT_SEED
    most = i("evaluations", evaluations, 1, 100_000) if evaluations is not None else 220
    d50 = i("d50-runs", d50_runs, 20, 100_000) if d50_runs is not None else cb.D50_RUNS
    return cb.calibrate_study(path, runs=runs, seed=seed, workers=_workers(workers), cv=bool(cv),
                              max_evaluations=most, progress=progress, d50_runs=d50)  # fmt: skip


def report(study="study", *, out=None) -> Path:
    """``clog report``: the side-by-side CA and DEM report, into ``out`` (default
    ``STUDY/report``); returns the HTML file's path."""
    from clog.pipeline.report import build_report
    from clog.pipeline.store import Study

    path = _study_path(study)
    Study.open(path).close()
    return build_report(path, out)


def export(study="study", *, out=None) -> list[Path]:
    """``clog export``: every realization, point and summary as CSV and Parquet, into ``out``
    (default ``STUDY/export``); returns the files written."""
    from clog.pipeline.export import export as _export

    return _export(_study_path(study), out)


def run(study="demo", *, runs=None, mu=None, target_d50=None, target_ci=None, budget=None,
        max_runs=None, deadline="7.5m", grains=None, config=None, workers=None, executor="local",
        scheduler=None, scheduler_file=None, events: Events | None = None,
        ) -> JobResult:  # fmt: skip
    """``clog run``: the main job (:func:`clog.pipeline.job.run`: screen, refine, calibrate,
    the calibrated screen, report) on the study ``study``; without ``config``, the main job's
    default study (:func:`clog.pipeline.job.main_job_config`). ``deadline``: the job's
    wall-clock limit; ``events``: a :class:`clog.pipeline.job.Events` told of progress and of
    each stage's result (its ``confirm`` is the screens' size guard). Every setting is checked,
    the refine's frictions against the screen's, before anything runs. Returns the
    :class:`clog.pipeline.job.JobResult`."""
    from clog.pipeline import job

    path = _study_path(study)
    seconds = _config.parse_duration("deadline", deadline)
    known = known_screen(path)
    cfg = with_grains(load_config(config), grains, known)
    if config is None:  # the main job's refine, every setting of it chosen
        cfg = job.main_job_config(cfg)
        chosen = {f"refine.{f.name}" for f in dataclasses.fields(cfg.refine)} - {"refine.seed"}
        cfg = dataclasses.replace(cfg, given=cfg.given | chosen)
    spec, _, _ = screen_spec(screen_config(cfg, runs=runs, known=known))
    cfg = refine_config(
        cfg, mu=mu, target_ci=target_ci, budget=budget, max_runs=max_runs, target_d50=target_d50,
        known=spec,
    )  # fmt: skip
    spec.validate()
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        return job.run(path, cfg, spec, ex, workers=_workers(workers), deadline_s=seconds,
                       events=events)  # fmt: skip


def show(model="ca", *, D=3.0, mu=0.5, seed=1, realization=0, grains=None, frames=120, out="show",
         params=None) -> ShowResult:  # fmt: skip
    """``clog show``: run realization ``realization`` of ``model`` ("ca" or "dem") at (D, mu),
    the one a study with root seed ``seed`` stores under that index, and write its pictures,
    its animation (at most ``frames`` frames) and, for the DEM, its trajectory into the folder
    ``out`` (:mod:`clog.pipeline.show`). ``params``: further fields of the model's parameters
    (:class:`clog.dem.Scene` or :class:`clog.ca.CAParams`), e.g. ``{"t_settle": 5.0}``.
    Returns the :class:`~clog.pipeline.show.ShowResult`: its outcome, N_out and files."""
    from clog.pipeline.show import show_realization

    check_choice("model", model, ("ca", "dem"))
    D = check_widths("D", [check_float("D", D)])[0]
    mu = check_float("mu", mu, 0)
    seed = check_int("seed", seed, 0, MAX_SEED)
    realization = check_int("realization", realization, 0, MAX_RUNS)
    frames = check_int("frames", frames, 2, 10_000)
    extra = dict(params or {})
    if grains is not None:
        extra["n_grains"] = check_int("grains", grains, 1, 100_000)
    return show_realization(model, D, mu, seed, Path(out), realization, frames, **extra)


def avalanche(study="avalanche", *, model="ca", D="3,4,5", mu="0.5", sigma="0", tap=None,
              avalanches=None, runs=1, seed=1, silo="funnel", width=None, mu_wall=None, gap=None,
              grains=None, workers=None, executor="local", scheduler=None, scheduler_file=None,
              progress=None, confirm=None) -> AvalancheResult:  # fmt: skip
    """``clog avalanche``: intermittent flow in a recirculating silo
    (:mod:`clog.pipeline.avalanche`) over every combination of ``D``, ``mu``, ``sigma``
    (agitation) and ``tap`` (ranges or lists; ``tap`` default 1), ``avalanches`` per run after
    the first (CA 1000, DEM 100), ``runs`` per point, in the funnel or a ``"flat"`` silo of
    ``width`` (36 d); ``gap``: a time between exits above it is a clog (CA steps 20, DEM tau
    2). Writes ``avalanches.csv`` and ``avalanche_summary.csv`` into the study and returns the
    :class:`~clog.pipeline.results.AvalancheResult`."""
    from clog.pipeline.avalanche import AvalancheSpec, run_avalanche

    out = _study_path(study)
    check_choice("model", model, ("ca", "dem"))
    check_choice("silo", silo, ("funnel", "flat"))
    params = {"silo": silo}
    if silo == "flat":
        params["width"] = 36.0 if width is None else check_float("width", width)
    elif width is not None:
        raise ClogError("--width is the flat silo's (give --silo flat)")
    if mu_wall is not None:
        params["mu_wall"] = mu_wall
    if gap is not None:
        gap = check_float("gap", gap)
        params["gap"] = int(gap) if model == "ca" and gap.is_integer() else gap
    if grains is not None:
        params["n_grains"] = check_int("grains", grains, 1, 100_000)
    if avalanches is None:
        avalanches = 1000 if model == "ca" else 100
    spec = AvalancheSpec(
        model=model, D=check_widths("D", check_range("D", D)), mu=check_range("mu", mu),
        sigma=check_range("sigma", sigma), tap=check_range("tap", "1" if tap is None else tap),
        avalanches=check_int("avalanches", avalanches, 1, MAX_RUNS),
        runs=check_int("runs", runs, 1, MAX_RUNS), seed=check_int("seed", seed, 0, MAX_SEED),
        params=params,
    )  # fmt: skip
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        return run_avalanche(out, spec, ex, progress=progress, confirm=confirm)


def convergence(study="convergence", *, D=3.0, mu=0.5, runs=20, seed=1, dt="10,20,50,100,200",
                kn="2e4,2e5,2e6", grains=None, workers=None, executor="local", scheduler=None,
                scheduler_file=None, progress=None, params=None) -> ConvergenceResult:  # fmt: skip
    """``clog convergence``: the DEM's work-precision ladder at (D, mu), ``runs`` realizations
    per rung, over the time steps ``dt`` (fractions of the contact time: dt = t_c / value) and
    the stiffnesses ``kn`` (m g / d, each at dt = t_c / 50), and the scheme's order; writes
    ``convergence.csv`` and ``convergence.png`` into the study and returns the
    :class:`~clog.pipeline.results.ConvergenceResult` (:mod:`clog.pipeline.convergence`).
    ``params``: further :class:`clog.dem.Scene` fields of every rung."""
    from clog.pipeline.convergence import run_convergence

    out = _study_path(study)
    D = check_widths("D", [check_float("D", D)])[0]
    mu = check_float("mu", mu, 0)
    runs = check_int("runs", runs, 1, 100_000)
    seed = check_int("seed", seed, 0, MAX_SEED)
    fr, ks = check_range("dt", dt), check_range("kn", kn)
    if min(fr) <= 0 or min(ks) <= 0:
        raise ClogError("dt fractions and stiffnesses must be positive")
    scene = dict(params or {})
    if grains is not None:
        scene["n_grains"] = check_int("grains", grains, 1, 100_000)
    with _executor(executor, workers, scheduler, scheduler_file) as ex:
        return run_convergence(out, D, mu, runs, seed, dt_fractions=fr, k_ns=ks, executor=ex,
                               progress=progress, **scene)  # fmt: skip
