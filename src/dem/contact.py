"""Contact laws: linear spring-dashpot normal force and Cundall-Strack tangential force.

Both follow LAMMPS ``pair gran/hooke/history`` (and ``fix wall/gran hooke/history``) term by term;
the model is Silbert et al., PRE 64, 051302 (2001), with the tangential spring of Cundall & Strack,
Geotechnique 29, 47 (1979). Units: d, m, g, tau. n is the unit normal from j (or the wall) to i,
v the velocity of i relative to j at the contact, m_eff the reduced mass (a wall: m_i).
"""

from __future__ import annotations

from clog._jit import jit


@jit(inline="always")
def normal_force(k_n, gamma_n, m_eff, overlap, v_n):
    """Normal force on i along n (m g): F_n = k_n overlap - m_eff gamma_n v_n (v_n = v_rel . n)."""
    return k_n * overlap - m_eff * gamma_n * v_n


@jit(inline="always")
def tangential_force(k_t, gamma_t, m_eff, mu, f_n, u, up, s, dt):
    """Cundall-Strack tangential force on i (along the tangent t) and the updated shear.

    In 2D the tangential plane is the line t = (-n_y, n_x), so the shear displacement s (d) and
    the tangential contact velocity u = v_rel . t - (R_i w_i + R_j w_j) (d/tau) are scalars.
    u advances the shear over the step; up, the same at the force's time, enters the damper
    (LAMMPS uses u for both):
        s <- s + u dt;   F_t = -(k_t s + m_eff gamma_t up);
        if |F_t| > mu |F_n|: F_t <- F_t mu|F_n|/|F_t| and
            s <- (mu|F_n|/|F_t|)(s + m_eff gamma_t up / k_t) - m_eff gamma_t up / k_t.
    LAMMPS stores s as a 3D vector and projects it on the new tangent plane each step; in 2D
    that equals the scalar form up to a factor cos(dtheta) per step (dtheta: the normal's
    rotation in one step), i.e. O(dtheta^2). Returns (F_t, s).
    """
    s = s + u * dt
    damp = m_eff * gamma_t
    ft = -(k_t * s + damp * up)
    fcap = mu * abs(f_n)
    if ft * ft > fcap * fcap:
        if s != 0.0:
            ratio = fcap / abs(ft)
            c = damp / k_t
            s = ratio * (s + c * up) - c * up
            ft *= ratio
        else:
            ft = 0.0
    return ft, s
