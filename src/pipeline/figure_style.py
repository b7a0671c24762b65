"""What every figure of a study shares: new axes, saving, text that fits its axes, legends whose
swatches can be seen, and numbers short enough to read.

Titles and axis labels are wrapped to the axes' size (:func:`set_title`, :func:`set_xlabel`,
:func:`set_ylabel`): the text is measured with matplotlib's own font metrics
(:data:`matplotlib.textpath.text_to_path`, the widths the Agg renderer draws) and broken between
words, never inside a ``$...$`` math span, so that a long parameter-set label stays over its own
panel; in a figure with a constrained layout it is wrapped again to the axes' final size when the
figure is drawn (:class:`FittingLayoutEngine`). Legends (:func:`legend`) get a mid-grey face
when one of their swatches has the colour of the default white face (a white line or band drawn
over a colour map).
"""

from __future__ import annotations

import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import cbook  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.layout_engine import ConstrainedLayoutEngine  # noqa: E402

MARKERS = "osD^v<>p*h"
"""Marker of the i-th curve of a figure (cycled)."""

SAVE_DPI = 130
"""Resolution of a saved figure (dots per inch)."""


def new_axes(ax, figsize=(6.4, 4.8)):
    """``ax``, or the axes of a new figure of ``figsize`` inches with a constrained layout."""
    if ax is None:
        _, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return ax


def fixed_axes(figsize=(6.4, 4.8)):
    """Axes of a new figure with fixed margins, room for a colour bar at the right: half the
    drawing time of a constrained layout (0.1 s of a small screen's 5 s), for the one-map
    figures of the screens."""
    fig, ax = plt.subplots(figsize=figsize)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.11, top=0.93)
    return ax


def save(ax, path) -> None:
    """Save the figure of ``ax`` atomically (:data:`SAVE_DPI`) and close it."""
    from clog.pipeline.store import write_atomic

    fig = ax.figure
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=SAVE_DPI))
    plt.close(fig)


def nonneg(err):
    """Error-bar lengths with NaN as 0 and rounding below 0 (Wilson ends at 0 or 1) clipped."""
    return np.clip(np.where(np.isfinite(err), err, 0.0), 0.0, None)


# -- numbers ---------------------------------------------------------------------------------------
SIGNIFICANT = 4
"""Significant digits of a number a figure writes into a label it builds (:func:`short`)."""


def short(v, digits: int = SIGNIFICANT) -> str:
    """``v`` with at most ``digits`` significant digits and no trailing zeros: 0.061885 ->
    "0.06189", 2.0 -> "2", 10.25 -> "10.25"."""
    return f"{float(v):.{digits}g}"


_FLOAT = re.compile(r"(?<![\w.])[-+]?\d+\.\d+(?:[eE][-+]?\d+)?(?![\w.])")


def round_floats(text: str, digits: int = SIGNIFICANT) -> str:
    """``text`` with each decimal number of more than ``digits`` significant digits rounded to
    ``digits`` (:func:`short`): "p_geo=0.061885, span_gain=2.34834" -> "p_geo=0.06189,
    span_gain=2.348". Integers and numbers inside words are left as they are."""

    def one(m):
        s = m.group(0)
        mantissa = re.split("[eE]", s.lstrip("+-"))[0]
        digits_in = len(mantissa.replace(".", "").lstrip("0"))
        return short(float(s), digits) if digits_in > digits else s

    return _FLOAT.sub(one, text)


# -- text that fits ------------------------------------------------------------------------------
FIT_MARGIN = 0.96
"""Fraction of the axes' width (height, for a y label) that a wrapped line may fill."""


def text_width_pt(text: str, prop) -> float:
    """Width in points of one line of ``text`` in the font ``prop`` (a FontProperties), math
    spans laid out by mathtext as the renderer does."""
    from matplotlib.textpath import text_to_path

    w, _, _ = text_to_path.get_text_width_height_descent(text, prop, cbook.is_math_text(text))
    return float(w)


def _words(line: str) -> list[str]:
    """The words of ``line``: split at spaces outside ``$...$`` (an escaped ``\\$`` is a dollar
    sign, not a math delimiter), so that a math span is never broken; a word without a letter or
    a digit (a "%" or an "=") is kept with the word before it."""
    words, cur, math = [], [], False
    prev = ""
    for ch in line:
        if ch == "$" and prev != "\\":
            math = not math
        if ch == " " and not math:
            if cur:
                words.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
        prev = ch
    if cur:
        words.append("".join(cur))
    glued = []
    for w in words:  # a word of no letter or digit ("%", "=", "+-") stays with the one before
        if glued and not any(ch.isalnum() for ch in w):
            glued[-1] = f"{glued[-1]} {w}"
        else:
            glued.append(w)
    return glued


def wrap(text: str, width_pt: float, prop) -> str:
    """``text`` broken between words into lines no wider than ``width_pt`` points in the font
    ``prop`` (existing line breaks kept). A single word wider than that stays whole on its own
    line."""
    if not text or width_pt <= 0:
        return text
    out = []
    for para in text.split("\n"):
        if text_width_pt(para, prop) <= width_pt:
            out.append(para)
            continue
        line = ""
        for word in _words(para):
            trial = f"{line} {word}" if line else word
            if not line or text_width_pt(trial, prop) <= width_pt:
                line = trial
            else:
                out.append(line)
                line = word
        out.append(line)
    return "\n".join(out)


def axes_size_pt(ax) -> tuple[float, float]:
    """Width and height of ``ax`` in points, from its current position in the figure."""
    pos = ax.get_position()
    w, h = ax.figure.get_size_inches()
    return pos.width * w * 72.0, pos.height * h * 72.0


def laid_out_size_pt(ax) -> tuple[float, float]:
    """:func:`axes_size_pt` after the figure's layout engine (a constrained layout) has placed
    the axes as they are now (0.1 s for a three-map figure); the current size without one."""
    engine = ax.figure.get_layout_engine()
    if engine is not None:
        engine.execute(ax.figure)
    return axes_size_pt(ax)


class FittingLayoutEngine(ConstrainedLayoutEngine):
    """A constrained layout that wraps the titles and labels set by :func:`set_title`,
    :func:`set_xlabel` and :func:`set_ylabel` to their axes' final size each time it lays the
    figure out (at every draw): the layout, the texts re-wrapped (:func:`refit`), and the
    layout again if one of them changed. The axes of a figure still being filled (a panel's
    neighbours without their colour bars yet) are wider than they will be drawn: a text
    wrapped when it was set would overflow them."""

    def execute(self, fig):
        out = super().execute(fig)
        if refit(fig):
            out = super().execute(fig)
        return out


def _fitting(fig) -> bool:
    """Whether ``fig`` re-wraps its fitted texts when it is laid out: a constrained layout
    becomes a :class:`FittingLayoutEngine` (same parameters)."""
    engine = fig.get_layout_engine()
    if isinstance(engine, FittingLayoutEngine):
        return True
    if type(engine) is ConstrainedLayoutEngine:
        params = engine.get()
        fig.set_layout_engine(FittingLayoutEngine(compress=getattr(engine, "_compress", False),
                                                  **params))  # fmt: skip
        return True
    return False


def _wrapped(ax, t, source: str, along: int) -> str:
    return wrap(source, FIT_MARGIN * axes_size_pt(ax)[along], t.get_fontproperties())


def refit(fig) -> bool:
    """Re-wrap the fitted titles and labels of ``fig``'s axes to the axes' current size (a
    text changed since by other means is left as it is, and no longer fitted). Returns whether
    one changed."""
    changed = False
    for ax in fig.axes:
        for t in (ax.title, ax.xaxis.label, ax.yaxis.label):
            fit = getattr(t, "_fit", None)
            if fit is None:
                continue
            source, along, last = fit
            if t.get_text() != last:
                del t._fit
                continue
            new = _wrapped(ax, t, source, along)
            if new != last:
                t.set_text(new)
                t._fit = (source, along, new)
                changed = True
    return changed


def _fit(ax, t, text: str, along: int):
    """Set ``text`` on the Text ``t`` (a title or an axis label of ``ax``), wrapped to the
    axes' width (``along`` 0) or height (1): now, and again whenever a constrained layout lays
    the figure out (:class:`FittingLayoutEngine`)."""
    new = _wrapped(ax, t, text, along)
    t.set_text(new)
    if _fitting(ax.figure):
        t._fit = (text, along, new)
    return t


def set_title(ax, text: str, **kw):
    """``ax.set_title(text)`` with ``text`` wrapped to the axes' width (:func:`wrap`). Returns
    the title's Text."""
    return _fit(ax, ax.set_title(text, **kw), text, 0)


def set_xlabel(ax, text: str, **kw):
    """``ax.set_xlabel(text)`` wrapped to the axes' width. Returns the label's Text."""
    return _fit(ax, ax.set_xlabel(text, **kw), text, 0)


def set_ylabel(ax, text: str, **kw):
    """``ax.set_ylabel(text)`` wrapped to the axes' height. Returns the label's Text."""
    return _fit(ax, ax.set_ylabel(text, **kw), text, 1)


# -- legends -------------------------------------------------------------------------------------
LEGEND_FACES = ("0.6", "0.3")
"""Legend faces tried in turn after the legend's own (:func:`legend`): the first on which every
swatch can be seen is used (the last, if none)."""

CLASH = 0.12
"""A swatch whose colour (composited over the face) is within this of the face's, in every
RGB channel, cannot be seen on it."""


def handle_colours(handle) -> list[tuple[float, float, float, float]]:
    """The colours (RGBA) a legend swatch draws: a line's colour where its line is drawn, its
    markers' face and edge colours where they are; a patch's or a collection's face and edge
    where each is drawn (an edge of width 0 or a transparent face is not)."""
    from matplotlib.collections import Collection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    def some(c):
        return c is not None and not (isinstance(c, str) and c.lower() == "none")

    out = []
    if isinstance(handle, Line2D):
        if handle.get_linestyle() not in ("None", "none", "", " ") and handle.get_linewidth() > 0:
            out.append(handle.get_color())
        if handle.get_marker() not in (None, "None", "none", "", " "):
            out.append(handle.get_markerfacecolor())
            if handle.get_markeredgewidth() > 0:
                out.append(handle.get_markeredgecolor())
    elif isinstance(handle, Patch):
        out.append(handle.get_facecolor())
        if handle.get_linewidth() > 0:
            out.append(handle.get_edgecolor())
    elif isinstance(handle, Collection):
        face = np.asarray(handle.get_facecolor()).reshape(-1, 4)
        edge = np.asarray(handle.get_edgecolor()).reshape(-1, 4)
        widths = np.asarray(handle.get_linewidths()).reshape(-1)
        out.extend(face[:1])
        if len(edge) and len(widths) and widths[0] > 0:
            out.extend(edge[:1])
    return [tuple(to_rgba(c)) for c in out if some(c) and to_rgba(c)[3] > 0]


def visible(handle, face) -> bool:
    """Whether a legend swatch can be seen on ``face``: one of its colours
    (:func:`handle_colours`) does not clash with it (:func:`clashes`)."""
    return any(not clashes(c, face) for c in handle_colours(handle))


def clashes(colour, face) -> bool:
    """Whether a swatch of RGBA ``colour`` composited over the RGB(A) ``face`` is within
    :data:`CLASH` of the face in every channel."""
    c, f = np.asarray(to_rgba(colour)), np.asarray(to_rgba(face))[:3]
    over = c[3] * c[:3] + (1.0 - c[3]) * f
    return bool(np.all(np.abs(over - f) <= CLASH))


def legend(ax, *args, **kw):
    """``ax.legend(*args, **kw)`` on its own face if every swatch can be seen on it
    (:func:`visible`), else on the first of :data:`LEGEND_FACES` on which each can, opaque,
    with a dark edge (and white text on a dark face). Returns the legend."""
    leg = ax.legend(*args, **kw)
    frame = leg.get_frame()
    handles = [h for h in leg.legend_handles if h is not None and handle_colours(h)]
    if all(visible(h, frame.get_facecolor()) for h in handles):
        return leg
    for face in LEGEND_FACES:
        if all(visible(h, face) for h in handles):
            break
    frame.set_facecolor(face)
    frame.set_alpha(1.0)
    frame.set_edgecolor("0.2")
    if np.mean(to_rgba(face)[:3]) < 0.45:
        for t in [*leg.get_texts(), leg.get_title()]:
            t.set_color("w")
    return leg
