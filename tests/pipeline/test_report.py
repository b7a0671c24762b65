"""clog report: its sections on a small stored study, their numbers the result objects', every
D50 a value of transition.csv, every figure written, legible and embedded."""

import base64
import html
import re
import shutil
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest

from clog.pipeline import calibrate as cb
from clog.pipeline.config import from_dict
from clog.pipeline.errors import ClogError
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.refine import run_refine
from clog.pipeline.report import SECTIONS, build_report
from clog.pipeline.report.arches import rerun_realization
from clog.pipeline.report.page import NO_DEM, ci
from clog.pipeline.results import CalibrationResult, RefineResult
from clog.pipeline.screen import ScreenSpec, run_screen
from clog.pipeline.store import Study

HOSTILE = "<script>alert('x')</script> & radius_noise=0.1"
CONFIG = {
    "silo": {"n_grains": 40},
    "dem": {"t_settle": 2.0, "t_max": 10.0, "jam_window": 2.0, "t_remaining": 3.0},
    "refine": {"mu": [0.1, 0.3], "min_runs": 4, "max_runs": 6, "target_d50": 0.4,
               "budget": "90s", "slice_D": [2.0]},
    "variants": [{"name": HOSTILE, "radius_noise": 0.1, "mu": [0.1]}],
}  # fmt: skip
SCREEN = ScreenSpec(D=tuple(np.arange(1.0, 4.01, 0.25)), mu=(0.0, 0.1, 0.2, 0.3, 0.4), runs=30,
                    seed=1, ca={"n_grains": 40})  # fmt: skip
FIGURES = (
    "summary", "silo", "nout_vs_D", "pjam_vs_D", "variants", "nout_vs_mu", "pjam_vs_mu",
    "remaining_vs_mu", "arch", "transition", "dem_map", "calibration_cv", "comparison",
    "residuals", "error_vs_cpu",
)  # fmt: skip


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


def _dict_rows(table):
    header, *rows = table
    return [dict(zip(header, r, strict=True)) for r in rows]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A small real study: the CA screen, the DEM refine (40 grains, short times) with a
    variant of a hostile name, the calibration and the calibrated screen."""
    path = tmp_path_factory.mktemp("study") / "s"
    cfg = from_dict(CONFIG)
    with LocalExecutor(2) as ex:
        run_screen(path, SCREEN, ex)
        run_refine(path, cfg, ex)
        cal = cb.calibrate_study(path, runs=20, workers=2, max_evaluations=15, d50_runs=40)
        spec = ScreenSpec(**{**SCREEN.__dict__, "ca": {**SCREEN.ca, **cal.ca()}})
        run_screen(path, spec, ex, kind="screen_calibrated", calibration_id=cal.id)
    return path


@pytest.fixture(scope="module")
def report(study):
    return build_report(study)


@pytest.fixture(scope="module")
def text(report):
    return report.read_text(encoding="utf-8")


def test_every_figure_is_written_embedded_and_fits_the_page(report, text):
    from PIL import Image

    out = report.parent
    embedded = {name: base64.b64decode(data) for name, data in re.findall(
        r'data-file="([^"]+)" src="data:image/png;base64,([^"]+)"', text)}  # fmt: skip
    assert set(embedded) == {f"{n}.png" for n in FIGURES}
    for name in FIGURES:
        png = out / f"{name}.png"
        assert embedded[png.name] == png.read_bytes(), name  # the HTML holds this very file
        with Image.open(png) as im:
            width, height = im.size
        assert 500 <= width <= 1200 and height <= 1600, (name, width, height)  # the page: 1200
    assert not list(out.glob(".*"))  # no temporaries left
    assert NO_DEM not in text


def test_the_summary_comes_first_then_the_contents_and_the_seed_studys_figures(text):
    ids = re.findall(r'<section id="([^"]+)">', text)
    assert ids[0] == "summary" and len(ids) == 1 + len(SECTIONS)
    assert text.index('id="summary"') < text.index('id="contents"') < text.index('id="silo"')
    contents = re.findall(r'<li><a href="#([^"]+)">', text)
    assert contents == ids[1:]
    figs = [int(n) for n in re.findall(r"\(seed study Fig\. (\d)\)</h2>", text)]
    assert figs == sorted(figs) and set(figs) == set(range(1, 9))


def test_every_d50_of_the_summary_is_a_row_of_transition_csv(study, text):
    trans = pd.read_csv(study / "transition.csv", keep_default_na=False)
    rows = _dict_rows(_Tables(text).tables["summary-d50"])
    assert [r["mu"] for r in rows] == ["0.1", "0.3"]  # the DEM's frictions
    names = {"DEM": "dem", "calibrated CA": "ca_calibrated", "raw CA": "ca_raw"}
    for r in rows:
        for name, model in names.items():
            t = trans[(trans.model == model) & (trans.variant == "") & (trans.mu == float(r["mu"]))]
            assert len(t) == 1, (model, r["mu"])
            assert r[f"{name} D50 [95 %]"] == ci(t.D50.iloc[0], t.D50_low.iloc[0],
                                                t.D50_high.iloc[0])  # fmt: skip
    # and every "D50 = x [lo, hi]" the page quotes is one of them
    quoted = re.findall(r"(\d\.\d{3}) \[(\d\.\d{3}), (\d\.\d{3})\]", html.unescape(text))
    values = {(f"{a:.3f}", f"{b:.3f}", f"{c:.3f}") for a, b, c in
              zip(trans.D50, trans.D50_low, trans.D50_high, strict=True)}  # fmt: skip
    d50_like = [q for q in quoted if q in values]
    assert len(d50_like) >= 6  # the summary's six, the figures' captions
    page = html.unescape(text)
    for model in ("dem", "ca_calibrated", "ca_raw"):
        t = trans[(trans.model == model) & (trans.mu == 0.1) & (trans.variant == "")].iloc[0]
        assert ci(t.D50, t.D50_low, t.D50_high) in page


def test_every_d50_in_the_reports_tables_is_a_value_of_transition_csv(study, text):
    """Every table cell under a D50 header holds a D50 of transition.csv (its value, or its
    value and interval), but the cross-validation's predictions and the span table's D50 without
    the span limit, which are D50s of other CAs (fitted without a friction, or without the span
    limit) and say so."""
    trans = pd.read_csv(study / "transition.csv", keep_default_na=False)
    values = {f"{v:.3f}" for v in trans.D50} | {f"{v:g}" for v in trans.D50}
    intervals = {(f"{a:.3f}", f"{b:.3f}") for a, b in zip(trans.D50_low, trans.D50_high,
                                                          strict=True)}  # fmt: skip
    checked = 0
    for tid, rows in _Tables(text).tables.items():
        header, *body = rows
        for j, h in enumerate(header):
            if "D50" not in h or "predicted" in h or "without" in h or " - " in h:
                continue
            for r in body:
                m = re.match(r"(\d+\.\d+)(?: \[(\d+\.\d+), (\d+\.\d+)\])?", r[j])
                if m is None:
                    continue
                assert m.group(1) in values or f"{float(m.group(1)):.3f}" in values, (tid, h, r[j])
                if m.group(2):
                    assert (m.group(2), m.group(3)) in intervals, (tid, h, r[j])
                checked += 1
    assert checked >= 20, checked  # the summary, the tables, the comparison


def test_the_report_copies_of_the_tables_are_the_studys(study, report):
    out = report.parent
    pd.testing.assert_frame_equal(pd.read_csv(out / "transition.csv"),
                                  pd.read_csv(study / "transition.csv"))  # fmt: skip
    with Study.open(study) as st:
        ref = st.result("refine", RefineResult)
        n = st.count()
    pts = pd.read_csv(out / "points.csv")
    assert int(pts["runs"].sum()) == n  # every realization of the study, once
    dem = pd.read_csv(out / "refine.csv", keep_default_na=False)
    want = ref.points[ref.points["runs"] > 0]
    assert dem["runs"].tolist() == want["runs"].tolist()
    np.testing.assert_allclose(dem["p_jam"], want["p_jam"], rtol=1e-5)


def test_the_dem_points_table_is_the_refines_with_bounded_intervals(study, text):
    with Study.open(study) as st:
        ref = st.result("refine", RefineResult)
    rows = _dict_rows(_Tables(text).tables["points-dem"])
    want = ref.points[ref.points["runs"] > 0]
    assert len(rows) == len(want)
    for r, (_, w) in zip(rows, want.iterrows(), strict=True):
        assert r["P_jam [95 % Wilson]"] == ci(w.p_jam, w.p_jam_low, w.p_jam_high)
        mean, lo, hi = map(float, re.match(r"(\S+) \[(\S+), (\S+)\]",
                                           r["mean N_out [95 %, in 0..40]"]).groups())  # fmt: skip
        assert 0 <= lo <= mean <= hi <= 40


def test_the_report_escapes_names_from_the_study(text):
    assert "<script>" not in text and "&lt;script&gt;alert(" in text
    rows = _dict_rows(_Tables(text).tables["points-dem"])
    assert {r["variant"] for r in rows} == {"base", HOSTILE}  # the cell holds the name itself


def test_the_calibrated_ca_is_the_ca_and_its_convergence_is_said(study, text):
    page = html.unescape(text)
    with Study.open(study) as st:
        cal = st.result("calibration", CalibrationResult)
    assert "The CA drawn as the CA in every figure is the calibrated CA" in page
    if cal.fit.converged:
        assert "The calibration converged" in page
    else:
        assert "The calibration did NOT converge" in page and "NOT CONVERGED" in page
    rows = _dict_rows(_Tables(text).tables["calibration"])
    for r in rows:
        assert r["calibrated"] == f"{cal.fit.values[r['parameter']]:.4g}"
    assert "mapped" not in page.lower()  # no CA -> DEM mapping any more
    cv = _dict_rows(_Tables(text).tables["calibration-cv"])
    assert [r["held-out mu"] for r in cv] == ["0.1", "0.3"]


def test_the_arch_snapshot_reruns_a_stored_jammed_realization(study, text):
    page = html.unescape(text)
    assert page.count("same N_out as stored") == 2  # CA and DEM, each re-run exactly
    assert "DIFFERENT" not in page
    with Study.open(study) as st:
        df = st.realizations("dem")
        row = df[(df["outcome"] == 0) & (df["variant"] == "")].iloc[0]
        scene, res = rerun_realization(st, int(row["point_id"]), int(row["seed"]), int(row["r"]))
    assert scene.D == row["D"] and scene.n_grains == 40
    assert (res.n_out, res.arch.size) == (row["n_out"], row["arch_size"])


def test_a_stale_calibrated_screen_is_not_drawn_and_the_report_says_why(study, tmp_path):
    path = tmp_path / "s"
    shutil.copytree(study, path)
    with Study.open(path) as st:
        cal = st.result("calibration", CalibrationResult)
        import dataclasses

        st.put_result("calibration", dataclasses.replace(cal, id="another"))
    page = html.unescape(build_report(path).read_text(encoding="utf-8"))
    assert "Not used here: its calibrated screen was run with an earlier calibration" in page
    assert "calibrated CA" not in set(pd.read_csv(path / "report" / "transition.csv")["model"])
    assert "so every figure draws the raw, uncalibrated CA" in page


def test_a_ca_only_study_reports_an_uncalibrated_ca_and_no_dem(tmp_path):
    with LocalExecutor(2) as ex:
        run_screen(tmp_path / "s", SCREEN, ex)
    path = build_report(tmp_path / "s", tmp_path / "out")
    page = html.unescape(path.read_text(encoding="utf-8"))
    assert "The CA is uncalibrated: every figure draws the raw CA" in page
    assert page.count(NO_DEM) >= 4 and "run clog refine" in page
    assert (tmp_path / "out" / "arch.png").stat().st_size > 1000  # the CA's arch alone
    assert "Left out: the study has no scene variants" in page


def test_a_study_without_a_ca_screen_is_a_clear_error(tmp_path):
    with Study.create(tmp_path / "s") as st:
        pid = st.point_id("dem", {"D": 2.0, "mu": 0.1})
        st.record(pid, 1, [0], {"outcome": [1], "n_out": [40], "remaining": [0],
                                "arch_size": [0], "cpu_s": [0.1]})  # fmt: skip
    with pytest.raises(ClogError, match="has no CA screen of this clog; run clog screen"):
        build_report(tmp_path / "s")
    with pytest.raises(ClogError, match="no clog study"):
        build_report(tmp_path / "nothing")
