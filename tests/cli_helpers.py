"""Helpers of the CLI tests: run a command in-process, check a one-line error."""

from click.testing import CliRunner

from clog.pipeline.cli import main


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def one_line_error(res, *needles):
    """Exit 2 with one line of output that says 'error' and holds every needle."""
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    assert "error" in lines[0] and "Traceback" not in res.output
    for n in needles:
        assert n in lines[0], lines[0]
