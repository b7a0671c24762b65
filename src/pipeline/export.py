"""Export a study's tables for pandas users: CSV and Parquet, written atomically."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from clog.outcomes import Outcome, names
from clog.pipeline.identity import varying_columns
from clog.pipeline.stats import from_sums
from clog.pipeline.store import Study, write_atomic
from clog.pipeline.study_results import load, transition_table


def tables(study: Study) -> dict[str, pd.DataFrame]:
    """The study as tables: every realization, every point, per-point summaries, and the
    tables of its current stage results (:mod:`clog.pipeline.study_results`): ``transition``
    (transition.csv), ``refine`` and ``refine_history``, ``calibration`` and
    ``calibration_cv``, where the study has them.

    Outcomes are exported by name (``outcome``: "jammed", "flowed", "timeout", "unstable"),
    beside their code (``outcome_code``) and a boolean ``jammed``. Summaries are per point
    (``point_id``), with the point's fingerprint and every parameter that varies among the
    model's points as columns, so no two parameter sets are ever read as one.
    """
    real = study.realizations()
    codes = real["outcome"].to_numpy()
    real.insert(real.columns.get_loc("outcome"), "outcome_code", codes)
    real["outcome"] = names(codes)
    real.insert(real.columns.get_loc("outcome") + 1, "jammed", codes == Outcome.JAMMED)
    points = study.points()
    out = {"realizations": real, "points": points}
    for model in ("ca", "dem"):
        sums = study.summaries(model)
        if len(sums):
            table = from_sums(sums)
            pts = points[points["model"] == model].set_index("point_id").loc[table["point_id"]]
            table.insert(1, "fingerprint", pts["fingerprint"].to_numpy())
            extra = varying_columns(pts.reset_index())
            for i, c in enumerate(extra.columns):
                table.insert(table.columns.get_loc("mu") + 1 + i, c, extra[c].to_numpy())
            out[f"{model}_points_summary"] = table
    results = load(study)
    out["transition"] = transition_table(results)
    if results.refine is not None:
        out["refine"] = results.refine.points
        out["refine_history"] = results.refine.history
    if results.calibration is not None:
        out["calibration"] = results.calibration.fit.table()
        if results.calibration.cv is not None:
            out["calibration_cv"] = results.calibration.cv
    return out


def export(study_path, out_dir=None, formats=("csv", "parquet")) -> list[Path]:
    """Write each table of :func:`tables` as ``<name>.csv`` and ``<name>.parquet``."""
    study_path = Path(study_path)
    out = Path(out_dir) if out_dir is not None else study_path / "export"
    with Study.open(study_path) as st:  # a missing study is refused before anything is made
        data = tables(st)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, df in data.items():
        if "csv" in formats:
            written.append(
                write_atomic(out / f"{name}.csv", lambda tmp, d=df: d.to_csv(tmp, index=False))
            )
        if "parquet" in formats:
            written.append(
                write_atomic(
                    out / f"{name}.parquet", lambda tmp, d=df: d.to_parquet(tmp, index=False)
                )
            )
    return written
