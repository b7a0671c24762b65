"""The main job (``clog run``): the order of the stages, within one wall-clock deadline.

The job's stages are, in this order and only here: the screen, the refine, the calibration, the
calibrated screen and the report (:func:`run`); each stage hands the next its typed result
through the study store, and none runs another. All but the refine are a fixed amount of work;
the refine runs until its targets are met or its budget is spent, so it is the stage that gives
way on a slow machine. It starts no new DEM realization once

    now + f t_CA R_cal(points) + t_screen + t_report > deadline,

so that what comes after it still fits:

* ``R_cal``: :func:`clog.pipeline.calibrate.calibration_realizations` of the base-physics DEM
  points the refine has started (the variants are not calibrated on), an upper bound on the CA
  realizations of the calibration;
* ``t_CA``: wall seconds per CA realization, measured once before the refine (:func:`ca_rate`:
  the raw CA over the widths and frictions of the DEM's transitions); ``f`` =
  :data:`CA_MARGIN` for what that rate leaves out (the calibrated CA and the D50 grids up to
  7 d; the DEM realizations still running at the cut);
* ``t_screen``: the calibrated screen has the first screen's size, so its time is
  :func:`screen_allowance` of the first screen's CA CPU seconds;
* ``t_report``: :data:`REPORT_S`, the report's time on a slow 2-core machine.

The deadline counts from the job's start (the install is before it). A faster machine reaches
the refine's own budget first, and the job is the same as without a deadline.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from clog.pipeline import calibrate

MAIN_JOB_CALIBRATION = {"runs": 40, "evaluations": 250, "d50_runs": 200}
"""The main job's calibration: fewer CA runs and D50 runs than clog calibrate's defaults (300 and
400), so that more of the job's 10 minutes on 2 cores go to the DEM, and evaluations enough for
the fit to converge on the main job's data (from the screen's CA, Nelder-Mead has converged in
about 220; each held-out friction's fit has the same allowance). 40 CA runs give each point's
P_jam to +-0.08 (1 s.e. at 0.5), against the +-0.25 of the 2-4 DEM realizations per point such
a job measures (or more); 200 runs give a held-out D50 to 0.02-0.06 d."""

CA_MARGIN = 1.2
"""The measured CA rate's margin: in main jobs on a slow 2-core machine the calibration ran at
0.165-0.168 ms per CA realization, where :func:`ca_rate` measured 0.148-0.167 ms (and single
evaluations at the refine's first points 0.14-0.19 ms)."""

MEASUREMENTS = 3
"""Emulator evaluations timed for t_CA (their median): one alone varied by +-15 %."""

RATE_RUNS = 40
"""CA realizations per (D, mu) of each timed evaluation."""

REPORT_S = 40.0
"""Seconds reserved for the report: it took 27-38 s on a slow 2-core machine (13 figures and one
DEM realization rerun for the arch snapshots)."""


def ca_rate(base: dict, workers: int | None = None) -> float:
    """Wall seconds per raw-CA realization over the widths and frictions where the calibration
    runs the CA: the median of :data:`MEASUREMENTS` emulator evaluations of :data:`RATE_RUNS`
    realizations at each (D, mu) of D = 2, 2.5, ..., 6 and mu = 0, 0.25, ..., 1 (about 0.3 s
    each on a slow 2-core machine)."""
    D, mu = np.meshgrid(np.arange(2.0, 6.01, 0.5), np.arange(0.0, 1.01, 0.25))
    emu = calibrate.Emulator(mu.ravel(), D.ravel(), base, RATE_RUNS, workers=workers)
    walls = []
    for _ in range(MEASUREMENTS):
        t0 = time.perf_counter()
        emu.jams({})
        walls.append(time.perf_counter() - t0)
    return float(np.median(walls)) / (RATE_RUNS * D.size)


class Deadline:
    """``stop_at`` of :func:`clog.pipeline.refine.run_refine` for a job that has the
    calibration, the calibrated screen and the report still to do (module docstring).

    ``end``: the job's deadline (``time.monotonic()``); ``ca_s``: wall seconds per CA
    realization (:func:`ca_rate`); ``screen_s``: the calibrated screen's allowance.
    """

    def __init__(
        self,
        end: float,
        ca_s: float,
        screen_s: float,
        calibration: dict | None = None,
        report_s: float = REPORT_S,
    ):
        self.end, self.ca_s = float(end), float(ca_s)
        self.screen_s, self.report_s = float(screen_s), float(report_s)
        self.calibration = dict(MAIN_JOB_CALIBRATION if calibration is None else calibration)
        self.realizations = 0  # R_cal at the last reserve

    @classmethod
    def for_study(cls, path, end: float, screen_s: float, workers=None, calibration=None):
        """The deadline of the study at ``path``, whose screen has been run: its CA rate is
        measured now, with the screen's silo."""
        from clog.pipeline.store import Study
        from clog.pipeline.study_results import load

        with Study.open(path) as study:
            base, _ = calibrate.ca_base(load(study).screen)
        return cls(end, ca_rate(base, workers), screen_s, calibration)

    def reserve(self, points) -> float:
        """Seconds to keep for the stages after the refine, given the refine's points."""
        mu = [p.scene.mu for p in points if not p.variant]
        c = self.calibration
        self.realizations = calibrate.calibration_realizations(
            mu, c["runs"], c["evaluations"], cv=True,
            d50_runs=c.get("d50_runs", calibrate.D50_RUNS),
        )  # fmt: skip
        return CA_MARGIN * self.ca_s * self.realizations + self.screen_s + self.report_s

    def describe(self) -> str:
        """What the last reserve kept, in words."""
        cal_s = CA_MARGIN * self.ca_s * self.realizations
        return (
            f"{cal_s + self.screen_s + self.report_s:.0f} s kept for the stages after it:"
            f" {cal_s:.0f} s for the calibration (at most {self.realizations:,} CA realizations"
            f" at {self.ca_s * 1e3:.3f} ms each, measured, times {CA_MARGIN:g}),"
            f" {self.screen_s:.0f} s for the calibrated screen and {self.report_s:.0f} s for the"
            " report"
        )

    def __call__(self, points) -> float:
        return self.end - self.reserve(points)


SCREEN_OVERHEAD = 1.5
"""The calibrated screen's wall time over its CA CPU seconds per thread: the main job's screens
took 11-14 s wall for 20-23 CPU s on 2 cores (1.1-1.4)."""


def screen_allowance(ca_cpu_s: float, workers: int | None = None) -> float:
    """The calibrated screen's allowance: :data:`SCREEN_OVERHEAD` x the first screen's CA CPU
    seconds over the threads (not its wall time, which holds the first compilation of the
    kernels on a fresh machine, or nothing where the screen was resumed from the store)."""
    threads = workers or os.cpu_count() or 1
    return SCREEN_OVERHEAD * float(ca_cpu_s) / threads


def main_job_config(cfg):
    """The main job's study, ``cfg`` with its refine and variant: the DEM's transition at
    mu = 0, 0.25, 0.5, 0.6, 0.75 and 1, slices at D = 3, 3.5 and 4 for the friction figures,
    and a 10 % radius-noise variant at mu = 0.6."""
    import dataclasses

    from clog.pipeline.config import RefineConfig, Variant

    refine = RefineConfig(
        mu=(0.0, 0.25, 0.5, 0.6, 0.75, 1.0), target_d50=0.1, target_ci=0.2, budget=300.0,
        min_runs=4, batch=4, max_runs=48, slice_D=(3.0, 3.5, 4.0),
    )  # fmt: skip
    variants = (Variant("radius noise 10 %", {"radius_noise": 0.1}, (0.6,)),)
    return dataclasses.replace(cfg, refine=refine, variants=variants)


@dataclasses.dataclass(frozen=True)
class JobResult:
    """What the main job made: each stage's result, the report's path, how the refine ended
    (``kept``: what the deadline kept for the stages after it, "" when it did not cut the
    refine) and the job's wall seconds against its deadline."""

    screen: object
    refine: object
    calibration: object
    calibrated: object
    report: object
    kept: str
    seconds: float
    deadline_s: float


class Events:
    """What the main job tells its caller: ``progress(label)`` returns a progress factory
    (``factory(total, done) -> callback``) or None, for the stages "screen", "refine",
    "calibrate: <part>" and "calibrated screen"; the callbacks are told what
    :mod:`clog.pipeline.progress` describes (the refine's rounds, the calibration's -log L, the
    end of each stage), and :func:`clog.pipeline.progress.for_stage` makes them.
    ``confirm(label)`` is the size guard of a sweep or None; ``done(stage, result)`` is called
    as each stage finishes ("screen", "refine", "calibration", "screen_calibrated", "report").
    The defaults say nothing."""

    def progress(self, label: str):
        return None

    def confirm(self, label: str):
        return None

    def done(self, stage: str, result) -> None:
        pass


def run(out, cfg, screen_spec, executor, workers=None, deadline_s: float = 450.0,
        events: Events | None = None) -> JobResult:  # fmt: skip
    """The main job on the study ``out``: the screen of ``screen_spec``, the refine of
    ``cfg.refine`` (cut so that what follows fits the deadline, module docstring), the
    calibration (:data:`MAIN_JOB_CALIBRATION`), the calibrated screen on the screen's grid and
    the report. ``executor``: an entered executor for the sweeps; ``workers``: local threads of
    the CA work that runs in this process (the calibration). Returns a :class:`JobResult`."""
    from clog.pipeline import screen as sc
    from clog.pipeline.refine import run_refine
    from clog.pipeline.report import build_report

    ev = events or Events()
    t0 = time.monotonic()
    end = t0 + float(deadline_s)
    screened = sc.run_screen(
        out, screen_spec, executor, progress=ev.progress("screen"), confirm=ev.confirm("screen")
    )
    ev.done("screen", screened)
    allowance = screen_allowance(screened.cpu_s, workers)
    stop_at = Deadline.for_study(out, end, allowance, workers, MAIN_JOB_CALIBRATION)
    refined = run_refine(out, cfg, executor, progress=ev.progress("refine"), stop_at=stop_at)
    ev.done("refine", refined)
    kept = stop_at.describe() if refined.stopped_by == "deadline" else ""
    c = MAIN_JOB_CALIBRATION
    cal = calibrate.calibrate_study(
        out, runs=c["runs"], workers=workers, max_evaluations=c["evaluations"],
        d50_runs=c.get("d50_runs", calibrate.D50_RUNS),
        progress=_labelled(ev, "calibrate"),
    )  # fmt: skip
    ev.done("calibration", cal)
    spec = dataclasses.replace(screen_spec, ca={**screen_spec.ca, **cal.ca()})
    calibrated = sc.run_screen(
        out, spec, executor, progress=ev.progress("calibrated screen"),
        confirm=ev.confirm("calibrated screen"), kind="screen_calibrated", calibration_id=cal.id,
    )  # fmt: skip
    ev.done("screen_calibrated", calibrated)
    page = build_report(out)
    ev.done("report", page)
    return JobResult(screened, refined, cal, calibrated, page, kept, time.monotonic() - t0,
                     float(deadline_s))  # fmt: skip


def _labelled(ev: Events, stage: str):
    """The calibration's ``progress(label, total)`` from the events' factories."""

    def make(label, total):
        factory = ev.progress(f"{stage}: {label}")
        return factory(total, 0) if factory is not None else None

    return make
