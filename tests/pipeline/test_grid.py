import math

import numpy as np
import pytest

from clog.pipeline.errors import ClogError
from clog.pipeline.grid import parse_range


def test_range_includes_stop():
    assert parse_range("D", "1:6:0.25").tolist() == list(np.arange(1, 6.01, 0.25))
    assert parse_range("mu", "0:1:0.05").size == 21


def test_lists_and_scalars():
    assert parse_range("D", "3,1.5,2").tolist() == [1.5, 2.0, 3.0]
    assert parse_range("D", 2.5).tolist() == [2.5]


@pytest.mark.parametrize(
    ("text", "msg"),
    [
        ("", "empty range"),
        ("3:1:0.5", "stop below start"),
        ("1:2:0", "step must be positive"),
        ("1:2", "start:stop:step"),
        ("a,b", "not a number"),
        ("nan", "not a finite number"),
        ("1:inf:1", "not a finite number"),
    ],
)
def test_bad_ranges_are_one_clear_line(text, msg):
    with pytest.raises(ClogError, match=msg) as err:
        parse_range("D", text)
    assert "\n" not in str(err.value)
    assert str(err.value).startswith("D:")


def test_a_negative_zero_is_zero():
    """-0 is 0 in every form (the study keys a point's D and mu as numbers, and the two texts
    would seed two streams for one point)."""
    for text in ("-0,0.5", "-0.0:0.5:0.5", "0,-0.0,0.5", -0.0, [-0.0, 0.5]):
        values = parse_range("mu", text)
        assert values[0] == 0.0 and math.copysign(1.0, values[0]) == 1.0, text


def test_a_screen_of_minus_zero_is_the_screen_of_zero(tmp_path):
    from cli_helpers import invoke
    from clog.pipeline.screen import ScreenSpec
    from clog.pipeline.store import Study

    res = invoke("screen", "--D", "2,3", "--mu=-0,0.5", "--runs", 3, "--study", tmp_path / "s")
    assert res.exit_code == 0, res.output
    with Study.open(tmp_path / "s") as st:
        pts = st.points("ca")
    assert sorted(pts["mu"].unique()) == [0.0, 0.5] and '"mu": 0.0,' in pts["params"].iloc[0]
    with pytest.raises(ClogError, match="-0.0"):  # the library's spec says so in one line
        ScreenSpec(D=(2.0,), mu=(-0.0, 0.5))
