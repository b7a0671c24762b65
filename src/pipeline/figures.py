"""Figures. Each takes ``ax=None`` (a new figure when absent) and returns the axes."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


def _axes(ax, figsize=(6.4, 4.8)):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return ax


def pjam_heatmap(table: pd.DataFrame, ax=None, title: str | None = None, d50=None):
    """P_jam(D, mu) as a colour map with the P_jam = 0.5 contour.

    ``table`` has columns D, mu, p_jam (one row per grid point). ``d50`` optionally overlays
    transition lines: a dict ``label -> DataFrame(mu, D50, D50_se)``.
    """
    ax = _axes(ax)
    piv = table.pivot_table(index="mu", columns="D", values="p_jam")
    Ds = piv.columns.to_numpy(float)
    mus = piv.index.to_numpy(float)
    z = piv.to_numpy(float)
    mesh = ax.pcolormesh(Ds, mus, z, shading="nearest", cmap="viridis", vmin=0, vmax=1)
    ax.figure.colorbar(mesh, ax=ax, label=r"$P_\mathrm{jam}$")
    if z.shape[0] > 1 and z.shape[1] > 1 and np.nanmin(z) < 0.5 < np.nanmax(z):
        cs = ax.contour(
            Ds, mus, np.nan_to_num(z, nan=0.5), levels=[0.5], colors="w", linewidths=1.5
        )
        ax.clabel(cs, fmt={0.5: "0.5"}, fontsize=8)
    for label, line in (d50 or {}).items():
        ok = np.isfinite(line["D50"])
        ax.errorbar(
            line["D50"][ok],
            line["mu"][ok],
            xerr=line["D50_se"][ok],
            fmt="o-",
            ms=3,
            capsize=2,
            label=label,
        )
    if d50:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("orifice width D [grain diameters]")
    ax.set_ylabel(r"friction coefficient $\mu$")
    ax.set_title(title or r"$P_\mathrm{jam}(D, \mu)$")
    return ax


def save(ax, path) -> None:
    """Save the figure of ``ax`` atomically and close it."""
    from pipeline.store import write_atomic

    fig = ax.figure
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=130))
    plt.close(fig)
