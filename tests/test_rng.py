import numpy as np

from clog.rng import next_u64, normal, point_key, realization_seeds, uniform


def test_xoshiro256starstar_reference_vector():
    # First outputs of the authors' reference implementation for the state {1, 2, 3, 4}.
    s = np.array([1, 2, 3, 4], dtype=np.uint64)
    assert [int(next_u64(s)) for _ in range(4)] == [11520, 0, 1509978240, 1215971899390074240]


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
