"""Property-based: the TOML loader meets random and hostile values with a clear error."""

import math
import string

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clog.pipeline.config import StudyConfig, from_dict, load
from clog.pipeline.errors import ClogError

hostile_scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["1:6:0.25", "6:1:1", "1:2:0", "nan", "inf", "-1", "20m", "0s", "", "a,b"]),
)
value = st.recursive(hostile_scalar, lambda c: st.lists(c, max_size=3), max_leaves=4)
keys = st.sampled_from(
    [
        "D",
        "mu",
        "runs",
        "seed",
        "points",
        "target_ci",
        "budget",
        "min_runs",
        "max_runs",
        "D_scale",
        "mu_offset",
        "n_grains",
        "k_n",
        "sigma",
        "name",
        "bogus",
        "e",
        "dt",
    ]
)
table = st.dictionaries(keys, value, max_size=4)
config = st.fixed_dictionaries(
    {},
    optional={
        "screen": st.one_of(table, st.fixed_dictionaries({"ca": table})),
        "refine": st.one_of(table, st.fixed_dictionaries({"mapping": table})),
        "dem": table,
        "variants": st.one_of(st.lists(table, max_size=2), value),
        "extra": value,
    },
)


def _valid(cfg: StudyConfig) -> None:
    assert all(math.isfinite(x) for x in cfg.screen.D + cfg.screen.mu)
    assert cfg.screen.runs >= 1
    assert 0 < cfg.refine.target_ci <= 0.5
    assert cfg.refine.budget > 0 and math.isfinite(cfg.refine.budget)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(config)
def test_from_dict_gives_a_valid_config_or_one_clear_line(data):
    try:
        cfg = from_dict(data)
    except ClogError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and "Traceback" not in msg
    else:
        _valid(cfg)


@settings(max_examples=100, deadline=None)
@given(st.text(alphabet=string.printable, max_size=80))
def test_load_of_arbitrary_text_never_raises_anything_else(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("cfg") / "study.toml"
    p.write_text(text)
    try:
        _valid(load(p))
    except ClogError as exc:
        assert "\n" not in str(exc)
