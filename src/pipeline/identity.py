"""A point's identity: the model, its full parameters and the physics fingerprint of the code.

Two realizations are pooled only when they belong to the same point, that is the same model, the
same parameters (every field of :class:`clog.ca.CAParams` or :class:`clog.dem.Scene`, not only
D and mu) and the same physics fingerprint (:func:`clog.fingerprint.fingerprint`). Every
aggregation in the pipeline goes by ``point_id``, which the store assigns to that triple.

The physics that both models share (the silo) is one setting carried to both; a comparison of a
CA point with a DEM point whose shared physics differs is refused (:func:`check_comparable`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

from clog.pipeline.errors import ClogError

if TYPE_CHECKING:  # pandas loads off the start-up path (config imports this module)
    import pandas as pd

CA_WALL_ANGLE_DEG = 60.0
"""The lattice CA's funnel walls are lattice lines at 60 degrees to the horizontal."""

SHARED = ("n_grains", "wall_angle_deg")
"""Physics both models share. The CA's walls are as tall as its fill needs (no wall_height), so
the DEM's wall height is its own (documented in docs/pipeline.md)."""

COORDINATES = ("D", "mu")
"""The sweep coordinates: every table has them; other parameters are columns only where they
vary (:func:`varying_columns`)."""


def _as_dict(params) -> dict:
    if isinstance(params, Mapping):
        return dict(params)
    if dataclasses.is_dataclass(params):
        return dataclasses.asdict(params)
    if isinstance(params, str):
        return json.loads(params)
    raise TypeError(f"cannot read parameters from {type(params).__name__}")


def shared_physics(model: str, params) -> dict:
    """The shared silo physics of a point: ``{"n_grains": N, "wall_angle_deg": angle}``."""
    p = _as_dict(params)
    angle = CA_WALL_ANGLE_DEG if model == "ca" else float(p["wall_angle_deg"])
    return {"n_grains": int(p["n_grains"]), "wall_angle_deg": angle}


def describe(shared: Mapping) -> str:
    return ", ".join(
        f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in shared.items()
    )


def check_comparable(ca_params, dem_params, what: str = "compare") -> None:
    """Refuse (ClogError, one line) to pair CA and DEM points whose shared physics differs."""
    a = shared_physics("ca", ca_params)
    b = shared_physics("dem", dem_params)
    if a != b:
        raise ClogError(
            f"cannot {what} the CA ({describe(a)}) with the DEM ({describe(b)}): their shared"
            " silo physics differs; set the same [silo] values (or --grains) for both models"
        )


def varying_columns(points: pd.DataFrame, exclude: Iterable[str] = ()) -> pd.DataFrame:
    """Parameter columns that vary across ``points`` (a frame with a JSON ``params`` column).

    Returns a frame indexed like ``points`` with one column per parameter (other than D, mu and
    ``exclude``) whose value is not the same on every row; an empty frame if none varies.
    """
    import pandas as pd

    if points.empty:
        return pd.DataFrame(index=points.index)
    p = pd.DataFrame([json.loads(s) for s in points["params"]], index=points.index)
    drop = set(COORDINATES) | set(exclude)
    keep = [c for c in p.columns if c not in drop and p[c].astype(str).nunique(dropna=False) > 1]
    return p[keep]
