"""clog.flow: the cut of an exit record into avalanches, against a loop over the exits."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clog.flow import decode_steps, encode_steps, segment


def naive_segment(t, end, gap):
    """One exit at a time: a new avalanche starts after a time between exits above gap."""
    avs = []  # [size, first, last]
    for k, x in enumerate(t):
        if k == 0 or x - t[k - 1] > gap:
            avs.append([0, x, x])
        avs[-1][0] += 1
        avs[-1][2] = x
    rows = []
    for i, (s, a, b) in enumerate(avs):
        if i + 1 < len(avs):
            rows.append((s, a, b, avs[i + 1][1] - b, False, True))
        elif end - b > gap:
            rows.append((s, a, b, end - b, True, True))
        else:
            rows.append((s, a, b, math.nan, False, False))
    return rows


@given(
    st.lists(st.integers(0, 200), max_size=60),
    st.integers(0, 50),
    st.floats(0.5, 30.0),
)
def test_segment_matches_a_loop_over_the_exits(exits, extra, gap):
    t = np.sort(np.array(exits, dtype=np.int64))
    end = (int(t[-1]) if t.size else 0) + extra
    a = segment(t, end, gap)
    got = list(zip(a.size, a.start, a.stop, a.arrest, a.censored, a.complete, strict=True))
    want = naive_segment(t.tolist(), end, gap)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert g[:3] == w[:3] and g[4:] == w[4:]
        assert (math.isnan(g[3]) and math.isnan(w[3])) or g[3] == w[3]
    assert a.size.sum() == t.size


def test_segment_of_a_known_record():
    a = segment([0, 1, 2, 10, 11, 30], 40, 3)
    assert a.size.tolist() == [3, 2, 1]
    assert a.arrest.tolist() == [8.0, 19.0, 10.0]
    assert a.censored.tolist() == [False, False, True]
    b = segment([0, 1, 2, 10, 11, 30], 31, 3)
    assert math.isnan(b.arrest[-1]) and not b.complete[-1] and not b.censored[-1]


@pytest.mark.parametrize(
    ("t", "end", "gap", "msg"),
    [
        ([3, 1], 5, 1, "sorted"),
        ([1, 9], 5, 1, "sorted"),
        ([1], 5, 0, "gap"),
        ([1], 5, math.nan, "gap"),
    ],
)
def test_segment_refuses_bad_input(t, end, gap, msg):
    with pytest.raises(ValueError, match=msg):
        segment(t, end, gap)


@given(st.lists(st.integers(0, 2**40), max_size=200))
def test_steps_encode_and_decode(steps):
    t = np.sort(np.array(steps, dtype=np.int64))
    if t.size > 1 and np.diff(t).max() >= 2**32 or (t.size and t[0] >= 2**32):
        with pytest.raises(ValueError):
            encode_steps(t)
        return
    assert np.array_equal(decode_steps(encode_steps(t)), t)
