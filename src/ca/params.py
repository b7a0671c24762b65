"""Parameters of the lattice cellular automaton (CA) of a 2D funnel silo.

Units are the reference scene's: lengths in grain diameters d, time in CA steps (one step is one
random-sequential sweep in which every grain in the silo is visited once; a free grain falls one
lattice row, sqrt(3)/2 d, per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Inclination of the funnel walls to the horizontal [degrees]; fixed by the triangular lattice.
WALL_ANGLE_DEG = 60.0
#: Height the funnel walls reach [d] (reference scene).
WALL_HEIGHT = 40.0


def friction_share(mu: float, mu_c: float, mu_shape: float = 1.0) -> float:
    """Share of frictional wedges whose required friction m is at most mu, P(m <= mu).

    ``F(mu) = mu**h / (mu**h + mu_c**h)``: a log-logistic m with median ``mu_c`` and shape
    ``h = mu_shape`` (h = 1 is the law of clog 0.1; a larger h saturates faster above mu_c).
    """
    if mu <= 0.0:
        return 0.0
    return 1.0 / (1.0 + (mu_c / mu) ** mu_shape)


def hold_probability(
    mu: float, p_geo: float, p_rough: float, mu_c: float, mu_shape: float = 1.0
) -> float:
    """Probability that a wedged grain holds its place (one draw per wedged configuration).

    ``p_hold(mu) = p_geo + (p_rough - p_geo) * F(mu)``, F of :func:`friction_share`; with the
    default shape 1, ``F = mu / (mu + mu_c)``.

    The lattice resolves that a grain is pressed between supports on both sides, not the angles
    of its contacts, which are disorder below the lattice scale. A fraction ``p_geo`` of wedges
    has contact normals pointing far enough upward to carry the grain with normal forces alone
    (frictionless grains do arch: To, Lai & Pak, PRL 86, 71, 2001; Arevalo et al. PRE 89,
    042205, 2014). Another fraction, up to ``p_rough`` in all, can stand only if its contacts
    mobilize a tangential force ``|F_t| = m |F_n|``; by Coulomb's law it holds if m <= mu. The
    required ratio m varies from wedge to wedge with the unresolved geometry; we take it
    log-logistic with median ``mu_c``, P(m <= mu) = mu / (mu + mu_c), which gives the law above.
    The remaining ``1 - p_rough`` are wedges whose contacts open as the grain drops: no friction
    holds them. The defaults are calibrated so that D_50(mu), where P_jam = 0.5 for N = 200, runs
    from about 1.8 d at mu = 0 through 3.3 d at mu = 0.2 to 5.5 d at mu = 1 (2D hopper
    experiments and DEM: To et al. 2001; Janda et al. EPL 84, 44002, 2008; Arevalo 2014).
    """
    return p_geo + (p_rough - p_geo) * friction_share(mu, mu_c, mu_shape)


def span_factor(S: float, params: CAParams) -> float:
    """Share of keystone rows of continuum span S [d] that can bend into a stable arch.

    ``g(S) = 1 / (1 + exp((S - S_max(mu)) / (span_width F(mu))))``, with the largest stable
    span ``S_max(mu) = span_max0 + span_gain * F(mu)`` (F of :func:`friction_share`): without
    friction (F = 0) a sharp limit, g = 1 below span_max0 and 0 above; g = 1 everywhere when
    ``span_width`` is 0 (the span limit is off, as in clog 0.1).

    An arch of grains across a gap S must bend upward to carry its load: each grain's contacts
    then point up, within the friction cone. The wider the gap for its grains, the flatter the
    arch and the larger the tangential load its contacts need. Frictionless discs bridge a
    gap only if it is narrower than two of them (S < 2 d: a two-disc wedge; To, Lai & Pak, PRL
    86, 71, 2001), and friction lets flatter, wider arches stand, up to a limit set by the
    friction angle, beyond which more friction adds no wider arch (the saturation of D_50(mu)
    above mu of about 0.5 in 2D DEM and experiments: Arevalo et al., PRE 89, 042205, 2014).
    With friction the limit is spread by the random contact geometry of the grains: over a
    width that grows with the frictional share F(mu), as the limit itself does. The
    lattice resolves neither the gap nor the arch's shape, so the factor carries them: it is
    applied to every grain of a row and makes the probability that a row holds fall steeply
    once its span passes S_max, which sets the sharp transitions of DEM and experiments.
    """
    if params.span_width <= 0.0:
        return 1.0
    f = friction_share(params.mu, params.mu_c, params.mu_shape)
    s_max = params.span_max0 + params.span_gain * f
    w = params.span_width * f
    if w <= 0.0:  # frictionless: the geometric limit is sharp
        return 1.0 if S < s_max else 0.0
    z = (S - s_max) / w
    return 0.0 if z > 700.0 else 1.0 / (1.0 + math.exp(z))


def row_hold_probabilities(params: CAParams, n_rows: int) -> list[float]:
    """Holding probability of a wedged grain in each lattice row r = 0 .. n_rows - 1.

    Row r >= 1 spans the continuum width ``S_r = D + (r - 1)`` d (the funnel widens by 1 d per
    row at 60 degrees), so ``p_r = p_hold(mu) * g(S_r)`` (:func:`span_factor`). A grain wedged
    in the orifice row of a sub-grain orifice (D < 1) always holds: it cannot pass. Row 0 is the
    exit row, where no grain stays.
    """
    return [float(v) for v in row_hold_table(params, [params.D], [params.mu], n_rows)[0]]


def _finite(name: str, v, lo: float | None = None, lo_open: bool = False, hi: float | None = None):
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v <= hi
    if not ok:
        rng = ""
        if lo is not None:
            rng = f" {'>' if lo_open else '>='} {lo}"
        if hi is not None:
            rng += f"{' and' if rng else ''} <= {hi}"
        raise ValueError(f"{name} must be a finite number{rng}, got {v!r}")


def _integer(name: str, v, lo: int):
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")


@dataclass(frozen=True)
class CAParams:
    """All knobs of the CA, with their physical meaning. Validated on construction.

    D:
        orifice width [d], real, > 0. The lattice spans floor(D) or floor(D) + 1 sites at the
        orifice (random registry of the funnel on the lattice, mean exactly D); below 1 the
        orifice is narrower than a grain and passes none.
    mu:
        friction coefficient (grain-grain and grain-wall), >= 0; enters through
        :func:`hold_probability`.
    n_grains:
        N, grains filled into the silo.
    fill_fraction:
        fraction of funnel sites occupied by the initial random fill (bottom up), before settling
        with the orifice closed; sets how loose the poured packing is, in (0.5, 1].
    p_geo:
        probability that a wedge holds without friction (geometric arching), in [0, 1].
    p_rough:
        probability that a wedge holds with unlimited friction, in [p_geo, 1].
    mu_c:
        median friction coefficient that a wedge needs to stand, > 0 (see
        :func:`hold_probability`).
    mu_shape:
        shape h of the log-logistic friction law, > 0 (:func:`friction_share`); 1 by default.
    span_width:
        width [d] of the span limit of arches, >= 0; 0 (the default) turns it off
        (:func:`span_factor`).
    span_max0:
        largest stable span of a keystone row without friction [d], > 0 (2 d: two discs).
    span_gain:
        how much friction widens the largest stable span [d], >= 0: S_max(mu) = span_max0 +
        span_gain * F(mu).
    jam_window:
        steps without a discharged grain after which the arch test runs (a run is jammed when no
        grain left for this many steps and a blocking arch spans the orifice).
    max_steps:
        discharge steps before the run is called a timeout.
    settle_steps:
        cap on the settling steps with the orifice closed (settling stops earlier, as soon as a
        step moves no grain).
    """

    D: float
    mu: float
    n_grains: int = 200
    fill_fraction: float = 0.8
    p_geo: float = 0.06
    p_rough: float = 0.57
    mu_c: float = 0.53
    mu_shape: float = 1.0
    span_width: float = 0.0
    span_max0: float = 2.0
    span_gain: float = 2.0
    jam_window: int = 10
    max_steps: int = 20000
    settle_steps: int = 2000

    def __post_init__(self):
        _finite("D", self.D, lo=0.0, lo_open=True, hi=WALL_HEIGHT)
        _finite("mu", self.mu, lo=0.0)
        _integer("n_grains", self.n_grains, 1)
        _finite("fill_fraction", self.fill_fraction, lo=0.5, lo_open=True, hi=1.0)
        _finite("p_geo", self.p_geo, lo=0.0, hi=1.0)
        _finite("p_rough", self.p_rough, lo=self.p_geo, hi=1.0)
        _finite("mu_c", self.mu_c, lo=0.0, lo_open=True)
        _finite("mu_shape", self.mu_shape, lo=0.0, lo_open=True, hi=20.0)
        _finite("span_width", self.span_width, lo=0.0)
        _finite("span_max0", self.span_max0, lo=0.0, lo_open=True)
        _finite("span_gain", self.span_gain, lo=0.0)
        _integer("jam_window", self.jam_window, 2)
        _integer("max_steps", self.max_steps, 1)
        _integer("settle_steps", self.settle_steps, 1)
        self._check_fits()

    def _check_fits(self) -> None:
        """The fill must fit under the wall tops (ValueError otherwise)."""
        from clog.ca.lattice import geometry_for

        geometry_for(self)

    @property
    def p_hold(self) -> float:
        """Holding probability of a wedged grain, :func:`hold_probability` at this mu."""
        return hold_probability(
            float(self.mu),
            float(self.p_geo),
            float(self.p_rough),
            float(self.mu_c),
            float(self.mu_shape),
        )


def row_hold_table(base: CAParams, D, mu, n_rows: int) -> np.ndarray:
    """:func:`row_hold_probabilities` of ``replace(base, D=D[i], mu=mu[i])`` for every i, as a
    float64 array (len(D), n_rows), computed with NumPy (the rows of a whole screen at once):
    ``p_hold(mu) g(D + r - 1)`` in row r (:func:`hold_probability`, :func:`span_factor`), 1 in
    the orifice row of D < 1. The one implementation of the rows' probabilities, so every path
    to the kernel gets the same thresholds."""
    D = np.asarray(D, dtype=np.float64).reshape(-1)
    mu = np.asarray(mu, dtype=np.float64).reshape(-1)
    with np.errstate(divide="ignore", over="ignore"):
        f = np.where(
            mu > 0, 1.0 / (1.0 + (base.mu_c / np.where(mu > 0, mu, 1.0)) ** base.mu_shape), 0.0
        )
    p = base.p_geo + (base.p_rough - base.p_geo) * f
    out = np.repeat(p[:, None], n_rows, axis=1)
    if base.span_width > 0.0:
        S = D[:, None] + (np.arange(n_rows)[None, :] - 1.0)
        s_max = (base.span_max0 + base.span_gain * f)[:, None]
        w = (base.span_width * f)[:, None]
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            z = np.clip((S - s_max) / np.where(w > 0, w, 1.0), -700.0, 700.0)
            g = np.where(w > 0, 1.0 / (1.0 + np.exp(z)), np.where(S < s_max, 1.0, 0.0))
        out = out * g
    if n_rows > 1:
        out[D < 1.0, 1] = 1.0
    return out
