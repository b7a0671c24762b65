import numpy as np
from scipy import special, stats

from clog._jit import jit
from clog.rng import (
    ZIG_KI,
    ZIG_R,
    ZIG_V,
    ZIG_WI,
    next_u64,
    normal,
    point_key,
    point_seeds,
    realization_seeds,
    uniform,
    xoshiro_step,
    ziggurat_normal,
    ziggurat_normal4,
)


def test_xoshiro256starstar_reference_vector():
    # First outputs of the authors' reference implementation for the state {1, 2, 3, 4}.
    s = np.array([1, 2, 3, 4], dtype=np.uint64)
    assert [int(next_u64(s)) for _ in range(4)] == [11520, 0, 1509978240, 1215971899390074240]


def test_xoshiro_step_is_next_u64_on_scalars():
    s = np.array([1, 2, 3, 4], dtype=np.uint64)
    out = []
    for _ in range(1000):
        x, *words = xoshiro_step(*s)
        out.append(int(x))
        s = np.array(words, dtype=np.uint64)
    ref = np.array([1, 2, 3, 4], dtype=np.uint64)
    assert out[:4] == [11520, 0, 1509978240, 1215971899390074240]
    assert out == [int(next_u64(ref)) for _ in range(1000)]
    assert (s == ref).all()


def test_uniform_and_normal_moments():
    s = np.array([7, 11, 13, 17], dtype=np.uint64)
    u = np.array([uniform(s) for _ in range(20000)])
    z = np.array([normal(s) for _ in range(20000)])
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 5 * np.sqrt(1 / 12 / u.size)
    assert abs(z.mean()) < 5 / np.sqrt(z.size)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2 / z.size)


def test_realization_seeds_are_independent_of_the_slice():
    key = point_key(D=2.5, mu=0.3)
    whole = realization_seeds(1, key, 0, 10)
    part = realization_seeds(1, key, 4, 7)
    assert np.array_equal(whole[4:7], part)
    assert len({tuple(r) for r in whole}) == 10
    assert not np.array_equal(realization_seeds(2, key, 0, 3), whole[:3])


def test_point_key_depends_on_values_not_order():
    assert point_key(D=2.5, mu=0.3) == point_key(mu=0.3, D=2.5)
    assert point_key(D=2.5, mu=0.3) != point_key(D=2.5, mu=0.35)


def test_ziggurat_tables_close_the_ziggurat():
    # every layer has area v: the top one, [0, x_1] x [f(x_1), 1], closes at f = 1
    x1 = ZIG_WI[1] * 2.0**52
    assert abs(x1 * (1.0 - np.exp(-0.5 * x1 * x1)) / ZIG_V - 1.0) < 1e-8
    # base layer: r f(r) + the tail beyond r (sqrt(pi/2) erfc(r/sqrt 2)) is v as well
    tail = np.sqrt(np.pi / 2) * special.erfc(ZIG_R / np.sqrt(2.0))
    assert abs((ZIG_R * np.exp(-0.5 * ZIG_R**2) + tail) / ZIG_V - 1.0) < 1e-8
    assert np.all(np.diff(ZIG_WI[1:]) > 0) and ZIG_KI[1] == 0


@jit
def _ziggurat_draws(s, out):
    for i in range(out.size):
        out[i] = ziggurat_normal(s)


def test_ziggurat_is_standard_normal():
    s = np.array([7, 11, 13, 17], dtype=np.uint64)
    z = np.empty(400_000)
    _ziggurat_draws(s, z)
    assert stats.kstest(z, "norm").pvalue > 1e-3  # fixed seed: deterministic
    assert abs(z.mean()) < 5 / np.sqrt(z.size)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2 / z.size)
    # the tail beyond r = 3.654 (drawn by Marsaglia's method) has its normal weight
    n_tail = np.count_nonzero(np.abs(z) > ZIG_R)
    p_tail = special.erfc(ZIG_R / np.sqrt(2.0))
    assert abs(n_tail - z.size * p_tail) < 5 * np.sqrt(z.size * p_tail)
    # the scalar-state form draws the same stream
    s2 = np.array([7, 11, 13, 17], dtype=np.uint64)
    a, *st = ziggurat_normal4(*s2)
    assert a == z[0] and st[0] != s2[0]


def test_point_seeds_are_numpys_seed_sequence_words():
    rng = np.random.default_rng(5)
    cases = [
        (1, (0, 0, 0, 0), 0), (0, (1, 2, 3, 4), 199), (2**32 - 1, (5,), 1), (7, (1, 2), 3),
        (2**40 + 5, (9, 8, 7, 6), 2**32 - 1), (2**70 + 3, (1, 2, 3, 4), 12), (3, (4,), 2**33),
    ]  # fmt: skip
    for _ in range(200):
        nk = int(rng.choice([1, 2, 4, 6]))
        key = tuple(int(x) for x in rng.integers(0, 2**32, nk))
        cases.append((int(rng.integers(0, 2**62)), key, int(rng.integers(0, 2**20))))
    for seed, key, r in cases:
        ss = np.random.SeedSequence(entropy=(seed, *key), spawn_key=(r,))
        want = ss.generate_state(4, dtype=np.uint64)
        assert np.array_equal(point_seeds(seed, [key], [r])[0], want), (seed, key, r)
    keys = rng.integers(0, 2**32, (50, 4))
    rs = rng.integers(0, 500, 50)
    many = point_seeds(11, keys, rs)
    for i in (0, 17, 49):
        assert np.array_equal(many[i], realization_seeds(11, tuple(keys[i]), rs[i], rs[i] + 1)[0])


def test_grid_keys_are_the_seeding_keys_of_the_points():
    """A grid's keys (hashed once per D value, copied per point) are each point's own
    seeding_key, word for word: axes of awkward floats (many digits, tiny, huge, integers, 0.0
    beside -0.0) and parameters that sort before D."""
    from clog.ca import CAParams
    from clog.pipeline.models import params_dict
    from clog.rng import grid_seeding_keys, seeding_key

    D = np.array([1.0, 1.1, 2.0 / 3.0, 1e-7, 12345.678901234567, 3.0000000000000004])
    mu = np.array([0.0, -0.0, 0.1, 0.30000000000000004, 1e300, 5.0])
    iD, imu = np.divmod(np.arange(D.size * mu.size), mu.size)
    bases = (params_dict(CAParams(D=1.0, mu=0.0)), {"A": 1, "D": 0.0, "mu": 0.0, "z": "x"})
    for base in bases:
        got = grid_seeding_keys("ca", base, D[iD], mu[imu])
        assert got.dtype == np.int64 and got.shape == (iD.size, 4)
        one = [
            seeding_key("ca", base | {"D": float(D[i]), "mu": float(mu[j])})
            for i, j in zip(iD, imu, strict=True)
        ]
        assert np.array_equal(got, np.array(one, dtype=np.int64))
        assert not np.array_equal(got[imu == 0], got[imu == 1])  # -0.0 has keys of its own
    assert grid_seeding_keys("ca", bases[0], [], []).shape == (0, 4)


def test_a_late_field_enters_the_key_only_away_from_its_default():
    """Scene.noise_law came after the streams were fixed: at its default ("gaussian") every
    point keeps the key (and streams) it had without the field, in both key paths; another law
    is another point."""
    import dataclasses

    from clog.dem import Scene
    from clog.rng import LATE_FIELDS, grid_seeding_keys, point_key, seeding_key

    assert LATE_FIELDS == {"noise_law": "gaussian"}
    sc = Scene(sigma=0.05)
    before = {f.name: getattr(sc, f.name) for f in dataclasses.fields(sc)}
    del before["noise_law"]  # the fields as they were
    assert seeding_key("dem", sc) == point_key(model="dem", **before)
    assert seeding_key("dem", dataclasses.asdict(sc)) == seeding_key("dem", before)
    uni = Scene(sigma=0.05, noise_law="uniform")
    assert seeding_key("dem", uni) != seeding_key("dem", sc)
    assert seeding_key("dem", uni) == point_key(model="dem", **dataclasses.asdict(uni))
    for base in (dataclasses.asdict(sc), dataclasses.asdict(uni)):
        grid = grid_seeding_keys("dem", base, [3.0, 4.5], [0.5, 0.25])
        one = [seeding_key("dem", base | {"D": D, "mu": mu}) for D, mu in ((3.0, 0.5), (4.5, 0.25))]
        assert np.array_equal(grid, np.array(one, dtype=np.int64))
