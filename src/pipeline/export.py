"""Export a study's tables for pandas users: CSV and Parquet, written atomically."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from pipeline.stats import from_sums
from pipeline.store import Study, write_atomic


def tables(study: Study) -> dict[str, pd.DataFrame]:
    """The study as tables: every realization, every point, and per-point summaries."""
    out = {"realizations": study.realizations(), "points": study.points()}
    for model in ("ca", "dem"):
        sums = study.summaries(model)
        if len(sums):
            out[f"{model}_points_summary"] = from_sums(sums)
    return out


def export(study_path, out_dir=None, formats=("csv", "parquet")) -> list[Path]:
    """Write each table of :func:`tables` as ``<name>.csv`` and ``<name>.parquet``."""
    study_path = Path(study_path)
    out = Path(out_dir) if out_dir is not None else study_path / "export"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with Study.open(study_path) as st:
        data = tables(st)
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
