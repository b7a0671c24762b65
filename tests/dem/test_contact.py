"""Contact physics on small systems: collisions, energy, sliding and rolling, free fall."""

import math

import numpy as np
import pytest

from clog.dem import integrate as ig
from clog.dem.scene import contact_time, gamma_from_restitution, restitution

NO_WALLS = np.zeros((0, 4))


def params(k_n, gamma_n, mu, g=0.0, dt=None, m_eff=0.5, mu_wall=None, damper_predict=True):
    if dt is None:
        dt = contact_time(k_n, gamma_n, m_eff) / 50
    return ig.Params(
        k_n=k_n, gamma_n=gamma_n, k_t=2 / 7 * k_n, gamma_t=gamma_n / 2, mu=mu, g=g, dt=dt,
        mu_wall=mu_wall, damper_predict=damper_predict,
    )  # fmt: skip


def head_on(k_n, e, dt=None, damper_predict=True, gamma_n=None):
    """Two unit discs approaching at relative speed 2: measured (e, t_c) and analytic (e, t_c)."""
    g = gamma_from_restitution(e, k_n, 0.5) if gamma_n is None else gamma_n
    p = params(k_n, g, 0.0, dt=dt, damper_predict=damper_predict)
    s = ig.make_system([-0.6, 0.6], [0.0, 0.0], [1.0, -1.0], [0.0, 0.0], [0.5, 0.5], [1.0, 1.0],
                       NO_WALLS, p)  # fmt: skip
    ig.init(s)
    gap = [s.x[1] - s.x[0] - 1.0]
    t = [0.0]
    while True:
        ig.step(s, 1)
        gap.append(s.x[1] - s.x[0] - 1.0)
        t.append(s.time)
        if gap[-1] > 0.05 and min(gap) < 0:
            break
    gap = np.array(gap)
    t = np.array(t)
    k_in = np.flatnonzero(gap < 0)[0]
    k_out = np.flatnonzero(gap < 0)[-1] + 1
    # linear interpolation of the zero crossings of the gap
    t_in = t[k_in - 1] + (t[k_in] - t[k_in - 1]) * gap[k_in - 1] / (gap[k_in - 1] - gap[k_in])
    t_out = t[k_out - 1] + (t[k_out] - t[k_out - 1]) * gap[k_out - 1] / (
        gap[k_out - 1] - gap[k_out]
    )
    e_meas = (s.vx[1] - s.vx[0]) / 2.0
    return e_meas, t_out - t_in, restitution(k_n, g, 0.5), contact_time(k_n, g, 0.5)


@pytest.mark.parametrize("k_n", [1e3, 2e5, 1e7])
@pytest.mark.parametrize("e", [0.3, 0.883, 0.98])
def test_head_on_collision_restitution_and_contact_time(k_n, e):
    e_meas, tc_meas, e_th, tc_th = head_on(k_n, e)
    assert e_th == pytest.approx(e, rel=1e-12)
    assert e_meas == pytest.approx(e_th, rel=0.01)
    assert tc_meas == pytest.approx(tc_th, rel=0.01)


def test_lammps_dampers_give_lammps_restitution_and_first_order_contact_time():
    """With the dampers on v(t + dt/2) (``damper_predict=False``, LAMMPS nve/sphere), the
    reference contact (k_n = 2e5, gamma_n = 50, dt = 1e-4) rebounds with LAMMPS's own e =
    0.88627 (LAMMPS 29 Sep 2021, bench/fidelity_checks.py check 1; ours with the predicted
    velocity: 0.88641). The contact time's error is first order in dt with LAMMPS's dampers and
    second order with ours (time steps that divide the approach time 0.1 tau, so that the
    contact begins on a step at every dt)."""
    e_l, *_ = head_on(2e5, None, dt=1e-4, damper_predict=False, gamma_n=50.0)
    e_o, *_ = head_on(2e5, None, dt=1e-4, gamma_n=50.0)
    assert e_l == pytest.approx(0.88627, abs=1e-5)
    assert e_o == pytest.approx(0.88641, abs=1e-5)
    k = round(0.1 / (contact_time(2e5, 50.0, 0.5) / 50))
    for predict, order in ((False, 1), (True, 2)):
        err = [(lambda r: r[1] - r[3])(head_on(2e5, None, 0.1 / (k * m), predict, 50.0))
               for m in (1, 2, 4)]  # fmt: skip
        ratios = [err[0] / err[1], err[1] / err[2]]
        assert ratios == pytest.approx([2**order] * 2, rel=0.1), (predict, err)


def energy(s):
    """Kinetic + rotational + elastic energy (no gravity)."""
    alive = s.alive.astype(bool)
    ke = 0.5 * np.sum(s.mass * (s.vx**2 + s.vy**2))
    ke += 0.5 * np.sum(0.5 * s.mass * s.rad**2 * s.w**2)
    x, y, r = s.x[alive], s.y[alive], s.rad[alive]
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    ov = np.triu(np.clip(r[:, None] + r[None, :] - d, 0, None), 1)
    pe = 0.5 * s.par[0] * np.sum(ov**2)
    for ax, ay, bx, by in s.walls[: s.n_walls]:
        ex, ey = bx - ax, by - ay
        t = np.clip(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0, 1)
        dw = np.hypot(x - ax - t * ex, y - ay - t * ey)
        pe += 0.5 * s.par[0] * np.sum(np.clip(r - dw, 0, None) ** 2)
    return ke + pe


def test_energy_is_conserved_without_damping_or_friction():
    rng = np.random.default_rng(3)
    gx, gy = np.meshgrid(np.arange(6) * 1.5 - 3.75, np.arange(5) * 1.5 - 3.0)
    x = gx.ravel() + rng.uniform(-0.2, 0.2, gx.size)
    y = gy.ravel() + rng.uniform(-0.2, 0.2, gx.size)
    v = rng.normal(0, 2.0, (2, x.size))
    box = np.array([[-5, -5, 5, -5], [5, -5, 5, 5], [5, 5, -5, 5], [-5, 5, -5, -5]], float)
    s = ig.make_system(x, y, v[0], v[1], np.full(x.size, 0.5), np.ones(x.size), box,
                       params(2e5, 0.0, 0.0))  # fmt: skip
    ig.init(s)
    e0 = energy(s)
    es = []
    for _ in range(20):
        assert ig.step(s, 1000) == 0
        es.append(energy(s))
    assert s.ctl[ig.C_REBUILDS] > 5  # grains moved: lists were rebuilt
    assert max(abs(np.array(es) / e0 - 1.0)) < 1e-3


def slider(v0, mu, rotation, t_end, n_out=200, mu_wall=None):
    k_n = 2e5
    p = params(k_n, 50.0, mu, g=1.0, m_eff=1.0, mu_wall=mu_wall)
    y0 = 0.5 - 1.0 / k_n  # resting overlap m g / k_n
    floor = np.array([[-50.0, 0.0, 50.0, 0.0]])
    s = ig.make_system([0.0], [y0], [v0], [0.0], [0.5], [1.0], floor, p, rotation=rotation)
    ig.init(s)
    n = int(round(t_end / p.dt))
    ts, vs, slips = [], [], []
    for _ in range(n_out):
        ig.step(s, n // n_out)
        ts.append(s.time)
        vs.append(s.vx[0])
        slips.append(s.vx[0] + s.w[0] * 0.5)
    return np.array(ts), np.array(vs), np.array(slips)


def test_sliding_disc_starts_rolling_at_two_thirds_speed():
    v0, mu = 2.0, 0.5
    t, v, slip = slider(v0, mu, True, 3.0)
    t_roll = v0 / (3 * mu * 1.0)
    onset = t[np.flatnonzero(np.abs(slip) < 0.01 * v0)[0]]
    assert onset == pytest.approx(t_roll, rel=0.03)
    sliding = t < 0.9 * t_roll
    assert np.allclose(v[sliding], v0 - mu * t[sliding], atol=5e-3)
    assert v[-1] == pytest.approx(2 / 3 * v0, rel=0.01)
    assert np.all(np.abs(slip[t > 1.2 * t_roll]) < 0.01 * v0)


def test_sliding_disc_without_rotation_decelerates_at_mu_g():
    v0, mu = 2.0, 0.5
    t, v, _ = slider(v0, mu, False, 6.0)
    moving = t < 0.9 * v0 / mu
    slope = np.polyfit(t[moving], v[moving], 1)[0]
    assert slope == pytest.approx(-mu, rel=0.01)
    assert abs(v[-1]) < 1e-3  # stopped after v0 / (mu g) = 4 tau and stays


@pytest.mark.parametrize("mu, mu_wall", [(0.5, 0.2), (0.0, 0.3)])
def test_wall_friction_of_its_own_decelerates_at_mu_wall_g(mu, mu_wall):
    v0 = 2.0
    t, v, _ = slider(v0, mu, False, 6.0, mu_wall=mu_wall)
    moving = t < 0.9 * v0 / mu_wall
    slope = np.polyfit(t[moving], v[moving], 1)[0]
    assert slope == pytest.approx(-mu_wall, rel=0.01)


def test_wall_friction_defaults_to_the_grains_bit_for_bit():
    a = slider(2.0, 0.5, True, 1.0, n_out=20)
    b = slider(2.0, 0.5, True, 1.0, n_out=20, mu_wall=0.5)
    c = slider(2.0, 0.5, True, 1.0, n_out=20, mu_wall=0.25)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[1], c[1])


def test_free_fall_is_exact():
    p = params(2e5, 50.0, 0.5, g=1.0)
    s = ig.make_system([0.0, 3.0], [0.0, 10.0], [0.5, 0.0], [1.0, 0.0], [0.5, 0.5], [1.0, 1.0],
                       NO_WALLS, p)  # fmt: skip
    ig.init(s)
    n = 5000
    ig.step(s, n)
    t = n * p.dt
    assert s.x[0] == pytest.approx(0.5 * t, rel=1e-12)
    assert s.y[0] == pytest.approx(t - 0.5 * t * t, rel=1e-10, abs=1e-12)
    assert s.y[1] == pytest.approx(10 - 0.5 * t * t, rel=1e-12)
    assert s.vy[1] == pytest.approx(-t, rel=1e-12)


def test_a_falling_grain_leaves_below_the_exit_line():
    p = params(2e5, 50.0, 0.5, g=1.0)
    p.y_exit = -2.0
    s = ig.make_system([0.0], [0.0], [0.0], [0.0], [0.5], [1.0], NO_WALLS, p)
    ig.init(s)
    ig.step(s, int(math.ceil(2.2 / p.dt)))  # falls 2 d in 2 tau
    assert s.n_out == 1 and s.alive[0] == 0
    assert s.ctl[ig.C_LASTEXIT] * p.dt == pytest.approx(2.0, abs=2 * p.dt)
