"""``clog screen``: the CA swept over a (D, mu) grid, recorded in a study, summarized as a map."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from pipeline import figures
from pipeline.errors import ClogError
from pipeline.models import get_model
from pipeline.stats import from_sums
from pipeline.store import Study, write_atomic
from pipeline.sweep import execute, plan

DEFAULT_D = "1:6:0.25"
DEFAULT_MU = "0:1:0.05"
DEFAULT_RUNS = 200
DEFAULT_SEED = 1


@dataclasses.dataclass(frozen=True)
class ScreenSpec:
    D: tuple[float, ...]
    mu: tuple[float, ...]
    runs: int = DEFAULT_RUNS
    seed: int = DEFAULT_SEED
    ca: dict = dataclasses.field(default_factory=dict)  # further CAParams fields

    def __post_init__(self):
        if self.runs < 1:
            raise ClogError(f"runs must be at least 1, got {self.runs}")
        if self.seed < 0:
            raise ClogError(f"seed must be a non-negative integer, got {self.seed}")
        if not self.D or not self.mu:
            raise ClogError("the (D, mu) grid is empty")

    def params(self) -> list:
        model = get_model("ca")
        out = []
        for D in self.D:
            for mu in self.mu:
                try:
                    out.append(model.params(D=float(D), mu=float(mu), **self.ca))
                except (ValueError, TypeError) as exc:
                    raise ClogError(str(exc).splitlines()[0]) from None
        return out


def run_screen(
    out: Path,
    spec: ScreenSpec,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
) -> pd.DataFrame:
    """Run (or resume) the screen into the study ``out``; write its table and map; return the table.

    ``progress(total, already_done)`` may return a callback that is told how many realizations
    each finished chunk held.
    """
    params = spec.params()
    model = get_model("ca")
    with Study.create(out) as study:
        tasks = plan(study, model, params, spec.runs, spec.seed, chunk=executor.chunk(model.chunk))
        todo = tasks.todo
        total = len(params) * spec.runs
        if todo:
            model.warm(params[0])
        cb = progress(total, total - todo) if progress else None
        execute(study, tasks, executor, cb)
        table = screen_table(study, params, spec)
        study.set_meta(
            "screen",
            {
                "D": list(spec.D),
                "mu": list(spec.mu),
                "runs": spec.runs,
                "seed": spec.seed,
                "ca": spec.ca,
            },
        )
    write_outputs(Path(out), table)
    return table


def screen_table(study: Study, params: Sequence, spec: ScreenSpec) -> pd.DataFrame:
    """Per-point summary of this screen's realizations (its seed, r < runs), from SQL sums."""
    sums = study.summaries("ca", seed=spec.seed, r_max=spec.runs)
    want = {(float(p.D), float(p.mu)) for p in params}
    keep = [(d, m) in want for d, m in zip(sums["D"], sums["mu"], strict=True)]
    table = from_sums(sums[keep])
    return table.drop(columns=["point_id", "variant"]).reset_index(drop=True)


def write_outputs(out: Path, table: pd.DataFrame) -> dict[str, Path]:
    paths = {"csv": out / "screen.csv", "png": out / "screen_pjam.png"}
    write_atomic(paths["csv"], lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"))
    paths["parquet"] = out / "screen.parquet"
    write_atomic(paths["parquet"], lambda tmp: table.to_parquet(tmp, index=False))
    if len(table):
        ax = figures.pjam_heatmap(table, title=r"CA screen: $P_\mathrm{jam}(D, \mu)$")
        figures.save(ax, paths["png"])
    return paths
