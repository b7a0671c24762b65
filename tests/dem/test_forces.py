"""The Brownian forces of dem.forces against the ziggurat stream of clog.rng."""

import numpy as np

from clog._jit import jit
from clog.dem.forces import add_brownian_forces
from clog.rng import ZIG_R, ziggurat_normal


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
def _ours(s, alive, amp, n_calls):
    n = alive.size
    out = np.zeros((n_calls, 2, n))
    for c in range(n_calls):
        fx = np.zeros(n)
        fy = np.zeros(n)
        add_brownian_forces(fx, fy, alive, amp, s)
        out[c, 0] = fx
        out[c, 1] = fy
    return out


def test_brownian_forces_are_the_ziggurat_stream_bit_for_bit():
    # 40 calls x 2 x 1900 alive grains = 152,000 deviates: about 1,800 leave the inner box on
    # their first try (the wedge, or the tail beyond r), where the fast path hands over
    alive = np.ones(2000, dtype=np.uint8)
    alive[::20] = 0
    amp = 3.5
    s_ref = np.array([3, 5, 7, 11], dtype=np.uint64)
    s_ours = s_ref.copy()
    ref = _reference(s_ref, alive, amp, 40)
    ours = _ours(s_ours, alive, amp, 40)
    assert np.array_equal(ours, ref)
    assert np.array_equal(s_ours, s_ref)  # the same number of draws, retries included
    z = ref[:, :, alive == 1].ravel() / amp
    assert np.count_nonzero(np.abs(z) > ZIG_R) >= 10  # the tail was exercised
    assert np.all(ours[:, :, alive == 0] == 0.0)
