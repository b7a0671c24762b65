"""``clog report``: a study's CA and DEM side by side, in one HTML file.

The report folder (default ``<study>/report``) holds ``report.html`` (self-contained: figures
embedded as base64 PNG), the PNG files and the CSV tables it was built from. The report reads
the study's stage results (:mod:`clog.pipeline.results`, through
:mod:`clog.pipeline.study_results`) and computes nothing of its own: every D50 is a row of
``transition.csv``, every point's P_jam the screens' or the refine's, every comparison and cost
a function of :mod:`clog.pipeline.compare` and :mod:`clog.pipeline.costs`. Where the study has
a current calibrated CA, it is *the* CA of every figure, with the raw CA faded beside it;
without one the report says the CA is uncalibrated.

It opens with a summary (:mod:`.summary`), then a table of contents and the seed study's
figures in their order (:mod:`.scene` Fig. 1, :mod:`.curves` Figs. 2-3, :mod:`.variants`
Fig. 4, :mod:`.friction` Figs. 5-7, :mod:`.arches` Fig. 8), then the maps (:mod:`.maps`), the
calibration (:mod:`.calibration`), the comparison of both CAs with the DEM
(:mod:`.comparison`), error against run time (:mod:`.cost`), the tables (:mod:`.tables`) and
intermittent flow (:mod:`.avalanches`). Each section is a function from the study's data
(:class:`.data.ReportData`) to a :class:`.page.Section`; its text is a jinja2 template
(``templates/captions/<name>.txt``). Figure numbers are those of the seed study, Huisman and
Mejía, "Clogging in Granular Flow through a Bottleneck" (2025); the scene is
docs/reference-scene.md.
"""

from __future__ import annotations

import time
from pathlib import Path

from clog.pipeline.errors import ClogError
from clog.pipeline.report import (
    arches,
    avalanches,
    calibration,
    comparison,
    cost,
    curves,
    friction,
    maps,
    scene,
    summary,
    tables,
    variants,
)
from clog.pipeline.report.data import ReportData, load_data
from clog.pipeline.report.page import REFERENCE_SCENE, SEED_STUDY, render
from clog.pipeline.store import Study, write_atomic

SECTIONS = (
    scene.silo, curves.nout_vs_D, curves.pjam_vs_D, variants.variants, friction.nout_vs_mu,
    friction.pjam_vs_mu, friction.remaining_vs_mu, arches.arches, maps.transition_maps,
    maps.dem_map, calibration.calibration, comparison.comparison, cost.cost, tables.tables,
)  # fmt: skip
"""The sections after the summary, in the page's order."""


def build_report(study_path, out_dir=None) -> Path:
    """Build the report of the study at ``study_path``; returns the path of ``report.html``.

    Raises :class:`ClogError` when the study has neither a CA screen of this code nor
    recirculating runs to report.
    """
    study_path = Path(study_path)
    out = Path(out_dir) if out_dir is not None else study_path / "report"
    t0 = time.perf_counter()
    with Study.open(study_path) as study:
        _mkdir(out)
        data = load_data(study_path, out, study)
        if data.ca is None and not data.avalanches:
            why = data.results.notes.get("screen", "it has no CA screen; run clog screen first")
            raise ClogError(f"cannot report study {str(study_path)!r}: {why}")
        sections = []
        if data.ca is not None:
            sections = [summary.summary(data), *(s(data) for s in SECTIONS)]
        sections += avalanches.avalanches(data)
        records = [s.record() for s in sections]
        created = study.get_meta("created_by")
    context = _page(study_path, created, data, records, time.perf_counter() - t0)
    html_path = out / "report.html"
    body = render(context)
    write_atomic(html_path, lambda tmp: tmp.write_text(body, encoding="utf-8"))
    return html_path


def _mkdir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ClogError(f"cannot create report folder {str(out)!r}: {exc.strerror}") from None


def _page(study_path: Path, created, data: ReportData, records, build_s: float) -> dict:
    intro = [
        f"Written by {created or 'clog'}. Intervals are 95 % (Wilson for P_jam, 1.96 s.e.m. for"
        " means, the posterior's 2.5-97.5 % quantiles for D50; each table's header says which)."
        " Realizations are pooled only within a point (same model, parameters and physics"
        f" fingerprint). Report built in {build_s:.1f} s.",
        f"Figure numbers (seed study Fig. N) are those of the seed study, {SEED_STUDY}. The scene"
        f" is the reference scene of {REFERENCE_SCENE} in the clog repository.",
    ]
    first, rest = (records[:1], records[1:]) if data.ca is not None else ([], records)
    return {
        "study_name": study_path.name,
        "study_path": str(study_path),
        "intro": intro,
        "summary": first,
        "contents": [{"id": r["id"], "title": r["title"]} for r in rest],
        "sections": rest,
    }
