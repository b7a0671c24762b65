"""Parse and validate parameter ranges given as ``start:stop:step`` (stop included) or lists."""

from __future__ import annotations

import math

import numpy as np

from clog.pipeline.errors import ClogError


def _number(name: str, text: str) -> float:
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise ClogError(f"{name}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise ClogError(f"{name}: {text!r} is not a finite number")
    return x + 0.0  # -0 is 0: the study keys a point's D and mu as numbers


def parse_range(name: str, text: str | float | list) -> np.ndarray:
    """Values of ``start:stop:step`` (stop included when it lies on the grid) or ``a,b,c``.

    >>> parse_range("D", "1:2:0.25").tolist()
    [1.0, 1.25, 1.5, 1.75, 2.0]
    """
    if isinstance(text, int | float):
        values = [_number(name, str(text))]
    elif isinstance(text, list | tuple):
        values = [_number(name, str(v)) for v in text]
    else:
        text = str(text).strip()
        if not text:
            raise ClogError(f"{name}: empty range")
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ClogError(f"{name}: {text!r} is not of the form start:stop:step")
            start, stop, step = (_number(name, p) for p in parts)
            if step <= 0:
                raise ClogError(f"{name}: step must be positive, got {step:g}")
            if stop < start:
                raise ClogError(f"{name}: empty range {text!r} (stop below start)")
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            if n > 100_000:
                raise ClogError(f"{name}: range {text!r} has {n} values, more than 100000")
            values = [round(start + i * step, 12) for i in range(n)]
        else:
            values = [_number(name, p) for p in text.split(",") if p.strip()]
    if not values:
        raise ClogError(f"{name}: empty range")
    return np.unique(np.asarray(values, dtype=float))
