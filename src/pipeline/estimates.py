"""What the estimators of intermittent flow share (:mod:`clog.pipeline.flowstats`,
:mod:`clog.pipeline.powerlaw`): the default confidence level, a parameter's :class:`Estimate`,
and the checks of their inputs, each failing with one clear error."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LEVEL = 0.95
_CELLS = 2_000_000  # largest candidate x value matrix a threshold scan builds at once
_KS_ROWS = 64  # candidate thresholds per block of the power-law KS scan


@dataclass(frozen=True)
class Estimate:
    """A parameter's value and its confidence interval [low, high]."""

    value: float
    low: float
    high: float


def _level(level) -> float:
    try:
        x = float(level)
    except (TypeError, ValueError):
        raise ValueError(f"level must be a number in (0, 1), got {level!r}") from None
    if not 0.0 < x < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    return x


def _array(name: str, x, *, positive: bool = False, nonnegative: bool = False) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if positive and np.any(a <= 0):
        raise ValueError(f"{name} must be positive, got a minimum of {a.min()!r}")
    if nonnegative and np.any(a < 0):
        raise ValueError(f"{name} must not be negative, got a minimum of {a.min()!r}")
    return a


def _same_length(**arrays) -> None:
    sizes = {k: v.size for k, v in arrays.items()}
    if len(set(sizes.values())) > 1:
        raise ValueError(f"lengths differ: {sizes}")


def _number(name: str, x, *, positive: bool = False) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{name} must be a {'positive ' if positive else ''}number, got {x!r}")
    return v


def _censored(censored, n: int) -> np.ndarray:
    if censored is None:
        return np.zeros(n, bool)
    c = np.asarray(censored)
    if c.ndim != 1 or c.size != n:
        raise ValueError(f"censored must be one flag per time: {c.size} flags for {n} times")
    if c.dtype != bool and not np.all((c == 0) | (c == 1)):
        raise ValueError("censored must hold booleans (True: the arrest was still unbroken)")
    return c.astype(bool)
