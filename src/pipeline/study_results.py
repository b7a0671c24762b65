"""What a study holds now: its stages' current results, and the table of its transitions.

A stored result is *current* when this code could have made it: its model's physics
fingerprint is this code's, and a calibrated screen ran the study's current calibration. A
result that is not current is kept in the store but used nowhere; :attr:`StudyResults.notes`
says why, in words a user can act on. ``transition.csv`` (:func:`transition_table`) holds the
rows of the current raw and calibrated screens and of the current refine, one per (model,
variant, friction): every D50 that the report, the calibration's validation and the command
line show is one of its values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from clog.fingerprint import fingerprint
from clog.pipeline.results import CalibrationResult, RefineResult, ScreenResult

if TYPE_CHECKING:
    import pandas as pd

    from clog.pipeline.store import Study


@dataclass(frozen=True)
class StudyResults:
    """The current results of a study's stages (None: absent, or not current; ``notes`` has
    why, by stage: "screen", "screen_calibrated", "refine", "calibration")."""

    screen: ScreenResult | None = None
    calibrated: ScreenResult | None = None
    refine: RefineResult | None = None
    calibration: CalibrationResult | None = None
    notes: dict = field(default_factory=dict)

    def screens(self) -> dict[str, ScreenResult]:
        """The current screens by kind ("screen", "screen_calibrated")."""
        out = {"screen": self.screen, "screen_calibrated": self.calibrated}
        return {k: v for k, v in out.items() if v is not None}

    def calibration_dem_note(self) -> str:
        """Whether the calibration was fitted to all the refine's DEM realizations ("" if so)."""
        cal, ref = self.calibration, self.refine
        if cal is None or ref is None or cal.dem_counts is None:
            return ""
        fitted = int(cal.dem_counts["n"].sum())
        base = ref.points[ref.points["variant"] == ""]
        measured = int((base["runs"] - base["n_unstable"].fillna(0)).sum())
        if measured > fitted:
            return (
                f"the calibration was fitted to {fitted} DEM realizations and the refine has"
                f" {measured} now; rerun clog calibrate to fit them all"
            )
        return ""


def load(study: Study) -> StudyResults:
    """The study's current results (module docstring)."""
    notes = {}
    ca, dem = fingerprint("ca"), fingerprint("dem")
    screen = study.result("screen", ScreenResult)
    if screen is None and study.get_meta("avalanche"):
        notes["screen"] = (
            "it is an avalanche study (clog avalanche), not a screen: its tables are"
            " avalanches.csv and avalanche_summary.csv, and clog report draws them"
        )
    elif screen is None:
        notes["screen"] = "the study has no CA screen of this clog; run clog screen"
    elif screen.fingerprint != ca:
        notes["screen"] = (
            f"its CA screen was run by other CA code ({screen.fingerprint}, now {ca}); rerun"
            " clog screen (the old realizations are kept apart)"
        )
        screen = None
    cal = study.result("calibration", CalibrationResult)
    if cal is not None and (cal.ca_fingerprint != ca or cal.dem_fingerprint != dem):
        which = "CA" if cal.ca_fingerprint != ca else "DEM"
        notes["calibration"] = (
            f"its calibration was fitted for other {which} code; rerun clog calibrate"
        )
        cal = None
    calibrated = study.result("screen_calibrated", ScreenResult)
    if calibrated is not None:
        why = ""
        if calibrated.fingerprint != ca:
            why = "was run by other CA code; rerun clog screen --calibration"
        elif cal is None:
            why = "has no current calibration to belong to; run clog calibrate"
        elif calibrated.calibration_id != cal.id:
            why = (
                "was run with an earlier calibration; rerun clog screen --calibration with this one"
            )
        if why:
            notes["screen_calibrated"] = f"its calibrated screen {why}"
            calibrated = None
    elif cal is not None:
        notes["screen_calibrated"] = (
            "the study has no calibrated screen; run clog screen --calibration"
        )
    refine = study.result("refine", RefineResult)
    if refine is not None and refine.fingerprint != dem:
        notes["refine"] = (
            f"its refine was run by other DEM code ({refine.fingerprint}, now {dem}); rerun"
            " clog refine"
        )
        refine = None
    return StudyResults(screen, calibrated, refine, cal, notes)


def _parts(results: StudyResults) -> list:
    parts = [results.screen and results.screen.transition,
             results.calibrated and results.calibrated.transition,
             results.refine and results.refine.transition]  # fmt: skip
    return [p for p in parts if p is not None]


def transition_table(results: StudyResults) -> pd.DataFrame:
    """The rows of ``transition.csv`` (:data:`clog.pipeline.transition.COLUMNS`): the current
    raw screen's, the current calibrated screen's, the current refine's."""
    from clog.pipeline import transition as tr

    return tr.frame(_parts(results))


def write_transition(path) -> Path:
    """Write the study's ``transition.csv`` from its current results (without pandas where no
    stage result needs it: a first screen's)."""
    from clog.pipeline import transition as tr
    from clog.pipeline.store import Study, write_atomic

    path = Path(path)
    with Study.open(path) as study:
        cols = tr.concat(_parts(load(study)))
    return write_atomic(path / "transition.csv", lambda tmp: write_rows_csv(tmp, cols))


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, float | np.floating):
        return "" if v != v else f"{float(v):.6g}"
    return str(v)


def write_rows_csv(path, columns: dict) -> None:
    """A small table of mixed columns (text, booleans, numbers, None) as CSV, as pandas's
    ``to_csv(index=False, float_format="%.6g")`` writes it, without pandas."""
    import csv

    names = list(columns)
    n = len(next(iter(columns.values()))) if names else 0
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(names)
        for i in range(n):
            w.writerow([_cell(columns[c][i]) for c in names])
