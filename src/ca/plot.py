"""Drawing a CA state: walls, grains and the arch (matplotlib, ax=None -> ax)."""

from __future__ import annotations

import numpy as np

from clog.ca.arch import find_arch
from clog.ca.lattice import GRAIN, WALL, Geometry


def plot_state(
    result_or_lattice,
    ax=None,
    geometry: Geometry | None = None,
    arch=None,
    xlim=None,
    ylim=None,
):
    """Draw a lattice state: grains as discs of diameter 1 d, wall lines of the funnel, wall
    sites next to the funnel in grey, the arch's grains highlighted.

    ``result_or_lattice`` is a :class:`ca.run.CAResult` run with ``record=True`` (its final
    lattice, geometry and arch are used) or a (n_rows, n_cols) uint8 lattice with ``geometry``.
    ``xlim``, ``ylim``: the view in d (default: the whole funnel, from y = -2 d to its top
    row); give a DEM panel the same (``pipeline.figures.shared_limits``) to compare the two on
    one scale. Returns the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    if hasattr(result_or_lattice, "geometry"):
        res = result_or_lattice
        if res.lattice is None:
            raise ValueError("result_or_lattice must be a CAResult run with record=True")
        lat, geometry = res.lattice, res.geometry
        arch = res.arch if arch is None else arch
    else:
        lat = np.asarray(result_or_lattice)
        if geometry is None:
            raise ValueError("geometry must be given with a bare lattice")
        if arch is None:
            arch = find_arch(lat, geometry)
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    rows, cols = np.nonzero(lat == GRAIN)
    x, y = geometry.xy(rows, cols)
    in_arch = np.zeros(rows.size, dtype=bool)
    if arch is not None and len(arch):
        keys = set(map(tuple, np.asarray(arch).tolist()))
        in_arch = np.array([(r, k) in keys for r, k in zip(rows, cols, strict=True)], dtype=bool)
    discs = [Circle((xi, yi), 0.5) for xi, yi in zip(x, y, strict=True)]
    colors = np.where(in_arch, "tab:red", "tab:blue")
    ax.add_collection(PatchCollection(discs, facecolors=colors, edgecolors="k", linewidths=0.3))
    wr, wc = np.nonzero(lat == WALL)
    keep = wr >= 1
    wx, wy = geometry.xy(wr[keep], wc[keep])
    ax.scatter(wx, wy, s=4, c="0.75", marker="h", linewidths=0)
    for wx_line, wy_line in geometry.wall_lines():
        ax.plot(wx_line, wy_line, color="k", lw=2)
    ymax = (geometry.n_rows - 1) * np.sqrt(3) / 2
    xmax = geometry.n0 / 2 + ymax / np.sqrt(3) + 1
    ax.set_xlim(*((-xmax, xmax) if xlim is None else xlim))
    ax.set_ylim(*((-2, ymax) if ylim is None else ylim))
    ax.set_aspect("equal")
    ax.set_xlabel("x [d]")
    ax.set_ylabel("y [d]")
    ax.set_title(
        f"D = {geometry.D:.4g} d (orifice {geometry.n0} sites), arch: "
        f"{0 if arch is None else len(arch)} grains"
    )
    return ax
