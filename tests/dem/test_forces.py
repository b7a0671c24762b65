"""The Brownian forces of dem.forces against the ziggurat stream of clog.rng, and the uniform
law's against its written-out reference (tests/naive.py)."""

import math

import numpy as np
from scipy import stats

from clog._jit import jit
from clog.dem.forces import add_brownian_forces, add_uniform_forces
from clog.rng import ZIG_R, ziggurat_normal
from naive import uniform_impulses


@jit
def _reference(s, alive, amp, n_calls):
    """amp xi per alive grain and component, x before y, from ziggurat_normal (array state)."""
    n = alive.size
    out = np.zeros((n_calls, 2, n))
    for c in range(n_calls):
        for i in range(n):
            if alive[i]:
                out[c, 0, i] = amp * ziggurat_normal(s)
                out[c, 1, i] = amp * ziggurat_normal(s)
    return out


@jit
def _collect(add, s, alive, amp, n_calls):
    """The forces ``add`` (a kernel of dem.forces) gives zeroed fx, fy in n_calls calls."""
    n = alive.size
    out = np.zeros((n_calls, 2, n))
    for c in range(n_calls):
        fx = np.zeros(n)
        fy = np.zeros(n)
        add(fx, fy, alive, amp, s)
        out[c, 0] = fx
        out[c, 1] = fy
    return out


def _matches_reference(add, reference, alive, amp, state, n_calls):
    """The kernel ``add`` and its reference give the same forces bit for bit from the same
    state, leave the stream in the same state (the same number of draws) and give the dead
    grains nothing. Returns the reference's forces (n_calls, 2, n)."""
    s_ref = np.array(state, dtype=np.uint64)
    s_ours = s_ref.copy()
    ref = reference(s_ref, alive, amp, n_calls)
    ours = _collect(add, s_ours, alive, amp, n_calls)
    assert np.array_equal(ours, ref)
    assert np.array_equal(s_ours, s_ref)
    assert np.all(ours[:, :, alive == 0] == 0.0)
    return ref


def test_brownian_forces_are_the_ziggurat_stream_bit_for_bit():
    # 40 calls x 2 x 1900 alive grains = 152,000 deviates: about 1,800 leave the inner box on
    # their first try (the wedge, or the tail beyond r), where the fast path hands over; the
    # stream's state after them counts the retries too
    alive = np.ones(2000, dtype=np.uint8)
    alive[::20] = 0
    amp = 3.5
    ref = _matches_reference(add_brownian_forces, _reference, alive, amp, [3, 5, 7, 11], 40)
    z = ref[:, :, alive == 1].ravel() / amp
    assert np.count_nonzero(np.abs(z) > ZIG_R) >= 10  # the tail was exercised


def test_uniform_forces_are_the_written_out_law_bit_for_bit():
    alive = np.ones(300, dtype=np.uint8)
    alive[::7] = 0  # one draw per alive grain and call
    _matches_reference(add_uniform_forces, uniform_impulses, alive, 2.5, [13, 17, 19, 23], 30)


def test_uniform_forces_have_mean_zero_variance_one_and_the_uniform_law():
    # 400,000 deviates: their mean, variance and kurtosis against a uniform law of variance 1,
    # each within 5 standard errors; and the law itself (Kolmogorov-Smirnov on [-sqrt 3, sqrt 3])
    alive = np.ones(2000, dtype=np.uint8)
    z = _collect(add_uniform_forces, np.array([29, 31, 37, 41], dtype=np.uint64), alive, 1.0, 100)
    z = z.ravel()
    n = z.size
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * math.sqrt(0.8 / n)  # var(z^2) = 9/5 - 1 for this law
    kurt = np.mean(z**4) / np.mean(z**2) ** 2
    assert abs(kurt - 1.8) < 0.02
    assert np.max(np.abs(z)) < math.sqrt(3.0)
    assert stats.kstest(z, stats.uniform(-math.sqrt(3), 2 * math.sqrt(3)).cdf).pvalue > 1e-3
    x, y = z.reshape(100, 2, 2000)[:, 0].ravel(), z.reshape(100, 2, 2000)[:, 1].ravel()
    assert abs(np.corrcoef(x, y)[0, 1]) < 5 / math.sqrt(x.size)  # the two halves of one draw
