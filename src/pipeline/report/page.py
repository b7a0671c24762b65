"""The report's page: sections as records, their captions from jinja2 templates, figures saved
and embedded, tables as text cells, and the HTML page (``templates/report.html``).

A section's text lives in ``templates/captions/<name>.txt``: a jinja2 template of plain text
(paragraphs separated by blank lines) that the section fills with its numbers, already
formatted; the page template escapes every text it is given.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import math
import re
from pathlib import Path

import jinja2
import numpy as np
import pandas as pd

from clog.pipeline import figures
from clog.pipeline.figure_style import SAVE_DPI
from clog.pipeline.store import write_atomic

SEED_STUDY = 'Huisman and Mejía, "Clogging in Granular Flow through a Bottleneck" (2025)'
REFERENCE_SCENE = "docs/reference-scene.md"
NO_DEM = "no DEM data yet"
MODEL_NAMES = {"ca": "CA", "dem": "DEM"}


def fig_ref(n: int) -> str:
    """The seed study's figure ``n``, as section titles cite it."""
    return f"seed study Fig. {n}"


# -- formatting ------------------------------------------------------------------------------------
def _digits(u: float) -> int:
    if not math.isfinite(u) or u <= 0:
        return 3
    return max(0, 1 - int(math.floor(math.log10(u))))


def pm(v, u) -> str:
    """``v ± u`` rounded to the two significant digits of ``u``."""
    v, u = float(v), float(u)
    if not math.isfinite(v):
        return "n/a"
    if not math.isfinite(u):
        return f"{v:.4g} ± n/a"
    k = _digits(u)
    return f"{v:.{k}f} ± {u:.{k}f}"


def ci(p, lo, hi, digits: int = 3) -> str:
    """``p [lo, hi]`` with ``digits`` decimals ("n/a" for no value)."""
    p, lo, hi = float(p), float(lo), float(hi)
    if not math.isfinite(p):
        return "n/a"
    return f"{p:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def percent(v) -> str:
    v = float(v)
    return "n/a" if not math.isfinite(v) else f"{100 * v:.1f} %"


def cpu(v) -> str:
    v = float(v)
    return "n/a" if not math.isfinite(v) else (f"{v:.3g}" if v < 1000 else f"{v:.0f}")


def num(v, fmt: str = ".3f") -> str:
    v = float(v) if v is not None else math.nan
    return format(v, fmt) if math.isfinite(v) else "n/a"


def mus_text(mus) -> str:
    return ", ".join(f"{float(m):g}" for m in mus)


def cell(v) -> str:
    if isinstance(v, float | np.floating):
        return "" if math.isnan(v) else f"{v:g}"
    if v is None:
        return ""
    return str(v)


# -- records ---------------------------------------------------------------------------------------
def table(caption: str, frame: pd.DataFrame | None, csv: Path | None, id: str | None = None,
          inline: bool = True) -> dict:  # fmt: skip
    """A table record for the template: caption, column names, rows of text cells (none when
    not ``inline``: the table is only linked), the CSV file's name."""
    frame = frame if frame is not None else pd.DataFrame()
    return {
        "caption": caption,
        "id": id,
        "columns": [str(c) for c in frame.columns] if inline else [],
        "rows": [[cell(v) for v in row] for row in frame.itertuples(index=False, name=None)]
        if inline else [],
        "csv": Path(csv).name if csv is not None else None,
        "n_rows": len(frame),
    }  # fmt: skip


@dataclasses.dataclass
class Section:
    """One section of the page: its title and anchor, its paragraphs (plain text), its figure,
    its tables and further (caption, figure) pairs."""

    title: str
    id: str
    paragraphs: list[str] = dataclasses.field(default_factory=list)
    figure: Path | None = None
    tables: list[dict] = dataclasses.field(default_factory=list)
    more: list[tuple[str, Path]] = dataclasses.field(default_factory=list)

    def record(self) -> dict:
        def embed(path):
            data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
            return {"file": Path(path).name, "data": data}

        return {
            "title": self.title, "id": self.id,
            "paragraphs": [p for p in self.paragraphs if p],
            "figure": embed(self.figure) if self.figure is not None else None,
            "more": [{"caption": c, "figure": embed(f)} for c, f in self.more],
            "tables": self.tables,
        }  # fmt: skip


# -- figures and files -----------------------------------------------------------------------------
PAGE_PX = 1200
"""The page's width in pixels (report.css)."""
PAGE_WIDTH_IN = PAGE_PX / SAVE_DPI
"""Figures are drawn at most this wide (inches), so that saved at :data:`SAVE_DPI` they are
shown at their own size on the page, not shrunk (and their text with them)."""


def page_size(width: float, height: float) -> tuple[float, float]:
    """A figure size (inches) no wider than the page."""
    return min(float(width), PAGE_WIDTH_IN), float(height)


def panels(n: int = 2, height: float = 3.6, width: float | None = None, **kw):
    """A figure of ``n`` panels side by side, as wide as the page at most."""
    size = page_size(width if width is not None else 4.6 * n, height)
    fig, axes = figures.plt.subplots(1, n, figsize=size, constrained_layout=True, **kw)
    return fig, np.atleast_1d(axes)


def no_data(ax, text: str = NO_DEM):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=11,
            wrap=True)  # fmt: skip
    ax.set_xticks([])
    ax.set_yticks([])
    return ax


def save_fig(fig, path: Path) -> Path:
    figures.save(fig.axes[0], path)
    return path


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    return write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.6g"))


# -- text ------------------------------------------------------------------------------------------
@functools.cache
def _pages() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("clog.pipeline", "templates"),
        autoescape=jinja2.select_autoescape(["html"]),
        undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
        keep_trailing_newline=True,
    )  # fmt: skip


class _CaptionLoader(jinja2.PackageLoader):
    """The caption templates, each line that ends in a tag after some text given a space at its
    end: ``trim_blocks`` drops the newline after a tag, which would join its last word to the
    next line's first; a line holding a tag alone still vanishes whole."""

    def get_source(self, environment, template):
        source, filename, uptodate = super().get_source(environment, template)
        lines = []
        for line in source.split("\n"):
            s = line.strip()
            alone = s.startswith("{%") and s.endswith("%}") and s.count("{%") == 1
            lines.append(line + " " if s.endswith("%}") and not alone else line)
        return "\n".join(lines), filename, uptodate


@functools.cache
def _captions() -> jinja2.Environment:
    return jinja2.Environment(
        loader=_CaptionLoader("clog.pipeline", "templates/captions"),
        autoescape=False, undefined=jinja2.StrictUndefined, trim_blocks=True,
        lstrip_blocks=True,
    )  # fmt: skip


def caption(name: str, **context) -> list[str]:
    """The paragraphs of the caption template ``captions/<name>.txt`` filled with
    ``context``: blank lines separate paragraphs, other line breaks are spaces."""
    text = _captions().get_template(f"{name}.txt").render(**context)
    paras = [re.sub(r"\s+", " ", p).strip() for p in re.split(r"\n\s*\n", text)]
    return [p for p in paras if p]


def render(context: dict) -> str:
    """The page: ``templates/report.html`` filled with ``context`` (autoescaped)."""
    return _pages().get_template("report.html").render(**context)
