import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.container import ErrorbarContainer

from clog.outcomes import FLOWED, JAMMED, UNSTABLE
from clog.pipeline import figures
from clog.pipeline.stats import Z95, logistic, point_table, wilson
from plot_readers import band as _band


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


def test_each_model_names_its_own_remaining_observable():
    ca, dem = figures.remaining_definition("ca"), figures.remaining_definition("dem", 20.0)
    assert ca != dem  # different observables, never one quantity on one axis
    assert ca == "grains left when the run ends"
    assert dem == "grains inside at t = 20 tau of discharge"
    for unknown in (None, float("nan")):
        assert figures.remaining_definition("dem", unknown) == (
            "grains inside at the scene's t_remaining of discharge"
        )
    with pytest.raises(ValueError, match="unknown model"):
        figures.remaining_definition("lattice")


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


def _ca_and_dem(table):
    """The CA tables (calibrated and raw, as the report draws them) and the DEM's points and
    line posteriors at mu = 0.5, built from the same point table."""
    ca = {"ca_calibrated": table, "ca_raw": table.assign(p_jam=table["p_jam"] * 0.9)}
    dem = table.assign(variant="", runs=table["runs"])
    D = np.linspace(1.0, 4.0, 13)
    curves = pd.DataFrame({"variant": "", "mu": 0.5, "D": D, "p_jam": logistic(D, 2.5, 0.4),
                           "p_jam_low": logistic(D, 2.3, 0.4), "p_jam_high": logistic(D, 2.7, 0.4),
                           "slice": False})  # fmt: skip
    return ca, dem, curves


def test_every_legend_swatch_can_be_seen_on_its_legend(table):
    """The DEM map's white band, white P = 0.5 line and white D50 markers are on a grey legend
    (on the default white face they were invisible); coloured curves, the faded raw CA among
    them, keep the white face."""
    from clog.pipeline.report import plots

    pts = pd.DataFrame({"D": [1.5, 2.5, 3.5], "mu": [0.2, 0.4, 0.6], "p_jam": [1.0, 0.5, 0.0]})
    ax = figures.dem_map(LINES, pts, D_range=(1.0, 4.0), mu_range=(0.0, 0.8))
    leg = ax.get_legend()
    labels = [t.get_text() for t in leg.get_texts()]
    assert r"$D_{50}$ 95 % interval" in labels and "P = 0.5" in labels
    assert np.mean(leg.get_frame().get_facecolor()[:3]) < 0.9  # not white
    _assert_swatches_visible(leg)
    line = pd.DataFrame({"mu": [0.2, 0.5], "D50": [1.9, 2.5], "D50_se": [0.1, 0.2]})
    n = np.arange(1, 51)
    lo, hi = wilson(n // 2, n)
    conv = {m: pd.DataFrame({"n": n, "cpu_s": c * n, "halfwidth": (hi - lo) / 2})
            for m, c in (("CA", 0.01), ("DEM", 10.0))}  # fmt: skip
    ca, dem, curves = _ca_and_dem(table)
    both = plots.model_curves(ca, "D", "p_jam", {"mu": [0.2, 0.8]})
    plots.dem_points(dem, "D", "p_jam", {"mu": [0.5]}, ax=both, curves=curves)
    for ax in (
        figures.pjam_heatmap(table, d50={"CA": line}),
        figures.error_vs_cpu(conv),
        plots.model_curves(ca, "D", "n_out_mean", {"mu": [0.5]}, y_max=200),
        both,
    ):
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


def test_a_short_title_is_left_whole_and_built_text_rounds_long_floats(table):
    for ax in (figures.pjam_heatmap(table, title="short"), figures.dem_map(LINES, title="short")):
        assert ax.get_title() == "short"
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


def _count_draws(t, y_max):
    """Each grain count drawn by the report's curves (the CA's band, the DEM's bars), against D
    and against mu: (column, axes)."""
    from clog.pipeline.report import plots

    ca = {"ca_calibrated": t, "ca_raw": t}
    out = []
    for y in ("n_out_mean", "remaining_mean"):
        for x, at in (("D", {"mu": [0.2, 0.5, 0.8]}), ("mu", {"D": [1.0, 4.0]})):
            ax = plots.model_curves(ca, x, y, at, y_max=y_max)
            plots.dem_points(t, x, y, at, ax=ax, y_max=y_max)
            out.append((y, ax))
    return out


def test_grain_count_intervals_stay_inside_zero_to_n(table):
    t = _wide(table)
    for _, ax in _count_draws(t, 200):
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert bands and bars
        ends = [_band(b)[1:] for b in bands] + [_bars(c)[2:] for c in bars]
        for lo, hi in ends:
            assert lo.min() >= 0.0 and hi.max() <= 200.0
        assert all((hi == 200.0).any() or (lo == 0.0).any() for lo, hi in ends)  # cut, not inside
        for c in bars:  # each end is the normal interval's, cut at 0 and N
            x, yv, lo, hi = _bars(c)
            np.testing.assert_allclose(hi, np.minimum(yv + Z95 * 30.0, 200.0))
            np.testing.assert_allclose(lo, np.maximum(yv - Z95 * 30.0, 0.0))
        # the axis spans [0, N] with a margin: a mean of 0 or N is not drawn on the spine
        assert ax.get_ylim() == pytest.approx((-6.0, 206.0))


def test_grain_counts_without_n_keep_their_normal_upper_end(table):
    t = _wide(table)
    for _, ax in _count_draws(t, None):
        ends = [_band(b)[1:] for b in ax.collections if isinstance(b, PolyCollection)]
        ends += [_bars(c)[2:] for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert len(ends) >= 2
        for lo, hi in ends:  # each upper end the mean's + 1.96 s.e.m.; a count never below zero
            means = hi - Z95 * 30.0
            assert np.isin(np.round(means, 9), [2.0, 3.0, 197.0, 198.0]).all()
            np.testing.assert_allclose(lo, np.maximum(means - Z95 * 30.0, 0.0))
        assert max(hi.max() for _, hi in ends) > 200  # not cut at an N it was not given
        assert ax.get_ylim()[1] > 200  # no N given: the axis is matplotlib's
