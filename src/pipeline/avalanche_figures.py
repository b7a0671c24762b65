"""Figures of the intermittent-flow experiment. Each takes ``ax=None`` and returns the axes.

Inputs are the tables of :mod:`clog.pipeline.avalanche`: ``av`` (one row per avalanche) and
``summary`` (one row per point). Intervals drawn are the summary's 95 % intervals.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from clog.pipeline import figures
from clog.pipeline import flowstats as fs
from clog.pipeline.avalanche import beverloo_of


def _ax(ax):
    if ax is None:
        _, ax = figures.plt.subplots(figsize=(5.5, 4.2))
    return ax


def _empty(ax, text: str):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def _finish(ax, xlabel: str, ylabel: str, title: str, xlog: bool = False, ylog: bool = False):
    """Scales, axis labels, legend and title of an avalanche figure; returns the axes."""
    if xlog:
        ax.set_xscale("log")
    if ylog:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    ax.set_title(title)
    return ax


def _label(key) -> str:
    mu, sigma, tap = key
    return f"mu={mu:g}, sigma={sigma:g}, tap={tap:g}"


def _points(df: pd.DataFrame):
    """(label, rows) of each point (D, mu, sigma, tap) of a table."""
    for (D, mu, sigma, tap), g in df.groupby(["D", "mu", "sigma", "tap"]):
        yield f"D={D:g}, " + _label((mu, sigma, tap)), g


def _series(ax, s: pd.DataFrame, value: str, by: list, x: str, fmt="o", xf=None, label=_label):
    """Per group of ``by`` (sorted by ``x``): draw ``value`` with its interval (``value_low``,
    ``value_high``) against ``x`` (through ``xf``), and yield (key, group, line)."""
    for key, g in s.groupby(by):
        g = g.sort_values(x)
        xs = g[x].to_numpy() if xf is None else xf(g[x].to_numpy())
        y = g[value].to_numpy()
        err = [y - g[f"{value}_low"].to_numpy(), g[f"{value}_high"].to_numpy() - y]
        line = ax.errorbar(xs, y, yerr=err, fmt=fmt, capsize=3, label=label(key))
        yield key, g, line


def size_vs_D2(summary: pd.DataFrame, ax=None, title: str = ""):
    """<s> on a log scale against D^2, one line per (mu, sigma, tap), with the fit
    ln <s> = a + c D^2 (Thomas & Durian, PRL 114, 178001, 2015) where three D or more."""
    ax = _ax(ax)
    s = summary.dropna(subset=["mean_size"])
    if s.empty:
        return _empty(ax, "no avalanche sizes")
    for _, g, line in _series(ax, s, "mean_size", ["mu", "sigma", "tap"], "D", xf=np.square):
        x = g["D"].to_numpy() ** 2
        y = g["mean_size"].to_numpy()
        if len(g) >= 3:
            fit = fs.mean_size_vs_D2(
                g["D"].to_numpy(), y, g["mean_size_low"].to_numpy(), g["mean_size_high"].to_numpy()
            )
            xx = np.linspace(x.min(), x.max(), 50)
            ax.plot(xx, np.exp(fit.a.value + fit.c.value * xx), "--", color=line[0].get_color(),
                    label=f"ln<s> = {fit.a.value:.2f} + {fit.c.value:.3f} D^2")  # fmt: skip
    return _finish(ax, "D^2 [d^2]", "mean avalanche size <s> [grains]", title, ylog=True)


def size_distribution(av: pd.DataFrame, ax=None, title: str = ""):
    """P(S >= s) of the kept avalanches on a log scale, one curve per point (D and the rest),
    with its exponential tail fit (dashed)."""
    ax = _ax(ax)
    k = av[av["kept"]]
    if k.empty:
        return _empty(ax, "no avalanches")
    for lab, g in _points(k):
        s = np.sort(g["size"].to_numpy())
        ccdf = 1.0 - np.arange(s.size) / s.size
        line = ax.step(s, ccdf, where="post", label=lab)
        if s.size >= 10:
            tail = fs.exponential_tail(s, n_boot=0)
            xx = np.linspace(tail.s_min, s.max(), 50)
            frac = np.mean(s >= tail.s_min)
            ax.plot(xx, frac * np.exp(-(xx - tail.s_min) / tail.value), "--",
                    color=line[0].get_color(), lw=0.8)  # fmt: skip
    return _finish(ax, "avalanche size s [grains]", "P(S >= s)", title, ylog=True)


def arrest_survival(av: pd.DataFrame, unit: str, ax=None, title: str = ""):
    """Kaplan-Meier survival of the arrest times (censored: clogs unbroken at the end), log-log,
    one curve per point; a power law t^(1 - alpha) is a straight line."""
    ax = _ax(ax)
    a = av[av["index"] > 0].dropna(subset=["arrest_time"])
    if a.empty:
        return _empty(ax, "no arrests")
    for lab, g in _points(a):
        sv = fs.survival(g["arrest_time"].to_numpy(), g["censored"].to_numpy(bool))
        ok = sv.S > 0
        ax.step(sv.t[ok], sv.S[ok], where="post", label=lab)
    return _finish(ax, f"arrest time t [{unit}]", "survival P(T > t) (Kaplan-Meier)", title,
                   xlog=True, ylog=True)  # fmt: skip


def alpha_vs(summary: pd.DataFrame, x: str = "sigma", ax=None, title: str = ""):
    """The arrest times' tail exponent alpha with its interval against ``x`` ("sigma" or "D");
    the dotted line alpha = 2 separates intermittent flow (alpha > 2) from clogging."""
    ax = _ax(ax)
    s = summary.dropna(subset=["alpha"])
    if s.empty:
        return _empty(ax, "no arrest-time tails")
    other = [c for c in ("D", "mu", "sigma", "tap") if c != x]

    def lab(key):
        return ", ".join(f"{c}={v:g}" for c, v in zip(other, key, strict=True))

    for _ in _series(ax, s, "alpha", other, x, fmt="o-", label=lab):
        pass
    ax.axhline(2.0, ls=":", color="k", lw=1)
    return _finish(ax, x, "tail exponent alpha", title)


def flow_rate_vs_D(summary: pd.DataFrame, unit: str, ax=None, title: str = ""):
    """W(D) at constant head with its interval and the Beverloo fit W = C (D - k)^b (b free;
    :func:`clog.pipeline.avalanche.beverloo_of`), per (mu, sigma, tap) with four D or more."""
    ax = _ax(ax)
    s = summary.dropna(subset=["flow_rate"])
    if s.empty:
        return _empty(ax, "no flow rates")
    for _, g, line in _series(ax, s, "flow_rate", ["mu", "sigma", "tap"], "D"):
        D = g["D"].to_numpy()
        if len(g) >= 4:
            f = beverloo_of(g).free  # weighted by the one-sigma errors, not the 95 % half-widths
            xx = np.linspace(D.min(), D.max(), 50)
            lab = f"Beverloo b = {f.b.value:.2f} [{f.b.low:.2f}, {f.b.high:.2f}]"
            W_fit = f.C.value * np.clip(xx - f.k.value, 0, None) ** f.b.value
            ax.plot(xx, W_fit, "--", color=line[0].get_color(), label=lab)
    return _finish(ax, "D [d]", f"flow rate W [grains / {unit}]", title)
