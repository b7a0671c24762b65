"""The documentation's examples run: every ```python block of README.md and docs/*.md.

The blocks of one page run in order in one namespace, in a fresh working folder, as a reader
would paste them; each block's own assertions check what it claims.
"""

import re
from pathlib import Path

import matplotlib
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def blocks(page: Path) -> list[str]:
    return BLOCK.findall(page.read_text())


@pytest.mark.skipif(not (ROOT / "docs").is_dir(), reason="not run from a checkout")
@pytest.mark.parametrize("page", [p for p in PAGES if blocks(p)], ids=lambda p: p.name)
def test_the_examples_of_the_page_run(page, tmp_path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__docs__"}
    for i, code in enumerate(blocks(page)):
        exec(compile(code, f"{page.name}[{i}]", "exec"), ns)  # noqa: S102


def test_every_page_with_python_is_collected():
    assert {p.name for p in PAGES if blocks(p)} >= {"README.md", "ca.md", "dem.md", "pipeline.md"}
