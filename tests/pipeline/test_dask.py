"""The Dask executor on a LocalCluster (two worker processes) equals the local study bit for bit."""

import os
import signal
import sqlite3
import threading

import pytest

distributed = pytest.importorskip("distributed")

from clog.pipeline.executors import DaskExecutor, LocalExecutor  # noqa: E402
from clog.pipeline.screen import ScreenSpec, run_screen  # noqa: E402
from clog.pipeline.store import DB_NAME  # noqa: E402

pytestmark = pytest.mark.slow

SPEC = ScreenSpec(D=(1.5, 2.5, 3.5), mu=(0.2, 0.7), runs=400, seed=9)


def rows(study):
    conn = sqlite3.connect(study / DB_NAME)
    try:
        return conn.execute(
            "SELECT p.D, p.mu, r.seed, r.r, r.outcome, r.n_out, r.remaining, r.arch_size,"
            " r.n_steps FROM realizations r JOIN points p USING (point_id)"
            " ORDER BY p.D, p.mu, r.seed, r.r"
        ).fetchall()
    finally:
        conn.close()


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=50,
        ) as lc,
        Client(lc) as client,
    ):
        yield lc, client


@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "study"
    with LocalExecutor(2) as ex:
        run_screen(out, SPEC, ex)
    return out


def test_dask_screen_equals_local_bit_for_bit(cluster, local_study, tmp_path):
    lc, client = cluster
    with DaskExecutor(client=client) as ex:
        assert ex.workers == 2
        table = run_screen(tmp_path / "study", SPEC, ex).frame()
    assert rows(tmp_path / "study") == rows(local_study)
    assert len(table) == 6 and (table["runs"] == SPEC.runs).all()


def test_dask_scheduler_address_path(cluster, local_study, tmp_path):
    lc, _ = cluster
    with DaskExecutor(scheduler=lc.scheduler_address) as ex:
        run_screen(tmp_path / "study", SPEC, ex)
    assert rows(tmp_path / "study") == rows(local_study)


def test_a_worker_killed_mid_run_still_completes_the_study(cluster, local_study, tmp_path):
    lc, client = cluster
    pids = list(client.run(os.getpid).values())
    killed = threading.Event()

    def progress(total, done):
        def cb(n):
            if not killed.is_set():
                killed.set()
                os.kill(pids[0], signal.SIGKILL)  # a worker dies while chunks are in flight

        return cb

    with DaskExecutor(client=client) as ex:
        run_screen(tmp_path / "study", SPEC, ex, progress=progress)
    assert killed.is_set()
    assert rows(tmp_path / "study") == rows(local_study)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it


def test_dask_refine_equals_local(cluster, tmp_path):
    import shutil

    import numpy as np

    from clog.pipeline.config import from_dict
    from clog.pipeline.refine import run_refine

    cfg = from_dict(
        {
            "refine": {
                "mu": [0.5],
                "points": 2,
                "target_ci": 0.3,
                "min_runs": 3,
                "max_runs": 6,
                "seed": 5,
            },
            "silo": {"n_grains": 30},
            "dem": {
                "t_settle": 3.0,
                "t_max": 10.0,
                "jam_window": 2.0,
                "t_remaining": 3.0,
            },
        }
    )
    base = tmp_path / "base"
    with LocalExecutor(2) as ex:
        run_screen(
            base,
            ScreenSpec(
                D=tuple(np.arange(1.0, 6.01, 0.5)), mu=(0.5,), runs=40, seed=1, ca=cfg.ca_params()
            ),
            ex,
        )
    shutil.copytree(base, tmp_path / "dask")
    with LocalExecutor(2) as ex:
        local = run_refine(base, cfg, ex)
    _, client = cluster
    with DaskExecutor(client=client) as ex:
        remote = run_refine(tmp_path / "dask", cfg, ex)
    assert rows(tmp_path / "dask") == rows(base)
    assert remote.points.drop(columns="cpu_s").equals(local.points.drop(columns="cpu_s"))
    assert remote.transition.drop(columns="cpu_s").equals(local.transition.drop(columns="cpu_s"))
