"""The protocol end to end: outcomes, extreme scenes, determinism, specialisation, snapshots."""

import math

import numpy as np
import pytest

from clog import outcomes
from clog.rng import point_key, realization_seeds
from dem import Scene, run_batch, run_realization
from dem import integrate as ig
from dem.run import build_system, lattice_sites
from dem.walls import funnel_walls

SEEDS = realization_seeds(2024, point_key(test="dem-protocol"), 0, 8)
CLASSIFIED = {outcomes.JAMMED, outcomes.FLOWED, outcomes.TIMEOUT, outcomes.UNSTABLE}
SMALL = dict(n_grains=60, t_settle=6.0, t_max=20.0, t_remaining=10.0)


def check_record(r, scene):
    assert r.outcome in CLASSIFIED
    assert 0 <= r.n_out <= scene.n_grains
    assert (r.reason != "") == (r.outcome == outcomes.UNSTABLE)
    assert (r.arch.size > 0) == (r.outcome == outcomes.JAMMED)
    assert math.isnan(r.t_jam) != (r.outcome == outcomes.JAMMED)
    assert r.n_steps > 0 and r.cpu_s > 0
    assert np.isfinite(r.flow_rate)


def test_small_silo_is_classified_and_a_pure_function_of_the_seed():
    sc = Scene(**SMALL)
    state = SEEDS[0].copy()
    a = run_realization(sc, state)
    b = run_realization(sc, state)
    assert np.array_equal(state, SEEDS[0])  # the caller's state is not consumed
    check_record(a, sc)
    assert a.outcome != outcomes.UNSTABLE
    for f in ("outcome", "n_out", "remaining", "flow_rate", "n_steps"):
        assert getattr(a, f) == getattr(b, f)
    assert np.array_equal(a.arch, b.arch)
    c = run_realization(sc, SEEDS[1])
    assert (c.n_out, c.n_steps) != (a.n_out, a.n_steps) or c.flow_rate != a.flow_rate


def test_orifice_below_one_diameter_lets_nothing_out_and_jams():
    sc = Scene(D=0.8, n_grains=30, t_settle=5.0, t_max=20.0)
    r = run_realization(sc, SEEDS[2], snapshot=True)
    check_record(r, sc)
    assert r.outcome == outcomes.JAMMED
    assert r.n_out == 0 and r.remaining == 30 and r.t_jam == 0.0 and r.flow_rate == 0.0
    snap = r.snapshot
    pos, alive = snap["pos"], snap["alive"]
    # static pile: the walls carry the weight of all grains (vertical force balance)
    fy = 0.0
    for (i, j), fn in zip(snap["contacts"], snap["fn"], strict=True):
        if j < 0:
            ax, ay, bx, by = snap["walls"][-1 - j]
            ex, ey = bx - ax, by - ay
            t = np.clip(((pos[i, 0] - ax) * ex + (pos[i, 1] - ay) * ey) / (ex * ex + ey * ey), 0, 1)
            d = pos[i] - (ax + t * ex, ay + t * ey)
            fy += fn * d[1] / np.hypot(*d)
    weight = np.sum((snap["radius"][alive] / 0.5) ** 2)
    # friction on the walls carries part of the weight: normal forces alone balance within mu
    assert 0.5 * weight < fy < 1.5 * weight
    assert np.all(snap["ft"] <= sc.mu * np.abs(snap["fn"]) + 1e-9)
    assert set(r.arch) <= set(np.flatnonzero(alive))


def test_very_wide_orifice_flows_out():
    sc = Scene(D=30.0, n_grains=100, t_settle=3.0, t_max=20.0)
    r = run_realization(sc, SEEDS[3])
    check_record(r, sc)
    assert r.outcome == outcomes.FLOWED
    assert r.n_out == 100 and r.remaining == 0 and r.flow_rate > 5.0


def test_single_grain_flows_out():
    sc = Scene(n_grains=1, t_settle=3.0, t_max=20.0)
    r = run_realization(sc, SEEDS[4])
    assert r.outcome == outcomes.FLOWED and r.n_out == 1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mu": 0.0},
        {"mu": 10.0},
        {"k_n": 1e3},
        {"k_n": 1e7, "n_grains": 30, "t_settle": 2.0, "t_max": 2.0, "jam_window": 1.0},
        {"sigma": 30.0},
        {"radius_noise": 0.2, "rotation": False},
    ],
)
def test_extreme_scenes_end_classified(kwargs):
    sc = Scene(**{**SMALL, "t_max": 10.0, **kwargs})
    assert sc.dt_eff == pytest.approx(sc.t_c / 50)
    r = run_realization(sc, SEEDS[5])
    check_record(r, sc)


@pytest.mark.validate
@pytest.mark.parametrize("kwargs", [{"k_n": 1e7}, {"n_grains": 2000, "wall_height": 80.0}])
def test_extreme_full_protocol(kwargs):
    sc = Scene(**kwargs)
    r = run_realization(sc, SEEDS[6])
    check_record(r, sc)


def test_two_thousand_grains_fit_and_step():
    sc = Scene(n_grains=2000, wall_height=80.0, t_settle=0.3, t_max=0.3, jam_window=0.3,
               t_remaining=0.3)  # fmt: skip
    r = run_realization(sc, SEEDS[6])
    assert r.outcome == outcomes.TIMEOUT and r.remaining == 2000
    with pytest.raises(ValueError, match="wall_height"):
        lattice_sites(Scene(n_grains=2000))


def test_noiseless_scene_never_touches_its_random_stream():
    s = build_system(Scene(**SMALL), SEEDS[0])
    before = s.rng.copy()
    ig.step(s, 5000)
    assert np.array_equal(s.rng, before)
    noisy = build_system(Scene(**SMALL, sigma=0.5), SEEDS[0])
    before = noisy.rng.copy()
    ig.step(noisy, 10)
    assert not np.array_equal(noisy.rng, before)


def test_noise_impulse_has_variance_sigma_squared_dt():
    sigma = 2.0
    p = ig.Params(k_n=2e5, gamma_n=0.0, k_t=0.0, gamma_t=0.0, mu=0.0, g=0.0, dt=1e-3, sigma=sigma)
    n = 4000
    s = ig.make_system(np.arange(n) * 2.0, np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.5),
                       np.ones(n), np.zeros((0, 4)), p, rng_state=SEEDS[7].copy())  # fmt: skip
    ig.init(s)
    ig.step(s, 100)  # free grains: v(t) = sum of impulses, variance sigma^2 t per component
    var = np.var(np.concatenate([s.vx, s.vy]))
    expected = sigma**2 * 100 * p.dt
    assert abs(var / expected - 1) < 5 * math.sqrt(2 / (2 * n))


def test_each_variant_is_compiled_once_with_literal_flags():
    sc = Scene(**SMALL)
    s1 = build_system(sc, SEEDS[0])
    k1 = ig.kernel_for(s1)
    n_overloads = len(ig._advance.overloads)
    s2 = build_system(sc, SEEDS[1])
    assert ig.kernel_for(s2) is k1
    ig.step(s2, 10)
    assert len(ig._advance.overloads) == n_overloads
    s3 = build_system(Scene(**SMALL, mu=0.0), SEEDS[1])
    assert ig.kernel_for(s3) is not k1
    for sig in ig._advance.overloads:
        assert all(str(t).startswith("Literal[bool]") for t in sig[-4:])
    flags = {tuple(t.literal_value for t in sig[-4:]) for sig in ig._advance.overloads}
    assert len(flags) == len(ig._advance.overloads)  # one compiled kernel per flag set


def test_batch_is_independent_of_the_thread_count():
    sc = Scene(n_grains=40, t_settle=3.0, t_max=10.0, t_remaining=5.0)
    one = run_batch(sc, SEEDS[:4], n_threads=1)
    two = run_batch(sc, SEEDS[:4], n_threads=2)
    for k in one:
        if k != "cpu_s":
            assert np.array_equal(one[k], two[k], equal_nan=True), k
    assert one["outcome"].dtype == np.int8 and one["n_steps"].dtype == np.int64
    r = run_realization(sc, SEEDS[2])
    assert (r.outcome, r.n_out, r.remaining) == (one["outcome"][2], one["n_out"][2],
                                                 one["remaining"][2])  # fmt: skip


def test_settled_pile_stays_at_rest():
    s = build_system(Scene(n_grains=60), SEEDS[0])
    assert ig.step(s, int(30.0 / Scene().dt_eff)) == 0
    x0, y0 = s.x.copy(), s.y.copy()
    assert ig.step(s, int(3.0 / Scene().dt_eff)) == 0
    assert np.max(np.hypot(s.x - x0, s.y - y0)) < 1e-6  # no creep over 3 tau
    assert np.max(np.hypot(s.vx, s.vy)) < 1e-5


@pytest.mark.parametrize(
    ("target", "speed", "status"),
    [("flat", 20.0, 0), ("end", 20.0, 0), ("flat", 400.0, 5), ("end", 400.0, 5)],
)
def test_grains_never_tunnel_through_walls(target, speed, status):
    D = 4.0
    walls = funnel_walls(D, 60.0, 40.0, shutter=False)
    ax, ay, bx, by = walls[0]
    length = math.hypot(bx - ax, by - ay)
    tx, ty = (bx - ax) / length, (by - ay) / length
    nx, ny = ty, -tx  # inward normal of the left wall
    if target == "flat":
        cx, cy = ax + 5 * tx, ay + 5 * ty
        dx, dy = -nx, -ny
    else:
        cx, cy = ax, ay  # the wall's lower end point, hit from below-right
        dx, dy = -math.sqrt(0.5), math.sqrt(0.5)
    x0, y0 = cx - 1.5 * dx, cy - 1.5 * dy
    p = ig.Params(k_n=2e5, gamma_n=50.0, k_t=2e5 * 2 / 7, gamma_t=25.0, mu=0.5, g=0.0,
                  dt=Scene().dt_eff)  # fmt: skip
    cot = 1 / math.tan(math.radians(60))
    s = ig.make_system([x0], [y0], [speed * dx], [speed * dy], [0.5], [1.0], walls, p,
                       geo=(1.0, D / 2, cot, 40.0))  # fmt: skip
    ig.init(s)
    st = ig.step(s, int(3.0 / speed / p.dt))
    assert st == status
    if status == 0:  # bounced back to where it came from
        assert (s.x[0] - cx) * dx + (s.y[0] - cy) * dy < -0.5
        assert s.vx[0] * dx + s.vy[0] * dy < 0
    else:
        assert ig.status_text(st).startswith("an overlap")


def test_frictionless_splash_escapes_over_the_walls_unless_there_is_a_lid():
    # mu = 0: the pile's impact on the shutter splashes grains up the walls and over their tops
    state = realization_seeds(1, point_key(a=1), 2, 3)[0]
    sc = Scene(mu=0.0, t_settle=20.0, t_max=10.0, lid=False)
    r = run_realization(sc, state)
    assert r.outcome == outcomes.UNSTABLE and "outside the silo" in r.reason
    lidded = Scene(mu=0.0, t_settle=20.0, t_max=10.0)  # the default lid
    r = run_realization(lidded, state)
    check_record(r, lidded)
    assert r.outcome != outcomes.UNSTABLE
