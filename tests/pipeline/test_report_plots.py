"""The report's own figures (clog.pipeline.report.plots): each draws the values it is given,
with their intervals as given, in the style of its model."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.container import ErrorbarContainer

from clog.outcomes import FLOWED, JAMMED
from clog.pipeline import compare
from clog.pipeline.report import plots
from clog.pipeline.stats import Z95, logistic, point_table
from plot_readers import band as _band


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


# -- helpers -------------------------------------------------------------------------------------
def _errorbars(ax):
    return [c for c in ax.containers if isinstance(c, ErrorbarContainer)]


def _bars(container, axis=1):
    """(x, y, low, high) of an ErrorbarContainer: its data and the ends of its bars along
    ``axis`` (1: vertical bars, 0: horizontal)."""
    x, y = (np.asarray(v, float) for v in container.lines[0].get_data())
    (bars,) = container.lines[2]
    segs = [s.reshape(-1, 2) for s in bars.get_segments()]  # a NaN point's bar is empty
    lo = np.array([s[:, axis].min() if len(s) else np.nan for s in segs])
    hi = np.array([s[:, axis].max() if len(s) else np.nan for s in segs])
    return x, y, lo, hi


def _bands(ax):
    """The fill_between bands of ``ax`` (not the bars' line collections)."""
    return [c for c in ax.collections if isinstance(c, PolyCollection)]


def _line(ax, label):
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return ln


def _alpha(artist) -> float:
    a = artist.get_alpha()
    return 1.0 if a is None else float(a)


def _rgb(c):
    return np.asarray(to_rgba(c))[:3]


def _legend_texts(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg is not None else []


# -- inputs as the report has them ---------------------------------------------------------------
TRANSITION = pd.DataFrame(
    [  # model, variant, mu, D50, D50_low, D50_high: transition.csv, its rows out of order
        ("dem", "", 0.5, 3.2, 3.05, 3.45),
        ("dem", "", 0.0, 2.1, 1.9, 2.2),
        ("dem", "", 0.25, 2.6, 2.3, 2.7),
        ("dem", "", 0.75, np.nan, np.nan, np.nan),  # not bracketed: no D50
        ("dem", "noise=0.1", 0.5, 5.0, 4.0, 6.0),  # a variant: not the base scene's
        ("ca_calibrated", "", 0.75, 3.7, 3.65, 3.8),
        ("ca_calibrated", "", 0.0, 2.0, 1.97, 2.05),
        ("ca_calibrated", "", 0.25, np.nan, np.nan, np.nan),
        ("ca_calibrated", "", 0.5, 3.1, 3.0, 3.15),
        ("ca_raw", "", 0.0, 1.5, 1.48, 1.53),
        ("ca_raw", "", 0.5, 2.2, 2.1, 2.25),
        ("ca_raw", "", 1.0, 2.9, 2.85, 3.0),
    ],
    columns=["model", "variant", "mu", "D50", "D50_low", "D50_high"],
).assign(runs=40, bracketed=True)


def _base(model):
    t = TRANSITION[(TRANSITION["model"] == model) & (TRANSITION["variant"] == "")]
    return t[np.isfinite(t["D50"])].sort_values("mu")


def _realizations(n_grains=200, seed=7, runs=24):
    """CA-like realizations on a (D, mu) grid, P_jam a logistic in D whose D50 grows with mu."""
    rng = np.random.default_rng(seed)
    rows = []
    for D in (1.5, 2.0, 2.5, 3.0, 3.5, 4.0):
        for mu in (0.1 * 3, 0.5, 0.8):  # 0.1 * 3 = 0.30000000000000004, as a grid's steps give it
            p = logistic(D, 2.0 + 1.5 * mu, 0.3)
            for _ in range(runs):
                jam = rng.random() < p
                n_out = int(rng.integers(0, 40)) if jam else n_grains
                rows.append(dict(D=D, mu=mu, outcome=JAMMED if jam else FLOWED, n_out=n_out,
                                 remaining=n_grains - n_out, cpu_s=0.01))  # fmt: skip
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def cal():
    return point_table(_realizations(), ["D", "mu"])


@pytest.fixture(scope="module")
def raw():
    return point_table(_realizations(seed=8), ["D", "mu"]).assign(
        D=lambda t: t["D"] * 0.8  # the raw CA's own widths
    )


@pytest.fixture(scope="module")
def dem():
    """The refine's point table: base points (one at mu = 0.5 without runs yet) and a slice."""
    t = point_table(_realizations(seed=9, runs=12), ["D", "mu"])
    t = t.assign(variant="", role="design", point_id=np.arange(len(t)))
    t.loc[(t["D"] == 4.0) & (t["mu"] == 0.5), "runs"] = 0
    return t


def _posteriors(mus=(0.3, 0.5, 0.8), slice_D=(2.5, 3.5)):
    """The refine's line posteriors: P_jam(D) per friction on a fine D grid, plus the rows at
    the slice widths (slice True), as ``refine.curves``."""
    rows = []
    for mu in mus:
        d50 = 2.0 + 1.5 * mu
        for D, sl in [(D, False) for D in np.linspace(1.0, 5.0, 17)] + [(D, True) for D in slice_D]:
            rows.append(dict(variant="", mu=mu, D=D, p_jam=logistic(D, d50, 0.3),
                             p_jam_low=logistic(D, d50 - 0.2, 0.3),
                             p_jam_high=logistic(D, d50 + 0.1, 0.3), slice=sl))  # fmt: skip
    return pd.DataFrame(rows)


# -- d50_vs_mu -----------------------------------------------------------------------------------
def test_d50_vs_mu_draws_each_model_with_its_values_and_asymmetric_intervals():
    ax = plots.d50_vs_mu(TRANSITION.sample(frac=1.0, random_state=3))
    (dem,) = _errorbars(ax)
    want = _base("dem")
    x, y, lo, hi = _bars(dem)
    np.testing.assert_array_equal(x, want["mu"])  # sorted, the NaN and the variant left out
    np.testing.assert_array_equal(y, want["D50"])
    np.testing.assert_allclose(lo, want["D50_low"], rtol=1e-12)
    np.testing.assert_allclose(hi, want["D50_high"], rtol=1e-12)
    assert not np.allclose(y - lo, hi - y)  # the interval is asymmetric, and drawn so
    assert dem.get_label() == "DEM" and _alpha(dem.lines[0]) == 1.0
    bands = {tuple(_rgb(c.get_facecolor()[0])): c for c in _bands(ax)}
    for model, label in (("ca_calibrated", "calibrated CA"), ("ca_raw", "raw CA")):
        want = _base(model)
        ln = _line(ax, label)
        np.testing.assert_array_equal(ln.get_xdata(), want["mu"])
        np.testing.assert_array_equal(ln.get_ydata(), want["D50"])
        band = bands[tuple(_rgb(ln.get_color()))]  # the band in the line's colour
        bx, blo, bhi = _band(band)
        np.testing.assert_array_equal(bx, want["mu"])
        np.testing.assert_allclose(blo, want["D50_low"], rtol=1e-12)
        np.testing.assert_allclose(bhi, want["D50_high"], rtol=1e-12)
    raw, calibrated = _line(ax, "raw CA"), _line(ax, "calibrated CA")
    assert _alpha(raw) < 1.0 and _alpha(calibrated) == 1.0  # the raw CA faded
    assert not np.allclose(_rgb(raw.get_color()), _rgb(calibrated.get_color()))
    assert _alpha(bands[tuple(_rgb(raw.get_color()))]) < _alpha(
        bands[tuple(_rgb(calibrated.get_color()))]
    )
    assert sorted(_legend_texts(ax)) == ["DEM", "calibrated CA", "raw CA"]
    assert "D_{50}" in ax.get_ylabel() and r"\mu" in ax.get_xlabel()
    ax.figure.canvas.draw()


def test_d50_vs_mu_skips_a_model_without_any_d50():
    t = TRANSITION.copy()
    t.loc[t["model"] == "ca_calibrated", ["D50", "D50_low", "D50_high"]] = np.nan
    ax = plots.d50_vs_mu(t[t["model"] != "dem"], title="no DEM yet")
    assert not _errorbars(ax) and len(_bands(ax)) == 1
    assert [ln.get_label() for ln in ax.get_lines()] == ["raw CA"]
    assert _legend_texts(ax) == ["raw CA"] and ax.get_title() == "no DEM yet"
    ax = plots.d50_vs_mu(t[t["model"] == "ca_calibrated"])
    assert not ax.has_data() and ax.get_legend() is None  # nothing to draw, nothing claimed


# -- refine_progress -----------------------------------------------------------------------------
HISTORY = pd.DataFrame(
    [  # round, variant, mu, runs, cpu_s (of the line so far), halfwidth
        (2, "", 0.25, 60, 900.0, 0.31),
        (1, "", 0.25, 24, 300.0, 0.8),
        (3, "", 0.25, 120, 2100.0, 0.12),
        (1, "", 0.5, 24, 350.0, np.inf),  # not bracketed yet: no half-width
        (2, "", 0.5, 60, 1000.0, 0.45),
        (3, "", 0.5, 120, 2500.0, 0.2),
        (1, "", 0.75, 0, 0.0, np.nan),  # nothing run: nothing to draw
        (1, "noise=0.1", 0.5, 24, 400.0, 0.6),
    ],
    columns=["round", "variant", "mu", "runs", "cpu_s", "halfwidth"],
).assign(D50=3.0, D50_low=2.9, D50_high=3.1, bracketed=True)


def test_refine_progress_plots_each_frictions_halfwidth_against_its_cpu_on_log_axes():
    ax = plots.refine_progress(HISTORY, target=0.1)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    a, b = _line(ax, r"$\mu$ = 0.25"), _line(ax, r"$\mu$ = 0.5")
    np.testing.assert_array_equal(a.get_xdata(), [300.0, 900.0, 2100.0])  # round by round
    np.testing.assert_array_equal(a.get_ydata(), [0.8, 0.31, 0.12])
    np.testing.assert_array_equal(b.get_xdata(), [1000.0, 2500.0])  # the variant not among them
    np.testing.assert_array_equal(b.get_ydata(), [0.45, 0.2])
    assert a.get_color() != b.get_color()
    assert not [ln for ln in ax.get_lines() if "0.75" in ln.get_label()]
    target = _line(ax, "target ±0.1 d")
    assert np.asarray(target.get_ydata(), float).tolist() == [0.1, 0.1]
    assert target.get_linestyle() == ":"
    assert _legend_texts(ax) == [r"$\mu$ = 0.25", r"$\mu$ = 0.5", "target ±0.1 d"]
    ax.figure.canvas.draw()
    ax = plots.refine_progress(HISTORY)
    assert len(ax.get_lines()) == 2  # no target given: none drawn
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"


# -- model_curves --------------------------------------------------------------------------------
def _at(t, col, v):
    return t[np.isclose(t[col], v, rtol=0, atol=1e-9)]


def test_model_curves_draw_pjam_with_the_given_wilson_interval(cal, raw):
    ax = plots.model_curves({"ca_calibrated": cal, "ca_raw": raw}, "D", "p_jam", {"mu": [0.3]})
    for t, label in ((cal, r"calibrated CA, $\mu$ = 0.3"), (raw, r"raw CA, $\mu$ = 0.3")):
        want = _at(t, "mu", 0.3).sort_values("D")  # the table's 0.1 * 3 found at 0.3
        ln = _line(ax, label)
        np.testing.assert_array_equal(ln.get_xdata(), want["D"])
        np.testing.assert_array_equal(ln.get_ydata(), want["p_jam"])
        (band,) = [c for c in _bands(ax) if np.array_equal(_band(c)[0], want["D"])]
        _, lo, hi = _band(band)
        np.testing.assert_allclose(lo, want["p_jam_low"], rtol=1e-12)
        np.testing.assert_allclose(hi, want["p_jam_high"], rtol=1e-12)
        assert np.allclose(_rgb(band.get_facecolor()[0]), _rgb(ln.get_color()))
    c, r = _line(ax, r"calibrated CA, $\mu$ = 0.3"), _line(ax, r"raw CA, $\mu$ = 0.3")
    assert c.get_linestyle() == "-" and r.get_linestyle() == "--"  # the raw CA dashed
    assert _alpha(c) == 1.0 and _alpha(r) < 1.0  # and faded
    assert _alpha(_bands(ax)[1]) < _alpha(_bands(ax)[0])  # its band too
    assert ax.get_ylim() == pytest.approx((-0.03, 1.03))
    assert ax.get_xlabel() == plots.AXIS["D"] and ax.get_ylabel() == plots.AXIS["p_jam"]


@pytest.mark.parametrize("y", ["n_out_mean", "remaining_mean"])
def test_model_curves_draw_means_with_196_sem_clipped_to_zero_and_n(cal, y):
    base = y.removesuffix("_mean")
    ax = plots.model_curves({"ca_calibrated": cal}, "D", y, {"mu": [0.8]}, y_max=200)
    want = _at(cal, "mu", 0.8).sort_values("D")
    ln = _line(ax, r"calibrated CA, $\mu$ = 0.8")
    np.testing.assert_array_equal(ln.get_ydata(), want[y])
    (band,) = _bands(ax)
    x, lo, hi = _band(band)
    np.testing.assert_array_equal(x, want["D"])
    m, half = want[y].to_numpy(), Z95 * np.nan_to_num(want[f"{base}_sem"].to_numpy())
    np.testing.assert_allclose(lo, np.clip(m - half, 0, 200), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(hi, np.clip(m + half, 0, 200), rtol=1e-12, atol=1e-12)
    assert (m - half < 0).any() or (m + half > 200).any()  # the data reach past an end: cut
    assert half.max() > 0 and (hi > m).any()  # a real interval, not a line
    lo_y, hi_y = ax.get_ylim()
    assert lo_y < 0 <= lo.min() and hi.max() <= 200 < hi_y  # 0 and N inside the axes
    assert ax.get_ylabel() == plots.AXIS[y]


def test_model_curves_draw_one_curve_per_value_and_skip_what_is_missing(cal, raw):
    ax = plots.model_curves({"ca_calibrated": cal, "ca_raw": raw, "dem": None}, "mu",
                            "n_out_mean", {"D": [2.0, 3.0, 9.0]}, y_max=200)  # fmt: skip
    labels = [ln.get_label() for ln in ax.get_lines()]
    # the raw CA's widths are 0.8 x the grid's: it has D = 2 (2.5 x 0.8) and no D = 3
    assert labels == ["calibrated CA, D = 2", "calibrated CA, D = 3", "raw CA, D = 2"]
    assert len(_bands(ax)) == 3  # a band each; no width 9, no DEM table
    for lab, t, D in (("calibrated CA, D = 3", cal, 3.0), ("raw CA, D = 2", raw, 2.0)):
        want = _at(t, "D", D).sort_values("mu")
        np.testing.assert_allclose(_line(ax, lab).get_xdata(), want["mu"])
        np.testing.assert_array_equal(_line(ax, lab).get_ydata(), want["n_out_mean"])
    by_value = {lab: _rgb(ln.get_color()) for lab, ln in zip(labels, ax.get_lines(), strict=True)}
    assert np.allclose(by_value["calibrated CA, D = 2"], by_value["raw CA, D = 2"])
    assert not np.allclose(by_value["calibrated CA, D = 2"], by_value["calibrated CA, D = 3"])
    assert _legend_texts(ax) == labels


# -- dem_points ----------------------------------------------------------------------------------
def test_dem_points_draw_the_measured_points_with_their_intervals(dem):
    ax = plots.dem_points(dem, "D", "p_jam", {"mu": [0.5]})
    (c,) = _errorbars(ax)
    want = dem[(dem["mu"] == 0.5) & (dem["runs"] > 0)].sort_values("D")
    assert len(want) == (dem["mu"] == 0.5).sum() - 1  # the point without runs is not drawn
    x, y, lo, hi = _bars(c)
    np.testing.assert_array_equal(x, want["D"])
    np.testing.assert_array_equal(y, want["p_jam"])
    np.testing.assert_allclose(lo, want["p_jam_low"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(hi, want["p_jam_high"], rtol=1e-12)
    assert c.lines[0].get_linestyle() == "-"  # without a posterior the points are joined
    assert c.get_label() == r"DEM measured, $\mu$ = 0.5"
    assert not _bands(ax)  # no band claimed


def test_dem_points_draw_the_posterior_median_and_band_as_given(dem):
    curves = _posteriors()
    ax = plots.dem_points(dem, "D", "p_jam", {"mu": [0.5]}, curves=curves, label="DEM")
    want = curves[curves["mu"] == 0.5].sort_values("D")
    post = _line(ax, r"DEM posterior, $\mu$ = 0.5")
    np.testing.assert_array_equal(post.get_xdata(), want["D"])
    np.testing.assert_array_equal(post.get_ydata(), want["p_jam"])
    (band,) = _bands(ax)
    x, lo, hi = _band(band)
    np.testing.assert_array_equal(x, np.unique(want["D"]))
    np.testing.assert_allclose(lo, want.drop_duplicates("D")["p_jam_low"], rtol=1e-12)
    np.testing.assert_allclose(hi, want.drop_duplicates("D")["p_jam_high"], rtol=1e-12)
    (c,) = _errorbars(ax)
    assert c.lines[0].get_linestyle() == "None"  # the points beside the curve, not joined
    assert _legend_texts(ax) == [r"DEM posterior, $\mu$ = 0.5", r"DEM measured, $\mu$ = 0.5"]
    # against mu at fixed widths: each width's posterior is its slice rows, one per friction
    ax = plots.dem_points(dem, "mu", "p_jam", {"D": [2.5, 3.5]}, curves=curves)
    for D in (2.5, 3.5):
        want = curves[(curves["D"] == D) & curves["slice"]].sort_values("mu")
        post = _line(ax, f"DEM posterior, D = {D:g}")
        np.testing.assert_array_equal(post.get_xdata(), want["mu"])
        np.testing.assert_array_equal(post.get_ydata(), want["p_jam"])
    assert len(_bands(ax)) == 2 and len(_errorbars(ax)) == 2
    # a mean has no posterior curve: the curves are not drawn for it
    ax = plots.dem_points(dem, "D", "n_out_mean", {"mu": [0.5]}, curves=curves, y_max=200)
    assert not _bands(ax) and len(_errorbars(ax)) == 1


def test_dem_points_draw_means_with_196_sem_clipped_to_zero_and_n(dem):
    cut = set()
    for y in ("n_out_mean", "remaining_mean"):
        for mu in (0.3, 0.5, 0.8):
            ax = plots.dem_points(dem, "D", y, {"mu": [mu]}, y_max=200)
            (c,) = _errorbars(ax)
            want = _at(dem, "mu", mu)
            want = want[want["runs"] > 0].sort_values("D")
            x, yv, lo, hi = _bars(c)
            m = want[y].to_numpy()
            half = Z95 * np.nan_to_num(want[y.removesuffix("_mean") + "_sem"].to_numpy())
            np.testing.assert_array_equal(x, want["D"])
            np.testing.assert_array_equal(yv, m)
            np.testing.assert_allclose(lo, np.clip(m - half, 0, 200), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(hi, np.clip(m + half, 0, 200), rtol=1e-12, atol=1e-12)
            cut |= {0.0} if (m - half < 0).any() else set()
            cut |= {200.0} if (m + half > 200).any() else set()
            assert ax.get_ylim()[0] < 0 and ax.get_ylim()[1] > 200
            plt.close(ax.figure)
    assert cut == {0.0, 200.0}  # the data have intervals past both ends, and they are cut


# -- d50_marker ----------------------------------------------------------------------------------
def test_d50_marker_draws_the_rows_d50_with_its_interval_at_one_half():
    _, ax = plt.subplots()
    row = TRANSITION.iloc[1].to_dict()  # dem, mu = 0: D50 2.1 in [1.9, 2.2]
    plots.d50_marker(ax, row, "dem")
    (c,) = _errorbars(ax)
    x, y, lo, hi = _bars(c, axis=0)
    assert x.tolist() == [2.1] and y.tolist() == [0.5]
    np.testing.assert_allclose([lo[0], hi[0]], [1.9, 2.2], rtol=1e-12)
    (seg,) = c.lines[2][0].get_segments()
    np.testing.assert_array_equal(seg[:, 1], [0.5, 0.5])  # the bar lies at P = 0.5
    assert c.get_label() == "DEM D50 = 2.100 [1.900, 2.200]"
    assert np.allclose(_rgb(c.lines[0].get_color()), _rgb(plots.STYLE["dem"]["color"]))
    plots.d50_marker(ax, {"D50": 2.2, "D50_low": 2.1, "D50_high": 2.25}, "ca_raw", y=0.3)
    raw = _errorbars(ax)[1]
    assert _bars(raw, axis=0)[1].tolist() == [0.3] and _alpha(raw.lines[0]) < 1.0


def test_d50_marker_draws_nothing_without_a_d50():
    _, ax = plt.subplots()
    assert plots.d50_marker(ax, None, "dem") is ax
    assert plots.d50_marker(ax, TRANSITION.iloc[3].to_dict(), "dem") is ax  # NaN D50
    assert not ax.has_data() and not ax.containers


# -- residuals -----------------------------------------------------------------------------------
def test_residuals_draw_each_comparisons_dp_with_asymmetric_newcombe_bars(cal, raw, dem):
    base = dem[dem["runs"] > 0]
    comps = {"ca_calibrated": compare.pjam_comparison(cal, base),
             "ca_raw": compare.pjam_comparison(raw, base)}  # fmt: skip
    ax = plots.residuals(comps)
    bars = _errorbars(ax)
    assert [b.get_label() for b in bars] == ["DEM - calibrated CA", "DEM - raw CA"]
    xs = []
    for b, c in zip(bars, comps.values(), strict=True):
        ok = np.isfinite(c["dp"].to_numpy(float))
        x, y, lo, hi = _bars(b)
        np.testing.assert_array_equal(y, c["dp"])
        assert ok.sum() >= 6  # the points inside the CA's grid are compared and drawn
        np.testing.assert_allclose(lo[ok], c["dp_low"][ok], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(hi[ok], c["dp_high"][ok], rtol=1e-12, atol=1e-15)
        d, lo_, hi_ = (c[k].to_numpy(float)[ok] for k in ("dp", "dp_low", "dp_high"))
        assert not np.allclose(d - lo_, hi_ - d)  # Newcombe's interval is not symmetric
        xs.append(x - c["D"].to_numpy(float))
    off = np.concatenate([xs[0][:, None], xs[1][:, None]], axis=1)
    assert (off[:, 0] < 0).all() and (off[:, 1] > 0).all()  # side by side in D
    np.testing.assert_allclose(off.sum(axis=1), 0.0, atol=1e-12)  # about the point's D
    assert np.abs(off).max() < 0.05  # near enough to read as the same point
    assert _alpha(bars[1].lines[0]) < 1.0 and _alpha(bars[0].lines[0]) == 1.0
    assert len([ln for ln in ax.get_lines() if np.asarray(ln.get_ydata()).tolist() == [0, 0]]) == 1
    assert ax.get_ylim() == pytest.approx((-1.05, 1.05))


def test_residuals_skip_a_missing_or_empty_comparison():
    c = pd.DataFrame({"D": [2.0, 3.0], "dp": [0.2, -0.1], "dp_low": [-0.1, -0.4],
                      "dp_high": [0.4, 0.05]})  # fmt: skip
    ax = plots.residuals({"ca_calibrated": c.iloc[:0], "ca_raw": c})
    (b,) = _errorbars(ax)
    assert b.get_label() == "DEM - raw CA"
    x, y, lo, hi = _bars(b)
    np.testing.assert_allclose(x, [2.01, 3.01])  # the second comparison's place beside D
    np.testing.assert_array_equal(y, [0.2, -0.1])
    np.testing.assert_allclose(lo, [-0.1, -0.4])
    np.testing.assert_allclose(hi, [0.4, 0.05])
    assert _legend_texts(ax) == ["DEM - raw CA"]
    ax = plots.residuals({"ca_calibrated": None})
    assert not ax.containers and ax.get_legend() is None
