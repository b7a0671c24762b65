"""The DEM's numerical checks (dem.validation): the dt and k_n ladders, the energy balance of a
damping-free run, and the engine at N = 5000 (the order check: tests/dem/test_order.py)."""

import math
import warnings

import numpy as np
import pytest

from clog.dem import Scene
from clog.dem import integrate as ig
from clog.dem import validation as va
from clog.dem.run import BATCH_KEYS, Y_EXIT, build_system
from clog.dem.walls import funnel_walls
from clog.outcomes import JAMMED
from clog.rng import point_key, realization_seeds

SEEDS = realization_seeds(77, point_key(test="convergence"), 0, 8)


# -- the rungs ---------------------------------------------------------------------------------
def test_default_rungs_span_both_ladders_and_share_the_reference():
    rungs = va.convergence_rungs(3.0, 0.5)
    dt = [r for r in rungs if r.ladder == "dt"]
    kn = [r for r in rungs if r.ladder == "k_n"]
    base = Scene(D=3.0, mu=0.5)
    assert [r.dt_fraction for r in dt] == [10, 20, 50, 100, 200]
    for r in dt:
        assert r.scene.k_n == 2e5 and r.scene.dt_eff == pytest.approx(base.t_c / r.dt_fraction)
    assert [r.k_n for r in kn] == [2e4, 2e5, 2e6]
    for r in kn:  # the restitution is held, the time step follows t_c(k_n)
        assert r.scene.e_eff == pytest.approx(base.e_eff, rel=1e-9)
        assert r.scene.dt_eff == pytest.approx(r.scene.t_c / 50)
    assert kn[1].scene == dt[2].scene  # one shared reference rung
    assert len({r.scene for r in rungs}) == 7
    assert kn[0].scene.t_c == pytest.approx(base.t_c * math.sqrt(10), rel=1e-9)


def test_an_unstable_time_step_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"dt_fractions: t_c/1\.5 .*stability limit"):
        va.convergence_rungs(3.0, 0.5, dt_fractions=(1.5, 50))
    with pytest.raises(ValueError, match="dt is set by the convergence ladder"):
        va.convergence_rungs(3.0, 0.5, dt=1e-4)
    with pytest.raises(ValueError, match="not a DEM scene field"):
        va.convergence_rungs(3.0, 0.5, grains=10)
    with pytest.raises(ValueError, match="k_ns"):
        va.convergence_rungs(3.0, 0.5, k_ns=(-1.0,))


def test_a_realization_record_is_the_result_schema_in_plain_numbers():
    sc = Scene(D=0.8, n_grains=20, t_settle=5.0, t_max=10.0)  # D < d: it jams with none out
    rec = va.realization_record(sc, SEEDS[3])
    assert tuple(rec) == tuple(BATCH_KEYS)
    assert rec["outcome"] == JAMMED and rec["n_out"] == 0 and rec["remaining"] == 20
    assert rec["t_jam_tau"] == rec["t_jam_steps"] == 0.0 and rec["arch_size"] >= 1
    assert 0 < rec["max_overlap_d"] < 0.1 and rec["cpu_s"] > 0


def test_energy_error_of_the_damping_free_run_falls_with_dt():
    sc = Scene(n_grains=30)
    errs = []
    for f in (20, 40, 80):
        e = va.energy_check(Scene(n_grains=30, dt=sc.t_c / f), SEEDS[0], t_run=5.5, samples=100)
        assert e["energy_status"] == 0 and e["energy_t"] == pytest.approx(5.5, abs=1e-3)
        errs.append(e["energy_error"])
    assert 0 < errs[2] < errs[1] < errs[0] < 1e-2
    assert errs[0] / errs[2] > 4  # faster than first order (measured ~6x over 4x in dt)


def test_system_energy_is_what_the_formula_says():
    s = build_system(Scene(n_grains=3, t_settle=0.0), SEEDS[1])
    ke = 0.5 * np.sum(s.mass * (s.vx**2 + s.vy**2)) + np.sum(0.25 * s.mass * s.rad**2 * s.w**2)
    assert va.system_energy(s) == pytest.approx(ke + np.sum(s.mass * s.y), rel=1e-12)
    s.gr[1, 1] = s.y[0] + 0.9  # grain 1 right above grain 0: overlap 0.1 ...
    s.gr[0, 1] = s.x[0]
    ig.init(s)
    ke = 0.5 * np.sum(s.mass * (s.vx**2 + s.vy**2)) + np.sum(0.25 * s.mass * s.rad**2 * s.w**2)
    spring = 0.5 * 2e5 * 0.1**2  # ... stores k_n delta^2 / 2
    assert va.system_energy(s) == pytest.approx(ke + np.sum(s.mass * s.y) + spring, rel=1e-9)


def test_a_time_step_beyond_the_stability_limit_is_refused_not_run():
    with pytest.raises(ValueError, match="stability limit"):
        Scene(k_n=1e7, dt=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(RuntimeWarning, match="t_c/10"):
            Scene(k_n=1e7, dt=1.0e-4)


# -- 5000 grains in one silo ---------------------------------------------------------------------
def _reference_forces(s, idx, walls):
    """All-grains, all-walls normal spring-dashpot forces (mu = 0) on the grains ``idx``."""
    k_n, g_n = s.par[0], s.par[1]
    pos = np.stack([s.x, s.y], 1)
    vp = np.stack([s.vxp, s.vyp], 1)
    live = s.alive.astype(bool)
    out = np.zeros((idx.size, 2))
    for a, i in enumerate(idx):
        d = pos[i] - pos
        r = np.hypot(d[:, 0], d[:, 1])
        rs = s.rad[i] + s.rad
        hit = live & (r < rs)
        hit[i] = False
        nrm = d[hit] / r[hit, None]
        meff = s.mass[i] * s.mass[hit] / (s.mass[i] + s.mass[hit])
        vn = np.sum((vp[i] - vp[hit]) * nrm, axis=1)
        fn = k_n * (rs[hit] - r[hit]) - meff * g_n * vn
        out[a] = np.sum(fn[:, None] * nrm, axis=0)
        for ax, ay, bx, by in walls:
            e = np.array([bx - ax, by - ay])
            t = np.clip((pos[i] - (ax, ay)) @ e / (e @ e), 0, 1)
            dd = pos[i] - (np.array([ax, ay]) + t * e)
            rr = np.hypot(*dd)
            if rr < s.rad[i]:
                n = dd / rr
                out[a] += (k_n * (s.rad[i] - rr) - s.mass[i] * g_n * (vp[i] @ n)) * n
    return out


def test_five_thousand_grains_step_without_overflow_and_forces_match_all_pairs():
    sc = Scene(n_grains=5000, wall_height=105.0, mu=0.0)
    s = build_system(sc, SEEDS[2])
    assert s.x.size == 5000 and s.y.max() < sc.wall_height
    c = 0.97 / 1.1  # squeeze the lattice to spacing 0.97 d: ~2 pressed contacts per grain
    s.gr[0] = s.x * c
    s.gr[1] = 12.1 + (s.y - 12.1) * c
    walls = funnel_walls(sc.D, sc.wall_angle_deg, sc.wall_height, shutter=True)
    row = np.flatnonzero(s.y < 12.6)  # the bottom row (jittered by up to 0.04 d)
    low = row[np.argsort(s.x[row])]
    for i, side in ((low[0], -1), (low[-1], 1)):  # push the bottom row's ends onto the walls
        s.gr[0, i] = side * (sc.D / 2 + s.y[i] / math.tan(math.radians(60)) - 0.46 / math.sin(
            math.radians(60)))  # fmt: skip
    assert ig.init(s) == 0
    assert s.counts[ig.K_PAIRS] > 5000 and s.counts[ig.K_WALL] >= 2
    rng = np.random.default_rng(0)
    idx = np.unique(np.concatenate([rng.choice(5000, 300, replace=False), low[[0, -1]]]))
    for n_steps in (0, 200):  # at the start (walls pressed) and after 200 steps
        assert ig.step(s, n_steps) == 0 and s.steps == n_steps
        ref = _reference_forces(s, idx, walls)
        got = np.stack([s.fx[idx], s.fy[idx]], 1)
        assert np.abs(ref).max() > 1000  # real contact forces, not zeros
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-6)
    assert int(s.alive.sum()) == 5000
    assert np.all(s.y[s.alive.astype(bool)] > Y_EXIT)
