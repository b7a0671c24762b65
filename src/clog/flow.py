"""Intermittent flow, shared by both models: a run's exit record and its cut into avalanches.

A recirculating silo (grains that leave are put back above the pile, so the head stays steady)
yields one long run per realization. Its record is the step of every exit; everything else (the
avalanche sizes, the clog durations, the flow rate) follows from those steps and the threshold
``gap``:

- an **arrest** (a clog) is a time between two consecutive exits longer than ``gap`` steps;
- an **avalanche** is the run of exits between two arrests; its size is its number of grains;
- the arrest that ends an avalanche is its **arrest time** (the gap between its last exit and
  the next avalanche's first exit, in model time: steps x dt);
- if the run ends in a clog (more than ``gap`` steps after the last exit), the last arrest is
  right-censored: it lasted at least ``end - last exit``;
- if it ends during flow, its last avalanche is incomplete (its size is a lower bound).

The first avalanche after opening starts from the settled pile, not from the steady state;
the statistics discard it (Janda et al., EPL 84, 44002, 2008; Zuriguel et al., Sci. Rep. 4,
7324, 2014). Time units: the DEM's dt is in tau (sqrt(d/g)); the CA's step is one lattice sweep
(dt = 1, times in CA steps).
"""

from __future__ import annotations

import base64
import math
import zlib
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FlowRecord:
    """One recirculating run (either model).

    exit_steps: steps after opening at which each grain left (sorted, int64; ties are grains
    that left in the same step). end_step: steps run after opening. dt: model time per step
    (DEM: tau; CA: 1, one sweep). tap_steps: steps at which a tap was given. outcome: a
    clog.outcomes code (FLOWED: the run recorded its avalanches; TIMEOUT: its time ran out
    first; JAMMED: a clog that nothing breaks; UNSTABLE: the DEM blew up). reason: why it is
    unstable ('' otherwise). cpu_s: CPU seconds of the run. max_overlap_d: the DEM's largest
    overlap (d; NaN for the CA). n_grains: grains in the silo.
    """

    exit_steps: np.ndarray
    end_step: int
    dt: float
    outcome: int
    tap_steps: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    reason: str = ""
    cpu_s: float = math.nan
    max_overlap_d: float = math.nan
    n_grains: int = 0


@dataclass(frozen=True)
class Avalanches:
    """A run cut into avalanches (arrays of equal length, in run order, the first included).

    size: grains of each avalanche. start, stop: steps of its first and last exit.
    arrest: steps of the arrest after it (NaN if the run ended during it: ``complete`` False).
    censored: the arrest was still unbroken at the end of the run (``arrest`` a lower bound).
    """

    size: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    arrest: np.ndarray
    censored: np.ndarray
    complete: np.ndarray

    def __len__(self) -> int:
        return int(self.size.size)


def segment(exit_steps, end_step: int, gap: float) -> Avalanches:
    """Cut an exit record into avalanches at every time between exits longer than ``gap`` steps
    (module doc). A run with no exit has no avalanche."""
    t = np.asarray(exit_steps, dtype=np.int64)
    if t.ndim != 1:
        raise ValueError("exit_steps must be one-dimensional")
    if t.size and (np.any(np.diff(t) < 0) or t[0] < 0 or t[-1] > end_step):
        raise ValueError("exit_steps must be sorted, within 0 .. end_step")
    if not (math.isfinite(gap) and gap > 0):
        raise ValueError(f"gap must be a positive number of steps, got {gap!r}")
    if t.size == 0:
        e = np.empty(0, np.int64)
        return Avalanches(e, e, e, np.empty(0), np.empty(0, bool), np.empty(0, bool))
    breaks = np.flatnonzero(np.diff(t) > gap)  # exit i is the last of an avalanche
    last = np.append(breaks, t.size - 1)
    first = np.insert(breaks + 1, 0, 0)
    size = last - first + 1
    arrest = np.empty(size.size)
    arrest[:-1] = t[first[1:]] - t[last[:-1]]
    tail = end_step - t[-1]
    ended_clogged = tail > gap
    arrest[-1] = tail if ended_clogged else math.nan
    censored = np.zeros(size.size, bool)
    censored[-1] = ended_clogged
    complete = np.ones(size.size, bool)
    complete[-1] = ended_clogged
    return Avalanches(size, t[first], t[last], arrest, censored, complete)


def encode_steps(steps) -> str:
    """Sorted int64 steps as text: zlib-compressed, base64 little-endian uint32 differences
    (a run's many exits stay small in the study store). Inverse: :func:`decode_steps`."""
    t = np.asarray(steps, dtype=np.int64)
    d = np.diff(t, prepend=0)
    if d.size and (d.min() < 0 or d.max() >= 2**32):
        raise ValueError("steps must be sorted, non-negative and less than 2**32 apart")
    return base64.b64encode(zlib.compress(d.astype("<u4").tobytes(), 6)).decode("ascii")


def decode_steps(text: str) -> np.ndarray:
    """The steps of :func:`encode_steps`."""
    raw = zlib.decompress(base64.b64decode(text.encode("ascii")))
    return np.cumsum(np.frombuffer(raw, dtype="<u4").astype(np.int64))
