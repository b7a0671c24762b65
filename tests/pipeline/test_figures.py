import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.container import ErrorbarContainer

from clog.outcomes import FLOWED, JAMMED, UNSTABLE
from clog.pipeline import figures
from clog.pipeline.stats import Z95, logistic, point_table, wilson


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _realizations(seed=4):
    """Synthetic realizations on a 4 x 3 (D, mu) grid with a known logistic P_jam."""
    rng = np.random.default_rng(seed)
    rows = []
    for D in (1.0, 2.0, 3.0, 4.0):
        for mu in (0.2, 0.5, 0.8):
            p = logistic(D, 1.5 + 2 * mu, 0.4)
            for r in range(30):
                jam = rng.random() < p
                n_out = int(rng.integers(1, 60)) if jam else 200
                outcome = JAMMED if jam else FLOWED
                if r == 29 and D == 2.0:
                    outcome = UNSTABLE
                rows.append(
                    dict(model="ca", variant="", D=D, mu=mu, outcome=outcome, n_out=n_out,
                         remaining=200 - n_out, cpu_s=0.01)
                )  # fmt: skip
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def table():
    return point_table(_realizations(), ["D", "mu"])


def _bars(container):
    """(x, y, y_low, y_high) of an ErrorbarContainer's vertical bars."""
    line, _, (bars,) = container.lines[0], container.lines[1], container.lines[2]
    x, y = line.get_data()
    segs = bars.get_segments()
    lo = np.array([s[:, 1].min() for s in segs])
    hi = np.array([s[:, 1].max() for s in segs])
    return np.asarray(x, float), np.asarray(y, float), lo, hi


def test_pick_spreads_values_and_keeps_the_ends():
    assert figures.pick([3, 1, 2]) == [1.0, 2.0, 3.0]
    got = figures.pick(np.linspace(0, 1, 21), k=4)
    assert len(got) == 4 and got[0] == 0.0 and got[-1] == 1.0
    assert np.all(np.diff(got) > 0.25)


def test_pjam_vs_D_error_bars_are_the_wilson_intervals(table):
    ax = figures.pjam_vs_D(table, mus=[0.2, 0.8])
    conts = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert len(conts) == 2
    for c, mu in zip(conts, (0.2, 0.8), strict=True):
        sub = table[table["mu"] == mu].sort_values("D")
        x, y, lo, hi = _bars(c)
        n = (sub["runs"] - sub["n_unstable"]).to_numpy()
        wl, wh = wilson(sub["n_jammed"].to_numpy(), n)
        assert x.tolist() == sub["D"].tolist()
        np.testing.assert_allclose(y, sub["n_jammed"] / n)
        np.testing.assert_allclose(lo, wl, atol=1e-12)
        np.testing.assert_allclose(hi, wh, atol=1e-12)
    assert ax.get_legend() is not None
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [r"$\mu$ = 0.2", r"$\mu$ = 0.8"]


GOOD_FIT = {"D50": 2.5, "D50_se": 0.1, "width": 0.4, "width_se": 0.1, "ok": True}


def _curves(ax):
    return [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 200]


def test_pjam_vs_D_draws_the_fitted_logistic(table):
    fits = {0.5: GOOD_FIT, 0.2: {**GOOD_FIT, "D50": float("nan")}}
    ax = figures.pjam_vs_D(table, mus=[0.2, 0.5], fits=fits)
    curves = _curves(ax)
    assert len(curves) == 1  # the NaN fit draws nothing
    x, y = curves[0].get_data()
    np.testing.assert_allclose(y, logistic(np.asarray(x), 2.5, 0.4))
    assert x.min() == 1.0 and x.max() == 4.0


@pytest.mark.parametrize(
    "bad",
    [
        {"width": 0.027, "width_se": 14.0},  # the DEM mu = 0.25 "fit": a step, not a curve
        {"ok": False},
        {"D50_se": float("nan")},
        {"width_se": float("inf")},
    ],
)
def test_pjam_vs_D_draws_no_curve_for_an_unusable_fit(table, bad):
    fit = {**GOOD_FIT, **bad}
    ax = figures.pjam_vs_D(table, mus=[0.5], fits={0.5: fit})
    assert _curves(ax) == []
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]  # the points alone
    assert len(c.lines[0].get_xdata()) == 4
    assert figures.usable_logistic(GOOD_FIT) and not figures.usable_logistic(fit)


def test_pjam_vs_D_marks_the_interpolated_crossing_of_a_too_sharp_transition():
    from clog.pipeline.report import transition_fits

    sharp = pd.DataFrame(
        {"model": "dem", "variant": "", "mu": 0.25, "D": [2.46, 3.16, 3.86, 4.55],
         "runs": [18, 60, 18, 18], "n_unstable": 0, "n_jammed": [18, 32, 0, 0], "cpu_s": 1.0}
    )  # fmt: skip
    (f,) = transition_fits(sharp).to_dict("records")
    lo, hi = wilson(sharp["n_jammed"].to_numpy(), sharp["runs"].to_numpy())
    pts = sharp.assign(p_jam=sharp["n_jammed"] / sharp["runs"], p_jam_low=lo, p_jam_high=hi)
    ax = figures.pjam_vs_D(pts, fits={0.25: f})
    assert _curves(ax) == []  # no logistic of width ~0 drawn through the points
    points, cross = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert len(points.lines[0].get_xdata()) == 4
    x, y = (np.asarray(v, float) for v in cross.lines[0].get_data())
    assert x.tolist() == [pytest.approx(f["D50"])] and y.tolist() == [0.5]
    (band,) = cross.lines[2]
    seg = band.get_segments()[0]
    np.testing.assert_allclose(sorted(seg[:, 0]), [f["D50_low"], f["D50_high"]])
    assert f["D50_low"] < f["D50"] < f["D50_high"]
    assert f["method"] == "interpolated" and not figures.usable_logistic(f)


def test_mean_curves_have_95_percent_normal_intervals(table):
    ax = figures.nout_vs_D(table, mus=[0.5])
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    sub = table[table["mu"] == 0.5].sort_values("D")
    x, y, lo, hi = _bars(c)
    np.testing.assert_allclose(y, sub["n_out_mean"])
    np.testing.assert_allclose(hi - y, Z95 * sub["n_out_sem"])
    np.testing.assert_allclose(y - lo, Z95 * sub["n_out_sem"])
    ax = figures.remaining_vs_mu(table, Ds=[1.0, 2.0, 4.0], model="ca")
    conts = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert len(conts) == 3
    x, y, _, _ = _bars(conts[2])
    assert x.tolist() == [0.2, 0.5, 0.8]
    np.testing.assert_allclose(y, table[table["D"] == 4.0].sort_values("mu")["remaining_mean"])


def test_pjam_vs_mu_and_nout_vs_mu_group_by_D(table):
    for fn in (figures.pjam_vs_mu, figures.nout_vs_mu):
        ax = fn(table)
        conts = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert len(conts) == 4  # four D values, all shown
        for c in conts:
            assert len(c.lines[0].get_xdata()) == 3


def test_variants_one_curve_each_and_dollar_signs_are_literal(table):
    t = pd.concat(
        [
            table.assign(variant=""),
            table.assign(variant="noise=$0.1$", n_out_mean=table["n_out_mean"] + 5),
        ]
    )
    ax = figures.variants_vs_D(t, 0.5)
    conts = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert len(conts) == 2
    labels = [tx.get_text() for tx in ax.get_legend().get_texts()]
    assert labels == ["base", r"noise=\$0.1\$"]
    y0, y1 = conts[0].lines[0].get_ydata(), conts[1].lines[0].get_ydata()
    np.testing.assert_allclose(np.asarray(y1) - np.asarray(y0), 5.0)
    ax.figure.canvas.draw()  # mathtext would fail on an unescaped, unbalanced label


def test_pjam_difference_bars_are_the_given_interval():
    diff = pd.DataFrame(
        {
            "D": [2.0, 3.0, 2.0],
            "mu": [0.1, 0.1, 0.4],
            "dp": [0.1, -0.2, np.nan],
            "dp_low": [-0.1, -0.5, np.nan],
            "dp_high": [0.3, 0.05, np.nan],
        }
    )
    ax = figures.pjam_difference(diff)
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]  # NaN row dropped
    x, y, lo, hi = _bars(c)
    assert x.tolist() == [2.0, 3.0]
    np.testing.assert_allclose(lo, [-0.1, -0.5])
    np.testing.assert_allclose(hi, [0.3, 0.05])


CAL = pd.DataFrame(
    {"D50_ca": [2.0, 3.0, 4.0], "D50_ca_se": [0.1] * 3, "D50_dem": [3.0, 4.5, 6.0],
     "D50_dem_se": [0.2] * 3}
)  # fmt: skip
CAL_FIT = {"slope": 1.5, "slope_se": 0.1, "intercept": 0.0, "intercept_se": 0.2}


def _calibration_line(ax):
    """(line, its legend label) of the calibration line (50 points), if drawn."""
    legend = [t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 50]
    for ln in lines:
        assert ln.get_label() in legend  # it is in the legend
    return [(ln, ln.get_label()) for ln in lines]


def test_d50_calibration_line_is_the_fit():
    ax = figures.d50_calibration(CAL, {**CAL_FIT, "n": 3, "dof": 1})
    ((line, label),) = _calibration_line(ax)
    x, y = line.get_data()
    np.testing.assert_allclose(y, 1.5 * np.asarray(x))
    assert label.count(r"$\pm$") == 2  # slope and intercept with their errors
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert c.has_xerr and c.has_yerr


def test_d50_calibration_claims_no_error_from_two_points_and_no_line_from_one():
    two = CAL.iloc[:2]
    # even when handed errors (a chi-squared fit with 0 degrees of freedom), two points get the
    # line through them and no parameter errors
    ax = figures.d50_calibration(two, CAL_FIT)
    ((line, label),) = _calibration_line(ax)
    x, y = line.get_data()
    np.testing.assert_allclose(y, 1.5 * np.asarray(x))
    assert r"$\pm$" not in label
    assert "2 points: no error estimate, nothing to validate the line" in label
    ax.figure.canvas.draw()  # the label is valid mathtext
    ax = figures.d50_calibration(CAL.iloc[:1], {**CAL_FIT, "n": 1})
    assert _calibration_line(ax) == []


def test_remaining_panels_name_their_own_observable(table):
    ca = figures.remaining_vs_mu(table, model="ca")
    dem = figures.remaining_vs_mu(table, model="dem", t_remaining=20.0)
    ca_label, dem_label = (" ".join(a.get_ylabel().split()) for a in (ca, dem))  # wrapped
    assert ca_label != dem_label
    assert ca_label.startswith("CA: ") and "grains left when the run ends" in ca_label
    assert dem_label.startswith("DEM: ")
    assert "grains inside at t = 20 tau of discharge" in dem_label
    assert "CA" in ca.get_title() and "DEM" in dem.get_title()


def test_error_vs_cpu_reference_falls_as_one_over_sqrt_n():
    n = np.arange(1, 101)
    lo, hi = wilson(n // 2, n)
    conv = {"CA": pd.DataFrame({"n": n, "cpu_s": 0.01 * n, "halfwidth": (hi - lo) / 2})}
    ax = figures.error_vs_cpu(conv)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    data, ref = ax.get_lines()
    np.testing.assert_allclose(data.get_xdata(), 0.01 * n)
    x, y = (np.asarray(v, float) for v in ref.get_data())
    slope = np.diff(np.log(y)) / np.diff(np.log(x))
    np.testing.assert_allclose(slope, -0.5)
    assert x[0] == pytest.approx(0.1) and x[-1] == pytest.approx(1.0)  # from the 10th run on
    assert y[-1] == pytest.approx((hi[-1] - lo[-1]) / 2)


def test_error_vs_cpu_draws_the_total_error_at_or_above_the_statistical_one():
    n = np.arange(1, 201)
    lo, hi = wilson(n // 2, n)
    hw = (hi - lo) / 2
    conv = {
        "CA": pd.DataFrame({"n": n, "cpu_s": 0.01 * n, "halfwidth": hw, "bias": 0.08,
                            "total": np.hypot(hw, 0.08)}),
        "DEM": pd.DataFrame({"n": n, "cpu_s": 10.0 * n, "halfwidth": hw}),
    }  # fmt: skip
    ax = figures.error_vs_cpu(conv)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    total = lines["CA: total"]
    assert total.get_linestyle() == "--"
    y = np.asarray(total.get_ydata(), float)
    assert (y >= hw - 1e-12).all() and (y >= 0.08 - 1e-12).all()
    assert y[-1] == pytest.approx(np.hypot(hw[-1], 0.08))
    assert "DEM: total" not in lines  # no total column: nothing claimed
    floor = [c for c in ax.collections if len(c.get_segments())]
    assert len(floor) == 1 and floor[0].get_segments()[0][0][1] == pytest.approx(0.08)


def test_pjam_models_vs_D_draws_the_dem_points_and_each_ca_curve():
    D = np.array([2.0, 2.5, 3.0])
    k, n = np.array([9, 5, 1]), np.array([10, 10, 10])
    lo, hi = wilson(k, n)
    dem = pd.DataFrame({"D": D, "p_jam": k / n, "p_jam_low": lo, "p_jam_high": hi})
    grid = np.arange(1.0, 4.01, 0.5)
    raw = pd.DataFrame({"D": grid, "p_jam": logistic(grid, 2.2, 0.3)})
    cal = pd.DataFrame({"D": grid, "p_jam": logistic(grid, 2.5, 0.3), "p_jam_low": 0.0,
                        "p_jam_high": 1.0})  # fmt: skip
    ax = figures.pjam_models_vs_D(dem, {"raw CA": raw, "calibrated CA": cal, "none": None})
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert "raw CA" in labels and "calibrated CA" in labels and "none" not in labels
    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert len(bars) == 1
    np.testing.assert_allclose(bars[0].lines[0].get_ydata(), k / n)
    assert len(ax.collections) >= 1  # the calibrated CA's band (the raw one has no interval)


def test_pjam_residuals_offsets_the_models_and_keeps_their_intervals():
    D = np.array([2.0, 2.5, 3.0])
    res = {
        "raw CA": pd.DataFrame({"D": D, "dp": [0.3, 0.2, 0.1], "dp_low": [0.1, 0.0, -0.1],
                                "dp_high": [0.5, 0.4, 0.3]}),
        "calibrated CA": pd.DataFrame({"D": D, "dp": [0.05, -0.02, 0.0]}),
    }  # fmt: skip
    ax = figures.pjam_residuals(res)
    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert [b.get_label() for b in bars] == ["raw CA", "calibrated CA"]
    x0 = np.asarray(bars[0].lines[0].get_xdata(), float)
    x1 = np.asarray(bars[1].lines[0].get_xdata(), float)
    assert (x0 < D).all() and (x1 > D).all() and np.allclose((x0 + x1) / 2, D)
    np.testing.assert_allclose(bars[1].lines[0].get_ydata(), res["calibrated CA"]["dp"])


def test_grains_draws_discs_arch_and_forces():
    pos = np.array([[-0.5, 0.5], [0.5, 0.5], [0.0, 1.4], [3.0, 9.0]])
    walls = np.array([[-1.0, 0.0, -10.0, 15.6], [1.0, 0.0, 10.0, 15.6]])
    snap = {
        "pos": pos,
        "radius": np.full(4, 0.5),
        "alive": np.array([True, True, True, False]),
        "pairs": np.array([[0, 1], [0, 2], [0, -1], [1, -2]]),
        "fn": np.array([4.0, 1.0, 2.0, 2.0]),
        "walls": walls,
    }
    ax = figures.grains(snap, arch=[0, 1])
    (discs,) = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    assert len(discs.get_offsets()) == 3  # the grain that left is not drawn
    fc = discs.get_facecolor()
    assert fc[0][0] > 0.8 and fc[0][1] < 0.2 and fc[2][0] < 0.8  # arch grains red
    lines = [c for c in ax.collections if isinstance(c, LineCollection)]
    wall_lc, force_lc = lines
    assert len(wall_lc.get_segments()) == 2
    segs = force_segments = force_lc.get_segments()
    assert len(force_segments) == 4
    np.testing.assert_allclose(segs[0], [[-0.5, 0.5], [0.5, 0.5]])
    # the wall contact ends on the wall: the foot of the perpendicular from the centre
    a, b = walls[0, :2], walls[0, 2:]
    foot = segs[2][1]
    assert abs(np.cross(b - a, foot - a)) < 1e-9
    assert np.dot(segs[2][0] - foot, b - a) == pytest.approx(0.0, abs=1e-9)
    lw = force_lc.get_linewidths()  # proportional to the force, the widest at the largest
    np.testing.assert_allclose(lw, figures.FORCE_LW_MAX * np.array([4.0, 1.0, 2.0, 2.0]) / 4.0)


def test_pjam_heatmap_keeps_its_signature_and_overlays_lines(table, tmp_path):
    line = pd.DataFrame({"mu": [0.2, 0.5], "D50": [1.9, 2.5], "D50_se": [0.1, 0.2]})
    ax = figures.pjam_heatmap(table, d50={"CA": line})
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert np.asarray(c.lines[0].get_xdata()).tolist() == [1.9, 2.5]
    figures.save(ax, tmp_path / "h.png")
    assert (tmp_path / "h.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


@pytest.mark.parametrize("centres", [[1.0, 1.25, 1.5, 1.75], [2.0, 3.0, 5.0], [0.0, 0.05]])
def test_cell_edges_are_those_of_pcolormesh_nearest_shading(centres):
    c = np.array(centres)
    mesh = plt.gca().pcolormesh(c, [0.0, 1.0], np.zeros((2, c.size)), shading="nearest")
    np.testing.assert_allclose(figures.cell_edges(c, 9.0), mesh.get_coordinates()[0, :, 0])


def test_cell_edges_of_one_centre_take_the_lone_half_width():
    np.testing.assert_allclose(figures.cell_edges([3.0], 0.125), [2.875, 3.125])


@pytest.mark.parametrize("Ds", [[1.0, 1.5, 2.0], [1.0, 2.0, 4.0], [2.5]])
def test_pjam_heatmap_paints_each_point_on_its_own_cell(Ds):
    mus = [0.0, 0.1, 0.2, 0.3]
    rows = [(D, mu, (i * 7 + j) % 5 / 4) for i, D in enumerate(Ds) for j, mu in enumerate(mus)]
    t = pd.DataFrame(rows, columns=["D", "mu", "p_jam"]).sample(frac=1.0, random_state=2)
    t.loc[t.index[0], "p_jam"] = np.nan  # a point without an estimate stays blank
    ax = figures.pjam_heatmap(t)
    (im,) = ax.images
    z = np.ma.filled(np.ma.asarray(im.get_array(), dtype=float), np.nan)
    want = t.pivot_table(index="mu", columns="D", values="p_jam", dropna=False)
    np.testing.assert_array_equal(z, want.to_numpy(float))
    assert im.norm.vmin == 0 and im.norm.vmax == 1
    x0, x1 = figures.cell_edges(Ds, 0.125)[[0, -1]]
    y0, y1 = figures.cell_edges(mus, 0.025)[[0, -1]]
    np.testing.assert_allclose(im.get_extent(), [x0, x1, y0, y1])
    # a point's colour is found at its (D, mu): the image maps data to cells as drawn
    for D, mu, p in t[["D", "mu", "p_jam"]].itertuples(index=False):
        col = np.searchsorted(figures.cell_edges(Ds, 0.125), D) - 1
        assert np.array_equal(z[mus.index(mu), col], p, equal_nan=True)


def test_the_maps_grid_is_pandas_pivot_table_and_a_mapping_draws_the_frames_map():
    """grid_of lays a table out as ``pivot_table(index="mu", columns="D", dropna=False)`` does:
    repeated points averaged, NaN skipped, a cell without points or a width whose points all
    lack an estimate kept blank; the map drawn from a mapping of arrays is the frame's."""
    rng = np.random.default_rng(3)
    n = 300
    t = pd.DataFrame(
        {
            "D": rng.choice([1.0, 1.25, 2.0, 3.5, 7.0], n),
            "mu": rng.choice([0.0, 0.05, 0.5, 1.0], n),
            "p_jam": np.where(rng.random(n) < 0.2, np.nan, rng.random(n)),
        }
    )
    t.loc[t["D"] == 7.0, "p_jam"] = np.nan  # a width without any estimate
    t = t[~((t["D"] == 1.25) & (t["mu"] == 0.5))]  # a cell without points
    Ds, mus, z = figures.grid_of(t["D"], t["mu"], t["p_jam"])
    want = t.pivot_table(index="mu", columns="D", values="p_jam", dropna=False)
    assert Ds.tolist() == want.columns.tolist() and mus.tolist() == want.index.tolist()
    np.testing.assert_allclose(z, want.to_numpy(float), rtol=1e-14)
    assert np.isnan(z[mus.tolist().index(0.5), 1]) and np.isnan(z[:, -1]).all()
    a = figures.pjam_heatmap(t)
    b = figures.pjam_heatmap({c: t[c].to_numpy() for c in t.columns})
    za, zb = (np.ma.filled(np.ma.asarray(x.images[0].get_array(), float), np.nan) for x in (a, b))
    np.testing.assert_array_equal(za, zb)
    assert a.images[0].get_extent() == b.images[0].get_extent()


def test_d50_difference_plots_each_friction_with_its_error():
    d50 = pd.DataFrame(
        {"mu": [0.4, 0.2, 0.6], "dD50": [0.3, -0.1, np.nan], "dD50_se": [0.1, 0.2, 0.1]}
    )
    ax = figures.d50_difference(d50)
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    x, y, lo, hi = _bars(c)
    assert x.tolist() == [0.2, 0.4]
    np.testing.assert_allclose(lo, [-0.3, 0.2])
    np.testing.assert_allclose(hi, [0.1, 0.4])


def test_pjam_heatmap_draws_an_interval_line_as_asymmetric_bars(table):
    line = pd.DataFrame(
        {"mu": [0.2, 0.5], "D50": [1.9, 2.5], "D50_low": [1.7, 2.4], "D50_high": [2.0, 2.9]}
    )
    ax = figures.pjam_heatmap(table, d50={"DEM": line})
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    (bars,) = c.lines[2]
    ends = [sorted(s[:, 0]) for s in bars.get_segments()]
    np.testing.assert_allclose(ends, [[1.7, 2.0], [2.4, 2.9]])


LINES = pd.DataFrame(
    {"mu": [0.6, 0.2], "D50": [3.0, 2.0], "D50_low": [2.8, 1.9], "D50_high": [3.1, 2.2],
     "width": [0.4, 0.2]}
)  # fmt: skip


def test_transition_surface_joins_the_frictions_linearly_and_never_extrapolates():
    D, mu = np.array([1.5, 2.0, 3.0]), np.array([0.1, 0.2, 0.4, 0.6, 0.7])
    z = figures.transition_surface(LINES, D, mu)
    assert z.shape == (5, 3)
    assert np.isnan(z[[0, 4]]).all()  # outside 0.2..0.6
    np.testing.assert_allclose(z[1], logistic(D, 2.0, 0.2))
    np.testing.assert_allclose(z[2], logistic(D, 2.5, 0.3))  # halfway: D50 2.5, width 0.3
    np.testing.assert_allclose(z[3], logistic(D, 3.0, 0.4))
    assert np.isnan(figures.transition_surface(LINES.iloc[:1], D, mu)).all()


def test_dem_map_draws_the_surface_its_half_line_and_the_points():
    from matplotlib.collections import PathCollection, QuadMesh

    pts = pd.DataFrame({"D": [1.5, 2.5, 3.5], "mu": [0.2, 0.4, 0.6], "p_jam": [1.0, 0.5, 0.0]})
    ax = figures.dem_map(LINES, pts, D_range=(1.0, 4.0), mu_range=(0.0, 0.8))
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    z = np.ma.filled(mesh.get_array(), np.nan)
    assert np.isfinite(z).any() and np.nanmin(z) >= 0 and np.nanmax(z) <= 1
    assert mesh.norm.vmin == 0 and mesh.norm.vmax == 1  # the CA map's colour scale
    (half,) = [ln for ln in ax.lines if ln.get_label() == "P = 0.5"]
    x, y = half.get_data()
    np.testing.assert_allclose(x, np.interp(y, [0.2, 0.6], [2.0, 3.0]))
    assert y.min() == pytest.approx(0.2) and y.max() == pytest.approx(0.6)
    (sc,) = [c for c in ax.collections if isinstance(c, PathCollection)]
    np.testing.assert_allclose(sc.get_offsets(), pts[["D", "mu"]].to_numpy())
    np.testing.assert_allclose(sc.get_array(), pts["p_jam"])
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    np.testing.assert_allclose(c.lines[0].get_xdata(), [2.0, 3.0])  # D50 per friction, sorted


def test_dem_map_of_one_friction_draws_only_its_half_point():
    from matplotlib.collections import QuadMesh

    ax = figures.dem_map(LINES.iloc[:1])
    assert not [c for c in ax.collections if isinstance(c, QuadMesh)]
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert c.lines[0].get_xdata().tolist() == [3.0]
    (bars,) = c.lines[2]
    np.testing.assert_allclose(sorted(bars.get_segments()[0][:, 0]), [2.8, 3.1])


def test_posterior_curve_is_the_median_logistic_with_the_interval_at_one_half():
    _, ax = plt.subplots()
    row = {"D50": 3.0, "D50_low": 2.8, "D50_high": 3.1, "width": 0.4}
    figures.posterior_curve(ax, row, (1.0, 5.0), label="post")
    (curve,) = [ln for ln in ax.lines if ln.get_label() == "post"]
    x, y = curve.get_data()
    np.testing.assert_allclose(y, logistic(x, 3.0, 0.4))
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    (bars,) = c.lines[2]
    seg = bars.get_segments()[0]
    np.testing.assert_allclose(sorted(seg[:, 0]), [2.8, 3.1])
    np.testing.assert_allclose(seg[:, 1], [0.5, 0.5])


def test_count_intervals_never_reach_below_zero():
    from clog.pipeline.figures import _interval

    t = pd.DataFrame({"n_out_mean": [5.0, 100.0], "n_out_sem": [10.0, 10.0]})
    lo, hi = _interval(t, "n_out_mean")
    assert lo.tolist() == [0.0, pytest.approx(100 - 19.59964)]
    assert hi.tolist() == pytest.approx([5 + 19.59964, 100 + 19.59964])


def test_a_noisy_half_line_gets_a_few_labels_on_its_longest_pieces():
    """A map of one run per point: P_jam is 0 or 1 at random, its 0.5 contour hundreds of
    pieces; the labels go on the longest few, each on one of them. A smooth map keeps
    matplotlib's own labels."""
    rng = np.random.default_rng(4)
    D, mu = np.meshgrid(np.arange(1.0, 6.0, 0.05), np.arange(0.0, 1.0, 0.05))
    smooth = 1 / (1 + np.exp(-(D - 3.0) / 0.3))
    noisy = (rng.random(D.shape) < smooth).astype(float)
    for z, few in ((smooth, False), (noisy, True)):
        _, ax = plt.subplots()
        cs = ax.contour(D, mu, z, levels=[0.5])
        pieces = [s for s in cs.allsegs[0] if len(s)]
        figures._label_half_line(ax, cs)
        labels = cs.labelTexts
        assert labels and all(t.get_text() == "0.5" for t in labels)
        if few:
            assert len(pieces) > 50 and len(labels) <= figures.MAX_HALF_LABELS
            longest = sorted(pieces, key=len)[-figures.MAX_HALF_LABELS :]
            for t in labels:  # each on one of the longest pieces (the nearest vertex is one)
                x, y = t.get_position()
                gap = [np.hypot(s[:, 0] - x, s[:, 1] - y).min() for s in pieces]
                assert any(pieces[int(np.argmin(gap))] is s for s in longest)
        else:
            assert len(pieces) <= figures.MAX_HALF_LABELS
        plt.close(ax.figure)
    table = pd.DataFrame({"D": D.ravel(), "mu": mu.ravel(), "p_jam": noisy.ravel()})
    for runs, drawn in ((None, True), (figures.HALF_LINE_MIN_RUNS, True), (1, False)):
        t = table if runs is None else table.assign(runs=runs)
        ax = figures.pjam_heatmap(t)  # the map labels its half line so, if it draws it
        half = [c for c in ax.collections if hasattr(c, "labelTexts")]
        if drawn:
            (cs,) = half
            assert 1 <= len(cs.labelTexts) <= figures.MAX_HALF_LABELS
        else:  # one run per point: each estimate is 0 or 1, and no line traces their noise
            assert half == []
        plt.close(ax.figure)


# -- legends, titles, grain counts ---------------------------------------------------------------
def _swatch_colours(handle):
    """RGBA colours a legend swatch draws (line, marker face and edge, patch or collection face
    and edge), composited later over the legend's face."""
    from matplotlib.colors import to_rgba
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    out = []
    if isinstance(handle, Line2D):
        if handle.get_linestyle() not in ("None", "none", "") and handle.get_linewidth() > 0:
            out.append(handle.get_color())
        if handle.get_marker() not in (None, "None", "none", ""):
            out += [handle.get_markerfacecolor(), handle.get_markeredgecolor()]
    elif isinstance(handle, Patch):
        out.append(handle.get_facecolor())
        if handle.get_linewidth():
            out.append(handle.get_edgecolor())
    else:
        out += list(np.asarray(handle.get_facecolor()).reshape(-1, 4)[:1])
        if np.asarray(handle.get_linewidths()).reshape(-1)[:1].sum() > 0:
            out += list(np.asarray(handle.get_edgecolor()).reshape(-1, 4)[:1])
    return [to_rgba(c) for c in out if not (isinstance(c, str) and c == "none")]


def _assert_swatches_visible(leg):
    from matplotlib.colors import to_rgba

    face = np.asarray(to_rgba(leg.get_frame().get_facecolor()))[:3]
    assert leg.legend_handles
    for h, text in zip(leg.legend_handles, leg.get_texts(), strict=True):
        seen = []
        for c in map(np.asarray, _swatch_colours(h)):
            over = c[3] * c[:3] + (1 - c[3]) * face  # the swatch as drawn on the face
            seen.append(np.abs(over - face).max())
        assert seen and max(seen) > 0.15, f"{text.get_text()!r} is invisible on its legend"


def test_every_legend_swatch_can_be_seen_on_its_legend(table):
    """The DEM map's white band, white P = 0.5 line and white D50 markers are on a grey legend
    (on the default white face they were invisible); coloured curves keep the white face."""
    pts = pd.DataFrame({"D": [1.5, 2.5, 3.5], "mu": [0.2, 0.4, 0.6], "p_jam": [1.0, 0.5, 0.0]})
    ax = figures.dem_map(LINES, pts, D_range=(1.0, 4.0), mu_range=(0.0, 0.8))
    leg = ax.get_legend()
    labels = [t.get_text() for t in leg.get_texts()]
    assert r"$D_{50}$ 95 % interval" in labels and "P = 0.5" in labels
    assert np.mean(leg.get_frame().get_facecolor()[:3]) < 0.9  # not white
    _assert_swatches_visible(leg)
    line = pd.DataFrame({"mu": [0.2, 0.5], "D50": [1.9, 2.5], "D50_se": [0.1, 0.2]})
    for ax in (figures.pjam_heatmap(table, d50={"CA": line}), figures.nout_vs_D(table)):
        _assert_swatches_visible(ax.get_legend())
        assert ax.get_legend().get_frame().get_facecolor()[:3] == (1.0, 1.0, 1.0)
    ax.figure.canvas.draw()


def test_a_white_swatch_moves_its_legend_onto_grey():
    _, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], color="w", label="white line")
    ax.fill_between([0, 1], [0, 1], color="w", alpha=0.3, label="white band")
    leg = figures.legend(ax)
    assert leg.get_frame().get_facecolor()[:3] != (1.0, 1.0, 1.0)
    _assert_swatches_visible(leg)


LONG = (
    "CA P_jam: mu_shape=1, p_geo=0.061885, p_rough=0.443746, span_gain=2.34834, "
    "span_max0=2.59753, span_width=0.908657, mu_c=0.53, $D_{50}(\\mu)$ of the DEM mapped to CA "
    "units, calibrated on 6 frictions, 88200 realizations"
)


def test_long_titles_wrap_to_their_panels_and_stay_in_the_figure(table):
    assert len(LONG) >= 200
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    for ax in axes:
        figures.pjam_heatmap(table, ax=ax, title=LONG)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [ax.title.get_window_extent(r) for ax in axes]
    page = fig.bbox
    for ax, b in zip(axes, boxes, strict=True):
        assert ax.title.get_text().count("\n") >= 2  # wrapped, the words kept
        assert " ".join(ax.title.get_text().split()) == LONG
        assert "$D_{50}(\\mu)$" in ax.title.get_text()  # a math span is never broken
        assert page.x0 <= b.x0 and b.x1 <= page.x1 and page.y0 <= b.y0 and b.y1 <= page.y1
        assert b.width <= ax.get_window_extent(r).width * 1.001  # no wider than its axes
    assert boxes[0].x1 < boxes[1].x0  # side by side, no overlap


def test_a_short_title_is_left_whole_and_labels_round_long_floats(table):
    ax = figures.nout_vs_D(table, title="short")
    assert ax.get_title() == "short"
    t = table.assign(mu=table["mu"] + 0.0061885)
    ax = figures.nout_vs_D(t, mus=[0.2061885])
    assert [x.get_text() for x in ax.get_legend().get_texts()] == [r"$\mu$ = 0.2062"]
    assert figures.remaining_definition("dem", 20.123456) == (
        "grains inside at t = 20.12 tau of discharge"
    )
    assert figures.round_floats("p_geo=0.061885, n=200, D=10.25") == "p_geo=0.06189, n=200, D=10.25"


def _wide(table, n=200):
    """The table with intervals that cross 0 and N: the means near the ends, the errors large."""
    t = table.copy()
    t["n_out_mean"] = np.where(t["D"] >= 3, n - 2.0, 3.0)
    t["n_out_sem"] = 30.0
    t["remaining_mean"] = n - t["n_out_mean"]
    t["remaining_sem"] = 30.0
    return t


@pytest.mark.parametrize("where", ["keyword", "column"])
def test_grain_count_intervals_stay_inside_zero_to_n(table, where):
    t = _wide(table)
    kw = {"n_grains": 200} if where == "keyword" else {}
    if where == "column":
        t["n_grains"] = 200
    draws = [
        ("n_out_mean", figures.nout_vs_D(t, **kw)),
        ("n_out_mean", figures.nout_vs_mu(t, **kw)),
        ("remaining_mean", figures.remaining_vs_mu(t, model="ca", **kw)),
        ("n_out_mean", figures.variants_vs_D(t.assign(variant=""), 0.5, **kw)),
    ]
    for y, ax in draws:
        bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert bars
        for c in bars:
            _, yv, lo, hi = _bars(c)
            assert lo.min() >= 0.0 and hi.max() <= 200.0
            assert (hi == 200.0).any() or (lo == 0.0).any()  # cut, not merely inside
        bottom = 0.0 if y == "n_out_mean" else -4.0
        assert ax.get_ylim() == pytest.approx((bottom, 204.0))
    lo, hi = figures._interval(t, "n_out_mean", 200)
    assert (hi <= 200).all() and (lo >= 0).all()
    assert np.isclose(hi, np.minimum(t["n_out_mean"] + Z95 * 30.0, 200)).all()


def test_grain_counts_without_n_keep_their_normal_upper_end(table):
    t = _wide(table)
    ax = figures.nout_vs_D(t, mus=[0.5])
    (c,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    _, yv, lo, hi = _bars(c)
    np.testing.assert_allclose(hi, yv + Z95 * 30.0)
    assert ax.get_ylim()[1] > 200  # no N given: the axis is matplotlib's
