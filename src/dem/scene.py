"""The DEM scene: grains, funnel, contact parameters, and the quantities derived from them.

Units are the reference scene's (docs/reference-scene.md): grain diameter d, grain mass m,
gravity g, time tau = sqrt(d/g). A grain of diameter 1 has mass 1 (areal density 4/pi).

Normal law (Silbert et al., PRE 64, 051302, 2001; LAMMPS gran/hooke/history):

    F_n = k_n delta - m_eff gamma_n v_n,     m_eff = m_i m_j / (m_i + m_j)   (wall: m_eff = m_i)

so the overlap obeys  delta'' + gamma_n delta' + (k_n / m_eff) delta = 0  during a contact:

    omega_0 = sqrt(k_n / m_eff),   omega = sqrt(omega_0^2 - gamma_n^2 / 4),
    t_c = pi / omega,              e = exp(-gamma_n t_c / 2),
    gamma_n = 2 a omega_0 / sqrt(pi^2 + a^2)   with a = -ln e.

``e`` and ``t_c`` of a scene refer to a collision of two grains of the mean mass (m_eff = m / 2).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

NOISE_LAWS = ("gaussian", "uniform")
"""The laws of a step's Brownian impulse (:attr:`Scene.noise_law`)."""


def check_noise_law(law) -> None:
    """ValueError (one line) unless ``law`` is one of :data:`NOISE_LAWS`."""
    if not isinstance(law, str) or law not in NOISE_LAWS:
        raise ValueError(f"noise_law must be one of {', '.join(NOISE_LAWS)}, got {law!r}")


STABILITY_SAFETY = 1.0
"""dt must be below STABILITY_SAFETY x the velocity Verlet limit (see :func:`stability_limit`)."""

DT_WARN_FRACTION = 10.0
"""A dt above t_c / DT_WARN_FRACTION warns (contacts resolved by fewer than 10 steps)."""

DT_DEFAULT_FRACTION = 50.0
"""The default time step is t_c / DT_DEFAULT_FRACTION."""

LATTICE_SPACING = 1.1
"""Spacing (d) of the initial square lattice."""

LATTICE_Y0 = 12.1
"""Height (d) of the lowest row of the initial lattice."""

LATTICE_COLUMNS = 10
"""Columns of the initial lattice (the reference scene's 10 x 20)."""

JITTER = 0.04
"""Each initial position is displaced by up to JITTER d in x and in y (uniform)."""

V_INIT = 0.1
"""Standard deviation (d/tau) of each initial velocity component (LAMMPS velocity create 0.01)."""


def contact_time(k_n: float, gamma_n: float, m_eff: float) -> float:
    """Duration (tau) of a spring-dashpot contact: t_c = pi / sqrt(k_n/m_eff - gamma_n^2/4)."""
    w2 = k_n / m_eff - 0.25 * gamma_n * gamma_n
    if w2 <= 0.0:
        return math.inf
    return math.pi / math.sqrt(w2)


def restitution(k_n: float, gamma_n: float, m_eff: float) -> float:
    """Normal restitution coefficient e = exp(-gamma_n t_c / 2) (0 when overdamped)."""
    tc = contact_time(k_n, gamma_n, m_eff)
    return 0.0 if math.isinf(tc) else math.exp(-0.5 * gamma_n * tc)


def gamma_from_restitution(e: float, k_n: float, m_eff: float) -> float:
    """Damping rate (1/tau) for restitution e: 2 a omega_0 / sqrt(pi^2 + a^2), a = -ln e."""
    if e >= 1.0:
        return 0.0
    a = -math.log(e)
    return 2.0 * a * math.sqrt(k_n / m_eff) / math.sqrt(math.pi**2 + a * a)


def stability_limit(k_n: float, gamma_n: float, m_eff_min: float) -> float:
    """Largest stable velocity Verlet step (tau) for the stiffest contact oscillator.

    dt_max = (2 / omega_0) (sqrt(1 + zeta^2) - zeta), omega_0 = sqrt(k_n / m_eff_min),
    zeta = gamma_n / (2 omega_0): the central-difference limit with explicit damping
    (Belytschko & Hughes, Computational Methods for Transient Analysis, 1983).
    """
    w0 = math.sqrt(k_n / m_eff_min)
    zeta = 0.5 * gamma_n / w0
    return 2.0 / w0 * (math.sqrt(1.0 + zeta * zeta) - zeta)


def _positive(name: str, v, allow_zero: bool = False) -> None:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        kind = "a non-negative" if allow_zero else "a positive"
        raise ValueError(f"{name} must be {kind} finite number, got {v!r}")


@dataclass(frozen=True)
class Scene:
    """A 2D funnel silo and its grains (defaults = the reference scene; units d, m, g, tau).

    D: orifice width (d). mu: Coulomb friction, grain-grain and grain-wall. n_grains: discs.
    k_n: normal stiffness (m g / d).
    gamma_n: normal damping (1/tau, acts on m_eff), or e: restitution of a collision of two mean
        grains; give one of the two.
    kt_over_kn, gammat_over_gamman: tangential spring and damping ratios.
    rotation: integrate spins (I = m R^2 / 2).
    sigma: Brownian force strength (m d tau^-3/2; its impulse over dt has variance sigma^2 dt).
    noise_law: the law of each step's Brownian impulse: "gaussian" (exact normal deviates) or
        "uniform" (uniform deviates of the same mean and variance, as LAMMPS's fix langevin;
        the same process as dt -> 0, a third of the noise's cost; docs/dem.md, "Noise laws").
    radius_noise: relative half width of uniform radii, R = 0.5 (1 + radius_noise U(-1, 1)) d.
    dt: time step (tau); None -> t_c / 50.
    t_settle: settling time behind the shutter; t_max: longest discharge; jam_window: the jam
        check's window; t_remaining: discharge time at which the grains inside are counted (tau).
    wall_angle_deg: funnel wall angle to the horizontal; wall_height: wall top (d).
    skin: Verlet list skin (d).
    lid: close the funnel's top with a wall at y = wall_height (on by default, as the LAMMPS
        peer's region does), so that grains splashed up the walls during settling (mu = 0 most
        of all) cannot fly out over them; it lies far above the settled pile.
    """

    D: float = 4.0
    mu: float = 0.5
    n_grains: int = 200
    k_n: float = 2e5
    gamma_n: float | None = 50.0
    e: float | None = None
    kt_over_kn: float = 2.0 / 7.0
    gammat_over_gamman: float = 0.5
    rotation: bool = True
    sigma: float = 0.0
    noise_law: str = "gaussian"
    radius_noise: float = 0.0
    dt: float | None = None
    t_settle: float = 20.0
    t_max: float = 100.0
    jam_window: float = 5.0
    t_remaining: float = 20.0
    wall_angle_deg: float = 60.0
    wall_height: float = 40.0
    skin: float = field(default=0.1)
    lid: bool = True

    def __post_init__(self):
        _positive("D", self.D)
        _positive("mu", self.mu, allow_zero=True)
        if not isinstance(self.n_grains, int) or isinstance(self.n_grains, bool):
            raise ValueError(f"n_grains must be a positive integer, got {self.n_grains!r}")
        if self.n_grains < 1:
            raise ValueError(f"n_grains must be a positive integer, got {self.n_grains!r}")
        _positive("k_n", self.k_n)
        if (self.gamma_n is None) == (self.e is None):
            raise ValueError("gamma_n and e: give exactly one of the two (the other None)")
        if self.gamma_n is not None:
            _positive("gamma_n", self.gamma_n, allow_zero=True)
        if self.e is not None:
            ok = isinstance(self.e, (int, float)) and math.isfinite(self.e) and 0.0 < self.e <= 1.0
            if not ok:
                raise ValueError(f"e must be a number in (0, 1], got {self.e!r}")
        _positive("kt_over_kn", self.kt_over_kn)
        _positive("gammat_over_gamman", self.gammat_over_gamman, allow_zero=True)
        if not isinstance(self.rotation, bool):
            raise ValueError(f"rotation must be True or False, got {self.rotation!r}")
        if not isinstance(self.lid, bool):
            raise ValueError(f"lid must be True or False, got {self.lid!r}")
        _positive("sigma", self.sigma, allow_zero=True)
        check_noise_law(self.noise_law)
        _positive("radius_noise", self.radius_noise, allow_zero=True)
        if self.radius_noise >= 0.5:
            raise ValueError(f"radius_noise must be below 0.5, got {self.radius_noise!r}")
        _positive("t_settle", self.t_settle, allow_zero=True)
        _positive("t_max", self.t_max)
        _positive("jam_window", self.jam_window)
        _positive("t_remaining", self.t_remaining, allow_zero=True)
        a = self.wall_angle_deg
        if not (isinstance(a, (int, float)) and math.isfinite(a) and 0.0 < a < 90.0):
            raise ValueError(f"wall_angle_deg must be in (0, 90), got {a!r}")
        _positive("wall_height", self.wall_height)
        _positive("skin", self.skin)
        if self.skin > 1.0:
            raise ValueError(f"skin must be at most 1 grain diameter, got {self.skin!r}")
        if self.dt is not None:
            _positive("dt", self.dt)
        if self.gamma_n_eff > 0.0 and math.isinf(self.t_c):
            raise ValueError(f"gamma_n={self.gamma_n_eff:g} overdamps the contact (no finite t_c)")
        limit = self.dt_limit
        if self.dt_eff >= STABILITY_SAFETY * limit:
            raise ValueError(
                f"dt={self.dt_eff:g} tau is beyond the velocity Verlet stability limit "
                f"{limit:.4g} tau for k_n={self.k_n:g}, m_eff={self.m_eff_min:g}"
            )
        if self.dt_eff > self.t_c / DT_WARN_FRACTION:
            warnings.warn(
                f"dt={self.dt_eff:g} tau exceeds t_c/10 = {self.t_c / 10:.4g} tau: "
                "contacts are resolved by fewer than 10 steps",
                RuntimeWarning,
                stacklevel=3,
            )

    @property
    def m_mean(self) -> float:
        """Mass (m) of a grain of the mean radius 0.5 d."""
        return 1.0

    @property
    def m_eff_pair(self) -> float:
        """Reduced mass (m) of two mean grains, the mass ``e`` and ``t_c`` refer to."""
        return 0.5 * self.m_mean

    @property
    def m_eff_min(self) -> float:
        """Smallest reduced mass (m) of any contact: two grains of the smallest radius."""
        r_min = 0.5 * (1.0 - self.radius_noise)
        return 0.5 * (r_min / 0.5) ** 2

    @property
    def gamma_n_eff(self) -> float:
        """Normal damping rate gamma_n (1/tau), given or converted from e."""
        if self.gamma_n is not None:
            return float(self.gamma_n)
        return gamma_from_restitution(float(self.e), self.k_n, self.m_eff_pair)

    @property
    def e_eff(self) -> float:
        """Restitution of a collision of two mean grains, given or converted from gamma_n."""
        if self.e is not None:
            return float(self.e)
        return restitution(self.k_n, self.gamma_n_eff, self.m_eff_pair)

    @property
    def t_c(self) -> float:
        """Collision time (tau) of two mean grains."""
        return contact_time(self.k_n, self.gamma_n_eff, self.m_eff_pair)

    @property
    def dt_limit(self) -> float:
        """Velocity Verlet stability limit (tau) for the stiffest contact (smallest m_eff)."""
        return stability_limit(self.k_n, self.gamma_n_eff, self.m_eff_min)

    @property
    def dt_eff(self) -> float:
        """The time step used (tau): dt, or t_c / 50."""
        if self.dt is not None:
            return float(self.dt)
        return self.t_c / DT_DEFAULT_FRACTION

    @property
    def k_t(self) -> float:
        """Tangential stiffness (m g / d)."""
        return self.kt_over_kn * self.k_n

    @property
    def gamma_t(self) -> float:
        """Tangential damping rate (1/tau), acting on m_eff."""
        return self.gammat_over_gamman * self.gamma_n_eff

    @property
    def friction(self) -> bool:
        """Whether the scene carries tangential forces and history (mu > 0)."""
        return self.mu > 0.0

    @property
    def noise(self) -> bool:
        """Whether grains feel the Brownian force (sigma > 0)."""
        return self.sigma > 0.0

    @property
    def polydisperse(self) -> bool:
        """Whether grains carry their own radii (radius_noise > 0)."""
        return self.radius_noise > 0.0
