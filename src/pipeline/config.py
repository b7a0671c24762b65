"""Study configuration: a TOML file plus command-line overrides -> validated plain values.

Every unknown key and every out-of-range value is reported by its dotted name, e.g.
``study.toml: refine.target_ci must be in (0, 0.5], got 2``.

    [silo]                # physics both models share, carried to both
    n_grains = 200        # grains in the silo
    wall_angle_deg = 60   # funnel walls to the horizontal (the lattice CA has 60 only)
    wall_height = 40      # DEM wall top (d); the CA's walls are as tall as its fill needs

    [screen]              # the CA map
    D = "1:6:0.25"        # start:stop:step (stop included), or a list of numbers
    mu = "0:1:0.05"
    runs = 200
    seed = 1
    [screen.ca]           # further clog.ca.CAParams fields, e.g. p_geo = 0.06

    [refine]              # the DEM finds its transition at each friction
    mu = [0.25, 0.5, 0.75]   # frictions to refine (within the CA screen's mu range)
    points = 3            # DEM points per mu across the band
    design = "adaptive"   # the DEM finds its transition ("fixed": points across the CA band)
    target_d50 = 0.1      # half-width (d) of each friction's DEM D50 95 % interval
    target_ci = 0.05      # Wilson 95 % half-width of slice points (fixed design: every point)
    batch = 4             # realizations per chosen point and round
    slice_D = [3.5, 4.0]  # widths (multiples of 1/8 d) every friction measures, for P(mu)
    budget = "20m"        # wall-clock budget: "90s", "20m", "1.5h" or seconds
    min_runs = 10
    max_runs = 400
    seed = 1

    [dem]                 # clog.dem.Scene fields that differ from the reference scene
    k_n = 2e5

    [[variants]]          # scene variants run at the same DEM points
    name = "radius noise 10 %"
    radius_noise = 0.1
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from clog.pipeline.errors import ClogError
from clog.pipeline.grid import parse_range

MAX_RUNS = 10**7
"""The most realizations per point a command accepts."""
MAX_SEED = 2**63 - 1
"""Seeds are stored as SQLite integers."""


def parse_duration(name: str, value) -> float:
    """Seconds from ``90``, ``"90s"``, ``"20m"`` or ``"1.5h"``; must be positive and finite."""
    if isinstance(value, bool):
        raise ClogError(f"{name} must be a duration such as '20m', got {value!r}")
    if isinstance(value, int | float):
        seconds = float(value)
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([smh]?)\s*", str(value))
        if not m:
            raise ClogError(
                f"{name} must be a duration such as '90s', '20m' or '1h', got {value!r}"
            )
        seconds = float(m.group(1)) * {"": 1, "s": 1, "m": 60, "h": 3600}[m.group(2)]
    if not math.isfinite(seconds) or seconds <= 0:
        raise ClogError(f"{name} must be a positive duration, got {value!r}")
    return seconds


def check_int(name, v, lo=None, hi=None) -> int:
    """``v`` as an int in [lo, hi] (an integral float is taken), else one line naming ``name``."""
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise ClogError(f"{name} must be an integer, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ClogError(f"{name} must be {rng}, got {v}")
    return int(v)


def check_float(name, v, lo=None, hi=None, lo_open=False) -> float:
    """``v`` as a finite float in [lo, hi] ((lo, hi] with ``lo_open``), else one line."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ClogError(f"{name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ClogError(f"{name} must be a finite number, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ClogError(f"{name} must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise ClogError(f"{name} must be <= {hi:g}, got {v:g}")
    return v


MIN_D = 1.0
"""The narrowest orifice a command takes (grain diameters): a narrower one passes no grain."""


def check_widths(name, values) -> tuple[float, ...]:
    """Orifice widths ``values`` (numbers), each at least :data:`MIN_D`, else one line."""
    values = tuple(float(v) for v in values)
    for D in values:
        if not D >= MIN_D:
            raise ClogError(
                f"{name} must be at least {MIN_D:g} (grain diameters; a narrower orifice passes"
                f" no grain), got {D:g}"
            )
    return values


SHARED_FIELDS = ("n_grains", "wall_angle_deg", "wall_height")
"""Silo fields, set once in ``[silo]`` and carried to both models (not in [screen.ca]/[dem])."""


@dataclass(frozen=True)
class Silo:
    """The silo both models share. ``wall_height`` reaches the DEM only: the CA's lattice walls
    are as tall as its fill needs; the CA's walls are lattice lines at 60 degrees, so another
    ``wall_angle_deg`` is refused for CA screens."""

    n_grains: int = 200
    wall_angle_deg: float = 60.0
    wall_height: float = 40.0

    def ca(self) -> dict:
        from clog.pipeline.identity import CA_WALL_ANGLE_DEG

        if self.wall_angle_deg != CA_WALL_ANGLE_DEG:
            raise ClogError(
                f"silo.wall_angle_deg = {self.wall_angle_deg:g}: the lattice CA's funnel walls"
                f" are at {CA_WALL_ANGLE_DEG:g} degrees only"
            )
        return {"n_grains": self.n_grains}

    def dem(self) -> dict:
        return {
            "n_grains": self.n_grains,
            "wall_angle_deg": self.wall_angle_deg,
            "wall_height": self.wall_height,
        }


@dataclass(frozen=True)
class ScreenConfig:
    D: tuple[float, ...] = tuple(parse_range("D", "1:6:0.25"))
    mu: tuple[float, ...] = tuple(parse_range("mu", "0:1:0.05"))
    runs: int = 200
    seed: int = 1
    ca: dict = field(default_factory=dict)


DESIGNS = ("adaptive", "fixed")


@dataclass(frozen=True)
class RefineConfig:
    """The refine's settings (see :mod:`clog.pipeline.refine`)."""

    mu: tuple[float, ...] = (0.25, 0.5, 0.75)
    points: int = 3  # fixed design: widths across the CA band per friction
    target_ci: float = 0.05  # Wilson half-width of slice points (and of the fixed design)
    budget: float = 20 * 60.0
    min_runs: int = 10  # first-round realizations per point
    max_runs: int = 400
    seed: int = 1
    design: str = "adaptive"
    target_d50: float = 0.1  # half-width of the DEM D50's 95 % interval (adaptive design)
    batch: int = 4  # realizations per chosen point and round
    slice_D: tuple[float, ...] = ()  # lattice widths every friction measures to target_ci


@dataclass(frozen=True)
class Variant:
    """A scene variant run on its own lines; ``mu``: its frictions (None: the refine's)."""

    name: str
    overrides: dict
    mu: tuple[float, ...] | None = None


@dataclass(frozen=True)
class StudyConfig:
    silo: Silo = Silo()
    screen: ScreenConfig = ScreenConfig()
    refine: RefineConfig = RefineConfig()
    dem: dict = field(default_factory=dict)
    variants: tuple[Variant, ...] = ()
    given: frozenset[str] = field(default=frozenset(), compare=False)
    """The settings the study file gave, by dotted name ("silo.n_grains", "screen.D", ...):
    the others are defaults, which a study's own settings replace (:mod:`clog.pipeline.api`)."""

    def ca_params(self) -> dict:
        """CAParams fields of the screen: [screen.ca] plus the shared silo."""
        return {**self.screen.ca, **self.silo.ca()}

    def dem_params(self, variant: Variant | None = None) -> dict:
        """Scene fields of the refine: [dem], the variant's overrides, the shared silo."""
        return {**self.dem, **(variant.overrides if variant else {}), **self.silo.dem()}


def _check_keys(where: str, table: dict, allowed) -> None:
    if not isinstance(table, dict):
        raise ClogError(f"{where} must be a table")
    for k in table:
        if k not in allowed:
            raise ClogError(
                f"unknown key {where + '.' if where else ''}{k}"
                f" (allowed: {', '.join(sorted(allowed))})"
            )


def _model_fields(model: str) -> set[str]:
    if model == "ca":
        from clog.ca import CAParams as cls
    else:
        from clog.dem import Scene as cls
    return {f.name for f in fields(cls)} - {"D", "mu"}


def _model_overrides(where: str, table, model: str) -> dict:
    """Check a table of model parameters by building the model's frozen parameters from it."""
    if isinstance(table, dict) and not table:
        return {}
    if isinstance(table, dict):
        for k in table:
            if k in SHARED_FIELDS:
                raise ClogError(
                    f"{where}.{k}: {k} is physics both models share; set it once in [silo]"
                )
    _check_keys(where, table, _model_fields(model))
    for k, v in table.items():
        if isinstance(v, dict | list):
            raise ClogError(f"{where}.{k} must be a single value, got {v!r}")
    from clog.pipeline.models import get_model

    try:
        get_model(model).params(**{"D": 4.0, "mu": 0.5, **table})
    except (TypeError, ValueError) as exc:
        raise ClogError(f"{where}: {str(exc).splitlines()[0]}") from None
    return dict(table)


def check_choice(name, v, allowed) -> str:
    """``v`` if it is one of ``allowed``, else one line naming them."""
    if v not in allowed:
        raise ClogError(f"{name} must be one of {', '.join(allowed)}, got {v!r}")
    return v


def _lattice(name, v) -> tuple[float, ...]:
    """Widths on the refine's D lattice (multiples of 1/8 d), positive."""
    from clog.pipeline.design import LATTICE

    Ds = check_range(name, v)
    for D in Ds:
        if D <= 0 or abs(D / LATTICE - round(D / LATTICE)) > 1e-9:
            raise ClogError(f"{name}: {D:g} is not a positive multiple of {LATTICE:g} d")
    return tuple(sorted(set(Ds)))


def check_range(name, v) -> tuple[float, ...]:
    """The values of a range ``"start:stop:step"`` (stop included), a list or a number."""
    if isinstance(v, bool) or not isinstance(v, str | int | float | list):
        raise ClogError(f"{name} must be a range 'start:stop:step' or a list, got {v!r}")
    try:
        return tuple(parse_range(name, v))
    except ClogError as exc:
        raise ClogError(str(exc)) from None


def silo_from(where: str, table) -> Silo:
    """A validated :class:`Silo` from a table of its fields (missing ones default)."""
    _check_keys(where, table, set(SHARED_FIELDS))
    d = Silo()
    silo = Silo(
        n_grains=check_int(f"{where}.n_grains", table.get("n_grains", d.n_grains), 1, 100_000),
        wall_angle_deg=check_float(
            f"{where}.wall_angle_deg", table.get("wall_angle_deg", d.wall_angle_deg), 0, 90,
            lo_open=True,
        ),
        wall_height=check_float(
            f"{where}.wall_height", table.get("wall_height", d.wall_height), 0, lo_open=True
        ),
    )  # fmt: skip
    if silo.wall_angle_deg == 90:
        raise ClogError(f"{where}.wall_angle_deg must be below 90, got 90")
    return silo


def from_dict(data: dict) -> StudyConfig:
    _check_keys("", data, {"silo", "screen", "refine", "dem", "variants"})
    silo = silo_from("silo", data.get("silo", {}))
    s = dict(data.get("screen", {}))
    _check_keys("screen", s, {"D", "mu", "runs", "seed", "ca"})
    screen = ScreenConfig(
        D=check_widths("screen.D", check_range("screen.D", s["D"])) if "D" in s else ScreenConfig.D,
        mu=check_range("screen.mu", s["mu"]) if "mu" in s else ScreenConfig.mu,
        runs=check_int("screen.runs", s.get("runs", 200), 1, MAX_RUNS),
        seed=check_int("screen.seed", s.get("seed", 1), 0, MAX_SEED),
        ca=_model_overrides("screen.ca", s.get("ca", {}), "ca"),
    )
    r = dict(data.get("refine", {}))
    if "mapping" in r:
        raise ClogError(
            "refine.mapping: clog no longer maps CA units to DEM units; remove it (clog"
            " calibrate fits the CA to the DEM at the same D and mu)"
        )
    _check_keys("refine", r, {f.name for f in fields(RefineConfig)})
    mus = r.get("mu", list(RefineConfig.mu))
    mus = tuple(check_range("refine.mu", mus))
    if min(mus) < 0:
        raise ClogError(f"refine.mu must be >= 0, got {min(mus):g}")
    refine = RefineConfig(
        mu=mus,
        points=check_int("refine.points", r.get("points", 3), 1, 100),
        target_ci=check_float("refine.target_ci", r.get("target_ci", 0.05), 0, 0.5, lo_open=True),
        budget=parse_duration("refine.budget", r.get("budget", "20m")),
        min_runs=check_int("refine.min_runs", r.get("min_runs", 10), 1, MAX_RUNS),
        max_runs=check_int("refine.max_runs", r.get("max_runs", 400), 1, MAX_RUNS),
        seed=check_int("refine.seed", r.get("seed", 1), 0, MAX_SEED),
        design=check_choice("refine.design", r.get("design", "adaptive"), DESIGNS),
        target_d50=check_float("refine.target_d50", r.get("target_d50", 0.1), 0, 5, lo_open=True),
        batch=check_int("refine.batch", r.get("batch", 4), 1, 10_000),
        slice_D=check_widths("refine.slice_D", _lattice("refine.slice_D", r["slice_D"]))
        if "slice_D" in r
        else (),
    )
    if refine.max_runs < refine.min_runs:
        raise ClogError(
            f"refine.max_runs ({refine.max_runs}) is below refine.min_runs ({refine.min_runs})"
        )
    dem = _model_overrides("dem", data.get("dem", {}), "dem")
    variants = []
    vs = data.get("variants", [])
    if not isinstance(vs, list):
        raise ClogError("variants must be an array of tables ([[variants]])")
    for i, v in enumerate(vs):
        if not isinstance(v, dict):
            raise ClogError(f"variants[{i}] must be a table")
        v = dict(v)
        name = v.pop("name", None)
        if not isinstance(name, str) or not name.strip():
            raise ClogError(f"variants[{i}].name must be a non-empty string")
        vmu = tuple(check_range(f"variants[{i}].mu", v.pop("mu"))) if "mu" in v else None
        if vmu is not None and min(vmu) < 0:
            raise ClogError(f"variants[{i}].mu must be >= 0, got {min(vmu):g}")
        overrides = _model_overrides(f"variants[{i}]", v, "dem")
        variants.append(Variant(name.strip(), overrides, vmu))
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        raise ClogError("variants: names must be unique")
    given = {f"{t}.{k}" for t in ("silo", "screen", "refine") for k in data.get(t, {})}
    given |= {t for t in ("dem", "variants") if t in data}
    cfg = StudyConfig(silo=silo, screen=screen, refine=refine, dem=dem, variants=tuple(variants),
                      given=frozenset(given))  # fmt: skip
    from clog.pipeline.models import get_model

    for where, kw in [("silo", cfg.dem_params())] + [
        (f"variants[{i}]", cfg.dem_params(v)) for i, v in enumerate(cfg.variants)
    ]:
        try:
            get_model("dem").params(D=4.0, mu=0.5, **kw)
        except (TypeError, ValueError) as exc:
            raise ClogError(f"{where}: {str(exc).splitlines()[0]}") from None
    return cfg


def load(path) -> StudyConfig:
    """Read and validate a study TOML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ClogError(f"cannot read config {str(path)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ClogError(f"{path.name}: malformed TOML: {str(exc).splitlines()[0]}") from None
    try:
        return from_dict(data)
    except ClogError as exc:
        raise ClogError(f"{path.name}: {exc}") from None
