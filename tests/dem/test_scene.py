import math

import pytest

from clog.dem import Scene
from clog.dem.scene import contact_time, gamma_from_restitution, restitution, stability_limit


def test_reference_defaults_match_the_reference_scene():
    s = Scene()
    assert s.t_c == pytest.approx(4.97e-3, rel=1e-3)
    assert s.e_eff == pytest.approx(0.883, abs=5e-4)
    assert s.dt_eff == pytest.approx(s.t_c / 50)
    assert s.k_t == pytest.approx(2e5 * 2 / 7)
    assert s.gamma_t == pytest.approx(25.0)
    assert (s.friction, s.noise, s.polydisperse, s.rotation) == (True, False, False, True)


@pytest.mark.parametrize("e", [0.1, 0.5, 0.883, 0.99])
@pytest.mark.parametrize("k_n", [1e3, 2e5, 1e7])
def test_restitution_and_damping_convert_both_ways(e, k_n):
    g = gamma_from_restitution(e, k_n, 0.5)
    assert restitution(k_n, g, 0.5) == pytest.approx(e, rel=1e-12)
    s = Scene(k_n=k_n, gamma_n=None, e=e)
    assert s.gamma_n_eff == pytest.approx(g)
    assert s.t_c == pytest.approx(contact_time(k_n, g, 0.5))
    # e = exp(-gamma t_c / 2) with t_c = pi / sqrt(k/m - gamma^2/4)
    assert math.exp(-0.5 * g * s.t_c) == pytest.approx(e, rel=1e-12)


def test_elastic_limit():
    assert gamma_from_restitution(1.0, 2e5, 0.5) == 0.0
    assert Scene(gamma_n=0.0).e_eff == 1.0


def test_dt_beyond_the_stability_limit_is_refused_with_the_limit():
    limit = stability_limit(2e5, 50.0, 0.5)
    assert limit == pytest.approx(
        2 / math.sqrt(4e5) * (math.sqrt(1 + 0.0395**2) - 0.0395), rel=1e-3
    )
    with pytest.raises(ValueError, match=f"stability limit {limit:.4g}"):
        Scene(dt=1.01 * limit)


def test_dt_past_a_tenth_of_tc_warns():
    with pytest.warns(RuntimeWarning, match="t_c/10"):
        Scene(dt=Scene().t_c / 5)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"D": -1.0}, "D"),
        ({"mu": float("nan")}, "mu"),
        ({"n_grains": 0}, "n_grains"),
        ({"k_n": 0.0}, "k_n"),
        ({"gamma_n": None}, "gamma_n and e"),
        ({"gamma_n": 50.0, "e": 0.5}, "gamma_n and e"),
        ({"gamma_n": None, "e": 1.5}, "e must"),
        ({"radius_noise": 0.7}, "radius_noise"),
        ({"sigma": -1.0}, "sigma"),
        ({"noise_law": "cauchy"}, "noise_law must be one of gaussian, uniform"),
        ({"noise_law": ["uniform"]}, "noise_law"),
        ({"wall_angle_deg": 95.0}, "wall_angle_deg"),
        ({"dt": -1e-4}, "dt"),
        ({"rotation": 1}, "rotation"),
    ],
)
def test_invalid_fields_are_named(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Scene(**kwargs)
    with pytest.raises(ValueError) as info:
        Scene(**kwargs)
    assert "\n" not in str(info.value)
