import numpy as np
import pytest

from clog.ca import CAParams, find_arch, run_batch, run_realization
from clog.ca.lattice import EMPTY, GRAIN
from clog.outcomes import FLOWED, JAMMED, TIMEOUT
from clog.rng import point_key, realization_seeds

KEYS = {"outcome", "n_out", "n_steps", "t_jam_steps", "remaining", "arch_size", "cpu_s"}
DTYPES = {
    "outcome": np.int8,
    "n_out": np.int32,
    "n_steps": np.int64,
    "t_jam_steps": np.float64,
    "remaining": np.int32,
    "arch_size": np.int32,
    "cpu_s": np.float64,
}


@pytest.fixture(scope="module")
def batch():
    p = CAParams(D=3.0, mu=0.1)
    states = realization_seeds(1, point_key(D=3.0, mu=0.1), 0, 60)
    return p, states, run_batch(p, states, n_threads=1)


def test_batch_shapes_dtypes_and_records(batch):
    p, states, res = batch
    assert set(res) == KEYS
    for k, v in res.items():
        assert v.shape == (len(states),) and v.dtype == DTYPES[k]
    o = res["outcome"]
    assert set(np.unique(o)) == {JAMMED, FLOWED}
    assert np.all(res["n_out"] + res["remaining"] == p.n_grains)
    assert np.all(res["remaining"][o == FLOWED] == 0)
    assert np.all(res["arch_size"][o == FLOWED] == 0)
    jam = o == JAMMED
    assert np.all(res["remaining"][jam] > 0) and np.all(res["arch_size"][jam] >= 3)
    assert np.all(res["n_steps"][jam] >= p.jam_window)
    # the last exit lies a positive multiple of the jam window before the declared jam
    t_jam = res["t_jam_steps"]
    assert np.all(np.isnan(t_jam[~jam])) and np.all(t_jam[jam] >= 0)
    gap = res["n_steps"][jam] - t_jam[jam]
    assert np.all(gap >= p.jam_window) and np.all(gap % p.jam_window == 0)
    assert np.all(res["cpu_s"] > 0)


def test_batch_is_bit_identical_whatever_the_threads(batch):
    p, states, res = batch
    for n_threads in (2, 3):
        other = run_batch(p, states, n_threads=n_threads)
        for k in KEYS - {"cpu_s"}:
            assert np.array_equal(res[k], other[k], equal_nan=True), k
    half = run_batch(p, states[25:], n_threads=2)
    assert np.array_equal(half["n_steps"], res["n_steps"][25:])


def test_realization_matches_batch_and_records(batch):
    p, states, res = batch
    for i in range(12):
        r = run_realization(p, states[i], record=True)
        got = (r.outcome, r.n_out, r.n_steps, r.remaining, r.arch_size)
        want = tuple(
            int(res[k][i]) for k in ("outcome", "n_out", "n_steps", "remaining", "arch_size")
        )
        assert got == want
        g = r.geometry
        assert r.lattice.shape == (g.n_rows, g.n_cols)
        assert r.frames.shape[1:] == (g.n_rows, g.n_cols)
        assert r.frame_steps[0] == 0 and np.all(np.diff(r.frame_steps) > 0)
        counts = (r.frames == GRAIN).sum(axis=(1, 2))
        assert counts[0] == p.n_grains and np.all(np.diff(counts) <= 0)
        assert (r.lattice == GRAIN).sum() == r.remaining
        arch = find_arch(r.lattice, g)
        if r.outcome == JAMMED:
            assert np.array_equal(arch, r.arch) and len(arch) == r.arch_size
        else:
            assert arch is None and r.arch is None


def test_frames_are_subsampled_when_the_buffer_fills():
    p = CAParams(D=6.0, mu=0.0)
    r = run_realization(p, np.array([9, 8, 7, 6], np.uint64), record=True, max_frames=8)
    assert r.outcome == FLOWED and r.n_steps > 16
    assert 4 <= len(r.frames) <= 8
    steps = r.frame_steps
    assert steps[0] == 0 and np.all(np.diff(steps) == steps[1])


def test_timeout_when_the_run_is_cut_short():
    p = CAParams(D=6.0, mu=0.0, max_steps=5)
    res = run_batch(p, realization_seeds(2, point_key(x=1), 0, 10))
    assert np.all(res["outcome"] == TIMEOUT) and np.all(res["n_steps"] == 5)
    assert np.all(res["remaining"] > 0)


def test_input_validation():
    p = CAParams(D=3.0, mu=0.1)
    with pytest.raises(ValueError, match="^states must be a uint64 array"):
        run_batch(p, np.zeros((3, 4), dtype=np.int64))
    with pytest.raises(ValueError, match="^states must not contain"):
        run_batch(p, np.zeros((3, 4), dtype=np.uint64))
    with pytest.raises(ValueError, match="^n_threads must be"):
        run_batch(p, np.ones((3, 4), dtype=np.uint64), n_threads=0)
    with pytest.raises(ValueError, match="^params must be a CAParams"):
        run_batch({"D": 3.0}, np.ones((3, 4), dtype=np.uint64))
    with pytest.raises(ValueError, match="^state must be one"):
        run_realization(p, np.ones((2, 4), dtype=np.uint64))
    assert all(len(v) == 0 for v in run_batch(p, np.ones((0, 4), dtype=np.uint64)).values())


def test_plot_state_draws_walls_grains_and_arch(batch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from clog.ca import plot_state

    p, states, res = batch
    i = int(np.flatnonzero(res["outcome"] == JAMMED)[0])
    r = run_realization(p, states[i], record=True)
    ax = plot_state(r)
    faces = ax.collections[0].get_facecolors()
    assert len(faces) == r.remaining
    assert np.sum(np.all(np.isclose(faces[:, :3], matplotlib.colors.to_rgb("tab:red")), 1)) == (
        r.arch_size
    )
    fig, ax2 = plt.subplots()
    assert plot_state(r.frames[0], ax=ax2, geometry=r.geometry) is ax2
    plt.close("all")


def _v_angle(lat, g):
    """Angle [deg] of the pile's free surface: least-squares slope of the highest grain of each
    column against |x| (x = 0 on the funnel axis); a V-shaped surface has a positive angle."""
    rows, cols = np.nonzero(lat == GRAIN)
    x, y = g.xy(rows, cols)
    xs = np.unique(x)
    h = np.array([y[x == v].max() for v in xs])
    return float(np.degrees(np.arctan(np.polyfit(np.abs(xs), h, 1)[0]))) if len(xs) > 2 else 0.0


def test_jammed_pile_fills_the_void_above_the_arch_and_has_no_60_degree_step():
    # surface rolls relax the pile above a jammed arch: no hollow V with 60 degree sides and
    # grains lining the walls (a rathole); the grains rest on the arch and the surface is a
    # shallow V at the 30 degree stability angle at most
    angles = []
    for D, mu in [(3.0, 0.3), (4.0, 0.6), (5.0, 1.0)]:
        p = CAParams(D=D, mu=mu)
        states = realization_seeds(1, point_key(D=D, mu=mu), 0, 60)
        res = run_batch(p, states)
        for i in np.flatnonzero(res["outcome"] == JAMMED)[:20]:
            r = run_realization(p, states[i], record=True)
            lat, top = r.lattice, int(r.arch[:, 0].max())
            angles.append(_v_angle(lat, r.geometry))
            # at rest, no grain stands on the edge of a step steeper than 30 degrees
            rows, cols = np.nonzero(lat == GRAIN)
            for rr, k in zip(rows, cols, strict=True):
                if lat[rr - 1, k - 1] != EMPTY and lat[rr - 1, k + 1] != EMPTY:
                    assert not (lat[rr, k - 2] == EMPTY and lat[rr - 1, k - 3] == EMPTY)
                    assert not (lat[rr, k + 2] == EMPTY and lat[rr - 1, k + 3] == EMPTY)
            if r.remaining >= 40:  # enough grains to bury the arch: the rows above are full
                for a_r, a_k in r.arch:
                    assert GRAIN in (lat[a_r + 1, a_k - 1], lat[a_r + 1, a_k + 1])
                for row in range(top + 1, top + 4):
                    assert np.all(lat[row, r.geometry.row_sites(row)] == GRAIN)
    assert len(angles) >= 50
    assert max(angles) < 36.0 and np.median(angles) < 31.0  # walls: 60 degrees


@pytest.mark.parametrize("span", [{}, {"span_width": 0.3, "span_gain": 2.0, "mu_c": 0.2}])
def test_many_points_in_one_call_give_each_point_its_run_batch_results(span):
    import dataclasses

    from clog.ca.run import grid_kernel_args, kernel_args, run_points
    from clog.rng import seeds

    base = CAParams(D=1.0, mu=0.0, **span)
    Ds = np.repeat([0.5, 1.0, 2.25, 3.0, 5.5, 12.0], 3)
    mus = np.tile([0.0, 0.35, 1.0], 6)
    counts = np.array([2, 0, 3] * 6)
    ia, fa, thr = grid_kernel_args(base, Ds, mus)
    pairs = zip(Ds, mus, strict=True)
    points = [dataclasses.replace(base, D=float(d), mu=float(m)) for d, m in pairs]
    states = np.concatenate(
        [seeds("ca", p, 3, 0, int(c)) for p, c in zip(points, counts, strict=True) if c]
    )
    res = run_points(ia, fa, thr, counts, states)
    i = 0
    for k, (p, c) in enumerate(zip(points, counts, strict=True)):
        a = kernel_args(p)
        assert tuple(ia[k]) == (a[0], *a[2:7], *a[8:]) and fa[k] == a[1]
        assert np.array_equal(thr[k, : len(a[7])], a[7])  # the same thresholds, bit for bit
        ref = run_batch(p, states[i : i + c], n_threads=1)
        for key in ref:
            if key != "cpu_s":
                assert np.array_equal(ref[key], res[key][i : i + c], equal_nan=True), key
        i += c
    assert res["cpu_s"].sum() > 0 and len(res["cpu_s"]) == counts.sum()
    with pytest.raises(ValueError, match="counts"):
        run_points(ia, fa, thr, counts + 1, states)
