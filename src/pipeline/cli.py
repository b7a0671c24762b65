"""The ``clog`` command line: parse, build frozen parameters, call the library.

Errors a user can cause (bad values, a missing study, ...) surface as one line on stderr and a
non-zero exit (2), never as a traceback; Ctrl-C saves finished work and exits with 130.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from clog import __version__
from pipeline.errors import ClogError


class _Group(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ClogError as exc:
            click.echo(f"clog: error: {exc}", err=True)
            sys.exit(2)
        except KeyboardInterrupt:
            click.echo(
                "\nclog: interrupted; finished realizations are saved, rerun the same command to"
                " resume",
                err=True,
            )
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="clog")
def main() -> None:
    """Jam probability P_jam(D, mu) of granular flow through a 2D funnel orifice.

    A fast lattice cellular automaton screens a wide (D, mu) grid; a Numba DEM engine refines
    the transition region; a report compares both.
    """


def _progress(label: str):
    from pipeline.progress import Progress

    return lambda total, done: Progress(label, total, done)


def _executor(workers: int | None):
    from pipeline.executors import LocalExecutor

    if workers is not None and workers < 1:
        raise ClogError(f"workers must be at least 1, got {workers}")
    return LocalExecutor(workers)


@main.command()
@click.option(
    "--D",
    "D",
    default="1:6:0.25",
    show_default=True,
    help="orifice widths [grain diameters]: start:stop:step (stop included) or a,b,c",
)
@click.option(
    "--mu",
    default="0:1:0.05",
    show_default=True,
    help="friction coefficients: start:stop:step or a,b,c",
)
@click.option("--runs", default=200, show_default=True, type=int, help="realizations per point")
@click.option("--seed", default=1, show_default=True, type=int, help="root seed of the study")
@click.option(
    "--out",
    default="study",
    show_default=True,
    type=click.Path(path_type=Path),
    help="study folder (created, or resumed if it is a study)",
)
@click.option("--workers", default=None, type=int, help="threads [default: all cores]")
@click.option("--grains", default=None, type=int, help="grains in the silo [default: 200]")
def screen(D, mu, runs, seed, out, workers, grains):
    """Sweep the lattice CA over a (D, mu) grid and draw the P_jam map."""
    from pipeline.grid import parse_range
    from pipeline.screen import ScreenSpec, run_screen

    ca = {} if grains is None else {"n_grains": grains}
    spec = ScreenSpec(
        D=tuple(parse_range("D", D)), mu=tuple(parse_range("mu", mu)), runs=runs, seed=seed, ca=ca
    )
    with _executor(workers) as ex:
        table = run_screen(out, spec, ex, progress=_progress("screen"))
    cpu = table["cpu_s"].sum()
    click.echo(
        f"{len(table)} points x {runs} runs, {cpu:.1f} CPU s; wrote {out}/screen.csv and"
        f" {out}/screen_pjam.png"
    )
