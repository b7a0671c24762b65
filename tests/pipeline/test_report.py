import base64
import html
import json
import math
import re
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from clog import dem
from clog.ca import CAParams
from clog.outcomes import FLOWED, JAMMED, UNSTABLE
from clog.pipeline.cli import main
from clog.pipeline.errors import ClogError
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.models import get_model, params_dict
from clog.pipeline.report import (
    NO_DEM,
    Mapping,
    build_report,
    convergence,
    cost_table,
    d50_comparison,
    fit_calibration,
    grid_interpolator,
    load_mapping,
    pjam_comparison,
    rerun_realization,
    runs_for_halfwidth,
    transition_fits,
)
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.pipeline.stats import wilson
from clog.pipeline.store import Study
from clog.pipeline.sweep import execute, plan
from standin import StandIn

HOSTILE = "<script>alert('x')</script> & radius_noise=0.1"
SHORT = dict(n_grains=40, t_settle=2.0, t_max=10.0, jam_window=2.0, t_remaining=3.0)
FIGURES = (
    "pjam_vs_D", "nout_vs_D", "nout_vs_mu", "pjam_vs_mu", "remaining_vs_mu", "variants",
    "transition", "dem_map", "arch", "ca_vs_dem", "error_vs_cpu",
)  # fmt: skip
TABLES = (
    "points", "fits", "pjam_comparison", "d50_comparison", "d50_line", "cost", "convergence",
    "d50_lines",
)  # fmt: skip


def _screen(path):
    # the same silo as the DEM points (SHORT: 40 grains), so that the models may be compared
    spec = ScreenSpec(
        D=(1.5, 2.5, 3.5, 4.5, 5.5), mu=(0.1, 0.3), runs=20, seed=1, ca={"n_grains": 40}
    )
    with LocalExecutor(2) as ex:
        run_screen(path, spec, ex)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A tiny real study: a CA screen, 4 x 2 DEM points, one DEM variant with a hostile name."""
    path = tmp_path_factory.mktemp("study") / "s"
    _screen(path)
    model = get_model("dem")
    with Study.open(path) as st, LocalExecutor(2) as ex:
        scenes = [dem.Scene(D=D, mu=mu, **SHORT) for D in (1.6, 1.8, 2.0, 2.2) for mu in (0.1, 0.3)]
        execute(st, plan(st, model, scenes, runs=6, seed=1), ex)
        noisy = [dem.Scene(D=D, mu=0.1, radius_noise=0.1, **SHORT) for D in (1.6, 2.2)]
        execute(st, plan(st, model, noisy, runs=3, seed=1, variant=HOSTILE), ex)
        st.set_meta(
            "refine",
            {"mapping": {"D": {"scale": 1.0, "offset": 0.0}, "mu": {"scale": 1.0, "offset": 0.0}},
             "fits": [], "note": "<b>bold</b>"},
        )  # fmt: skip
    return path


@pytest.fixture(scope="module")
def report(study):
    return build_report(study)


def test_report_writes_every_figure_and_table_and_embeds_the_figures(report):
    out = report.parent
    assert report.name == "report.html" and out.name == "report"
    text = report.read_text(encoding="utf-8")
    embedded = {
        name: base64.b64decode(data)
        for name, data in re.findall(
            r'data-file="([^"]+)" src="data:image/png;base64,([^"]+)"', text
        )
    }
    for name in FIGURES:
        png = out / f"{name}.png"
        assert png.stat().st_size > 1000, name
        assert embedded[png.name] == png.read_bytes(), name  # the HTML holds this very file
    assert set(embedded) == {f"{n}.png" for n in FIGURES}
    for name in TABLES:
        assert (out / f"{name}.csv").stat().st_size > 0, name
        assert f"table: {name}.csv" in text
    assert not list(out.glob(".*"))  # no temporaries left
    assert NO_DEM not in text


def test_report_compares_the_models_at_both_frictions(report):
    out = report.parent
    d50 = pd.read_csv(out / "d50_comparison.csv")
    fits = pd.read_csv(out / "fits.csv", keep_default_na=False)
    assert d50["mu"].tolist() == [0.1, 0.3]  # both DEM frictions have a usable fit
    dem_fit = fits[(fits["model"] == "dem") & (fits["variant"] == "") & (fits["mu"] == 0.3)]
    assert d50["D50_dem"].iloc[1] == pytest.approx(float(dem_fit["D50"].iloc[0]), rel=1e-5)
    np.testing.assert_allclose(d50["dD50"], d50["D50_dem"] - d50["D50_ca"], atol=2e-5)  # a=1, b=0
    cal = pd.read_csv(out / "d50_line.csv").iloc[0]
    assert cal["n"] == 2 and cal["dof"] == 0
    # two points: the line passes through both, and nothing estimates its errors
    assert cal["slope"] == pytest.approx(
        np.diff(d50["D50_dem"])[0] / np.diff(d50["D50_ca"])[0], rel=1e-4
    )
    assert math.isnan(cal["slope_se"]) and math.isnan(cal["intercept_se"])
    text = report.read_text(encoding="utf-8")
    assert "through the 2 frictions" in text
    assert "2 points: no error estimate, nothing to validate the line" in text
    assert "Weighted least squares" not in text and "degrees of freedom" not in text
    comp = pd.read_csv(out / "pjam_comparison.csv")
    assert (
        len(comp) == 8
        and (comp["dp_low"] <= comp["dp"]).all()
        and (comp["dp"] <= comp["dp_high"]).all()
    )


def test_report_tables_match_the_store(study, report):
    pts = pd.read_csv(report.parent / "points.csv", keep_default_na=False)
    with Study.open(study) as st:
        df = st.realizations()
    assert int(pts["runs"].sum()) == len(df)

    def sel(t):
        return (t["model"] == "dem") & (t["variant"] == "") & (t["D"] == 1.8) & (t["mu"] == 0.1)

    dem_pt = pts[sel(pts)].iloc[0]
    rows = df[sel(df)]
    k = int((rows["outcome"] == JAMMED).sum())
    lo, hi = wilson(k, len(rows))
    assert dem_pt["p_jam_low"] == pytest.approx(lo, abs=1e-6)
    assert dem_pt["p_jam_high"] == pytest.approx(hi, abs=1e-6)
    assert dem_pt["cpu_s"] == pytest.approx(rows["cpu_s"].sum(), rel=1e-5)
    text = report.read_text(encoding="utf-8")
    assert f"{k / len(rows):.3f} [{lo:.3f}, {hi:.3f}]" in text  # P_jam with its interval


def test_report_escapes_names_from_the_study(report):
    text = report.read_text(encoding="utf-8")
    assert "<script>" not in text and "<b>bold</b>" not in text
    assert "&lt;script&gt;alert(" in text and HOSTILE in html.unescape(text)
    assert "&lt;b&gt;bold&lt;/b&gt;" in text
    header, *rows = _Tables(text).tables["points-dem"]
    variants = {r[header.index("variant")] for r in rows}
    assert variants == {"base", HOSTILE}  # the cell holds the name itself, escaped in the page


def test_the_arch_snapshot_reruns_a_stored_jammed_realization(study, report):
    text = report.read_text(encoding="utf-8")
    assert text.count("same N_out as stored") == 2  # CA and DEM
    with Study.open(study) as st:
        df = st.realizations("dem")
        row = df[(df["outcome"] == JAMMED) & (df["variant"] == "")].iloc[0]
        scene, res = rerun_realization(st, int(row["point_id"]), int(row["seed"]), int(row["r"]))
    assert scene.D == row["D"] and scene.n_grains == 40
    assert (res.outcome, res.n_out, res.arch.size) == (JAMMED, row["n_out"], row["arch_size"])


def test_a_ca_only_study_reports_and_says_no_dem_yet(tmp_path):
    _screen(tmp_path / "s")
    path = build_report(tmp_path / "s", tmp_path / "out")
    assert path == tmp_path / "out" / "report.html"
    text = path.read_text(encoding="utf-8")
    assert text.count(NO_DEM) >= 4
    assert (tmp_path / "out" / "pjam_vs_D.png").stat().st_size > 1000
    assert (tmp_path / "out" / "arch.png").stat().st_size > 1000  # the CA's arch alone
    assert "CA: realization r = " in text
    text = html.unescape(text)
    assert "Left out: the study has no scene variants" in text and "[[variants]]" in text
    assert "The DEM panel is empty (no DEM data yet): add 0.6 to [refine] mu" in text


def test_a_study_without_a_ca_screen_is_a_clear_error(tmp_path):
    with Study.create(tmp_path / "s") as st:
        pid = st.point_id("dem", {"D": 2.0, "mu": 0.1})
        one = {"outcome": [FLOWED], "n_out": [40], "remaining": [0], "arch_size": [0],
               "cpu_s": [0.1]}  # fmt: skip
        st.record(pid, 1, [0], one)
    with pytest.raises(ClogError, match="has no CA screen; run clog screen first"):
        build_report(tmp_path / "s")
    with pytest.raises(ClogError, match="no clog study"):
        build_report(tmp_path / "nothing")


# -- the pieces -----------------------------------------------------------------------------------
def _pt(D, mu, k, n, model="ca"):
    lo, hi = wilson(k, n)
    return dict(model=model, variant="", D=D, mu=mu, runs=n, n_jammed=k, n_unstable=0,
                p_jam=k / n, p_jam_low=lo, p_jam_high=hi, cpu_s=0.1 * n)  # fmt: skip


def test_grid_interpolator_is_exact_on_a_bilinear_function():
    t = pd.DataFrame(
        [dict(D=D, mu=mu, v=1 + 2 * D - 3 * mu + D * mu) for D in (1, 2, 4) for mu in (0, 0.5, 1)]
    )
    f = grid_interpolator(t, "v")
    for D, mu in [(1.5, 0.25), (3.0, 0.9), (4.0, 1.0), (2.0, 0.5)]:
        assert f(D, mu) == pytest.approx(1 + 2 * D - 3 * mu + D * mu)
    assert math.isnan(f(4.5, 0.5))
    assert math.isnan(f(2.0, -0.1))


def test_pjam_comparison_uses_the_mapping_and_newcombe_interval():
    ca = pd.DataFrame([_pt(D, mu, k, 40) for D, k in ((2.0, 30), (3.0, 10)) for mu in (0.2, 0.4)])
    dem_t = pd.DataFrame([_pt(4.5, 0.6, 3, 10, "dem")])
    m = Mapping(a=1.5, b=0.0, c=2.0, e=0.0, source="test")  # (4.5, 0.6) -> CA (3.0, 0.3)
    (row,) = pjam_comparison(ca, dem_t, m).to_dict("records")
    assert (row["D_ca"], row["mu_ca"]) == pytest.approx((3.0, 0.3))
    lo2, hi2 = wilson(10, 40)
    lo1, hi1 = wilson(3, 10)
    assert row["p_ca"] == pytest.approx(0.25)
    assert row["dp"] == pytest.approx(0.3 - 0.25)
    assert row["dp_low"] == pytest.approx(0.05 - math.hypot(0.3 - lo1, hi2 - 0.25))
    assert row["dp_high"] == pytest.approx(0.05 + math.hypot(hi1 - 0.3, 0.25 - lo2))


def test_calibration_fit_recovers_a_known_line():
    rng = np.random.default_rng(2)
    x = np.array([2.0, 2.6, 3.1, 3.9, 4.4])
    sy = np.full(5, 0.05)
    y = 1.3 * x + 0.4 + rng.normal(0, 0.05, 5)
    cal = pd.DataFrame({"D50_ca": x, "D50_ca_se": np.full(5, 1e-6), "D50_dem": y, "D50_dem_se": sy})
    fit = fit_calibration(cal)
    assert fit["n"] == 5 and fit["dof"] == 3
    assert abs(fit["slope"] - 1.3) < 3 * fit["slope_se"]
    assert abs(fit["intercept"] - 0.4) < 3 * fit["intercept_se"]
    # ordinary weighted least squares when the CA errors vanish
    A = np.column_stack([x, np.ones(5)])
    beta = np.linalg.lstsq(A, y, rcond=None)[0]
    assert fit["slope"] == pytest.approx(beta[0], rel=1e-6)
    assert fit["slope_se"] == pytest.approx(
        math.sqrt(np.linalg.inv(A.T @ A / 0.05**2)[0, 0]), rel=1e-4
    )
    assert math.isnan(fit_calibration(cal.iloc[:1])["slope"])


def test_calibration_errors_need_a_degree_of_freedom():
    cal = pd.DataFrame(
        {"D50_ca": [2.0, 3.0, 4.0], "D50_ca_se": [0.1] * 3, "D50_dem": [3.0, 4.6, 6.0],
         "D50_dem_se": [0.2] * 3}
    )  # fmt: skip
    two = fit_calibration(cal.iloc[:2])
    assert (two["n"], two["dof"]) == (2, 0)
    assert two["slope"] == pytest.approx(1.6) and two["intercept"] == pytest.approx(-0.2)
    assert all(math.isnan(two[k]) for k in ("slope_se", "intercept_se", "chi2"))
    three = fit_calibration(cal)
    assert (three["n"], three["dof"]) == (3, 1)
    assert 0 < three["slope_se"] < 1 and three["chi2"] > 0


def test_d50_comparison_maps_friction_and_width():
    fits = pd.DataFrame(
        [
            dict(
                model="ca",
                variant="",
                mu=0.2,
                D50=2.0,
                D50_se=0.1,
                width=0.3,
                ok=True,
                usable=True,
                cpu_s=1.0,
            ),
            dict(
                model="ca",
                variant="",
                mu=0.4,
                D50=3.0,
                D50_se=0.1,
                width=0.3,
                ok=True,
                usable=True,
                cpu_s=1.0,
            ),
            dict(
                model="dem",
                variant="",
                mu=0.6,
                D50=5.0,
                D50_se=0.2,
                width=0.3,
                ok=True,
                usable=True,
                cpu_s=9.0,
            ),
        ]
    )
    (row,) = d50_comparison(fits, Mapping(a=2.0, b=0.5, c=2.0, e=0.0)).to_dict("records")
    assert row["mu_ca"] == pytest.approx(0.3)
    assert row["D50_ca"] == pytest.approx(2.5)
    assert row["D50_ca_mapped"] == pytest.approx(5.5)
    assert row["dD50"] == pytest.approx(-0.5)
    assert row["dD50_se"] == pytest.approx(math.hypot(0.2, 0.2))


def test_runs_for_halfwidth_is_the_smallest_sufficient_n():
    n = runs_for_halfwidth(0.05)
    lo, hi = wilson(n / 2, n)
    lo1, hi1 = wilson((n - 1) / 2, n - 1)
    assert (hi - lo) / 2 <= 0.05 < (hi1 - lo1) / 2
    assert 370 < n < 390  # ~ z^2 / (4 h^2) = 384


def test_convergence_and_cost_follow_the_realizations():
    rows = [
        dict(model=m, variant="", D=2.0, mu=0.1, point_id=i, seed=1, r=r,
             outcome=JAMMED if r % 3 else FLOWED, cpu_s=c)
        for i, (m, c, n) in enumerate((("ca", 0.001, 60), ("dem", 2.0, 12))) for r in range(n)
    ]  # fmt: skip
    df = pd.DataFrame(rows)
    conv = convergence(df)
    ca = conv["CA D=2 mu=0.1"]
    assert ca["n"].tolist() == list(range(1, 61))
    np.testing.assert_allclose(ca["cpu_s"], 0.001 * np.arange(1, 61))
    k = np.cumsum([1 if r % 3 else 0 for r in range(60)])
    lo, hi = wilson(k, np.arange(1, 61))
    np.testing.assert_allclose(ca["halfwidth"], (hi - lo) / 2)
    cost = cost_table(df).set_index("model")
    assert cost.loc["dem", "dem_over_ca"] == pytest.approx(2000.0)
    assert cost.loc["ca", "cpu_for_target"] == pytest.approx(0.001 * runs_for_halfwidth())


def test_load_mapping_reads_refine_or_falls_back_to_identity(tmp_path):
    with Study.create(tmp_path / "s") as st:
        assert load_mapping(st) == Mapping()
        st.set_meta(
            "refine",
            {"mapping": {"D": {"scale": 2, "offset": 1}, "mu": {"scale": 0.5, "offset": 0.1}}},
        )
        m = load_mapping(st)
        assert (m.a, m.b, m.c, m.e) == (2.0, 1.0, 0.5, 0.1)
        assert m.to_ca(*m.to_dem(3.0, 0.4)) == pytest.approx((3.0, 0.4))
        st.set_meta("refine", {"mapping": {"D": {"scale": 0}}})
        assert load_mapping(st) == Mapping()


def test_a_transition_too_sharp_to_fit_gets_an_interpolated_d50():
    from clog.pipeline.report import transition_fits
    from clog.pipeline.stats import interpolated_transition

    pts = pd.DataFrame(
        {
            "model": "dem",
            "variant": "",
            "mu": 0.25,
            "D": [2.46, 3.16, 3.86, 4.55],
            "runs": [18, 60, 18, 18],
            "n_unstable": 0,
            "n_jammed": [18, 32, 0, 0],
            "cpu_s": 1.0,
        }
    )
    f = transition_fits(pts).iloc[0]
    it = interpolated_transition(pts["D"], pts["n_jammed"], pts["runs"])
    assert f["usable"] and f["method"] == "interpolated"
    assert (f["D50"], f["D50_se"]) == pytest.approx((it["D50"], it["D50_se"]))


def test_report_captions_give_each_model_its_own_remaining_definition(report):
    text = report.read_text(encoding="utf-8")
    assert "CA: grains left when the run ends; DEM: grains inside at t = 3 tau of discharge" in text


def test_report_cites_the_seed_study_and_the_reference_scene(report):
    text = html.unescape(report.read_text(encoding="utf-8"))
    cite = 'Huisman and Mejía, "Clogging in Granular Flow through a Bottleneck" (2025)'
    assert f"Figure numbers (seed study Fig. N) are those of the seed study, {cite}" in text
    assert "docs/reference-scene.md" in text and "shared/reference-scene" not in text


# -- points are identities, not (D, mu) ------------------------------------------------------------
class _Tables(HTMLParser):
    """The report's tables by id: a list of rows (header first) of cell texts."""

    def __init__(self, text):
        super().__init__()
        self.tables, self._id, self._row, self._cell = {}, None, None, None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self._id = dict(attrs).get("id")
            self.tables[self._id] = []
        elif tag == "tr" and self._id is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._id].append(self._row)
            self._row = None
        elif tag == "table":
            self._id = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _rows(k, n, n_grains):
    outcome = [JAMMED] * k + [FLOWED] * (n - k)
    n_out = [5] * k + [n_grains] * (n - k)
    return {"outcome": outcome, "n_out": n_out, "remaining": [n_grains - x for x in n_out],
            "arch_size": [3] * k + [0] * (n - k), "cpu_s": [0.01] * n}  # fmt: skip


CA_JAMMED = {1.5: 9, 2.5: 5, 3.5: 2}  # of 10, for n_grains = 40; 2 fewer for n_grains = 30


DEM_JAMMED = {1.5: (3, 4), 2.5: (1, 4), 3.5: (0, 4)}  # D: (jammed, runs)
SHARP = {2.46: (18, 18), 3.16: (32, 60), 3.86: (0, 18), 4.55: (0, 18)}  # too sharp for a logistic


def _fake_study(path, dem_grains=None, dem_points=DEM_JAMMED):
    """CA points at n_grains 40 and 30 on one (D, mu) grid; optionally DEM points at dem_grains."""
    with Study.create(path) as st:
        for g in (40, 30):
            for D, k in CA_JAMMED.items():
                for mu in (0.1, 0.3):
                    pid = st.point_id("ca", params_dict(CAParams(D=D, mu=mu, n_grains=g)))
                    st.record(pid, 1, range(10), _rows(k if g == 40 else k - 2, 10, g))
        if dem_grains is not None:
            short = {**SHORT, "n_grains": dem_grains}
            for D, (k, n) in dem_points.items():
                pid = st.point_id("dem", params_dict(dem.Scene(D=D, mu=0.1, **short)))
                st.record(pid, 1, range(n), _rows(k, n, dem_grains))
    return path


def test_ca_points_of_two_parameter_sets_are_two_rows_with_their_n_grains(tmp_path):
    path = build_report(_fake_study(tmp_path / "s"), tmp_path / "out")
    header, *rows = _Tables(path.read_text(encoding="utf-8")).tables["points-ca"]
    assert "n_grains" in header
    col = {c: i for i, c in enumerate(header)}
    cells = {(r[col["D"]], r[col["mu"]], r[col["n_grains"]]): r for r in rows}
    assert len(rows) == len(cells) == 12  # 3 D x 2 mu x 2 n_grains, nothing pooled
    for D, k in CA_JAMMED.items():
        for g, kk in ((40, k), (30, k - 2)):
            r = cells[(f"{D:g}", "0.1", str(g))]
            assert r[col["runs"]] == "10"
            assert r[col["jammed / flowed / timeout / unstable"]] == f"{kk} / {10 - kk} / 0 / 0"
    pts = pd.read_csv(tmp_path / "out" / "points.csv")
    ca = pts[pts["model"] == "ca"]
    assert len(ca) == 12 and (ca["runs"] == 10).all()
    assert sorted(ca["n_grains"].unique()) == [30, 40]
    assert (ca.groupby(["D", "mu"]).size() == 2).all()
    fits = pd.read_csv(tmp_path / "out" / "fits.csv")
    assert len(fits[fits["model"] == "ca"]) == 4  # one fit per (parameter set, mu)


def test_points_table_keys_on_the_point_not_on_d_and_mu():
    from clog.pipeline.report import points_table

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
    t = points_table(df, points).set_index("point_id")
    assert t.loc[1, "p_jam"] == 0.8 and t.loc[2, "p_jam"] == 0.2
    assert t["set"].tolist() == [1, 2]
    fits = transition_fits(t.reset_index())
    assert sorted(fits["set"]) == [1, 2]


def test_dem_points_are_compared_with_the_ca_set_of_their_silo(tmp_path):
    path = build_report(_fake_study(tmp_path / "s", dem_grains=30), tmp_path / "out")
    comp = pd.read_csv(tmp_path / "out" / "pjam_comparison.csv").set_index("D")
    for D, k in CA_JAMMED.items():  # the n_grains = 30 set, not the pooled grid
        assert comp.loc[D, "p_ca"] == pytest.approx((k - 2) / 10)
    text = path.read_text(encoding="utf-8")
    assert "Compared: the CA points with n_grains=30 and the DEM points, which share" in text


def test_dem_points_without_a_ca_set_of_their_silo_are_refused_in_one_line(tmp_path):
    study = _fake_study(tmp_path / "s", dem_grains=50)
    with pytest.raises(ClogError) as err:
        build_report(study)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("cannot compare the CA (n_grains=") and "DEM (n_grains=50" in msg
    assert not (study / "report").exists()
    res = CliRunner().invoke(main, ["report", "--study", str(study)])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert lines == [f"clog: error: {msg}"]


def test_report_draws_and_says_no_logistic_for_a_transition_too_sharp_to_fit(tmp_path):
    path = build_report(_fake_study(tmp_path / "s", 40, SHARP), tmp_path / "out")
    fits = pd.read_csv(tmp_path / "out" / "fits.csv", keep_default_na=False)
    (f,) = fits[fits["model"] == "dem"].to_dict("records")
    assert f["method"] == "interpolated" and not f["width_se"] < f["width"]
    text = html.unescape(path.read_text(encoding="utf-8"))
    assert "DEM: mu = 0.1: the logistic fit is not usable (width " in text
    assert f"points only, with the interpolated D50 crossing {f['D50']:.3g}" in text


# -- a refined study: the DEM's own transition lines (transition.csv) ---------------------------
# The refine runs a stand-in in place of the DEM (as tests/pipeline/test_design.py does): a
# realization at width D jams with probability 1 / (1 + exp((D - 3 - 0.2 mu) / 0.15)), drawn from
# the realization's own state, so the study is as deterministic as a DEM one and costs seconds.


def _no_dem_rerun(original):
    """``rerun_realization`` for the CA only: the stand-in's realizations are no DEM's."""

    def rerun(study, point_id, seed, r, **kw):
        pts = study.points()
        if pts.loc[pts["point_id"] == point_id, "model"].iloc[0] == "dem":
            raise ValueError("a stand-in realization")
        return original(study, point_id, seed, r, **kw)

    return rerun


VARIANT = "radius noise <10 %>"


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    """A CA screen at mu 0.3, 0.6, 0.9, the refine's adaptive design at each (slices at D = 3 and
    3.5) and a variant run at mu = 0.6 only; then its report."""
    from clog.pipeline import refine as rf
    from clog.pipeline import report as rp
    from clog.pipeline.config import from_dict

    path = tmp_path_factory.mktemp("refined") / "s"
    spec = ScreenSpec(D=tuple(np.arange(1.0, 6.01, 0.5)), mu=(0.3, 0.6, 0.9), runs=30, seed=1)
    cfg = from_dict(
        {"refine": {"mu": [0.3, 0.6, 0.9], "min_runs": 4, "max_runs": 40, "budget": "10m",
                    "slice_D": [3.0, 3.5]},
         "variants": [{"name": VARIANT, "radius_noise": 0.1, "mu": [0.6]}]}
    )  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rf, "get_model", lambda name: StandIn())
        mp.setattr(rp, "rerun_realization", _no_dem_rerun(rp.rerun_realization))
        with LocalExecutor(2) as ex:
            run_screen(path, spec, ex)
            rf.run_refine(path, cfg, ex)
        html_path = build_report(path)
    return path, html_path


def _read_transition(path):
    t = pd.read_csv(path, keep_default_na=False, na_values=[""])
    t["variant"] = t["variant"].fillna("")
    return t


def _ci_cell(cell):
    v, lo, hi = re.fullmatch(r"(\S+) \[(\S+), (\S+)\]", cell).groups()
    return float(v), float(lo), float(hi)


def test_the_transition_table_holds_the_rows_of_transition_csv(refined):
    study, page = refined
    trans = _read_transition(study / "transition.csv")
    with Study.open(study) as st:
        meta = st.get_meta("refine")
    assert len(meta["transition"]) == len(trans) == 3 + 3 + 1  # CA, DEM, DEM variant at 0.6
    header, *rows = _Tables(page.read_text(encoding="utf-8")).tables["transition-lines"]
    assert header == ["model", "variant", "mu (DEM)", "D50 [95%]", "width", "bracketed", "runs",
                      "CPU s"]  # fmt: skip
    assert len(rows) == len(trans)
    for r, (_, t), m in zip(rows, trans.iterrows(), meta["transition"], strict=True):
        assert r[0] == {"ca": "CA", "dem": "DEM"}[t["model"]]
        assert r[1] == (t["variant"] or "base")
        assert float(r[2]) == pytest.approx(t["mu"])
        # the meta's numbers, rounded to 3 decimals; the CSV's (6 digits) agree within that
        assert r[3] == f"{m['D50']:.3f} [{m['D50_low']:.3f}, {m['D50_high']:.3f}]"
        assert _ci_cell(r[3]) == pytest.approx((t["D50"], t["D50_low"], t["D50_high"]), abs=6e-4)
        assert float(r[4]) == pytest.approx(t["width"], abs=6e-4)
        assert r[5] == ("yes" if t["bracketed"] else "no")
        assert int(r[6]) == t["runs"]
        assert float(r[7]) == pytest.approx(t["cpu_s"], rel=5e-3)
    assert VARIANT in [r[1] for r in rows]  # the name itself, escaped in the page
    copy = _read_transition(page.parent / "transition.csv")
    pd.testing.assert_frame_equal(copy, trans, check_dtype=False, rtol=1e-5)


def test_the_transition_figure_draws_the_dem_posterior_with_its_interval(refined):
    study, page = refined
    trans = _read_transition(study / "transition.csv")
    dem = trans[(trans["model"] == "dem") & (trans["variant"] == "")].reset_index(drop=True)
    lines = pd.read_csv(page.parent / "d50_lines.csv")
    drawn = lines[lines["line"].str.startswith("DEM D50, design posterior")].reset_index(drop=True)
    # the mapping is the identity: CA units are DEM units
    for c in ("mu", "D50", "D50_low", "D50_high"):
        np.testing.assert_allclose(drawn[c], dem[c], rtol=1e-5)
    # and the comparison takes the same D50s (1 s.e. = the 95 % half-width / 1.96)
    d50 = pd.read_csv(page.parent / "d50_comparison.csv")
    np.testing.assert_allclose(d50["D50_dem"], dem["D50"], rtol=1e-5)
    np.testing.assert_allclose(
        d50["D50_dem_se"], (dem["D50_high"] - dem["D50_low"]) / (2 * 1.959964), rtol=1e-4
    )
    text = html.unescape(page.read_text(encoding="utf-8"))
    assert "from the refine's sequential design: the median of its grid posterior" in text


def test_the_dem_map_is_drawn_from_the_transition_lines(refined):
    study, page = refined
    out = page.parent
    trans = _read_transition(study / "transition.csv")
    dem = trans[(trans["model"] == "dem") & (trans["variant"] == "")].reset_index(drop=True)
    text = page.read_text(encoding="utf-8")
    assert 'id="dem_map"' in text and 'data-file="dem_map.png"' in text
    assert (out / "dem_map.png").stat().st_size > 1000
    used = _read_transition(out / "dem_map.csv")
    pd.testing.assert_frame_equal(used, dem, check_dtype=False, rtol=1e-5)
    assert "at each of its 3 refined frictions (mu = 0.3, 0.6, 0.9)" in html.unescape(text)


def test_a_dem_map_of_one_friction_draws_its_d50_point_and_says_why(refined, tmp_path):
    import shutil

    from clog.pipeline import report as rp

    study = shutil.copytree(refined[0], tmp_path / "s")
    with Study.open(study) as st:
        meta = st.get_meta("refine")
        meta["transition"] = [r for r in meta["transition"] if r["model"] == "ca" or r["mu"] == 0.6]
        st.set_meta("refine", meta)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rp, "rerun_realization", _no_dem_rerun(rp.rerun_realization))
        page = build_report(study, tmp_path / "out")
    text = html.unescape(page.read_text(encoding="utf-8"))
    assert "the DEM has one refined friction (mu = 0.6), so there is no surface" in text
    assert len(pd.read_csv(tmp_path / "out" / "dem_map.csv")) == 1


def test_the_designs_efficiency_is_the_cpu_share_at_open_points(refined):
    study, page = refined
    with Study.open(study) as st:
        df = st.realizations("dem")
    share = {}
    inside = total = 0.0
    for _, g in df.groupby("point_id"):
        p = (g["outcome"] == JAMMED).sum() / (g["outcome"] != UNSTABLE).sum()
        total += g["cpu_s"].sum()
        inside += g["cpu_s"].sum() if 0.05 < p < 0.95 else 0.0
    share = inside / total
    assert 0 < share < 1
    cost = pd.read_csv(page.parent / "cost.csv").set_index("model")
    assert cost.loc["dem", "cpu_share_open"] == pytest.approx(share, rel=1e-5)
    header, *rows = _Tables(page.read_text(encoding="utf-8")).tables["cost"]
    col = header.index("CPU share at 0.05 < P_jam < 0.95")
    (dem_row,) = [r for r in rows if r[0] == "DEM"]
    assert dem_row[col] == f"{100 * share:.1f} %"
    assert "For the DEM it is the design's efficiency" in html.unescape(
        page.read_text(encoding="utf-8")
    )


def test_open_cpu_share_counts_every_realization_of_an_open_point():
    from clog.pipeline.report import open_cpu_share

    rows = [dict(point_id=1, outcome=o, cpu_s=1.0) for o in (JAMMED, FLOWED, UNSTABLE)]  # p = 1/2
    rows += [dict(point_id=2, outcome=JAMMED, cpu_s=2.0) for _ in range(3)]  # p = 1: settled
    rows += [dict(point_id=3, outcome=UNSTABLE, cpu_s=5.0)]  # no P_jam: outside
    assert open_cpu_share(pd.DataFrame(rows)) == pytest.approx(3.0 / 14.0)


def test_the_representative_friction_is_0_6_when_the_dem_has_it(refined, report):
    from clog.pipeline.report import representative_mu

    assert representative_mu([0.3, 0.9, 0.6]) == 0.6
    assert representative_mu([0.25, 0.5, 0.75]) == 0.5 and representative_mu([]) is None
    study, page = refined
    text = html.unescape(page.read_text(encoding="utf-8"))
    drawn = (
        "Drawn at the seed study's representative friction: the DEM at mu = 0.6, the CA at mu = 0.6"
    )
    assert text.count(drawn) == 3  # Figs. 2, 3 and 8
    assert "DEM: realization r = " in text and "at D = " in text
    arch = re.search(r"DEM: realization r = \d+ of seed 1 at D = \S+, mu = (\S+) could", text)
    assert arch.group(1) == "0.6"
    assert "DEM: mu = 0.6: the refine's design posterior (transition.csv)" in text
    # the study without DEM points at 0.6 says what was left out and how to get it
    old = html.unescape(report.read_text(encoding="utf-8"))
    assert "Drawn at the DEM at mu = 0.3 (its friction nearest the seed study's mu = 0.6)" in old
    assert "Left out: the DEM at mu = 0.6, which the study lacks; to get it, add 0.6 to" in old


def test_curves_against_mu_use_the_slice_widths_and_variants_their_friction(refined, report):
    study, page = refined
    text = html.unescape(page.read_text(encoding="utf-8"))
    assert text.count("DEM widths: 3, 3.5 (its slice widths, measured at every friction)") == 3
    assert f"DEM, mu = 0.6: variants {VARIANT} (" in text
    assert "Left out: the base scene" not in text
    old = html.unescape(report.read_text(encoding="utf-8"))
    assert "Left out: the refine's transition lines" in old  # a study refined before them
    assert "Left out: the DEM's fitted surface" in old


# -- the calibrated CA --------------------------------------------------------------------------
CAL_FIGURES = ("calibrated_maps", "calibrated_pjam")


@pytest.fixture(scope="module")
def calibrated_study(tmp_path_factory):
    """A CA screen (40 grains), stand-in DEM points at three frictions, a calibration (with its
    cross-validation) and the calibrated screen, as clog run makes them."""
    from clog.pipeline import calibrate as cb
    from clog.pipeline import models

    path = tmp_path_factory.mktemp("calreport") / "s"
    grid = dict(D=tuple(np.arange(1.0, 5.01, 0.5)), mu=(0.25, 0.5, 0.75), runs=20, seed=1)
    with LocalExecutor(2) as ex:
        run_screen(path, ScreenSpec(**grid, ca={"n_grains": 40}), ex)
        sd = StandIn(D50=2.0, w=0.2, slope=1.2)
        scenes = [models.MODELS["dem"].params(D=float(D), mu=mu, n_grains=40)
                  for mu in (0.25, 0.5, 0.75) for D in np.arange(2.0, 3.51, 0.25)]  # fmt: skip
        with Study.open(path) as st:
            execute(st, plan(st, sd, scenes, runs=12, seed=1), ex)
        cb.calibrate_study(path, runs=40, max_evaluations=25, cv_evaluations=10, workers=2)
        spec = ScreenSpec(**grid, ca={"n_grains": 40, **cb.calibrated_ca(path)})
        run_screen(path, spec, ex, kind="screen_calibrated")
    return path


@pytest.fixture(scope="module")
def cal_report(calibrated_study):
    return build_report(calibrated_study)


def _section(text, sid):
    """The HTML of the section with id ``sid`` (up to the next section)."""
    start = text.index(f'<h2 id="{sid}">')
    end = text.find("<h2 ", start + 1)
    return text[start : end if end > 0 else len(text)]


def test_the_calibrated_section_shows_raw_calibrated_and_dem(calibrated_study, cal_report):
    from clog.pipeline import calibrate as cb

    out = cal_report.parent
    text = cal_report.read_text(encoding="utf-8")
    sec = _section(text, "calibrated")
    for name in CAL_FIGURES:
        assert (out / f"{name}.png").stat().st_size > 1000
        assert f'data-file="{name}.png"' in sec
    params = pd.read_csv(out / "calibration.csv")
    with Study.open(calibrated_study) as st:
        meta = cb.load(st)
    assert set(params["parameter"]) == set(cb.PARAMETERS)
    fixed = params[~params["free"]]
    assert fixed[["low", "high"]].isna().all().all()
    assert sec.count("fixed (not fitted)") == len(fixed) > 0
    for name in meta["free"]:
        row = params[params["parameter"] == name].iloc[0]
        assert row["value"] == pytest.approx(meta["values"][name], rel=1e-5)
    cv = pd.read_csv(out / "calibration_cv.csv")
    assert list(cv["mu"]) == [0.25, 0.5, 0.75]
    assert 'id="calibration-cv"' in sec and "Held out, the calibrated CA did" in sec
    res = pd.read_csv(out / "calibrated_residuals.csv")
    assert set(res["ca"]) == {"raw CA", "calibrated CA"} and len(res) == 2 * 21
    np.testing.assert_allclose(res["dp"], res["p_dem"] - res["p_ca"], atol=1e-5)
    assert "clog calibrate --study" not in sec  # nothing left to run
    assert "STALE" not in text


def test_the_total_error_sits_at_or_above_the_statistical_one(calibrated_study, cal_report):
    from clog.pipeline import calibrate as cb
    from clog.pipeline.report import cv_bias

    conv = pd.read_csv(cal_report.parent / "convergence.csv")
    with Study.open(calibrated_study) as st:
        cv = pd.DataFrame(cb.load(st)["cv"])
    for prefix, which in (("raw CA", "raw"), ("calibrated CA", "cal")):
        c = conv[conv["curve"].str.startswith(prefix + " ")]
        assert len(c), prefix
        b = cv_bias(cv, which)
        assert math.isfinite(b) and b > 0
        np.testing.assert_allclose(c["bias"], b, rtol=1e-5)  # CSV: 6 digits
        assert (c["total"] >= c["halfwidth"] * (1 - 1e-5)).all()
        np.testing.assert_allclose(c["total"], np.hypot(c["halfwidth"], b), rtol=1e-5)
        assert (c["total"] >= b * (1 - 1e-5)).all()  # the floor: no number of runs goes below it
    dem = conv[conv["curve"].str.startswith("DEM")]
    assert len(dem) and (dem["bias"] == 0).all()
    np.testing.assert_allclose(dem["total"], dem["halfwidth"])
    cost = _section(cal_report.read_text(encoding="utf-8"), "cost")
    assert "sqrt(halfwidth^2 + bias^2)" in cost and "bias 0" in cost
    assert "times cheaper" in cost or "cannot reach" in cost


def test_a_study_without_a_calibration_says_what_to_run(report):
    text = report.read_text(encoding="utf-8")
    sec = _section(text, "calibrated")
    assert "no calibration of the CA on the DEM" in sec
    assert "clog calibrate --study" in sec and "--calibration" in sec
    assert not (report.parent / "calibrated_maps.png").exists()
    cost = _section(text, "cost")
    assert "the study has no calibration" in cost


def _copy_study(src, dst):
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("report"))
    return dst


def test_a_calibration_of_other_ca_code_is_shown_stale_and_not_used(calibrated_study, tmp_path):
    path = _copy_study(calibrated_study, tmp_path / "stale")
    with Study.open(path) as st:
        meta = st.get_meta("calibration")
        st.set_meta("calibration", {**meta, "ca_fingerprint": "0.0.0+ca.000000000000"})
    page = build_report(path)
    text = page.read_text(encoding="utf-8")
    sec = _section(text, "calibrated")
    assert "STALE" in sec and "other CA code" in sec and "0.0.0+ca.000000000000" in sec
    assert not (page.parent / "calibrated_pjam.png").exists()
    conv = pd.read_csv(page.parent / "convergence.csv")
    assert not conv["curve"].str.startswith("calibrated CA").any()
    assert "calibration is stale" in _section(text, "cost")


def test_a_calibration_without_its_calibrated_screen_says_what_to_run(calibrated_study, tmp_path):
    path = _copy_study(calibrated_study, tmp_path / "nocal")
    with Study.open(path) as st:  # a newer calibration than the calibrated screen's
        meta = st.get_meta("calibration")
        values = {**meta["values"], "mu_c": meta["values"]["mu_c"] * 1.5}
        st.set_meta("calibration", {**meta, "values": values})
    page = build_report(path)
    sec = _section(page.read_text(encoding="utf-8"), "calibrated")
    assert "an earlier calibration" in sec and "clog screen --out" in sec
    assert "--calibration" in sec and 'id="calibration-cv"' in sec
    res = pd.read_csv(page.parent / "calibrated_residuals.csv")
    assert set(res["ca"]) == {"raw CA"}
