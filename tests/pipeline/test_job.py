"""clog run's deadline: what the refine keeps for the calibration, calibrated screen and report."""

import types

import pytest

from clog.pipeline import calibrate as cb
from clog.pipeline import job
from clog.pipeline.executors import LocalExecutor
from clog.pipeline.screen import ScreenSpec, run_screen

CAL = {"runs": 20, "evaluations": 5}


@pytest.fixture(scope="module")
def screened(tmp_path_factory):
    out = tmp_path_factory.mktemp("job") / "study"
    spec = ScreenSpec(D=(2.0, 3.0, 4.0), mu=(0.25, 0.5), runs=10, seed=1, ca={"n_grains": 40})
    with LocalExecutor(2) as ex:
        run_screen(out, spec, ex)
    return out


def _point(D, mu, variant=""):
    return types.SimpleNamespace(variant=variant, scene=types.SimpleNamespace(D=D, mu=mu))


def test_the_reserve_is_the_measured_ca_time_of_the_calibration_to_come(screened, monkeypatch):
    evaluations = []
    real = cb.Emulator.jams

    def jams(self, values):
        evaluations.append((self.runs, self.mu.size, dict(values)))
        return real(self, values)

    monkeypatch.setattr(cb.Emulator, "jams", jams)
    dl = job.Deadline.for_study(screened, end=1000.0, screen_s=7.0, workers=2, calibration=CAL)
    # measured once, now, with the raw CA of the screen's silo over 9 widths x 5 frictions
    assert evaluations == [(job.RATE_RUNS, 45, {})] * job.MEASUREMENTS and dl.ca_s > 0
    assert dl.reserve([]) == 7.0 + job.REPORT_S  # no DEM point: nothing to calibrate
    pts = [_point(D, mu) for mu in (0.25, 0.5) for D in (2.5, 3.0, 3.5)]
    r1 = dl.reserve(pts)
    n = cb.calibration_realizations([p.scene.mu for p in pts], 20, 5)
    assert r1 == pytest.approx(job.CA_MARGIN * dl.ca_s * n + 7.0 + job.REPORT_S)
    assert f"{n:,} CA realizations" in dl.describe()
    more = pts + [_point(4.0, 0.5)]
    r2 = dl.reserve(more + [_point(4.0, 0.5, variant="radius noise 10 %")])
    assert len(evaluations) == job.MEASUREMENTS  # not measured again
    n2 = cb.calibration_realizations([0.25] * 3 + [0.5] * 4, 20, 5)
    assert r2 == pytest.approx(job.CA_MARGIN * dl.ca_s * n2 + 7.0 + job.REPORT_S)
    assert r2 > r1 and dl(more) == pytest.approx(1000.0 - r2)  # variants are not calibrated on


def test_the_ca_rate_is_per_realization():
    base = {"n_grains": 40}
    small = job.ca_rate(base, workers=1)
    assert 0 < small < 0.01  # seconds per 40-grain CA realization


def test_the_screen_allowance_is_the_screens_ca_time_over_its_threads():
    assert job.screen_allowance(20.0, workers=2) == job.SCREEN_OVERHEAD * 10.0
    assert job.screen_allowance(8.0, workers=4) == job.SCREEN_OVERHEAD * 2.0


def test_the_main_job_runs_its_stages_in_order_each_on_the_last_ones_result(tmp_path, monkeypatch):
    """job.run: screen, refine, calibration, calibrated screen, report, in that order and once
    each; the calibrated screen runs the calibration's parameters and names its id; the refine
    leaves the calibration to the calibration stage; transition.csv ends with the rows of all
    three models, the calibrated CA's the calibrated screen's own."""
    import dataclasses

    import pandas as pd

    from clog.pipeline import refine as rf
    from clog.pipeline.config import StudyConfig
    from clog.pipeline.results import CalibrationResult, RefineResult, ScreenResult
    from standin import StandIn

    monkeypatch.setattr(rf, "get_model", lambda name: StandIn(D50=2.0, w=0.2, slope=1.2))
    monkeypatch.setattr(job, "MAIN_JOB_CALIBRATION", {**CAL, "d50_runs": 40})
    cfg = dataclasses.replace(job.main_job_config(StudyConfig()))
    cfg = dataclasses.replace(
        cfg, silo=dataclasses.replace(cfg.silo, n_grains=40), variants=(),
        refine=dataclasses.replace(cfg.refine, mu=(0.25, 0.5), budget=60.0, max_runs=8),
    )  # fmt: skip
    spec = ScreenSpec(D=tuple(x / 4 for x in range(4, 25)), mu=(0.0, 0.25, 0.5, 0.75), runs=20,
                      seed=1, ca={"n_grains": 40})  # fmt: skip
    seen = []

    class Events(job.Events):
        def done(self, stage, result):
            seen.append((stage, result))

    with LocalExecutor(2) as ex:
        done = job.run(tmp_path / "demo", cfg, spec, ex, workers=2, deadline_s=400.0,
                       events=Events())  # fmt: skip
    stages = [s for s, _ in seen]
    assert stages == ["screen", "refine", "calibration", "screen_calibrated", "report"]
    kinds = [type(r) for _, r in seen[:4]]
    assert kinds == [ScreenResult, RefineResult, CalibrationResult, ScreenResult]
    cal, calibrated = seen[2][1], seen[3][1]
    assert calibrated.kind == "screen_calibrated" and calibrated.calibration_id == cal.id
    assert all(calibrated.spec.ca[k] == v for k, v in cal.fit.values.items())
    assert done.report.name == "report.html" and done.report.is_file()
    trans = pd.read_csv(tmp_path / "demo" / "transition.csv", keep_default_na=False)
    assert set(trans["model"]) == {"ca_raw", "ca_calibrated", "dem"}
    for mu in (0.25, 0.5):
        assert {"ca_raw", "ca_calibrated", "dem"} <= set(trans.loc[trans.mu == mu, "model"])
    ours = pd.DataFrame(calibrated.transition)
    got = trans[trans.model == "ca_calibrated"].reset_index(drop=True)
    assert got["D50"].to_numpy() == pytest.approx(ours["D50"].to_numpy(), rel=1e-5)
