"""User-facing errors: one clear line, a non-zero exit, never a traceback."""

import signal


class ClogError(Exception):
    """An error the user can fix (bad input, a missing or foreign study, ...).

    The CLI prints ``clog: error: <message>`` on one line and exits with status 2.
    """


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch scheduler's time limit, ``kill``): stop as on Ctrl-C, exit 143."""


_PENDING: list[int] = []
"""Signals (SIGINT, SIGTERM) the CLI received in this process, in order."""


def note_signal(signum: int) -> None:
    """Record a stop signal, then raise its exception (KeyboardInterrupt, :class:`Terminated`).

    CPython drops an exception raised inside a finaliser (``__del__``, a weakref callback),
    which it reports as "Exception ignored in ...", and a signal's exception can land there.
    The record lets the run stop anyway at its next chunk (:func:`raise_if_stopped`).
    """
    _PENDING.append(signum)
    raise _exception(signum)


def _exception(signum: int) -> type[KeyboardInterrupt]:
    return Terminated if signum == signal.SIGTERM else KeyboardInterrupt


def stop_signal() -> int | None:
    """The first stop signal received, or None."""
    return _PENDING[0] if _PENDING else None


def raise_if_stopped() -> None:
    """Raise the exception of a stop signal already received (its first raise was dropped, or
    it came while the code that would have raised it was not running)."""
    if _PENDING:
        raise _exception(_PENDING[0])


def clear_stop_signals() -> None:
    """Forget received signals (when a CLI invocation ends: in-process runners and tests)."""
    _PENDING.clear()
