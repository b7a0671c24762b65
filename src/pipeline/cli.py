"""The ``clog`` command line: parse the options, call the command's function of
:mod:`clog.pipeline.api` (the size guard and the progress lines passed in as callbacks), print
what it returns.

Errors a user can cause (bad values, a missing study, ...) surface as one line on stderr and a
non-zero exit (2), never as a traceback; Ctrl-C saves finished work and exits with 130, SIGTERM
(a batch scheduler's time limit) likewise with 143.
"""

from __future__ import annotations

import atexit
import functools
import gc
import math
import os
import signal
import sqlite3
import sys
import threading
import warnings
from pathlib import Path

import click

from clog import __version__
from clog.pipeline.errors import (
    ClogError,
    Terminated,
    clear_stop_signals,
    note_signal,
    stop_signal,
)


def _on_signal(signum, frame):
    note_signal(signum)


class _Group(click.Group):
    """A click group whose user errors are one line on stderr (exit 2), Ctrl-C exit 130 and
    SIGTERM exit 143, both after the finished realizations are saved."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        warnings.formatwarning = lambda message, *a, **k: f"clog: warning: {message}\n"
        on_main = threading.current_thread() is threading.main_thread()
        before = {}
        if on_main:
            for sig in (signal.SIGINT, signal.SIGTERM):
                if sig == signal.SIGINT and signal.getsignal(sig) is signal.SIG_IGN:
                    continue  # a background job's ignored Ctrl-C stays ignored (as Python's own)
                before[sig] = signal.signal(sig, _on_signal)
        try:
            self._main(args, prog_name, complete_var, **extra)
        finally:
            for sig, handler in before.items():
                signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
            clear_stop_signals()

    def _main(self, args, prog_name, complete_var, **extra):
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except ClogError as exc:
            click.echo(f"clog: error: {exc}", err=True)
            sys.exit(2)
        except sqlite3.DatabaseError as exc:
            click.echo(f"clog: error: the study database is corrupt or unreadable: {exc}", err=True)
            sys.exit(2)
        except click.UsageError as exc:
            cmd = exc.ctx.command_path if exc.ctx else "clog"
            click.echo(f"{cmd}: error: {exc.format_message()} (see --help)", err=True)
            sys.exit(2)
        except click.ClickException as exc:
            click.echo(f"clog: error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        except (KeyboardInterrupt, click.Abort) as exc:
            term = isinstance(exc, Terminated) or isinstance(exc.__cause__, Terminated)
            _stopped(term)
        if stop_signal() is not None:  # a signal whose exception was dropped (errors.note_signal)
            _stopped(stop_signal() == signal.SIGTERM)
        sys.exit(rv if isinstance(rv, int) else 0)


def _stopped(term: bool):
    how = "terminated" if term else "interrupted"
    click.echo(
        f"\nclog: {how}; finished realizations are saved, rerun the same command to resume",
        err=True,
    )
    sys.exit(143 if term else 130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="clog")
def main() -> None:
    """Jam probability P_jam(D, mu) of granular flow through a 2D funnel orifice.

    A fast lattice cellular automaton screens a wide (D, mu) grid (clog screen); a Numba DEM
    engine finds its own transition where the CA predicts it (clog refine); the CA is fitted to
    the DEM (clog calibrate) and screened again (clog screen --calibration); a report compares
    them (clog report). clog run does these five stages in order on a small default study.
    """


GC_THRESHOLDS = (20_000, 50, 100)
"""The cyclic collector's thresholds in a ``clog`` process (Python's are 700, 10, 10)."""


ENV_DEFAULTS = {"OPENBLAS_NUM_THREADS": "1", "ARROW_DEFAULT_MEMORY_POOL": "system"}
"""Environment of a ``clog`` process where the user set none (a Dask cluster it starts on this
machine inherits it; remote workers keep their own), set before anything imports NumPy:

* ``OPENBLAS_NUM_THREADS``: clog's work runs on its own thread pools and its linear algebra is
  small fits, so OpenBLAS's pool of one thread per core is never used; NumPy's and SciPy's
  OpenBLAS each start that pool when imported: 0.43 CPU s for ``import numpy, scipy.linalg``
  against 0.29 s with one thread (six runs each, 2 cores), for every command.
* ``ARROW_DEFAULT_MEMORY_POOL``: pyarrow's default allocator (mimalloc) keeps the pages of the
  Arrow copy of a table it wrote to Parquet for later use; a command writes each table once, so
  they only raised its peak memory: a 192,001-point screen's by about 40 MiB (421 against 382
  MiB), at the same speed (0.08 s for its Parquet file either way).
"""


def entry(args=None) -> None:
    """The ``clog`` script and ``python -m clog``: :func:`main` in a process of its own, with
    the cyclic garbage collector set for a short-lived command and the environment defaults of
    :data:`ENV_DEFAULTS` (OpenBLAS on one thread, pyarrow on the system allocator).

    NumPy, Numba, pandas and matplotlib leave about 130,000 tracked objects that live until the
    process ends, and each full collection traverses all of them (0.09 s here). With Python's
    thresholds a default screen made three full collections while it ran, and the interpreter
    makes more while it shuts down: 0.35-0.45 CPU s while it ran and 0.3-0.6 s of wall time
    after its last line (bench/bench_ca.py prints the default screen both ways). Here a young
    collection waits for 20,000 new objects, not 700, and an old one for 50 young ones (cyclic
    garbage is rare in this code: the work is in compiled kernels and NumPy arrays). At exit
    the survivors are frozen (:func:`gc.freeze`, by an exit handler registered before the
    command runs, so after the command's own), and shutdown skips the traversals; it still runs
    the exit handlers and frees what reference counting frees. What stays in cycles goes back
    to the system with the process. The study needs no finaliser: it is committed chunk by
    chunk and survives even SIGKILL. :func:`main` called in a longer-lived process (tests, a
    notebook) leaves the collector as it is.
    """
    for name, value in ENV_DEFAULTS.items():
        os.environ.setdefault(name, value)
    gc.set_threshold(*GC_THRESHOLDS)
    atexit.register(gc.freeze)
    main(args)


def _api():
    from clog.pipeline import api

    return api


def _progress(label: str):
    """The progress factory of the stage ``label`` (:func:`clog.pipeline.progress.for_stage`)."""
    from clog.pipeline.progress import for_stage

    return for_stage(label)


def _confirm(yes: bool, label: str):
    """The size guard: print a sweep's size and CPU estimate; past the threshold ask on a
    terminal, and refuse elsewhere unless ``--yes``."""

    def check(size):
        if not size.needs_confirmation or yes:
            click.echo(f"{label}: {size.describe()}", err=True)
            return
        if sys.stdin.isatty() and sys.stderr.isatty():
            click.echo(f"{label}: {size.describe()}", err=True)
            if click.confirm(f"{label}: run it?", default=False, err=True):
                return
            raise ClogError(f"{label} not run")
        article = "an" if label[0] in "aeiou" else "a"
        raise ClogError(
            f"refusing {article} {label} of {size.describe()} without --yes (over one CPU hour"
            " or 1,000,000 points)"
        )

    return check


# -- options -------------------------------------------------------------------------------------
def _apply(opts):
    def deco(f):
        for o in reversed(opts):
            f = o(f)
        return f

    return deco


def _renamed(f, old: str, new: str, dest: str, alias: str):
    """``f`` taking the option ``new`` (parameter ``dest``) also as its old name ``old``
    (parameter ``alias``, hidden), with a one-line note; giving both is refused."""

    @functools.wraps(f)
    def wrapper(*args, **kw):
        value = kw.pop(alias)
        if value is not None:
            ctx = click.get_current_context()
            if ctx.get_parameter_source(dest) is not click.core.ParameterSource.DEFAULT:
                raise click.UsageError(f"give {new} only ({old} is its old name)")
            click.echo(f"clog: note: {old} is now {new}; {old} goes in the next release", err=True)
            kw[dest] = value
        return f(*args, **kw)

    return wrapper


def _study_opt(default: str, help: str, alias: bool = False):
    """--study (the study folder); with ``alias``, --out too, its old name."""

    def deco(f):
        if alias:
            f = _renamed(f, "--out", "--study", "study", "out_alias")
            f = click.option("--out", "out_alias", default=None, hidden=True,
                             type=click.Path(path_type=Path))(f)  # fmt: skip
        return click.option("--study", default=default, show_default=True,
                            type=click.Path(path_type=Path), help=help)(f)  # fmt: skip

    return deco


def _grains_opt(default: str = "the study's, else 200", shared: bool = True):
    """--grains: the silo's grain count (``shared``: the silo both models share)."""
    what = "for both models (the study file's [silo] n_grains)" if shared else "of the model"
    return click.option(
        "--grains", default=None, type=int, help=f"grains in the silo, {what}  [default: {default}]"
    )


_yes_opt = click.option(
    "--yes", is_flag=True, help="run a sweep over one CPU hour or 10^6 points without asking"
)

_config_opt = click.option(
    "--config",
    type=click.Path(path_type=Path),
    default=None,
    help="study TOML file (options override it; see examples/)",
)

_model_opt = click.option(
    "--model", type=click.Choice(["ca", "dem"]), default="ca", show_default=True,
    help="the lattice CA or the DEM",
)  # fmt: skip

_workers_opt = click.option(
    "--workers", default=None, type=int, help="local threads  [default: all cores]"
)

_executor_opts = _apply(
    [
        _workers_opt,
        click.option(
            "--executor",
            type=click.Choice(["local", "dask"]),
            default="local",
            show_default=True,
            help="where realizations run",
        ),
        click.option(
            "--scheduler",
            default=None,
            help="Dask scheduler address tcp://host:port  [default: a local cluster]",
        ),
        click.option(
            "--scheduler-file",
            default=None,
            type=click.Path(dir_okay=False),
            help="Dask scheduler file (instead of --scheduler)",
        ),
    ]
)


REFINE_DEFAULTS = {
    "refine": {"mu": "0.25,0.5,0.75 within the screen's frictions", "target_ci": "0.05",
               "budget": "20m", "max_runs": "400", "target_d50": "0.1"},
    "run": {"mu": "0,0.25,0.5,0.6,0.75,1", "target_ci": "0.2", "budget": "5m", "max_runs": "48",
            "target_d50": "0.1"},
}  # fmt: skip
"""The defaults of the refine's options in ``clog refine`` and in the main job (``clog run``)."""


def _opt(*names, shown=None, help="", **kw):
    """A ``click.option`` whose help ends in its default: ``shown`` (the words for a default
    that depends on the study, or for what None stands for), else the default itself."""
    if shown is not None:
        return click.option(*names, default=None, help=f"{help}  [default: {shown}]", **kw)
    return click.option(*names, show_default=True, help=help, **kw)


def _refine_opts(command: str):
    """The options ``clog refine`` and ``clog run`` share (one config field each, the same
    meaning in both), with the command's defaults (:data:`REFINE_DEFAULTS`)."""
    d = REFINE_DEFAULTS[command]
    return _apply(
        [
            _opt("--mu", shown=d["mu"], help="frictions to refine"),
            _opt("--target-d50", type=float, shown=d["target_d50"],
                 help="half-width (d) of each friction's DEM D50 95 % interval to reach (the"
                 " adaptive design's stop; refine.target_d50)"),
            _opt("--target-ci", type=float, shown=d["target_ci"],
                 help="Wilson 95 % half-width of P_jam to reach at every slice point and, in the"
                 " fixed design, at every point (refine.target_ci)"),
            _opt("--budget", shown=d["budget"],
                 help="the refine's wall-clock budget, e.g. 90s, 20m, 1h"),
            _opt("--max-runs", type=int, shown=d["max_runs"],
                 help="most DEM realizations per point"),
        ]
    )  # fmt: skip


# -- what the commands print ---------------------------------------------------------------------
def _print_screen(result, out) -> None:
    """What a finished screen says: realizations kept apart, its size, its D50 note, files."""
    label = "screen" if result.kind == "screen" else "calibrated screen"
    for fp, n in result.other.items():
        click.echo(
            f"screen: {n} stored realizations of these points were made by other CA code ({fp});"
            " they are kept apart, not pooled",
            err=True,
        )
    if result.d50_note:
        click.echo(f"{label}: {result.d50_note}", err=True)
    click.echo(
        f"{label}: {len(result)} points x {result.spec.runs} runs, {result.cpu_s:.1f} CPU s;"
        f" wrote {out}/{result.kind}.csv, {out}/{result.kind}_pjam.png and {out}/transition.csv"
    )


def _print_calibration(result, study) -> None:
    click.echo(_format_calibration(result))
    click.echo(
        f"calibrate: wrote {study}/calibration.csv"
        + (f" and {study}/calibration_cv.csv" if result.cv is not None else "")
    )


def _format_calibration(result) -> str:
    cal, cv_table = result.fit, result.cv
    lines = [
        f"calibration: {cal.n_points} DEM points ({cal.n_realizations} realizations) at"
        f" mu = {', '.join(f'{m:g}' for m in cal.frictions)}; -log L {cal.nll_start:.1f}"
        f" -> {cal.nll:.1f} in {cal.evaluations} evaluations, {cal.cpu_s:.0f} CPU s"
        + ("" if cal.converged else "; NOT CONVERGED: the fit stopped at its evaluation limit"
           " (rerun clog calibrate to go on from here, or give it more --evaluations)")
    ]  # fmt: skip
    for r in cal.table().itertuples():
        if r.parameter not in cal.free:
            ci = "(fixed)"
        elif not (math.isfinite(r.low) and math.isfinite(r.high)):
            why = ("the fit did not converge" if not cal.converged else
                   "the data do not pin it down" if r.parameter in cal.unpinned else
                   "the information matrix is not positive definite")  # fmt: skip
            ci = f"(no interval: {why})"
        else:
            ci = f"[{r.low:.4g}, {r.high:.4g}] (95 %)"
        lines.append(f"  {r.parameter:11s} {r.value:8.4g}  {ci}")
    if cv_table is not None and len(cv_table):
        lines.append(
            "leave-one-friction-out: mu, D50 DEM, error raw / calibrated CA (d),"
            " mean |dP_jam| raw / calibrated"
        )
        for r in cv_table.itertuples():
            cal_err = f"{r.err_D50_cal:+6.2f}" if r.predictable else "  n/a"
            lines.append(
                f"  {r.mu:5g}  {r.D50_dem:6.3f}  {r.err_D50_raw:+6.2f} /"
                f" {cal_err}   {r.mae_pjam_raw:.3f} / {r.mae_pjam_cal:.3f}"
                + (f"   ({r.note})" if r.note else "")
            )
    return "\n".join(lines)


def _print_refine(result, study) -> None:
    from clog.pipeline.refine import format_table

    click.echo(format_table(result))
    if result.stopped_by == "deadline":
        click.echo(
            "refine: stopped early to leave the calibration, the calibrated screen and the"
            " report their time before the job's --deadline; rerun to continue"
        )
    elif result.stopped_by:
        click.echo(
            "refine: budget spent before every interval reached the target; rerun to continue"
        )
    click.echo(f"refine: wrote {study}/refine.csv, refine.parquet and transition.csv")


def _print_show(result) -> None:
    name = {"ca": "CA", "dem": "DEM"}[result.model]
    click.echo(
        f"{name} realization {result.realization} at D = {result.D:g}, mu = {result.mu:g}"
        f" (seed {result.seed}): {result.outcome}, N_out = {result.n_out}"
    )
    for name, p in result.paths.items():
        click.echo(f"{name}: {p}")


AVALANCHE_COLUMNS = (
    "D", "mu", "sigma", "tap", "n_avalanches", "mean_size", "mean_size_low", "mean_size_high",
    "alpha", "alpha_low", "alpha_high", "alpha_gof_p", "flow_rate", "time_unit",
)  # fmt: skip
"""The columns of the avalanche summary that ``clog avalanche`` prints."""


def _print_avalanche(result, out) -> None:
    summary = result.summary
    shown = summary[[c for c in AVALANCHE_COLUMNS if c in summary]]
    click.echo(shown.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for r in summary.itertuples(index=False):  # why a point has no tail exponent
        note = getattr(r, "alpha_note", "")
        if isinstance(note, str) and note:
            where = f"D={r.D:g}, mu={r.mu:g}, sigma={r.sigma:g}, tap={r.tap:g}"
            click.echo(f"no alpha at {where}: {note}")
    click.echo(f"avalanche: wrote {out}/avalanches.csv and {out}/avalanche_summary.csv")


def _print_convergence(result, out) -> None:
    click.echo(result.table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    oc = result.order
    click.echo(
        f"order of the scheme (fixed trajectory against dt/4 refinements, {oc['n_contacts']:.0f}"
        f" contacts, none opened or closed: {not oc['contacts_changed']}): positions"
        f" {oc['order']:.2f}, velocities {oc['order_velocity']:.2f} (velocity Verlet: 2)"
    )
    click.echo(f"convergence: wrote {out}/")


class _JobEcho:
    """The main job's events (:class:`clog.pipeline.job.Events`) on the terminal."""

    def __init__(self, out, yes: bool):
        self.out, self.yes = out, yes

    def progress(self, label: str):
        return _progress(label)

    def confirm(self, label: str):
        return _confirm(self.yes, label)

    def done(self, stage: str, result) -> None:
        if stage in ("screen", "screen_calibrated"):
            _print_screen(result, self.out)
        elif stage == "refine":
            _print_refine(result, self.out)
        elif stage == "calibration":
            _print_calibration(result, self.out)
        elif stage == "report":
            click.echo(f"report: wrote {result}")


# -- the commands --------------------------------------------------------------------------------
_path = click.Path(path_type=Path)


@main.command()
@_opt("--D", "D", shown="the study's, else 1:6:0.25",
      help="orifice widths [grain diameters], each at least 1: start:stop:step (stop included)"
      " or a,b,c")  # fmt: skip
@_opt("--mu", shown="the study's, else 0:1:0.05", help="friction coefficients")
@_opt("--runs", type=int, shown="the study's, else 200", help="realizations per point")
@_opt("--seed", type=int, shown="the study's, else 1", help="root seed")
@_study_opt("study", "study folder (created, or resumed if it is a study)", alias=True)
@click.option("--calibration", default=None, type=_path,
              help="run the calibrated CA of this study (see clog calibrate) into"
              " screen_calibrated.*")  # fmt: skip
@_grains_opt()
@_yes_opt
@_executor_opts
@_config_opt
def screen(D, mu, runs, seed, study, calibration, grains, yes, config, **ex):
    """Sweep the lattice CA over a (D, mu) grid and draw the P_jam map.

    A study's grid, runs, seed and silo are taken from its screen where options and the study
    file leave them out: clog screen --study S --calibration S screens the calibrated CA on the
    raw screen's grid.
    """
    label = "screen" if calibration is None else "calibrated screen"
    result = _api().screen(
        study, D=D, mu=mu, runs=runs, seed=seed, calibration=calibration, grains=grains,
        config=config, progress=_progress(label), confirm=_confirm(yes, label), **ex,
    )  # fmt: skip
    _print_screen(result, study)


@main.command()
@_study_opt("study", "study folder with a CA screen and DEM realizations")
@_opt("--runs", type=int, shown="300", help="CA realizations per DEM point and evaluation")
@_opt("--seed", type=int, shown="11", help="seed of the CA's common random numbers")
@_opt("--evaluations", type=int, shown="220", help="most likelihood evaluations")
@_opt("--cv/--no-cv", default=True, help="leave-one-friction-out cross-validation")
@_opt("--d50-runs", type=int, shown="400",
      help="CA realizations per width of a held-out friction's D50")  # fmt: skip
@_workers_opt
def calibrate(study, runs, seed, evaluations, cv, d50_runs, workers):
    """Fit the CA to the study's DEM results (maximum likelihood) and cross-validate it."""
    result = _api().calibrate(
        study, runs=runs, seed=seed, evaluations=evaluations, cv=cv, d50_runs=d50_runs,
        workers=workers, progress=lambda label, total: _progress(f"calibrate: {label}")(total, 0),
    )  # fmt: skip
    _print_calibration(result, study)


@main.command()
@_study_opt("study", "study folder holding a CA screen")
@_refine_opts("refine")
@_opt("--design", type=click.Choice(["adaptive", "fixed"]), shown="adaptive",
      help="adaptive: the DEM finds its transition in rounds; fixed: --points widths across the"
      " CA's band, each to --target-ci")  # fmt: skip
@_opt("--points", type=int, shown="3", help="the fixed design's DEM points per friction")
@_opt("--min-runs", type=int, shown="10", help="first-round DEM realizations per point")
@_opt("--seed", type=int, shown="the study's screen's", help="root seed")
@_grains_opt("the study's screen's")
@_executor_opts
@_config_opt
def refine(study, mu, target_d50, target_ci, budget, max_runs, design, points, min_runs, seed,
           grains, config, **ex):  # fmt: skip
    """Let the DEM find its transition (the CA's map as its prior) until each D50 is tight.

    The silo and the seed are the study's screen's; a friction off the screen's grid takes the
    CA's D50 interpolated in mu as its prior.
    """
    result = _api().refine(
        study, mu=mu, points=points, target_ci=target_ci, budget=budget, min_runs=min_runs,
        max_runs=max_runs, seed=seed, target_d50=target_d50, design=design, grains=grains,
        config=config, progress=_progress("refine"), **ex,
    )  # fmt: skip
    _print_refine(result, study)


@main.command()
@_study_opt("study", "study folder to report on")
@_opt("--out", type=_path, shown="STUDY/report", help="report folder")
def report(study, out):
    """Write the side-by-side CA vs DEM report (one HTML file, PNGs and CSV tables)."""
    click.echo(f"report: wrote {_api().report(study, out=out)}")


@main.command()
@_model_opt
@_opt("--D", "D", type=float, default=3.0, help="orifice width [grain diameters], at least 1")
@_opt("--mu", type=float, default=0.5, help="friction coefficient")
@_opt("--seed", type=int, default=1, help="root seed")
@_opt("--realization", type=int, default=0,
      help="realization index: the one a study of this seed stores under it")  # fmt: skip
@click.option("--r", "r_alias", type=int, default=None, hidden=True)
@_grains_opt("200", shared=False)
@_opt("--frames", type=int, default=120, help="most animation frames")
@_opt("--out", default="show", type=_path,
      help="folder for the pictures, the animation and (DEM) the trajectory")  # fmt: skip
@functools.partial(_renamed, old="--r", new="--realization", dest="realization", alias="r_alias")
def show(model, D, mu, seed, realization, grains, frames, out):
    """Run one realization and save snapshots, an animation and (DEM) a trajectory file."""
    result = _api().show(
        model, D=D, mu=mu, seed=seed, realization=realization, grains=grains, frames=frames,
        out=out,
    )  # fmt: skip
    _print_show(result)


@main.command()
@_study_opt("demo", "study folder (created, or resumed)", alias=True)
@_opt("--runs", type=int, shown="the study's, else 200",
      help="CA realizations per point of the screens")  # fmt: skip
@_refine_opts("run")
@_opt("--deadline", default="7.5m",
      help="the whole job's wall-clock limit: the refine stops early enough for the calibration,"
      " the calibrated screen and the report to fit before it")  # fmt: skip
@_grains_opt()
@_yes_opt
@_executor_opts
@_config_opt
def run(study, runs, mu, target_d50, target_ci, budget, max_runs, deadline, grains, yes, config,
        **ex):  # fmt: skip
    """The main job on a small default study: screen, refine, calibrate, the calibrated screen,
    report (under 10 min on 2 cores, install included).

    Without --config: the DEM's transition at mu = 0, 0.25, 0.5, 0.6, 0.75 and 1, slices at
    D = 3, 3.5 and 4 for the friction figures, and a 10 % radius-noise variant at mu = 0.6.
    """
    done = _api().run(
        study, runs=runs, mu=mu, target_d50=target_d50, target_ci=target_ci, budget=budget,
        max_runs=max_runs, deadline=deadline, grains=grains, config=config,
        events=_JobEcho(study, yes), **ex,
    )  # fmt: skip
    if done.kept:
        click.echo(f"run: the refine stopped at its deadline, {done.kept}")
    click.echo(f"run: done in {done.seconds:.0f} s (deadline {done.deadline_s:.0f} s)")


@main.command()
@_opt("--D", "D", type=float, default=3.0, help="orifice width [grain diameters], at least 1")
@_opt("--mu", type=float, default=0.5, help="friction coefficient")
@_opt("--runs", type=int, default=20, help="realizations per rung")
@_opt("--seed", type=int, default=1, help="root seed")
@_opt("--dt", default="10,20,50,100,200",
      help="time-step ladder as fractions of t_c (dt = t_c / value)")  # fmt: skip
@_opt("--kn", default="2e4,2e5,2e6", help="stiffness ladder k_n [m g / d], each at dt = t_c / 50")
@_grains_opt("200", shared=False)
@_study_opt("convergence", "study folder (created, or resumed)", alias=True)
@_executor_opts
def convergence(D, mu, runs, seed, dt, kn, grains, study, **ex):
    """DEM work-precision ladder over dt and k_n at one point, and the scheme's order."""
    result = _api().convergence(
        study, D=D, mu=mu, runs=runs, seed=seed, dt=dt, kn=kn, grains=grains,
        progress=_progress("convergence"), **ex,
    )  # fmt: skip
    _print_convergence(result, study)


@main.command()
@_model_opt
@_opt("--D", "D", default="3,4,5",
      help="orifice widths [grain diameters], each at least 1: start:stop:step or a,b,c (the CA:"
      " a run keeps one lattice registry, so a fractional D needs many --runs)")  # fmt: skip
@_opt("--mu", default="0.5", help="friction coefficients")
@_opt("--sigma", default="0",
      help="agitation, always on: CA, probability per step that a held grain lets go, in [0, 1];"
      " DEM, Brownian force strength [m d tau^-3/2]")  # fmt: skip
@_opt("--tap", shown="1",
      help="tap after each clog: CA, probability that a tap frees a held grain, in [0, 1]; DEM,"
      " the kick [d/tau] (see docs/avalanches.md); 0: none")  # fmt: skip
@_opt("--avalanches", type=int, shown="CA 1000, DEM 100",
      help="avalanches per run after the first (discarded)")  # fmt: skip
@_opt("--runs", type=int, default=1, help="runs per point")
@_opt("--seed", type=int, default=1, help="root seed")
@_opt("--silo", type=click.Choice(["funnel", "flat"]), default="funnel",
      help="the 60 degree funnel or a flat-bottomed silo (floor and vertical walls)")  # fmt: skip
@_opt("--width", type=float, shown="36", help="the flat silo's width [d]")
@_opt("--mu-wall", type=float, shown="the grains' mu", help="the walls' friction coefficient")
@_opt("--gap", type=float, shown="CA 20 steps, DEM 2 tau",
      help="a time between exits above this is a clog")  # fmt: skip
@_grains_opt("1000", shared=False)
@_study_opt("avalanche", "study folder (created, or resumed)", alias=True)
@_yes_opt
@_executor_opts
def avalanche(study, yes, **options):
    """Intermittent flow in a recirculating silo: avalanche sizes, clog durations, flow rate."""
    result = _api().avalanche(
        study, progress=_progress("avalanche"), confirm=_confirm(yes, "avalanche"), **options
    )
    _print_avalanche(result, study)


@main.command()
@_study_opt("study", "study folder to export")
@_opt("--out", type=_path, shown="STUDY/export", help="folder")
def export(study, out):
    """Export every realization, point and per-point summary as CSV and Parquet."""
    for p in _api().export(study, out=out):
        click.echo(str(p))
