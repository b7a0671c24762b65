import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.patches import FancyBboxPatch

from clog import dem
from clog.dem.protocol import Y_EXIT, lattice_sites
from clog.pipeline import figures, scene_figures


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _snapshot():
    """Four grains (one gone) on a funnel of orifice 2 d, with grain and wall contacts [m g]."""
    return {
        "pos": np.array([[-0.5, 0.5], [0.5, 0.5], [0.0, 1.4], [3.0, 9.0]]),
        "radius": np.full(4, 0.5),
        "alive": np.array([True, True, True, False]),
        "pairs": np.array([[0, 1], [0, 2], [0, -1], [1, -2]]),
        "fn": np.array([37.3, 12.0, 20.0, 6.5]),
        "walls": np.array([[-1.0, 0.0, -10.0, 15.6], [1.0, 0.0, 10.0, 15.6]]),
    }


def _inside(fig, artists):
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    page = fig.bbox
    for a in artists:
        b = a.get_window_extent(r)
        assert page.x0 - 1 <= b.x0 and b.x1 <= page.x1 + 1, a
        assert page.y0 - 1 <= b.y0 and b.y1 <= page.y1 + 1, a


def test_the_force_key_names_round_forces_at_widths_proportional_to_them():
    snap = _snapshot()
    ax = figures.grains(snap, arch=[0, 1])
    (force_lc,) = [c for c in ax.collections if isinstance(c, LineCollection)][1:]
    f_max = snap["fn"].max()
    drawn = force_lc.get_linewidths() / np.array([37.3, 12.0, 20.0, 6.5])
    np.testing.assert_allclose(drawn, figures.FORCE_LW_MAX / f_max)  # width = k f
    key = ax.get_legend()
    assert key.get_title().get_text() == "normal force [m g]"
    values = np.array([float(t.get_text()) for t in key.get_texts()])
    assert values.tolist() == [10.0, 20.0, 30.0]  # round, at most the largest force
    widths = np.array([h.get_linewidth() for h in key.legend_handles])
    np.testing.assert_allclose(widths / values, figures.FORCE_LW_MAX / f_max)  # the same k
    assert all(h.get_color() == "k" for h in key.legend_handles)
    _inside(ax.figure, [key])


@pytest.mark.parametrize("f_max", [0.004, 0.7, 1.0, 9.9, 47.0, 1234.0])
def test_force_key_values_are_three_round_forces_up_to_the_largest(f_max):
    v = figures.force_key_values(f_max)
    assert len(v) == 3 and v == sorted(v) and 0 < v[0] and v[-1] <= f_max
    assert v[-1] >= f_max / 2  # the widest key line is near the widest drawn
    step = np.diff(v)
    np.testing.assert_allclose(step, step[0])
    mant = step[0] / 10 ** math.floor(math.log10(step[0]))
    assert any(np.isclose(mant, m) for m in (1, 2, 2.5, 5))


def test_grains_without_forces_has_no_key_and_honours_given_limits():
    ax = figures.grains(_snapshot(), forces=False, xlim=(-12, 12), ylim=(-3, 18))
    assert ax.get_legend() is None
    ax.figure.canvas.draw()
    assert ax.get_xlim() == (-12, 12) and ax.get_ylim() == (-3, 18)


def test_a_ca_and_a_dem_panel_share_one_scale():
    from clog import ca
    from clog.outcomes import JAMMED

    p = ca.CAParams(D=3.0, mu=0.6)
    for k in range(1, 50):
        r = ca.run_realization(p, np.array([k, 2, 3, 4], dtype=np.uint64), record=True)
        if r.outcome == JAMMED:
            break
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 6.4), constrained_layout=True)
    ca.plot_state(r, ax=left)
    figures.grains(_snapshot(), [0, 1], ax=right)
    own = [left.get_xlim(), left.get_ylim(), right.get_xlim(), right.get_ylim()]
    xlim, ylim = figures.shared_limits(left, right)
    fig.canvas.draw()
    assert left.get_xlim() == right.get_xlim() == xlim
    assert left.get_ylim() == right.get_ylim() == ylim
    assert xlim == (min(own[0][0], own[2][0]), max(own[0][1], own[2][1]))  # the union
    assert ylim == (min(own[1][0], own[3][0]), max(own[1][1], own[3][1]))
    assert left.get_aspect() == right.get_aspect() == 1.0
    # a view both models are given
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 6.4), constrained_layout=True)
    ca.plot_state(r, ax=a, xlim=(-9, 9), ylim=(-2.5, 12))
    figures.grains(_snapshot(), ax=b, xlim=(-9, 9), ylim=(-2.5, 12))
    fig.canvas.draw()
    assert a.get_xlim() == b.get_xlim() == (-9, 9)
    assert a.get_ylim() == b.get_ylim() == (-2.5, 12)
    pa, pb = a.get_window_extent(), b.get_window_extent()
    assert pa.width == pytest.approx(pb.width, rel=1e-6)  # one scale: 1 d the same length
    assert pa.height == pytest.approx(pb.height, rel=1e-6)


def _lines(ax, gid):
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


@pytest.mark.parametrize("D, angle", [(3.0, 60.0), (5.0, 75.0)])
def test_the_silo_is_drawn_from_its_scene(D, angle):
    scene = dem.Scene(D=D, wall_angle_deg=angle)
    ax = figures.silo_scene(scene)
    walls = _lines(ax, "wall")
    assert len(walls) == 2
    for w, side in zip(sorted(walls, key=lambda w: min(w.get_xdata())), (-1, 1), strict=True):
        x, y = (np.asarray(v, float) for v in w.get_data())
        bottom, top = np.argmin(y), np.argmax(y)
        assert (x[bottom], y[bottom]) == pytest.approx((side * D / 2, 0.0))
        assert y[top] == pytest.approx(scene.wall_height)
        run = abs(x[top] - x[bottom])
        assert math.degrees(math.atan2(y[top] - y[bottom], run)) == pytest.approx(angle)
        assert np.sign(x[top] - x[bottom]) == side  # up and outward
    (shutter,) = _lines(ax, "shutter")
    assert sorted(shutter.get_xdata()) == pytest.approx([-D / 2, D / 2])
    assert list(shutter.get_ydata()) == [0.0, 0.0]
    (exit_line,) = _lines(ax, "exit")
    assert set(exit_line.get_ydata()) == {Y_EXIT}
    assert len(_lines(ax, "lid")) == 1
    (grains,) = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    xs, ys = lattice_sites(scene)
    np.testing.assert_allclose(grains.get_offsets(), np.c_[xs, ys])
    assert len(xs) == scene.n_grains
    texts = " | ".join(t.get_text() for t in ax.texts)
    assert f"D = {D:g} d" in texts and f"{angle:g}°" in texts
    assert f"wall height {scene.wall_height:g} d" in texts
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert f"{scene.n_grains} grains, initial lattice" in legend
    _inside(ax.figure, [ax.title, ax.get_legend(), *ax.texts])


def test_a_flat_bottomed_silo_has_a_floor_and_no_wall_angle():
    scene = dem.FlowScene(silo="flat", D=4.0, width=24.0, wall_height=30.0, n_grains=150,
                          sigma=0.5)  # fmt: skip
    ax = figures.silo_scene(scene)
    walls = [np.asarray(w.get_xydata(), float) for w in _lines(ax, "wall")]
    floor = [w for w in walls if np.allclose(w[:, 1], 0.0)]
    sides = [w for w in walls if np.allclose(w[0, 0], w[1, 0])]
    assert sorted(sorted(abs(w[:, 0])) for w in floor) == [[2.0, 12.0], [2.0, 12.0]]
    assert sorted(w[0, 0] for w in sides) == [-12.0, 12.0]
    assert all(w[:, 1].max() == 30.0 for w in sides)
    texts = " | ".join(t.get_text() for t in ax.texts)
    assert "width 24 d" in texts and "°" not in texts


def test_the_workflow_draws_one_box_per_stage_and_greys_those_not_run():
    ax = figures.workflow(stages={"screen", "refine"})
    boxes = {p.get_gid(): p for p in ax.patches if isinstance(p, FancyBboxPatch)}
    keys = [k for k, *_ in figures.WORKFLOW]
    assert list(boxes) == [f"stage:{k}" for k in keys] and len(keys) == 5
    texts = {t.get_gid(): t for t in ax.texts}
    for key, name, command, text in figures.WORKFLOW:
        assert " ".join(texts[f"name:{key}"].get_text().split()) == name
        assert texts[f"command:{key}"].get_text() == command
        assert " ".join(texts[f"text:{key}"].get_text().split()) == text
        run = key in ("screen", "refine")
        face = boxes[f"stage:{key}"].get_facecolor()
        want = scene_figures.STAGE_RUN if run else scene_figures.STAGE_NOT_RUN
        assert face == pytest.approx(matplotlib.colors.to_rgba(want["face"]))
        assert (f"not-run:{key}" in texts) is not run
    names = [texts[f"name:{k}"].get_text() for k in keys]
    assert "CA screen" in names[0] and "report" in names[-1]
    _inside(ax.figure, list(ax.texts))
    fig = ax.figure
    r = fig.canvas.get_renderer()
    for key in keys:  # each text inside its own box
        box = boxes[f"stage:{key}"].get_window_extent(r)
        for part in ("name", "command", "text"):
            b = texts[f"{part}:{key}"].get_window_extent(r)
            assert box.x0 <= b.x0 and b.x1 <= box.x1 and box.y0 <= b.y0 and b.y1 <= box.y1
    every = figures.workflow()
    assert not [t for t in every.texts if (t.get_gid() or "").startswith("not-run")]
    with pytest.raises(ValueError, match="unknown stage"):
        figures.workflow(stages=["screen", "simulate"])
