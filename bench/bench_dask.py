"""Realizations per second of a CA screen: local threads vs a Dask LocalCluster of the same size.

    python bench/bench_dask.py [--workers 2] [--runs 2000]

Prints both rates and the overhead ratio local / dask, measured in this invocation (these
machines are shared and noisy: compare the ratio, not the absolute rates).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from clog.pipeline.executors import DaskExecutor, LocalExecutor
from clog.pipeline.screen import ScreenSpec, run_screen


def timed(executor, out: Path, spec: ScreenSpec) -> float:
    t0 = time.perf_counter()
    with executor as ex:
        run_screen(out, spec, ex)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=int, default=2000)
    args = ap.parse_args()
    spec = ScreenSpec(D=(1.5, 2.5, 3.5, 4.5), mu=(0.2, 0.5, 0.8), runs=args.runs, seed=3)
    n = len(spec.D) * len(spec.mu) * spec.runs
    from distributed import Client, LocalCluster

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        warm = ScreenSpec(D=(2.0,), mu=(0.5,), runs=10, seed=1)
        timed(LocalExecutor(args.workers), tmp / "warm", warm)  # compile / load the cache
        t_local = timed(LocalExecutor(args.workers), tmp / "local", spec)
        with (
            LocalCluster(
                n_workers=args.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=50,
            ) as lc,
            Client(lc) as client,
        ):
            timed(DaskExecutor(client=client), tmp / "dwarm", warm)
            t_dask = timed(DaskExecutor(client=client), tmp / "dask", spec)
    print(f"realizations: {n} ({len(spec.D) * len(spec.mu)} points x {spec.runs})")
    print(f"local ({args.workers} threads):        {n / t_local:10.0f} realizations/s")
    print(f"dask LocalCluster ({args.workers} workers): {n / t_dask:10.0f} realizations/s")
    print(f"overhead ratio local/dask:     {t_dask / t_local:10.2f}")


if __name__ == "__main__":
    main()
