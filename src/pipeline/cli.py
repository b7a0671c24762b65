"""The ``clog`` command line: parse, build frozen parameters, call the library.

Errors a user can cause (bad values, a missing study, ...) surface as one line on stderr and a
non-zero exit, never as a traceback.
"""

from __future__ import annotations

import click

from clog import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="clog")
def main() -> None:
    """Jam probability P_jam(D, mu) of granular flow through a 2D funnel orifice.

    A fast lattice cellular automaton screens a wide (D, mu) grid; a Numba DEM engine refines
    the transition region; a report compares both.
    """
