"""User-facing errors: one clear line, a non-zero exit, never a traceback."""


class ClogError(Exception):
    """An error the user can fix (bad input, a missing or foreign study, ...).

    The CLI prints ``clog: error: <message>`` on one line and exits with status 2.
    """
