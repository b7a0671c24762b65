"""A study's points as a table, keyed on the point (clog.pipeline.points)."""

import json

import pandas as pd

from clog.outcomes import FLOWED, JAMMED
from clog.pipeline.points import points_table, set_labels, varying_parameters


def test_points_table_keys_on_the_point_not_on_d_and_mu():
    rows = []
    for pid, (g, k) in enumerate(((40, 8), (30, 2)), start=1):
        for r in range(10):
            rows.append(dict(point_id=pid, model="ca", variant="", D=2.0, mu=0.1,
                             outcome=JAMMED if r < k else FLOWED, n_out=5, remaining=g - 5,
                             cpu_s=0.01))  # fmt: skip
    df = pd.DataFrame(rows)
    points = pd.DataFrame(
        {"point_id": [1, 2], "params": [json.dumps({"D": 2.0, "mu": 0.1, "n_grains": g})
                                        for g in (40, 30)]}
    )  # fmt: skip
    t = points_table(df, points)
    by = t.set_index("point_id")
    assert by.loc[1, "p_jam"] == 0.8 and by.loc[2, "p_jam"] == 0.2
    assert (by.loc[1, "set"], by.loc[2, "set"]) == (1, 2)  # two sets, numbered by first point
    assert list(varying_parameters(t, "ca").columns) == ["n_grains"]
    assert set(set_labels(t).values()) == {"n_grains=40", "n_grains=30"}
