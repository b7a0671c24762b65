"""``clog screen``: the CA swept over a (D, mu) grid, recorded in a study, summarized as a map."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from clog.fingerprint import fingerprint
from clog.pipeline import figures
from clog.pipeline.errors import ClogError
from clog.pipeline.identity import varying_columns
from clog.pipeline.models import get_model, params_dict
from clog.pipeline.stats import from_sums
from clog.pipeline.store import DB_NAME, Study, is_study, write_atomic
from clog.pipeline.sweep import SweepSize, execute, plan, sweep_size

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
    ca: dict = dataclasses.field(default_factory=dict)  # further CAParams fields (n_grains too)

    def __post_init__(self):
        if self.runs < 1:
            raise ClogError(f"runs must be at least 1, got {self.runs}")
        if self.seed < 0:
            raise ClogError(f"seed must be a non-negative integer, got {self.seed}")
        if not self.D or not self.mu:
            raise ClogError("the (D, mu) grid is empty")

    def params(self, pairs=None) -> list:
        """The CAParams of every grid point (or of the (D, mu) ``pairs`` given)."""
        model = get_model("ca")
        pairs = ((D, mu) for D in self.D for mu in self.mu) if pairs is None else pairs
        out = []
        for D, mu in pairs:
            try:
                out.append(model.params(D=float(D), mu=float(mu), **self.ca))
            except (ValueError, TypeError) as exc:
                raise ClogError(str(exc).splitlines()[0]) from None
        return out

    def validate(self) -> None:
        """Check every D and every mu (along the grid's two edges) without building the grid:
        each CAParams field is checked on its own, so the edges find any bad value."""
        self.params([(D, self.mu[0]) for D in self.D] + [(self.D[0], mu) for mu in self.mu])

    def as_meta(self) -> dict:
        return {
            "D": list(self.D),
            "mu": list(self.mu),
            "runs": self.runs,
            "seed": self.seed,
            "ca": dict(self.ca),
            "fingerprint": fingerprint("ca"),
        }

    @classmethod
    def from_meta(cls, meta: dict) -> ScreenSpec:
        return cls(
            D=tuple(meta["D"]),
            mu=tuple(meta["mu"]),
            runs=int(meta["runs"]),
            seed=int(meta["seed"]),
            ca=dict(meta.get("ca", {})),
        )


def screen_size(out: Path, spec: ScreenSpec) -> SweepSize:
    """The screen's size and CPU estimate, before anything is written (the rate is the study's
    own, if ``out`` is already a study with CA realizations)."""
    n_points = len(spec.D) * len(spec.mu)
    n_grains = int(spec.ca.get("n_grains", 200))
    if is_study(out):
        try:
            with Study.open(out) as study:
                return sweep_size("ca", n_points, spec.runs, n_grains, study)
        except ClogError:
            if (Path(out) / DB_NAME).stat().st_size:  # broken: refused before anything runs
                raise
            # else an empty database: another process has just begun to create this study
    return sweep_size("ca", n_points, spec.runs, n_grains)


def run_screen(
    out: Path,
    spec: ScreenSpec,
    executor,
    progress: Callable[[int, int], Callable[[int], None]] | None = None,
    confirm: Callable[[SweepSize], None] | None = None,
    kind: str = "screen",
) -> pd.DataFrame:
    """Run (or resume) the screen into the study ``out``; write its table and map; return the table.

    ``kind`` names the screen: "screen" (the raw CA: ``screen.csv``, the map the refine starts
    from) or "screen_calibrated" (the calibrated CA of ``clog screen --calibration``: its own
    ``screen_calibrated.csv`` and map, beside the raw screen in the same study).

    ``progress(total, already_done)`` may return a callback that is told how many realizations
    each finished chunk held. Points this code has not run yet, but that the study holds from
    another code version (another physics fingerprint), are run anew and never pooled with the
    old ones; ``table.attrs["other_fingerprints"]`` counts the old realizations kept apart.
    ``confirm(size)``, called before anything is built or written, may refuse the sweep by
    raising (the CLI's size guard: :data:`clog.pipeline.sweep.CONFIRM_CPU_S`).
    """
    if confirm is not None:
        spec.validate()
        Study.check_target(out)
        confirm(screen_size(Path(out), spec))
    params = spec.params()
    model = get_model("ca")
    with Study.create(out) as study:
        tasks = plan(study, model, params, spec.runs, spec.seed, chunk=executor.chunk(model.chunk))
        todo = tasks.todo
        total = len(params) * spec.runs
        others = study.other_fingerprints("ca", [params_dict(p) for p in params]) if todo else {}
        if todo:
            model.warm(params[0])
        cb = progress(total, total - todo) if progress else None
        execute(study, tasks, executor, cb)
        table = screen_table(study, tasks.point_ids, spec)
        meta = spec.as_meta()
        screens = [m for m in study.get_meta("screens", []) if m != meta]
        study.set_meta("screens", [*screens, meta])
        study.set_meta(kind, meta)
    table.attrs["other_fingerprints"] = others
    write_outputs(Path(out), table, kind)
    return table


def screen_table(study: Study, point_ids: Sequence[int], spec: ScreenSpec) -> pd.DataFrame:
    """Per-point summary of this screen's realizations (its points, seed and r < runs), from SQL
    sums; the silo's grain count and every CA parameter that varies are columns."""
    sums = study.summaries("ca", seed=spec.seed, r_max=spec.runs, point_ids=point_ids)
    table = from_sums(sums)
    pts = study.points("ca").set_index("point_id").loc[table["point_id"]]
    extra = varying_columns(pts.reset_index(), exclude=("n_grains",))
    shared = [json.loads(p)["n_grains"] for p in pts["params"]]
    table.insert(table.columns.get_loc("mu") + 1, "n_grains", shared)
    for c in extra.columns:
        table.insert(table.columns.get_loc("n_grains") + 1, c, extra[c].to_numpy())
    return table.drop(columns=["point_id", "variant"]).reset_index(drop=True)


KINDS = {"screen": "CA screen", "screen_calibrated": "calibrated CA screen"}


def write_outputs(out: Path, table: pd.DataFrame, kind: str = "screen") -> dict[str, Path]:
    paths = {"csv": out / f"{kind}.csv", "png": out / f"{kind}_pjam.png"}
    write_atomic(paths["csv"], lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"))
    paths["parquet"] = out / f"{kind}.parquet"
    write_atomic(paths["parquet"], lambda tmp: table.to_parquet(tmp, index=False))
    if len(table):
        ax = figures.pjam_heatmap(table, title=KINDS[kind] + r": $P_\mathrm{jam}(D, \mu)$")
        figures.save(ax, paths["png"])
    return paths
