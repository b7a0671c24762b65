import math

import pytest

from clog.ca import CAParams, hold_probability
from clog.ca.params import friction_share, row_hold_probabilities, row_hold_table, span_factor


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
        ({"mu_shape": 0.0}, "mu_shape"),
        ({"span_width": -0.1}, "span_width"),
        ({"span_width": math.nan}, "span_width"),
        ({"span_max0": 0.0}, "span_max0"),
        ({"span_gain": -1.0}, "span_gain"),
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


def test_friction_law_shape():
    assert friction_share(0.0, 0.3, 2.0) == 0.0
    assert friction_share(0.3, 0.3, 5.0) == pytest.approx(0.5)  # median mu_c whatever h
    assert friction_share(0.6, 0.3, 2.0) == pytest.approx(4 / 5)
    assert friction_share(0.6, 0.3) == pytest.approx(0.6 / 0.9)  # h = 1: clog 0.1's law
    p = CAParams(D=3.0, mu=0.6, mu_shape=2.0, mu_c=0.3)
    assert p.p_hold == pytest.approx(0.06 + 0.51 * 0.8)


def test_span_factor_and_row_probabilities():
    raw = CAParams(D=3.3, mu=0.5)
    assert row_hold_probabilities(raw, 6) == [raw.p_hold] * 6  # span limit off: clog 0.1
    kw = {"span_width": 0.2, "span_max0": 2.0, "span_gain": 1.5, "mu_c": 0.5}
    p = CAParams(D=3.3, mu=0.5, **kw)
    f = 0.5  # F(mu_c) = 1/2
    s_max, w = 2.0 + 1.5 * f, 0.2 * f
    rows = row_hold_probabilities(p, 5)
    for r in range(1, 5):
        S = 3.3 + (r - 1)
        assert rows[r] == pytest.approx(p.p_hold / (1 + math.exp((S - s_max) / w)))
    assert span_factor(s_max, p) == pytest.approx(0.5)
    # frictionless: a sharp geometric limit at span_max0
    z = CAParams(D=1.9, mu=0.0, **kw)
    assert (span_factor(1.99, z), span_factor(2.01, z)) == (1.0, 0.0)
    assert row_hold_probabilities(z, 3)[1:] == [z.p_geo, 0.0]
    # an orifice narrower than a grain: the orifice row always holds
    assert row_hold_probabilities(CAParams(D=0.8, mu=0.0, **kw), 3)[1] == 1.0


def test_row_table_of_many_points_is_the_scalar_law_at_each():
    import dataclasses

    import numpy as np

    for kw in [{}, {"span_width": 0.3, "span_gain": 2.0, "mu_c": 0.2, "mu_shape": 2.0}]:
        base = CAParams(D=3.0, mu=0.5, **kw)
        D = np.tile([0.7, 1.9, 2.0, 3.3, 5.0], 3)
        mu = np.repeat([0.0, 0.3, 1.0], 5)
        table = row_hold_table(base, D, mu, 12)
        for i, (d, m) in enumerate(zip(D, mu, strict=True)):
            p = dataclasses.replace(base, D=float(d), mu=float(m))
            want = [p.p_hold * span_factor(float(d) + r - 1, p) for r in range(12)]
            if d < 1:
                want[1] = 1.0
            assert table[i] == pytest.approx(want, abs=1e-15)
