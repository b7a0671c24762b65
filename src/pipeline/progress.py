"""Progress lines on stderr: rewritten in place on a terminal, a line now and then in a log.

A stage's ``progress`` argument is a factory: ``progress(total, done)`` (the calibration's:
``progress(label, total)``) returns a callback or None. The stage calls the callback with the
number of realizations (or likelihood evaluations) each finished piece of work held, and these
methods where the callback has them:

* ``skip(n)``: ``n`` realizations were found stored (done, but not run here);
* ``round(n, runs, widest, target, budget)``: the refine starts its round ``n`` with ``runs`` DEM
  realizations done; ``widest`` is the widest 95 % half-width (d) of its frictions' D50s after
  the last round (NaN before the first), ``target`` the half-width it aims at (None where the
  design stops on something else), ``budget`` its wall-clock budget in seconds;
* ``nll(value)``: the -log likelihood of the evaluation about to be counted (the calibration's
  fit);
* ``close(stopped_by="", **final)``: the stage is over (``stopped_by``: "budget" or "deadline"
  when one of them cut it short; ``final``: what it ended with, the refine's ``widest``
  half-width). The line says "done", once, and is ended before anything else prints.

:class:`Progress` is a bar for work of known size (a screen); :class:`Rounds` the refine's
line against its budget, :class:`Evaluations` the calibration's against its evaluation limit,
:class:`Runs` the avalanche runs'; :func:`for_stage` picks the one for a stage's label.
"""

from __future__ import annotations

import math
import sys
import time


def _fmt(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h:d}:{m:02d}:{s:02d}"


def clock(seconds: float) -> str:
    """``m:ss`` under an hour, ``h:mm:ss`` from one on."""
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h:d}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class Progress:
    """Counts realizations done; the ETA uses only the work done in this process."""

    def __init__(self, label: str, total: int, done: int = 0, stream=None, width: int = 30):
        self.label, self.total, self.done, self.width = label, int(total), int(done), width
        self.stream = stream or sys.stderr
        self.start_done = self.done
        self.t0 = time.monotonic()
        self._last = 0.0
        self._last_decile = -1
        self._closed = False
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._draw(force=True)

    def __call__(self, n: int) -> None:
        self.done += int(n)
        self._draw(force=self.done >= self.total)

    def skip(self, n: int) -> None:
        """Count ``n`` realizations found already stored (done, but not run here: the ETA
        leaves them out)."""
        self.done += int(n)
        self.start_done += int(n)
        self._draw(force=self.done >= self.total)

    def close(self, stopped_by: str = "", **final) -> None:
        """End the bar where it stands (a bar that reached its total has ended already)."""
        if self._closed:
            return
        self._closed = True
        if self.tty:
            self.stream.write("\r" + self.text() + "\n")
        else:
            self.stream.write(self.text() + "\n")
        self.stream.flush()

    def text(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        elapsed = time.monotonic() - self.t0
        ran = self.done - self.start_done
        if self.done >= self.total:
            eta = f"done in {_fmt(elapsed)}"
        elif ran > 0:
            eta = "ETA " + _fmt(elapsed / ran * (self.total - self.done))
        else:
            eta = "ETA --:--:--"
        return f"{self.label} [{bar}] {100 * frac:5.1f}% {self.done}/{self.total} {eta}"

    def _draw(self, force: bool = False) -> None:
        if self._closed:
            return
        now = time.monotonic()
        if self.tty:
            if force or now - self._last > 0.2:
                self.stream.write("\r" + self.text())
                if self.done >= self.total:
                    self.stream.write("\n")
                    self._closed = True
                self.stream.flush()
                self._last = now
        else:
            decile = int(10 * self.done / self.total) if self.total else 10
            if decile != self._last_decile or (force and self.done >= self.total):
                if decile != self._last_decile:
                    self.stream.write(self.text() + "\n")
                    self.stream.flush()
                self._last_decile = decile
            if self.done >= self.total:
                self._closed = True


class _Line:
    """One line of ``|``-separated fields for work that goes on until a limit: drawn at most
    every 0.2 s on a terminal (the last draw padded over the one before), and in a log each
    time :meth:`tenth` passes another tenth of the limit or :meth:`draw` is forced; "done" is
    said once, by :meth:`close`."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self._last = -math.inf
        self._width = 0
        self._tenth = -1
        self._closed = False

    def fields(self) -> list[str]:
        raise NotImplementedError

    def tenth(self) -> int:
        """How many tenths of its limit the work has passed."""
        raise NotImplementedError

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def text(self, end: str = "") -> str:
        return " | ".join([self.label, *self.fields(), *([end] if end else [])])

    def draw(self, force: bool = False, end: str = "") -> None:
        if self._closed:
            return
        now = time.monotonic()
        if self.tty:
            if not (force or end or now - self._last > 0.2):
                return
            text = self.text(end)
            self.stream.write("\r" + text.ljust(self._width) + ("\n" if end else ""))
            self._width = len(text)
        else:
            tenth = self.tenth()
            if not (force or end or tenth > self._tenth):
                return
            self._tenth = max(self._tenth, tenth)
            self.stream.write(self.text(end) + "\n")
        self.stream.flush()
        self._last = now

    def close(self, stopped_by: str = "", **final) -> None:
        """The last line: "done" (with what cut the work short, if anything), then a newline."""
        how = {"budget": "done (budget spent)", "deadline": "done (the job's deadline)"}
        self.draw(end=how.get(stopped_by, "done"))
        self._closed = True


class Rounds(_Line):
    """The refine's line: its round, the time against its budget, the DEM realizations done,
    and the widest D50 half-width against the target, e.g. ``refine round 4 | 2:31 / 5:00 |
    212 runs | widest D50 +-0.14 d (target 0.10)``. In a log: a line per round and each tenth
    of the budget."""

    def __init__(self, label: str, total: int = 0, done: int = 0, stream=None):
        super().__init__(label, stream)
        self.total, self.done = int(total), int(done)
        self.n, self.widest, self.target, self.budget = None, math.nan, None, math.nan

    def __call__(self, n: int) -> None:
        self.done += int(n)
        self.draw()

    def skip(self, n: int) -> None:
        self.done += int(n)
        self.draw()

    def round(self, n: int, runs: int, widest: float, target: float | None, budget: float):
        self.n, self.done, self.target = int(n), int(runs), target
        self.widest, self.budget = float(widest), float(budget)
        self.draw(force=True)

    def close(self, stopped_by: str = "", widest: float | None = None, **final) -> None:
        """The last line, with the widest half-width the refine ended with."""
        if widest is not None:
            self.widest = float(widest)
        super().close(stopped_by)

    def tenth(self) -> int:
        b = self.budget
        return int(10 * self.elapsed() / b) if b > 0 and math.isfinite(b) else 0

    def fields(self) -> list[str]:
        head = "" if self.n is None else f"round {self.n}"
        limit = f" / {clock(self.budget)}" if math.isfinite(self.budget) else ""
        if math.isfinite(self.widest):
            widest = f"widest D50 +-{self.widest:.2f} d"
            if self.target is not None:
                widest += f" (target {self.target:.2f})"
        else:
            widest = "widest D50 not estimated yet"
        runs = f"{self.done:,} run" + ("" if self.done == 1 else "s")
        return [f for f in (head, clock(self.elapsed()) + limit, runs, widest) if f]

    def text(self, end: str = "") -> str:  # "refine round 4 | ...": the round joins the label
        fields = self.fields()
        lead = self.label + (f" {fields.pop(0)}" if self.n is not None else "")
        return " | ".join([lead, *fields, *([end] if end else [])])


class Evaluations(_Line):
    """The calibration's line: likelihood evaluations against their limit, the best -log L so
    far (where the stage reports it) and the time, e.g. ``calibrate: fit (12 DEM points) |
    112 / 260 evaluations | best -log L 123.4 | 0:45``. In a log: each tenth of the limit."""

    def __init__(self, label: str, total: int, done: int = 0, stream=None):
        super().__init__(label, stream)
        self.total, self.done, self.best = int(total), int(done), math.inf

    def __call__(self, n: int) -> None:
        self.done += int(n)
        self.draw()

    def nll(self, value: float) -> None:
        if value < self.best:
            self.best = float(value)

    def tenth(self) -> int:
        return int(10 * min(self.done, self.total) / self.total) if self.total else 10

    def fields(self) -> list[str]:
        out = [f"{min(self.done, self.total):,} / {self.total:,} evaluations"]
        if math.isfinite(self.best):
            out.append(f"best -log L {self.best:.1f}")
        return [*out, clock(self.elapsed())]


class Runs(_Line):
    """Runs of known number that each take long (recirculating runs), e.g. ``avalanche | 2 / 6
    runs | 1:12 | ETA 0:36``; the ETA counts only the runs made in this process. In a log:
    each tenth of the runs."""

    def __init__(self, label: str, total: int, done: int = 0, stream=None):
        super().__init__(label, stream)
        self.total, self.done, self.start_done = int(total), int(done), int(done)
        self.draw(force=True)

    def __call__(self, n: int) -> None:
        self.done += int(n)
        self.draw(force=True)

    def tenth(self) -> int:
        return int(10 * self.done / self.total) if self.total else 10

    def fields(self) -> list[str]:
        elapsed = self.elapsed()
        ran, left = self.done - self.start_done, self.total - self.done
        out = [f"{self.done:,} / {self.total:,} runs", clock(elapsed)]
        if ran > 0 and left > 0:
            out.append(f"ETA {clock(elapsed / ran * left)}")
        return out


STAGES = {"refine": Rounds, "calibrate": Evaluations, "avalanche": Runs}
"""The line of each stage, by the first word of its label; any other stage gets a bar."""


def for_stage(label: str, stream=None):
    """The progress factory ``factory(total, done)`` of the stage named by ``label``
    ("screen", "refine", "calibrate: fit (12 DEM points)", ...): its :data:`STAGES` line, else
    a :class:`Progress` bar."""
    cls = STAGES.get(label.replace(":", " ").split(" ")[0], Progress)
    return lambda total, done=0: cls(label, total, done, stream=stream)


def close(bar, stopped_by: str = "", **final) -> None:
    """Tell a stage's progress callback that the stage is over, where it listens."""
    end = getattr(bar, "close", None)
    if end is not None:
        end(stopped_by, **final)
