import base64
import html
import math
import re

import numpy as np
import pandas as pd
import pytest

import dem
from clog.outcomes import FLOWED, JAMMED
from pipeline.errors import ClogError
from pipeline.executors import LocalExecutor
from pipeline.models import get_model
from pipeline.report import (
    NO_DEM,
    Mapping,
    build_report,
    convergence,
    cost_table,
    d50_comparison,
    fit_calibration,
    interpolate_grid,
    load_mapping,
    pjam_comparison,
    rerun_realization,
    runs_for_halfwidth,
)
from pipeline.screen import ScreenSpec, run_screen
from pipeline.stats import wilson
from pipeline.store import Study
from pipeline.sweep import execute, plan

HOSTILE = "<script>alert('x')</script> & radius_noise=0.1"
SHORT = dict(n_grains=40, t_settle=2.0, t_max=10.0, jam_window=2.0, t_remaining=3.0)
FIGURES = (
    "pjam_vs_D", "nout_vs_D", "nout_vs_mu", "pjam_vs_mu", "remaining_vs_mu", "variants",
    "transition", "arch", "ca_vs_dem", "error_vs_cpu",
)  # fmt: skip
TABLES = (
    "points", "fits", "pjam_comparison", "d50_comparison", "calibration", "cost", "convergence",
)  # fmt: skip


def _screen(path):
    spec = ScreenSpec(D=(1.5, 2.5, 3.5, 4.5, 5.5), mu=(0.1, 0.3), runs=20, seed=1)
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
    np.testing.assert_allclose(d50["dD50"], d50["D50_dem"] - d50["D50_ca"], rtol=1e-5)  # a=1, b=0
    cal = pd.read_csv(out / "calibration.csv").iloc[0]
    assert cal["n"] == 2 and cal["dof"] == 0
    # two points: the line passes through both
    assert cal["slope"] == pytest.approx(
        np.diff(d50["D50_dem"])[0] / np.diff(d50["D50_ca"])[0], rel=1e-4
    )
    assert math.isfinite(cal["slope_se"]) and cal["slope_se"] > 0
    text = report.read_text(encoding="utf-8")
    assert "Weighted least squares D50_dem = slope x D50_ca + intercept over 2 frictions" in text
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
    assert html.escape(HOSTILE) in text
    assert "&lt;b&gt;bold&lt;/b&gt;" in text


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


def test_interpolate_grid_is_exact_on_a_bilinear_function():
    t = pd.DataFrame(
        [dict(D=D, mu=mu, v=1 + 2 * D - 3 * mu + D * mu) for D in (1, 2, 4) for mu in (0, 0.5, 1)]
    )
    for D, mu in [(1.5, 0.25), (3.0, 0.9), (4.0, 1.0), (2.0, 0.5)]:
        assert interpolate_grid(t, "v", D, mu) == pytest.approx(1 + 2 * D - 3 * mu + D * mu)
    assert math.isnan(interpolate_grid(t, "v", 4.5, 0.5))
    assert math.isnan(interpolate_grid(t, "v", 2.0, -0.1))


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
    from pipeline.report import transition_fits
    from pipeline.stats import interpolated_transition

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
