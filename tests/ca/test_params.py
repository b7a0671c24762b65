import math

import pytest

from clog.ca import CAParams, hold_probability


def test_defaults_and_hold_law():
    p = CAParams(D=3.0, mu=0.5)
    assert (p.n_grains, p.jam_window) == (200, 10)
    assert p.p_hold == pytest.approx(0.06 + 0.51 * 0.5 / 1.03)
    assert CAParams(D=3.0, mu=0.0).p_hold == pytest.approx(p.p_geo)
    assert hold_probability(1e9, 0.06, 0.57, 0.53) == pytest.approx(0.57)
    mus = [0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0]
    ps = [CAParams(D=3.0, mu=m).p_hold for m in mus]
    assert all(b > a for a, b in zip(ps, ps[1:], strict=False))
    assert hold_probability(0.65, 0.0, 1.0, 0.65) == pytest.approx(0.5)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"D": -1.0}, "D"),
        ({"D": 0.0}, "D"),
        ({"D": math.nan}, "D"),
        ({"D": math.inf}, "D"),
        ({"mu": -0.1}, "mu"),
        ({"mu": math.nan}, "mu"),
        ({"n_grains": 0}, "n_grains"),
        ({"n_grains": 2.5}, "n_grains"),
        ({"fill_fraction": 0.3}, "fill_fraction"),
        ({"p_geo": 1.5}, "p_geo"),
        ({"p_rough": 0.01}, "p_rough"),
        ({"mu_c": 0.0}, "mu_c"),
        ({"jam_window": 1}, "jam_window"),
        ({"max_steps": 0}, "max_steps"),
        ({"settle_steps": True}, "settle_steps"),
        ({"n_grains": 5000}, "n_grains"),
    ],
)
def test_validation_names_the_field(kw, field):
    args = {"D": 3.0, "mu": 0.5, **kw}
    with pytest.raises(ValueError, match=rf"^{field} must") as e:
        CAParams(**args)
    assert "\n" not in str(e.value)


def test_frozen():
    p = CAParams(D=3.0, mu=0.5)
    with pytest.raises(AttributeError):
        p.D = 4.0
