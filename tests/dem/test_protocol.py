"""The protocol end to end: outcomes, extreme scenes, determinism, specialisation, snapshots,
observers (they never change a realization) and chunked stepping (bit-identical)."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from clog import outcomes
from clog.dem import FrameRecorder, Scene, run_batch, run_protocol, run_realization
from clog.dem import integrate as ig
from clog.dem import protocol as pr
from clog.dem.run import BATCH_KEYS, build_system, lattice_sites
from clog.dem.walls import funnel_walls
from clog.outcomes import RESULT_COLUMNS
from clog.rng import point_key, realization_seeds

SEEDS = realization_seeds(2024, point_key(test="dem-protocol"), 0, 8)
CLASSIFIED = {outcomes.JAMMED, outcomes.FLOWED, outcomes.TIMEOUT, outcomes.UNSTABLE}
SMALL = dict(n_grains=60, t_settle=6.0, t_max=20.0, t_remaining=10.0)


def check_record(r, scene):
    assert r.outcome in CLASSIFIED
    assert 0 <= r.n_out <= scene.n_grains
    assert (r.reason != "") == (r.outcome == outcomes.UNSTABLE)
    assert (r.arch.size > 0) == (r.outcome == outcomes.JAMMED) and r.arch_size == r.arch.size
    assert math.isnan(r.t_jam_tau) != (r.outcome == outcomes.JAMMED)
    assert math.isnan(r.t_jam_steps) != (r.outcome == outcomes.JAMMED)
    if r.outcome == outcomes.JAMMED:  # the last exit, in steps and in tau, before the end
        assert r.t_jam_steps == int(r.t_jam_steps) and r.t_jam_tau == r.t_jam_steps * scene.dt_eff
        assert 0 <= r.t_jam_steps < r.n_steps
    assert r.n_steps > 0 and r.cpu_s > 0
    assert np.isfinite(r.flow_rate_per_tau) and r.max_overlap_d > 0
    # the blow-up check stops a run at 10 % of the contact's diameters (0.12 d at most here)
    assert r.outcome == outcomes.UNSTABLE or r.max_overlap_d <= 0.12


def test_small_silo_is_classified_and_a_pure_function_of_the_seed():
    sc = Scene(**SMALL)
    state = SEEDS[0].copy()
    a = run_realization(sc, state)
    b = run_realization(sc, state)
    assert np.array_equal(state, SEEDS[0])  # the caller's state is not consumed
    check_record(a, sc)
    assert a.outcome != outcomes.UNSTABLE
    for f in ("outcome", "n_out", "remaining", "flow_rate_per_tau", "n_steps"):
        assert getattr(a, f) == getattr(b, f)
    assert np.array_equal(a.arch, b.arch)
    c = run_realization(sc, SEEDS[1])
    assert (c.n_out, c.n_steps, c.flow_rate_per_tau) != (a.n_out, a.n_steps, a.flow_rate_per_tau)


def test_orifice_below_one_diameter_lets_nothing_out_and_jams():
    sc = Scene(D=0.8, n_grains=30, t_settle=5.0, t_max=20.0)
    r = run_realization(sc, SEEDS[2], snapshot=True)
    check_record(r, sc)
    assert r.outcome == outcomes.JAMMED
    assert r.n_out == 0 and r.remaining == 30 and r.flow_rate_per_tau == 0.0
    assert r.t_jam_tau == 0.0 and r.t_jam_steps == 0.0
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
    assert r.n_out == 100 and r.remaining == 0 and r.flow_rate_per_tau > 5.0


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
def test_extreme_full_protocols():
    from concurrent.futures import ThreadPoolExecutor

    scenes = [Scene(k_n=1e7), Scene(n_grains=2000, wall_height=80.0)]
    with ThreadPoolExecutor(2) as ex:  # one realization a thread: the kernels release the GIL
        records = list(ex.map(lambda sc: run_realization(sc, SEEDS[6]), scenes))
    for r, sc in zip(records, scenes, strict=True):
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


@pytest.mark.parametrize("law", ["gaussian", "uniform"])
def test_noise_impulse_has_variance_sigma_squared_dt(law):
    sigma = 2.0
    p = ig.Params(k_n=2e5, gamma_n=0.0, k_t=0.0, gamma_t=0.0, mu=0.0, g=0.0, dt=1e-3, sigma=sigma,
                  noise_law=law)  # fmt: skip
    n = 4000
    s = ig.make_system(np.arange(n) * 2.0, np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.5),
                       np.ones(n), np.zeros((0, 4)), p, rng_state=SEEDS[7].copy())  # fmt: skip
    ig.init(s)
    ig.step(s, 100)  # free grains: v(t) = sum of impulses, variance sigma^2 t per component
    var = np.var(np.concatenate([s.vx, s.vy]))
    expected = sigma**2 * 100 * p.dt
    assert abs(var / expected - 1) < 5 * math.sqrt(2 / (2 * n))


def test_noise_impulse_of_one_step_is_normal():
    # one velocity Verlet step: v = (dt/2) (F(0) + F(dt)) / m, two independent Brownian forces
    # of variance sigma^2 / dt each, so v ~ N(0, sigma^2 dt / 2) per component (the ziggurat)
    sigma, dt, n = 2.0, 1e-3, 20000
    p = ig.Params(k_n=2e5, gamma_n=0.0, k_t=0.0, gamma_t=0.0, mu=0.0, g=0.0, dt=dt, sigma=sigma)
    s = ig.make_system(np.arange(n) * 2.0, np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.5),
                       np.ones(n), np.zeros((0, 4)), p, rng_state=SEEDS[5].copy())  # fmt: skip
    ig.init(s)
    ig.step(s, 1)
    v = np.concatenate([s.vx, s.vy]) / math.sqrt(0.5 * sigma**2 * dt)
    assert stats.kstest(v, "norm").pvalue > 1e-3  # fixed seed: deterministic
    assert abs(v.var() - 1.0) < 5 * math.sqrt(2 / v.size)
    assert abs(np.corrcoef(s.vx, s.vy)[0, 1]) < 5 / math.sqrt(n)


def test_noise_impulse_of_one_step_is_the_sum_of_two_uniform_impulses():
    # the uniform law: v = (dt/2) (F(0) + F(dt)) / m is the sum of two independent uniform
    # forces, so v / sqrt(sigma^2 dt / 2) has the triangular law on [-sqrt 6, sqrt 6]
    sigma, dt, n = 2.0, 1e-3, 20000
    p = ig.Params(k_n=2e5, gamma_n=0.0, k_t=0.0, gamma_t=0.0, mu=0.0, g=0.0, dt=dt, sigma=sigma,
                  noise_law="uniform")  # fmt: skip
    s = ig.make_system(np.arange(n) * 2.0, np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.5),
                       np.ones(n), np.zeros((0, 4)), p, rng_state=SEEDS[5].copy())  # fmt: skip
    ig.init(s)
    ig.step(s, 1)
    v = np.concatenate([s.vx, s.vy]) / math.sqrt(0.5 * sigma**2 * dt)
    r6 = math.sqrt(6.0)
    with pytest.raises(ValueError, match="noise_law must be one of gaussian, uniform, got 'x'"):
        ig.make_system([0.0], [0.0], [0.0], [0.0], [0.5], [1.0], np.zeros((0, 4)),
                       dataclasses.replace(p, noise_law="x"))  # fmt: skip
    assert stats.kstest(v, stats.triang(0.5, loc=-r6, scale=2 * r6).cdf).pvalue > 1e-3
    assert stats.kstest(v, "norm").pvalue < 1e-6  # not the Gaussian law's step
    assert abs(v.var() - 1.0) < 5 * math.sqrt(1.4 / v.size)  # var(v^2) = 2.4 - 1
    assert np.max(np.abs(v)) < r6


def _floor_oscillators(law, n=1000, sigma=1e-3, burn=1000, every=200, samples=60):
    """Mean v_y^2 over time and grains of n grains resting apart on a floor under gravity and
    the Brownian force, over sigma^2 / (2 gamma_n): each is a damped linear oscillator
    (m = m_eff = 1, overlap g / k_n = 5e-6 d against an rms motion of 2e-7 d: it never leaves)."""
    gamma_n = 50.0
    p = ig.Params(k_n=2e5, gamma_n=gamma_n, k_t=0.0, gamma_t=0.0, mu=0.0, g=1.0, dt=1e-4,
                  sigma=sigma, noise_law=law)  # fmt: skip
    x = 2.0 * np.arange(n) - n
    floor = np.array([[-n - 10.0, 0.0, n + 10.0, 0.0]])
    s = ig.make_system(x, np.full(n, 0.5 - 1.0 / 2e5), np.zeros(n), np.zeros(n), np.full(n, 0.5),
                       np.ones(n), floor, p, rng_state=SEEDS[3].copy())  # fmt: skip
    ig.init(s)
    ig.step(s, burn)
    v2 = np.zeros(n)
    for _ in range(samples):
        ig.step(s, every)
        v2 += s.vy**2
    assert s.ctl[ig.C_STATUS] == 0
    return float(v2.mean() / samples / (sigma**2 / (2.0 * gamma_n)))


def test_both_noise_laws_give_a_linear_contact_the_same_stationary_velocity_variance():
    # A linear system's second moments depend only on the impulses' covariance, which both laws
    # share; the Ornstein-Uhlenbeck value sigma^2 / (2 gamma) holds to the step's O(dt) error.
    # The estimate is tight (energy balance): its spread over seeds is about 0.5 %.
    g = _floor_oscillators("gaussian")
    u = _floor_oscillators("uniform")
    assert abs(g - 1.0) < 0.04 and abs(u - 1.0) < 0.04
    assert abs(g - u) < 0.04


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
        kinds = [str(t).split("(")[0] for t in sig[-len(s1.flags) :]]
        assert kinds == ["Literal[bool]"] * 2 + ["Literal[int]"] + ["Literal[bool]"] * 2
    flags = {tuple(t.literal_value for t in sig[-len(s1.flags) :]) for sig in ig._advance.overloads}
    assert len(flags) == len(ig._advance.overloads)  # one compiled kernel per flag set


def test_batch_is_independent_of_the_thread_count():
    sc = Scene(n_grains=40, t_settle=3.0, t_max=10.0, t_remaining=5.0)
    one = run_batch(sc, SEEDS[:4], n_threads=1)
    two = run_batch(sc, SEEDS[:4], n_threads=2)
    for k in one:
        if k != "cpu_s":
            assert np.array_equal(one[k], two[k], equal_nan=True), k
    assert tuple(one) == (*RESULT_COLUMNS, "max_overlap_d")  # the one result schema
    assert all(one[k].dtype == t for k, t in BATCH_KEYS.items())
    assert one["outcome"].dtype == np.int8 and one["n_steps"].dtype == np.int64
    jam = one["outcome"] == outcomes.JAMMED
    assert np.array_equal(np.isnan(one["t_jam_steps"]), ~jam)
    assert np.array_equal(one["t_jam_tau"][jam], one["t_jam_steps"][jam] * sc.dt_eff)
    r = run_realization(sc, SEEDS[2])
    assert (r.outcome, r.n_out, r.remaining) == (one["outcome"][2], one["n_out"][2],
                                                 one["remaining"][2])  # fmt: skip


def test_settled_pile_stays_at_rest():
    # A pile comes to rest (every speed below 1e-7 d/tau), and then static friction holds it:
    # no creep over 3 tau. How long it takes varies with the pile: a slow stick-slip creep
    # outlasts 30 tau in about one pile of five, so it settles 5 tau at a time, up to 150.
    s = build_system(Scene(n_grains=60), SEEDS[0])
    steps = int(5.0 / Scene().dt_eff)
    assert ig.step(s, 6 * steps) == 0
    for _ in range(24):
        if np.max(np.hypot(s.vx, s.vy)) < 1e-7:
            break
        assert ig.step(s, steps) == 0
    assert np.max(np.hypot(s.vx, s.vy)) < 1e-7  # at rest within 150 tau
    x0, y0 = s.x.copy(), s.y.copy()
    assert ig.step(s, int(3.0 / Scene().dt_eff)) == 0
    assert np.max(np.hypot(s.x - x0, s.y - y0)) < 1e-6  # no creep over 3 tau
    assert np.max(np.hypot(s.vx, s.vy)) < 1e-7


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


# -- observers and chunked stepping ----------------------------------------------------------------
STATE_ARRAYS = ("gr", "alive", "ctl", "counts", "obs", "rng", "start", "nbj", "nbi", "psx",
                "wl_i", "wl_w", "wsx", "walls")  # fmt: skip


def test_stepping_in_chunks_is_bit_identical_to_one_call():
    # velocity Verlet keeps its whole state between two steps in the system's arrays (positions,
    # full-step velocities, F(t), lists, shear histories, the noise stream, the rebuild flag)
    sc = Scene(**SMALL, sigma=0.5)  # friction and noise: shear histories and the random stream
    one = build_system(sc, SEEDS[0])
    chunked = build_system(sc, SEEDS[0])
    ig.step(one, 6000)
    for n in (1, 2, 997, 1, 3000, 1999):
        ig.step(chunked, n)
    assert one.steps == chunked.steps == 6000 and one.ctl[ig.C_REBUILDS] > 5
    assert np.any(one.psx != 0.0)  # tangential springs were loaded
    for name in STATE_ARRAYS:
        assert np.array_equal(getattr(one, name), getattr(chunked, name)), name


class EventLog:
    """Observer recording (kind, phase, step) of every event, FRAMEs every ``every`` steps."""

    def __init__(self, every):
        self.every = every
        self.events = []
        self.end = None

    def __call__(self, ev):
        self.events.append((ev.kind, ev.phase, ev.step))
        assert ev.time == ev.step * ev.scene.dt_eff
        if ev.kind == pr.WINDOW:
            assert ev.jammed == (ev.arch.size > 0)
        if ev.kind == pr.END:
            self.end = ev.result


JAM_SCENE = dict(D=2.0, n_grains=60, t_settle=4.0, t_max=12.0, jam_window=2.0, t_remaining=3.0)


def test_observers_see_the_protocol_and_do_not_change_it():
    sc = Scene(**JAM_SCENE)
    plain = run_realization(sc, SEEDS[4], snapshot=True)
    assert plain.outcome == outcomes.JAMMED  # the run passes the jam checks' windows
    log, rec = EventLog(7), FrameRecorder(1001)  # frame steps split the loop off the windows
    seen = run_realization(sc, SEEDS[4], snapshot=True, observers=[log, rec])
    for f in ("outcome", "reason", "n_out", "remaining", "arch_size", "n_steps", "t_jam_tau",
              "t_jam_steps", "flow_rate_per_tau", "max_overlap_d"):  # fmt: skip
        assert getattr(seen, f) == getattr(plain, f), f
    assert np.array_equal(seen.arch, plain.arch)
    for k in ("pos", "vel", "alive", "contacts", "fn", "ft", "walls"):
        assert np.array_equal(seen.snapshot[k], plain.snapshot[k]), k
    assert log.end is not None and log.end.n_steps == plain.n_steps
    # the events, in order: placement, frames, settled and opened at the same step, windows
    n_set = pr.steps_of(sc.t_settle, sc.dt_eff)
    n_win = pr.steps_of(sc.jam_window, sc.dt_eff)
    kinds = [k for k, _, _ in log.events if k != pr.FRAME]
    n_windows = (plain.n_steps - n_set) // n_win
    assert kinds == [pr.PLACED, pr.SETTLED, pr.OPENED, *[pr.WINDOW] * n_windows, pr.END]
    at = {k: st for k, _, st in log.events if k != pr.WINDOW}
    assert at[pr.PLACED] == 0 and at[pr.SETTLED] == at[pr.OPENED] == n_set
    windows = [st for k, _, st in log.events if k == pr.WINDOW]
    assert windows == [n_set + n_win * (k + 1) for k in range(n_windows)]
    frames = [(ph, st) for k, ph, st in log.events if k == pr.FRAME]
    assert [st for _, st in frames] == list(range(7, plain.n_steps + 1, 7))
    assert all((ph == pr.SETTLE) == (st <= n_set) for ph, st in frames)
    # the recorder: placement, every 1001 steps, the end of settling and the end, once each
    steps = [f["step"] for f in rec.frames]
    assert steps == sorted({0, *range(1001, plain.n_steps + 1, 1001), n_set, plain.n_steps})
    assert rec.t_open == n_set * sc.dt_eff
    assert np.array_equal(rec.frames[-1]["pos"], plain.snapshot["pos"])


def test_an_unstable_run_tells_its_observers_the_end():
    log = EventLog(0)
    r = run_protocol(Scene(**{**SMALL, "t_max": 10.0, "k_n": 1e3}), SEEDS[5], [log])
    assert r.outcome == outcomes.UNSTABLE and "settling" in r.reason  # the soft drop overlaps
    assert [k for k, _, _ in log.events] == [pr.PLACED, pr.END] and log.end == r
    assert math.isnan(r.t_jam_tau) and math.isnan(r.t_jam_steps)


def test_bad_observers_are_refused():
    with pytest.raises(ValueError, match="every"):
        FrameRecorder(0)
    with pytest.raises(ValueError, match="callable"):
        run_protocol(Scene(**SMALL), SEEDS[0], [42])


def test_settling_ends_at_rest_only_when_asked():
    sc = Scene(**{**SMALL, "t_settle": 16.0})  # this pile passes 1e-3 at 11.5-12.5 tau
    rec_off, rec_on = pr.FrameRecorder(10**9), pr.FrameRecorder(10**9)
    off = run_protocol(sc, SEEDS[3], [rec_off])
    again = run_protocol(sc, SEEDS[3], settle_ke=None)
    assert off.n_steps == again.n_steps and np.array_equal(off.arch, again.arch)
    on = run_protocol(sc, SEEDS[3], [rec_on], settle_ke=1e-3)
    check_record(on, sc)
    settled_off = [f for f in rec_off.frames if f["phase"] == "settle"][-1]
    settled_on = [f for f in rec_on.frames if f["phase"] == "settle"][-1]
    assert settled_off["step"] == pr.steps_of(sc.t_settle, sc.dt_eff)
    n_check = pr.steps_of(pr.KE_CHECK_TAU, sc.dt_eff)
    assert settled_on["step"] < settled_off["step"] and settled_on["step"] % n_check == 0
    s = build_system(sc, SEEDS[3])
    ig.step(s, settled_on["step"])
    assert pr.kinetic_energy(s) < 1e-3
    for bad in (0.0, -1.0, math.nan, True, "1e-3"):
        with pytest.raises(ValueError, match="settle_ke"):
            run_protocol(sc, SEEDS[3], settle_ke=bad)
