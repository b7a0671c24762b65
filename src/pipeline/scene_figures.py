"""Pictures of a silo and of what runs in it: the DEM scene with its dimensions (seed study
Fig. 1), the workflow of a study, and a state's grains, arch and contact forces with a force
scale (Fig. 8). Each plot function takes ``ax=None`` and returns the axes; importable from
:mod:`pipeline.figures` too.

Lengths are in grain diameters d, forces in m g (the reference scene's units, docs/dem.md).
:func:`shared_limits` puts panels of the two models (:func:`grains`, :func:`clog.ca.plot_state`)
on one scale.
"""

from __future__ import annotations

import math

import numpy as np

from clog.pipeline.figure_style import (
    axes_size_pt,
    laid_out_size_pt,
    legend,
    new_axes,
    set_title,
    short,
    text_width_pt,
    wrap,
)

# -- a state's grains and forces -----------------------------------------------------------------
FORCE_LW_MAX = 4.0
"""Width (points) of the segment of the largest normal force of a state (:func:`force_width`)."""

FORCE_ALPHA = 0.8
"""Opacity of the force segments (and of their key's lines)."""

FORCE_KEY_ENTRIES = 3
"""Reference widths in the force key (:func:`force_key`)."""

ARCH_COLOUR = (0.85, 0.1, 0.1, 1.0)
GRAIN_COLOUR = (0.7, 0.75, 0.85, 1.0)


def force_width(fn, f_max: float) -> np.ndarray:
    """Line width (points) of a normal force ``fn`` [m g]: proportional to the force,
    :data:`FORCE_LW_MAX` at the state's largest force ``f_max`` (negative forces as 0)."""
    return FORCE_LW_MAX * np.clip(np.asarray(fn, float), 0.0, None) / float(f_max)


def force_key_values(f_max: float, n: int = FORCE_KEY_ENTRIES) -> list[float]:
    """Up to ``n`` round forces [m g] (1, 2, 2.5 or 5 x 10^k steps) at or below ``f_max``, the
    largest last: the reference widths of :func:`force_key`."""
    from matplotlib.ticker import MaxNLocator

    keep = []
    for bins in range(n, n + 6):  # the first tick spacing that puts n ticks below f_max
        ticks = MaxNLocator(nbins=bins, steps=[1, 2, 2.5, 5, 10]).tick_values(0.0, float(f_max))
        keep = [float(f"{t:.12g}") for t in ticks if 0.0 < t <= f_max * (1 + 1e-12)]
        if len(keep) >= n:
            break
    return keep[-n:] if keep else [float(f_max)]


def force_key(ax, f_max: float, loc="lower right", fontsize: float = 8):
    """A legend of reference line widths for the force segments of :func:`grains`: round forces
    (:func:`force_key_values`) drawn at their :func:`force_width`, labelled in m g. Returns the
    legend."""
    from matplotlib.lines import Line2D

    values = force_key_values(f_max)
    handles = [
        Line2D([], [], color="k", alpha=FORCE_ALPHA, lw=float(force_width(v, f_max)))
        for v in values
    ]
    return legend(
        ax, handles, [short(v) for v in values], title="normal force [m g]", loc=loc,
        fontsize=fontsize, title_fontsize=fontsize, handlelength=2.5, framealpha=0.9,
    )  # fmt: skip


def grains(
    snapshot: dict,
    arch=None,
    ax=None,
    forces: bool = True,
    title=None,
    xlim=None,
    ylim=None,
    key_loc="lower right",
):
    """Discs, walls, the arch (red) and the normal contact forces of a DEM state (Fig. 8).

    ``snapshot`` holds ``pos`` (N, 2) and ``radius`` (N,) in grain diameters, optionally
    ``alive`` (N,) bool, ``walls`` (K, 4) segments x0, y0, x1, y1, and the contacts as
    ``pairs`` (M, 2) grain indices (``j = -1 - w`` for wall ``w``) with ``fn`` (M,) normal force
    magnitudes [m g]. Forces are drawn as segments between the centres (to the touching point for
    a wall) of width proportional to ``fn`` (:func:`force_width`), with a key of reference
    widths in m g (:func:`force_key`, at ``key_loc``; None: no key); ``arch`` holds the indices
    of the arch grains. ``xlim``, ``ylim``: the view (default: the grains inside and 1.5 d
    round them, down to y = -2.5 d); give two panels the same (or :func:`shared_limits`) to
    draw them on one scale. Returns the axes.
    """
    from matplotlib.collections import EllipseCollection, LineCollection

    ax = new_axes(ax, figsize=(5.5, 6.4))
    pos = np.asarray(snapshot["pos"], float).reshape(-1, 2)
    rad = np.asarray(snapshot["radius"], float).reshape(-1)
    alive = np.asarray(snapshot.get("alive", np.ones(len(pos), bool)), bool).reshape(-1)
    in_arch = np.zeros(len(pos), bool)
    if arch is not None and len(arch):
        in_arch[np.asarray(arch, int)] = True
    colors = np.where(in_arch[alive][:, None], [ARCH_COLOUR], [GRAIN_COLOUR])
    d = 2 * rad[alive]
    ax.add_collection(
        EllipseCollection(
            d,
            d,
            np.zeros_like(d),
            units="xy",
            offsets=pos[alive],
            offset_transform=ax.transData,
            facecolors=colors,
            edgecolors="0.3",
            linewidths=0.3,
        )
    )
    walls = np.asarray(snapshot.get("walls", np.zeros((0, 4))), float).reshape(-1, 4)
    if len(walls):
        ax.add_collection(LineCollection(walls.reshape(-1, 2, 2), colors="k", linewidths=2))
    pairs = np.asarray(snapshot.get("pairs", np.zeros((0, 2))), int).reshape(-1, 2)
    fn = np.asarray(snapshot.get("fn", np.zeros(len(pairs))), float).reshape(-1)
    if forces and len(pairs):
        seg, f = force_segments(pos, pairs, fn, walls)
        f_max = float(np.nanmax(f)) if len(f) else 0.0
        if len(seg) and f_max > 0:
            lw = force_width(f, f_max)
            ax.add_collection(LineCollection(seg, colors="k", linewidths=lw, alpha=FORCE_ALPHA))
            if key_loc is not None:
                force_key(ax, f_max, loc=key_loc)
    if alive.any():
        lo = pos[alive].min(axis=0) - 1.5
        hi = pos[alive].max(axis=0) + 1.5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(min(lo[1], -2.5), hi[1])
    if xlim is not None:
        ax.set_xlim(*xlim)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    set_title(ax, title or "grains, arch (red) and normal contact forces")
    return ax


def force_segments(pos, pairs, fn, walls):
    """Segments of the contact force network: centre to centre for two grains, centre to the
    nearest point of the wall for ``j = -1 - w``. Returns (segments (M, 2, 2), fn (M,))."""
    pos = np.asarray(pos, float)
    pairs = np.asarray(pairs, int).reshape(-1, 2)
    fn = np.asarray(fn, float).reshape(-1)
    walls = np.asarray(walls, float).reshape(-1, 4)
    i, j = pairs[:, 0], pairs[:, 1]
    grain = j >= 0
    w = -1 - j
    wall = (~grain) & (w < len(walls))
    a = pos[i[grain]]
    b = pos[j[grain]]
    segs = [np.stack([a, b], axis=1)]
    if wall.any():
        p = pos[i[wall]]
        wa, wb = walls[w[wall], :2], walls[w[wall], 2:]
        t = np.clip(np.sum((p - wa) * (wb - wa), axis=1) / np.sum((wb - wa) ** 2, axis=1), 0, 1)
        segs.append(np.stack([p, wa + t[:, None] * (wb - wa)], axis=1))
    return np.concatenate(segs), np.concatenate([fn[grain], fn[wall]])


def shared_limits(*axes):
    """Put ``axes`` on one scale: each gets the union of their current view limits and an equal
    aspect (e.g. a CA and a DEM state side by side, :func:`clog.ca.plot_state` and
    :func:`grains`). Axes boxes of the same size then draw 1 d at the same length. Returns the
    limits ((x0, x1), (y0, y1))."""
    xs = np.array([ax.get_xlim() for ax in axes], float)
    ys = np.array([ax.get_ylim() for ax in axes], float)
    xlim = (float(xs.min()), float(xs.max()))
    ylim = (float(ys.min()), float(ys.max()))
    for ax in axes:
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal")
    return xlim, ylim


# -- the silo (Fig. 1) ---------------------------------------------------------------------------
WALL_GID, SHUTTER_GID, LID_GID, EXIT_GID = "wall", "shutter", "lid", "exit"
"""The ``gid`` of the lines :func:`silo_scene` draws (each wall segment is one line)."""

DIM_COLOUR = "0.25"
DIM_FONT = 9
"""Colour and font size (points) of the dimension annotations."""

LEGEND_DROP_PT = 40
"""A legend below its axes starts this far (points) under them: below the ticks' labels and
the axis label."""


def _rows(walls) -> set[tuple[float, ...]]:
    return {tuple(np.round(r, 12)) for r in np.asarray(walls, float)}


def silo_scene(scene, ax=None, title=None):
    """The DEM scene of ``scene`` (a :class:`clog.dem.Scene`, or a :class:`clog.dem.FlowScene`
    with a flat bottom) as it starts (seed study Fig. 1), in grain diameters d.

    Drawn from the scene's own geometry: the walls of :func:`clog.dem.walls.silo_of` (funnel
    walls from the orifice ends (-+D/2, 0) up and outward at ``wall_angle_deg`` to the
    horizontal, to y = ``wall_height``; or the flat floor and vertical side walls), the shutter
    across the orifice at y = 0 while the grains settle (dashed), the lid (if the scene has one),
    the exit line y = :data:`clog.dem.protocol.Y_EXIT` below which grains are removed (dotted),
    the ``n_grains`` discs of the initial lattice (:func:`clog.dem.protocol.lattice_sites`,
    drawn at the mean diameter 1 d, without the placement's jitter), and gravity. Dimensions:
    the orifice width D, the wall angle (funnel) or the inner width (flat), the wall height.
    Returns the axes.
    """
    from matplotlib.collections import EllipseCollection
    from matplotlib.font_manager import FontProperties
    from matplotlib.lines import Line2D
    from matplotlib.patches import Arc
    from matplotlib.transforms import offset_copy

    from clog.dem.protocol import Y_EXIT, lattice_sites
    from clog.dem.walls import silo_of

    silo = silo_of(scene)
    D, H = silo.D, silo.wall_height
    top = silo.half_width(H)
    xh = top + 3.0  # the wall height's dimension line
    xlim = (-top - 3.0, xh + 4.0)
    ylim = (Y_EXIT - 2.0, H + (5.0 if silo.flat else 3.0))
    if ax is None:  # the silo 5.6 in wide or 5 in tall, room for the text round it
        scale = min(5.6 / (xlim[1] - xlim[0]), 5.0 / (ylim[1] - ylim[0]))
        size = ((xlim[1] - xlim[0]) * scale + 1.0, (ylim[1] - ylim[0]) * scale + 2.2)
        ax = new_axes(None, figsize=size)
    closed, opened = silo.walls(shutter=True), silo.walls(shutter=False)
    lid = opened[-1] if silo.lid else None
    sides = opened[:-1] if silo.lid else opened
    shutter = [r for r in closed if tuple(np.round(r, 12)) not in _rows(opened)]
    handles = [Line2D([], [], color="k", lw=2.2, label="walls")]
    for x0, y0, x1, y1 in sides:
        ax.plot([x0, x1], [y0, y1], color="k", lw=2.2, solid_capstyle="round", gid=WALL_GID)
    for x0, y0, x1, y1 in shutter:
        ax.plot([x0, x1], [y0, y1], color="C3", lw=2, ls="--", gid=SHUTTER_GID)
    handles.append(Line2D([], [], color="C3", lw=2, ls="--", label="shutter (closed to settle)"))
    if lid is not None:
        ax.plot(lid[[0, 2]], lid[[1, 3]], color="0.45", lw=1.2, gid=LID_GID)
        handles.append(Line2D([], [], color="0.45", lw=1.2, label="lid"))
    reach = 0.5 * D + 5.0
    ax.plot([-reach, reach], [Y_EXIT, Y_EXIT], color="C0", lw=1.2, ls=":", gid=EXIT_GID)
    handles.append(Line2D([], [], color="C0", lw=1.2, ls=":",
                          label=f"exit: grains below y = {short(Y_EXIT)} d removed"))  # fmt: skip
    xs, ys = lattice_sites(scene)
    ones = np.ones(xs.size)
    ax.add_collection(
        EllipseCollection(ones, ones, 0 * ones, units="xy", offsets=np.c_[xs, ys],
                          offset_transform=ax.transData, facecolors=GRAIN_COLOUR,
                          edgecolors="0.3", linewidths=0.3)
    )  # fmt: skip
    handles.append(Line2D([], [], ls="none", marker="o", ms=7, mfc=GRAIN_COLOUR, mec="0.3",
                          mew=0.5, label=f"{xs.size} grains, initial lattice"))  # fmt: skip
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    # dimensions
    dim = dict(arrowstyle="<->", color=DIM_COLOUR, lw=1, shrinkA=0, shrinkB=0)
    font = dict(fontsize=DIM_FONT, color=DIM_COLOUR)
    w_pt, h_pt = axes_size_pt(ax)
    pt_per_d = min(w_pt / (xlim[1] - xlim[0]), h_pt / (ylim[1] - ylim[0]))
    label = f"D = {short(D)} d"
    half = 0.5 * text_width_pt(label, FontProperties(size=DIM_FONT)) / pt_per_d + 0.5
    yd = 1.2
    # the label above its arrow, high enough to clear the walls (its half width inside them)
    ylab = yd + 0.5 if silo.flat else max(yd + 0.5, (half - 0.5 * D) * math.tan(
        math.radians(silo.wall_angle_deg)))  # fmt: skip
    ax.annotate("", xy=(-0.5 * D, yd), xytext=(0.5 * D, yd), arrowprops=dim)
    ax.text(0, ylab, label, ha="center", va="bottom", **font)
    ax.annotate("", xy=(xh, 0), xytext=(xh, H), arrowprops=dim)
    for y, x_from in ((0.0, 0.5 * D), (H, top)):
        ax.plot([x_from, xh + 0.8], [y, y], color=DIM_COLOUR, lw=0.6, ls=":")
    ax.text(xh + 0.8, 0.5 * H, f"wall height {short(H)} d", rotation=90, ha="left",
            va="center", **font)  # fmt: skip
    if silo.flat:
        yw = H + 2.0
        ax.annotate("", xy=(-0.5 * silo.width, yw), xytext=(0.5 * silo.width, yw),
                    arrowprops=dim)  # fmt: skip
        ax.text(0, yw + 0.6, f"width {short(silo.width)} d", ha="center", va="bottom", **font)
        shape = f"flat bottom, width {short(silo.width)} d"
    else:
        angle = silo.wall_angle_deg
        r = min(0.2 * H, 8.0)
        ax.add_patch(Arc((0.5 * D, 0.0), 2 * r, 2 * r, theta1=0, theta2=angle, color=DIM_COLOUR,
                         lw=1))  # fmt: skip
        mid = math.radians(angle / 2)
        ax.text(0.5 * D + 1.2 * r * math.cos(mid), 1.2 * r * math.sin(mid), f"{short(angle)}°",
                ha="left", va="center", **font)  # fmt: skip
        shape = f"walls at {short(angle)}° to the horizontal"
    # gravity: left of the left wall (inside a flat silo, below the grains)
    gx = 0.5 * (xlim[0] - silo.half_width(6.0)) if not silo.flat else -top + 3.0
    ax.annotate("", xy=(gx, 3.0), xytext=(gx, 9.0),
                arrowprops=dict(arrowstyle="-|>", color="k", lw=1.5))  # fmt: skip
    ax.text(gx + 0.8, 6.0, "g", ha="left", va="center", fontsize=11, style="italic")
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    below = offset_copy(ax.transAxes, fig=ax.figure, y=-LEGEND_DROP_PT, units="points")
    legend(ax, handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0),
           bbox_transform=below, ncol=2, fontsize=8, borderaxespad=0)  # fmt: skip
    set_title(ax, title or f"DEM scene: D = {short(D)} d, {shape}")
    return ax


# -- the workflow ----------------------------------------------------------------------------------
WORKFLOW = (
    ("screen", "CA screen", "clog screen",
     r"the lattice CA's $P_\mathrm{jam}(D, \mu)$ over a fine grid of D and $\mu$"),
    ("refine", "DEM refine", "clog refine",
     "DEM realizations where the DEM's transition lies, the CA map as the prior"),
    ("calibrate", "calibrate the CA on the DEM", "clog calibrate",
     "the CA's parameters fitted to the DEM's jams by maximum likelihood"),
    ("calibrated", "calibrated CA screen", "clog screen --calibration",
     "the CA map again, with the calibrated parameters"),
    ("report", "report", "clog report",
     "figures, CSV tables and the HTML page: the CA against the DEM"),
)  # fmt: skip
"""The stages of a study, in order: (key, name, command, one-line description)."""

STAGE_RUN = {"face": "#dbe8f6", "edge": "0.2", "text": "k", "ls": "-"}
STAGE_NOT_RUN = {"face": "0.93", "edge": "0.6", "text": "0.5", "ls": "--"}
"""Box styles of a stage the study has run, and of one it has not."""


def _stages_run(stages) -> dict[str, bool]:
    keys = [k for k, *_ in WORKFLOW]
    if stages is None:
        return dict.fromkeys(keys, True)
    ran = dict(stages) if isinstance(stages, dict) else dict.fromkeys(stages, True)
    unknown = sorted(set(ran) - set(keys))
    if unknown:
        raise ValueError(f"unknown stage(s) {', '.join(unknown)}; the stages are {', '.join(keys)}")
    return {k: bool(ran.get(k, False)) for k in keys}


def workflow(ax=None, stages=None, title=None):
    """The workflow of a study as boxes and arrows (:data:`WORKFLOW`): CA screen -> DEM refine
    -> calibrate the CA on the DEM -> calibrated CA screen -> report, each box with the stage's
    name, its command and a one-line description.

    ``stages`` marks what a study has run: a collection of stage keys ("screen", "refine",
    "calibrate", "calibrated", "report"), or a mapping key -> bool; a stage it has not run is a
    grey, dashed box marked "not run". None: every stage drawn as run. ValueError for a key that
    is not a stage. Returns the axes.
    """
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    ran = _stages_run(stages)
    ax = new_axes(ax, figsize=(11, 1.9))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    n = len(WORKFLOW)
    gap = 0.035
    bw = (1.0 - gap * (n - 1)) / n
    box_pt = 0.9 * bw * laid_out_size_pt(ax)[0]
    y0, bh = 0.02, 0.94
    for i, (key, name, command, text) in enumerate(WORKFLOW):
        style = STAGE_RUN if ran[key] else STAGE_NOT_RUN
        x0 = i * (bw + gap)
        ax.add_patch(FancyBboxPatch(
            (x0, y0), bw, bh, boxstyle="round,pad=0,rounding_size=0.02", facecolor=style["face"],
            edgecolor=style["edge"], ls=style["ls"], lw=1.2, gid=f"stage:{key}",
        ))  # fmt: skip
        head = ax.text(x0 + bw / 2, y0 + bh - 0.07, name, ha="center", va="top", fontsize=9.5,
                       weight="bold", color=style["text"], gid=f"name:{key}")  # fmt: skip
        head.set_text(wrap(name, box_pt, head.get_fontproperties()))
        below = dict(textcoords="offset points", ha="center", va="top", color=style["text"])
        cmd = ax.annotate(command, (0.5, 0.0), xycoords=head, xytext=(0, -3), fontsize=8,
                          family="monospace", gid=f"command:{key}", **below)  # fmt: skip
        body = ax.annotate(text, (0.5, 0.0), xycoords=cmd, xytext=(0, -6), fontsize=8.5,
                           gid=f"text:{key}", **below)  # fmt: skip
        body.set_text(wrap(text, box_pt, body.get_fontproperties()))
        if not ran[key]:
            ax.text(x0 + bw / 2, y0 + 0.06, "not run", ha="center", va="bottom", fontsize=8,
                    style="italic", color=style["text"], gid=f"not-run:{key}")  # fmt: skip
        if i:
            ax.add_patch(
                FancyArrowPatch((x0 - gap + 0.004, y0 + bh / 2), (x0 - 0.004, y0 + bh / 2),
                                arrowstyle="-|>", mutation_scale=12, color="0.25", lw=1.2)
            )  # fmt: skip
    if title:
        set_title(ax, title)
    return ax
