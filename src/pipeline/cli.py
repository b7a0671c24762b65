"""The ``clog`` command line: parse, build frozen parameters, call the library.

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


def _progress(label: str):
    """The progress factory of the stage ``label`` (:func:`clog.pipeline.progress.for_stage`)."""
    from clog.pipeline.progress import for_stage

    return for_stage(label)


def _local_workers(ex) -> int | None:
    """The --workers of ``ex`` (None: all cores), for work that runs in this process."""
    return ex.get("workers") if isinstance(ex, dict) else None


def _executor(ex: dict):
    from clog.pipeline.executors import DaskExecutor, LocalExecutor

    workers = ex.get("workers")
    if workers is not None and workers < 1:
        raise ClogError(f"workers must be at least 1, got {workers}")
    if ex.get("executor", "local") == "dask":
        return DaskExecutor(ex.get("scheduler"), ex.get("scheduler_file"))
    if ex.get("scheduler") or ex.get("scheduler_file"):
        raise ClogError("--scheduler and --scheduler-file go with --executor dask")
    return LocalExecutor(workers)


def _api():
    from clog.pipeline import api

    return api


def _config(path: Path | None):
    return _api().load_config(path)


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
        raise ClogError(
            f"refusing a {label} of {size.describe()} without --yes (over one CPU hour or"
            " 1,000,000 points)"
        )

    return check


_grains_opt = click.option(
    "--grains",
    default=None,
    type=int,
    help="grains in the silo, for both models (the config's [silo] n_grains)  [default: 200]",
)
_yes_opt = click.option(
    "--yes", is_flag=True, help="run a sweep over one CPU hour or 10^6 points without asking"
)

_config_opt = click.option(
    "--config",
    "config_path",
    type=click.Path(path_type=Path),
    default=None,
    help="study TOML file (options override it)",
)


def _workers_opt(f):
    """--workers / --executor / --scheduler / --scheduler-file, gathered into ``ex``."""
    opts = [
        click.option("--workers", default=None, type=int, help="local threads [all cores]"),
        click.option(
            "--executor",
            type=click.Choice(["local", "dask"]),
            default="local",
            show_default=True,
            help="where realizations run",
        ),
        click.option("--scheduler", default=None, help="Dask scheduler address tcp://host:port"),
        click.option(
            "--scheduler-file",
            default=None,
            type=click.Path(dir_okay=False),
            help="Dask scheduler file",
        ),
    ]

    @functools.wraps(f)
    def wrapper(*args, workers, executor, scheduler, scheduler_file, **kw):
        ex = {
            "workers": workers,
            "executor": executor,
            "scheduler": scheduler,
            "scheduler_file": scheduler_file,
        }
        return f(*args, ex=ex, **kw)

    for o in reversed(opts):
        wrapper = o(wrapper)
    return wrapper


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


def _do_screen(out, scfg, ex, yes=False, calibration=None):
    from clog.pipeline.screen import run_screen

    spec, kind, cal_id = _api().screen_spec(scfg, calibration)
    label = "screen" if kind == "screen" else "calibrated screen"
    with _executor(ex) as executor:
        result = run_screen(
            out, spec, executor, progress=_progress(label), confirm=_confirm(yes, label),
            kind=kind, calibration_id=cal_id,
        )  # fmt: skip
    _print_screen(result, out)
    return result


def _print_calibration(result, study) -> None:
    click.echo(_format_calibration(result))
    click.echo(
        f"calibrate: wrote {study}/calibration.csv"
        + (f" and {study}/calibration_cv.csv" if result.cv is not None else "")
    )


def _do_calibrate(study, ex, runs=None, seed=None, cv=True, evaluations=None, d50_runs=None):
    workers = _local_workers(ex)
    result = _api().calibrate(
        study, runs=runs, seed=seed, workers=workers, cv=cv, evaluations=evaluations,
        d50_runs=d50_runs,
        progress=lambda label, total: _progress(f"calibrate: {label}")(total, 0),
    )  # fmt: skip
    _print_calibration(result, study)
    return result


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


def _do_refine(study, cfg, ex):
    from clog.pipeline.refine import run_refine

    with _executor(ex) as executor:
        result = run_refine(study, cfg, executor, progress=_progress("refine"))
    _print_refine(result, study)
    return result


def _do_report(study, out):
    from clog.pipeline.report import build_report

    html = build_report(study, out)
    click.echo(f"report: wrote {html}")
    return html


@main.command()
@click.option(
    "--D",
    "D",
    default=None,
    help="orifice widths [grain diameters]: start:stop:step"
    " (stop included) or a,b,c  [default: 1:6:0.25]",
)
@click.option("--mu", default=None, help="friction coefficients  [default: 0:1:0.05]")
@click.option("--runs", default=None, type=int, help="realizations per point  [default: 200]")
@click.option("--seed", default=None, type=int, help="root seed  [default: 1]")
@click.option(
    "--out",
    default="study",
    show_default=True,
    type=click.Path(path_type=Path),
    help="study folder (created, or resumed if it is a study)",
)
@click.option(
    "--calibration",
    default=None,
    type=click.Path(path_type=Path),
    help="run the calibrated CA of this study (see clog calibrate) into screen_calibrated.*",
)
@_grains_opt
@_yes_opt
@_workers_opt
@_config_opt
def screen(D, mu, runs, seed, out, calibration, grains, yes, ex, config_path):
    """Sweep the lattice CA over a (D, mu) grid and draw the P_jam map."""
    scfg = _api().screen_config(_api().with_grains(_config(config_path), grains), D, mu, runs, seed)
    _do_screen(out, scfg, ex, yes, calibration)


@main.command()
@click.option(
    "--study",
    default="study",
    show_default=True,
    type=click.Path(path_type=Path),
    help="study folder with a CA screen and DEM realizations",
)
@click.option(
    "--runs",
    default=None,
    type=int,
    help="CA realizations per DEM point and likelihood evaluation  [300]",
)
@click.option("--seed", default=None, type=int, help="seed of the CA's common random numbers")
@click.option("--evaluations", default=None, type=int, help="most likelihood evaluations [220]")
@click.option(
    "--cv/--no-cv", default=True, show_default=True, help="leave-one-friction-out cross-validation"
)
@click.option(
    "--d50-runs",
    default=None,
    type=int,
    help="CA realizations per width of a held-out friction's D50 [400]",
)
@click.option("--workers", default=None, type=int, help="local threads [all cores]")
def calibrate(study, runs, seed, evaluations, cv, d50_runs, workers):
    """Fit the CA to the study's DEM results (maximum likelihood) and cross-validate it."""
    _do_calibrate(study, {"workers": workers}, runs, seed, cv, evaluations, d50_runs)


_refine_opts = [
    click.option(
        "--mu", default=None, help="CA friction values to refine  [default: 0.25,0.5,0.75]"
    ),
    click.option("--points", default=None, type=int, help="DEM points per mu  [default: 3]"),
    click.option(
        "--target-ci",
        default=None,
        type=float,
        help="Wilson 95 % half-width to reach  [default: 0.05]",
    ),
    click.option(
        "--budget", default=None, help="wall-clock budget, e.g. 90s, 20m, 1h  [default: 20m]"
    ),
    click.option("--min-runs", default=None, type=int, help="first-round runs per point  [10]"),
    click.option("--max-runs", default=None, type=int, help="most runs per point  [400]"),
    click.option("--seed", default=None, type=int, help="root seed  [default: 1]"),
    click.option(
        "--target-d50",
        default=None,
        type=float,
        help="half-width (d) of each friction's DEM D50 95 % interval to reach  [default: 0.1]",
    ),
    click.option(
        "--design",
        type=click.Choice(["adaptive", "fixed"]),
        default=None,
        help="adaptive: the DEM finds its transition; fixed: points across the CA band",
    ),
]


def _apply(opts):
    def deco(f):
        for o in reversed(opts):
            f = o(f)
        return f

    return deco


@main.command()
@click.option(
    "--study",
    default="study",
    show_default=True,
    type=click.Path(path_type=Path),
    help="study folder holding a CA screen",
)
@_apply(_refine_opts)
@_grains_opt
@_workers_opt
@_config_opt
def refine(
    study, mu, points, target_ci, budget, min_runs, max_runs, seed, target_d50, design, grains,
    ex, config_path,
):  # fmt: skip
    """Let the DEM find its transition (the CA's map as its prior) until each D50 is tight."""
    cfg = _api().refine_config(
        _api().with_grains(_config(config_path), grains),
        mu, points, target_ci, budget, min_runs, max_runs, seed, target_d50, design,
    )  # fmt: skip
    _do_refine(study, cfg, ex)


@main.command()
@click.option("--study", default="study", show_default=True, type=click.Path(path_type=Path))
@click.option(
    "--out",
    default=None,
    type=click.Path(path_type=Path),
    help="report folder  [default: STUDY/report]",
)
def report(study, out):
    """Write the side-by-side CA vs DEM report (one HTML file, PNGs and CSV tables)."""
    from clog.pipeline.store import Study

    Study.open(study).close()
    _do_report(study, out)


@main.command()
@click.option("--model", type=click.Choice(["ca", "dem"]), default="ca", show_default=True)
@click.option(
    "--D", "D", type=float, default=3.0, show_default=True, help="orifice width [grain diameters]"
)
@click.option("--mu", type=float, default=0.5, show_default=True, help="friction coefficient")
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--r", "r", type=int, default=0, show_default=True, help="realization index")
@click.option("--out", default="show", show_default=True, type=click.Path(path_type=Path))
def show(model, D, mu, seed, r, out):
    """Run one realization and save snapshots, an animation and (DEM) a trajectory file."""
    from clog.pipeline.show import show as run_show

    paths = run_show(model, D, mu, seed, out, r=r)
    for name, p in paths.items():
        click.echo(f"{name}: {p}")


@main.command()
@click.option(
    "--out", default="demo", show_default=True, type=click.Path(path_type=Path), help="study folder"
)
@click.option("--runs", default=None, type=int, help="CA realizations per point  [200]")
@_apply(
    [
        click.option("--mu", default=None, help="frictions  [default: 0,0.25,0.5,0.6,0.75,1]"),
        click.option("--target-d50", default=None, type=float, help="D50 half-width  [0.1]"),
        click.option("--target-ci", default=None, type=float, help="slice half-width  [0.2]"),
        click.option("--budget", default=None, help="refine wall-clock budget  [5m]"),
        click.option("--max-runs", default=None, type=int, help="most DEM runs per point  [48]"),
        click.option(
            "--deadline",
            default="7.5m",
            show_default=True,
            help="the whole job's wall-clock limit: the refine stops early enough for the"
            " calibration, the calibrated screen and the report to fit before it",
        ),  # fmt: skip
    ]
)
@_grains_opt
@_yes_opt
@_workers_opt
@_config_opt
def run(
    out, runs, mu, target_d50, target_ci, budget, max_runs, deadline, grains, yes, ex, config_path
):
    """The main job on a small default study: screen, refine, calibrate, the calibrated screen,
    report (under 10 min on 2 cores, install included).

    Without --config: the DEM's transition at mu = 0, 0.25, 0.5, 0.6, 0.75 and 1, slices at
    D = 3, 3.5 and 4 for the friction figures, and a 10 % radius-noise variant at mu = 0.6.
    """
    events = _JobEcho(out, yes)
    with _executor(ex) as executor:
        done = _api().run(
            out, runs=runs, mu=mu, target_d50=target_d50, target_ci=target_ci, budget=budget,
            max_runs=max_runs, deadline=deadline, grains=grains, config=config_path,
            workers=_local_workers(ex), executor=executor, events=events,
        )  # fmt: skip
    if done.kept:
        click.echo(f"run: the refine kept {done.kept}")
    click.echo(f"run: done in {done.seconds:.0f} s (deadline {done.deadline_s:.0f} s)")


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


@main.command()
@click.option(
    "--D", "D", type=float, default=3.0, show_default=True, help="orifice width [grain diameters]"
)
@click.option("--mu", type=float, default=0.5, show_default=True, help="friction coefficient")
@click.option("--runs", type=int, default=20, show_default=True, help="realizations per rung")
@click.option("--seed", type=int, default=1, show_default=True)
@click.option(
    "--dt",
    "dt_fractions",
    default="10,20,50,100,200",
    show_default=True,
    help="time-step ladder as fractions of t_c (dt = t_c / value)",
)
@click.option(
    "--kn",
    "k_ns",
    default="2e4,2e5,2e6",
    show_default=True,
    help="stiffness ladder k_n [m g / d], each with dt = t_c / 50",
)
@click.option("--out", default="convergence", show_default=True, type=click.Path(path_type=Path))
@_workers_opt
def convergence(D, mu, runs, seed, dt_fractions, k_ns, out, ex):
    """DEM work-precision ladder over dt and k_n at one point, and the scheme's order."""
    from clog.pipeline.config import _int
    from clog.pipeline.convergence import run_convergence
    from clog.pipeline.grid import parse_range

    _int("runs", runs, 1, 100_000)
    fr = tuple(parse_range("dt", dt_fractions))
    kn = tuple(parse_range("kn", k_ns))
    if min(fr) <= 0 or min(kn) <= 0:
        raise ClogError("dt fractions and stiffnesses must be positive")
    with _executor(ex) as executor:
        result = run_convergence(
            out, D, mu, runs, seed, dt_fractions=fr, k_ns=kn, executor=executor,
            progress=_progress("convergence"),
        )  # fmt: skip
    click.echo(result.table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    oc = result.order
    click.echo(
        f"order of the scheme (fixed trajectory against dt/4 refinements, {oc['n_contacts']:.0f}"
        f" contacts, none opened or closed: {not oc['contacts_changed']}): positions"
        f" {oc['order']:.2f}, velocities {oc['order_velocity']:.2f} (velocity Verlet: 2)"
    )
    click.echo(f"convergence: wrote {out}/")


@main.command()
@click.option("--model", type=click.Choice(["ca", "dem"]), default="ca", show_default=True)
@click.option(
    "--D", "D", default="3,4,5", show_default=True,
    help="orifice widths [grain diameters]: start:stop:step or a,b,c (the CA: a run keeps one"
    " lattice registry, so a fractional D needs many --runs)",
)  # fmt: skip
@click.option("--mu", default="0.5", show_default=True, help="friction coefficients")
@click.option(
    "--sigma", default="0", show_default=True,
    help="agitation, always on: CA, probability per step that a held grain lets go, in [0, 1];"
    " DEM, Brownian force strength [m d tau^-3/2]",
)  # fmt: skip
@click.option(
    "--tap", default=None,
    help="tap after each clog: CA, probability that a tap frees a held grain, in [0, 1]; DEM,"
    " the kick [d/tau] (see docs/avalanches.md); 0: none  [default: 1]",
)  # fmt: skip
@click.option(
    "--avalanches", "K", type=int, default=None,
    help="avalanches per run after the first (discarded)  [default: CA 1000, DEM 100]",
)  # fmt: skip
@click.option("--runs", type=int, default=1, show_default=True, help="runs per point")
@click.option("--seed", type=int, default=1, show_default=True, help="root seed")
@click.option(
    "--silo", type=click.Choice(["funnel", "flat"]), default="funnel", show_default=True,
    help="the 60 degree funnel or a flat-bottomed silo (floor and vertical walls)",
)  # fmt: skip
@click.option("--width", type=float, default=None, help="the flat silo's width [d]  [36]")
@click.option(
    "--mu-wall", "mu_wall", type=float, default=None,
    help="the walls' friction coefficient  [default: the grains' mu]",
)  # fmt: skip
@click.option(
    "--gap", type=float, default=None,
    help="a time between exits above this is a clog: CA steps [20], DEM tau [2]",
)  # fmt: skip
@_grains_opt
@click.option(
    "--out", default="avalanche", show_default=True, type=click.Path(path_type=Path),
    help="study folder (created, or resumed)",
)  # fmt: skip
@_yes_opt
@_workers_opt
def avalanche(
    model, D, mu, sigma, tap, K, runs, seed, silo, width, mu_wall, gap, grains, out, yes, ex
):
    """Intermittent flow in a recirculating silo: avalanche sizes, clog durations, flow rate."""
    from clog.pipeline.avalanche import AvalancheSpec, run_avalanche
    from clog.pipeline.grid import parse_range

    params = {"silo": silo}
    if silo == "flat":
        params["width"] = 36.0 if width is None else width
    elif width is not None:
        raise ClogError("--width is the flat silo's (give --silo flat)")
    if mu_wall is not None:
        params["mu_wall"] = mu_wall
    if gap is not None:
        params["gap"] = int(gap) if model == "ca" and float(gap).is_integer() else gap
    if grains is not None:
        params["n_grains"] = grains
    if tap is None:
        tap = "1"
    if K is None:
        K = 1000 if model == "ca" else 100
    spec = AvalancheSpec(
        model=model, D=tuple(parse_range("D", D)), mu=tuple(parse_range("mu", mu)),
        sigma=tuple(parse_range("sigma", sigma)), tap=tuple(parse_range("tap", tap)),
        avalanches=K, runs=runs, seed=seed, params=params,
    )  # fmt: skip
    with _executor(ex) as executor:
        result = run_avalanche(
            out, spec, executor, progress=_progress("avalanche"),
            confirm=_confirm(yes, "avalanche"),
        )  # fmt: skip
    cols = [
        "D", "mu", "sigma", "tap", "n_avalanches", "mean_size", "mean_size_low",
        "mean_size_high", "alpha", "alpha_low", "alpha_high", "alpha_gof_p", "flow_rate",
        "time_unit",
    ]  # fmt: skip
    summary = result.summary
    show = summary[[c for c in cols if c in summary]]
    click.echo(show.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for r in summary.itertuples(index=False):  # why a point has no tail exponent
        note = getattr(r, "alpha_note", "")
        if isinstance(note, str) and note:
            where = f"D={r.D:g}, mu={r.mu:g}, sigma={r.sigma:g}, tap={r.tap:g}"
            click.echo(f"no alpha at {where}: {note}")
    click.echo(f"avalanche: wrote {out}/avalanches.csv and {out}/avalanche_summary.csv")


@main.command()
@click.option("--study", default="study", show_default=True, type=click.Path(path_type=Path))
@click.option(
    "--out", default=None, type=click.Path(path_type=Path), help="folder  [default: STUDY/export]"
)
def export(study, out):
    """Export every realization, point and per-point summary as CSV and Parquet."""
    from clog.pipeline.export import export as run_export

    for p in run_export(study, out):
        click.echo(str(p))
