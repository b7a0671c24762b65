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
