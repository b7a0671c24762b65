"""A progress bar with an ETA on stderr (a line every 10 % when stderr is not a terminal)."""

from __future__ import annotations

import sys
import time


def _fmt(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h:d}:{m:02d}:{s:02d}"


class Progress:
    """Counts realizations done; the ETA uses only the work done in this process."""

    def __init__(self, label: str, total: int, done: int = 0, stream=None, width: int = 30):
        self.label, self.total, self.done, self.width = label, int(total), int(done), width
        self.stream = stream or sys.stderr
        self.start_done = self.done
        self.t0 = time.monotonic()
        self._last = 0.0
        self._last_decile = -1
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
        now = time.monotonic()
        if self.tty:
            if force or now - self._last > 0.2:
                self.stream.write("\r" + self.text())
                if self.done >= self.total:
                    self.stream.write("\n")
                self.stream.flush()
                self._last = now
        else:
            decile = int(10 * self.done / self.total) if self.total else 10
            if decile != self._last_decile or (force and self.done >= self.total):
                if decile != self._last_decile:
                    self.stream.write(self.text() + "\n")
                    self.stream.flush()
                self._last_decile = decile
