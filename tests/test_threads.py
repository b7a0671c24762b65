"""clog.threads: the check of a batch's thread count, and every batch runner refuses a bad one.

The DEM's runners keep checks of their own (moving them would change the DEM's physics
fingerprint, and stored DEM realizations would no longer pool): ``dem.run_batch`` takes True
as 1 thread."""

import os

import numpy as np
import pytest

from clog.threads import n_threads_of

BAD = [0, -1, 1.5, True, "2", np.float64(2.0)]


def test_a_positive_integer_or_none():
    assert n_threads_of(None) == (os.cpu_count() or 1)
    assert n_threads_of(1) == 1 and n_threads_of(3) == 3
    for bad in BAD:
        with pytest.raises(ValueError, match=r"^n_threads must be a positive integer or None"):
            n_threads_of(bad)


def _runners():
    """Each public batch runner, called with valid arguments and the given n_threads."""
    from clog.ca import CAParams, run_batch
    from clog.ca.flow import CAFlowParams, run_flow_batch
    from clog.ca.run import grid_kernel_args
    from clog.dem import Scene
    from clog.dem import run_batch as dem_batch
    from clog.dem.flow import FlowScene
    from clog.dem.flow import run_flow_batch as dem_flow_batch
    from clog.pipeline.calibrate import run_points_parallel

    states = np.ones((2, 4), dtype=np.uint64)
    args = grid_kernel_args(CAParams(D=1.0, mu=0.0), np.array([2.0]), np.array([0.5]))
    return {
        "ca.run_batch": lambda n: run_batch(CAParams(D=3.0, mu=0.5), states, n_threads=n),
        "ca.run_flow_batch": lambda n: run_flow_batch(
            CAFlowParams(D=4.0, mu=0.3, n_grains=300, avalanches=20, gap=10), states, n_threads=n
        ),
        "dem.run_batch": lambda n: dem_batch(Scene(D=4.0, mu=0.5), states, n_threads=n),
        "dem.run_flow_batch": lambda n: dem_flow_batch(
            FlowScene(D=4.0, tap=1.0, n_grains=150, wall_height=25.0, t_settle=8.0),
            states,
            n_threads=n,
        ),
        "calibrate.run_points_parallel": lambda n: run_points_parallel(
            *args, np.array([2]), states, n_threads=n
        ),
    }


@pytest.mark.parametrize("name", list(_runners()))
def test_every_batch_runner_refuses_a_bad_thread_count_before_it_runs(name):
    run = _runners()[name]
    for bad in BAD:
        if name == "dem.run_batch" and bad is True:
            continue
        with pytest.raises(ValueError, match=r"^n_threads must be a positive integer"):
            run(bad)
