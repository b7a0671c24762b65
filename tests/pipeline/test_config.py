import pytest

from clog.pipeline.config import from_dict, load, parse_duration
from clog.pipeline.errors import ClogError


def test_defaults_without_a_file():
    cfg = from_dict({})
    assert len(cfg.screen.D) == 21 and len(cfg.screen.mu) == 21
    assert cfg.screen.runs == 200 and cfg.refine.target_ci == 0.05
    assert cfg.refine.budget == 1200.0


def test_full_file_round_trip(tmp_path):
    p = tmp_path / "study.toml"
    p.write_text(
        """
[screen]
D = "2:4:0.5"
mu = [0.1, 0.5]
runs = 50
seed = 3
[refine]
mu = [0.5]
points = 2
target_ci = 0.1
budget = "90s"
max_runs = 30
[[variants]]
name = "noise"
sigma = 0.5
"""
    )
    cfg = load(p)
    assert cfg.screen.D == (2.0, 2.5, 3.0, 3.5, 4.0) and cfg.screen.mu == (0.1, 0.5)
    assert (cfg.screen.runs, cfg.screen.seed) == (50, 3)
    assert cfg.refine.budget == 90.0 and cfg.refine.points == 2
    assert cfg.variants[0].name == "noise" and cfg.variants[0].overrides == {"sigma": 0.5}


@pytest.mark.parametrize(
    ("data", "msg"),
    [
        ({"scren": {}}, "unknown key scren"),
        ({"screen": {"runz": 3}}, "unknown key screen.runz"),
        ({"screen": {"runs": 0}}, "screen.runs must be"),
        ({"screen": {"runs": "many"}}, "screen.runs must be an integer"),
        ({"screen": {"D": "6:1:1"}}, "stop below start"),
        ({"refine": {"target_ci": 2}}, "refine.target_ci must be <= 0.5"),
        ({"refine": {"target_ci": 0}}, "refine.target_ci must be > 0"),
        ({"refine": {"budget": 0}}, "refine.budget must be a positive duration"),
        ({"refine": {"budget": "soon"}}, "refine.budget must be a duration"),
        ({"refine": {"mapping": {"D_scale": 1}}}, "refine.mapping: clog no longer maps"),
        ({"refine": {"min_runs": 50, "max_runs": 10}}, "below refine.min_runs"),
        ({"refine": {"mu": [-0.5]}}, "refine.mu must be >= 0"),
        ({"variants": [{"sigma": 1.0}]}, "variants\\[0\\].name"),
        ({"variants": {"name": "x"}}, "array of tables"),
        ({"refine": {"target_ci": float("nan")}}, "finite"),
    ],
)
def test_bad_values_are_reported_by_name(data, msg):
    with pytest.raises(ClogError, match=msg) as err:
        from_dict(data)
    assert "\n" not in str(err.value)


def test_malformed_toml_is_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[screen\nruns = 3\n")
    with pytest.raises(ClogError, match="bad.toml: malformed TOML") as err:
        load(p)
    assert "\n" not in str(err.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(ClogError, match="cannot read config"):
        load(tmp_path / "absent.toml")


@pytest.mark.parametrize(("text", "s"), [("90s", 90), ("20m", 1200), ("1.5h", 5400), (42, 42)])
def test_durations(text, s):
    assert parse_duration("budget", text) == s


@pytest.mark.parametrize("bad", ["0", 0, "-5m", "1d", "", True, float("inf")])
def test_bad_durations(bad):
    with pytest.raises(ClogError, match="budget"):
        parse_duration("budget", bad)


def test_the_example_study_files_load():
    """Every example loads; study.toml is the adaptive design, fixed-design.toml the fixed one
    with the settings that design uses; each one's command line names --study."""
    from pathlib import Path

    examples = {
        p.name: p for p in (Path(__file__).resolve().parents[2] / "examples").glob("*.toml")
    }
    assert {"study.toml", "fixed-design.toml", "seed-study.toml"} <= set(examples)
    for name, p in examples.items():
        cfg = load(p)
        assert cfg.ca_params()["n_grains"] == cfg.dem_params()["n_grains"] == cfg.silo.n_grains
        assert f"--config examples/{name} --study" in p.read_text()
        assert "--out" not in p.read_text()
    adaptive, fixed = load(examples["study.toml"]), load(examples["fixed-design.toml"])
    assert adaptive.refine.design == "adaptive" and "refine.target_d50" in adaptive.given
    assert fixed.refine.design == "fixed"
    assert {"refine.points", "refine.target_ci"} <= fixed.given


def test_the_study_file_says_which_settings_it_gives():
    """``given`` names the settings the file gave (the others are defaults, which a study's
    own settings replace); it is no part of the settings' value."""
    import dataclasses

    cfg = from_dict({"silo": {"n_grains": 40}, "refine": {"seed": 3}, "dem": {"k_n": 2e5}})
    assert cfg.given == {"silo.n_grains", "refine.seed", "dem"}
    assert from_dict({}).given == frozenset()
    assert cfg == dataclasses.replace(cfg, given=frozenset())


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"screen": {"D": "0.5:2:0.5"}}, "screen.D must be at least 1"),
        ({"refine": {"slice_D": [0.75, 3.0]}}, "refine.slice_D must be at least 1"),
    ],
)
def test_an_orifice_narrower_than_a_grain_is_refused_in_the_study_file(data, needle):
    with pytest.raises(ClogError) as e:
        from_dict(data)
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"refine": {"design": "greedy"}}, "refine.design must be one of adaptive, fixed"),
        ({"refine": {"slice_D": [3.3]}}, "refine.slice_D: 3.3 is not a positive multiple"),
        ({"refine": {"slice_D": [-1.0]}}, "not a positive multiple"),
        ({"refine": {"target_d50": -0.1}}, "refine.target_d50 must be > 0"),
        ({"refine": {"batch": 0}}, "refine.batch must be in"),
        ({"variants": [{"name": "v", "mu": [-0.5]}]}, "variants[0].mu must be >= 0"),
        ({"silo": {"n_grains": 0}}, "silo.n_grains must be in"),
        ({"silo": {"wall_angle_deg": 90}}, "silo.wall_angle_deg must be below 90"),
        ({"silo": {"colour": 1}}, "unknown key silo.colour"),
        ({"dem": {"noise_law": "cauchy"}}, "dem: noise_law must be one of gaussian, uniform"),
    ],
)
def test_bad_refine_and_silo_settings_are_one_clear_line(data, needle):
    with pytest.raises(ClogError) as e:
        from_dict(data)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_variant_runs_at_its_own_frictions():
    cfg = from_dict({"variants": [{"name": "noisy", "radius_noise": 0.1, "mu": [0.6]}]})
    v = cfg.variants[0]
    assert v.mu == (0.6,) and v.overrides == {"radius_noise": 0.1}
    assert cfg.dem_params(v)["radius_noise"] == 0.1


def test_the_dem_table_takes_the_noise_law():
    cfg = from_dict({"dem": {"sigma": 0.05, "noise_law": "uniform"}})
    assert cfg.dem_params()["noise_law"] == "uniform"
