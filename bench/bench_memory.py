"""Peak memory of `clog screen` against the number of realizations (the goal: bounded memory).

    python bench/bench_memory.py            # 21 x 11 points x {100, 1000} runs
    python bench/bench_memory.py --large    # also 81 x 41 points x 1000 runs (a few minutes)

Each screen runs in a fresh subprocess; its peak resident memory (ru_maxrss) is printed with the
ratio to the smallest run measured in the same invocation. Results stream into SQLite and the
summaries are aggregated there, so the peak should stay flat as the realizations grow.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def peak_of(args: list[str]) -> tuple[float, float]:
    """(peak RSS in MiB, wall seconds) of one `clog screen` in a child process."""
    code = (
        "import resource, sys\n"
        "from clog.pipeline.cli import entry\n"  # as the clog script runs it
        "try:\n    entry(sys.argv[1:])\n"
        "except SystemExit:\n    pass\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True
    )
    wall = time.perf_counter() - t0
    return int(out.stdout.strip().splitlines()[-1]) / 1024, wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--large", action="store_true", help="add the 81 x 41 x 1000 screen")
    a = ap.parse_args()
    cases = [("21 x 11", "1:6:0.25", "0:1:0.1", 100), ("21 x 11", "1:6:0.25", "0:1:0.1", 1000)]
    if a.large:
        cases.append(("81 x 41", "1:6:0.0625", "0:1:0.025", 1000))
    with tempfile.TemporaryDirectory() as tmp:
        peak_of(["screen", "--D", "2", "--mu", "0.5", "--runs", "5", "--study", f"{tmp}/warm"])
        base = None
        head = ("grid", "runs", "realizations", "peak MiB", "ratio", "wall s")
        print("{:>8} {:>6} {:>13} {:>9} {:>6} {:>7}".format(*head))
        for i, (name, D, mu, runs) in enumerate(cases):
            mib, wall = peak_of(
                [
                    "screen",
                    "--D",
                    D,
                    "--mu",
                    mu,
                    "--runs",
                    str(runs),
                    "--study",
                    str(Path(tmp) / f"s{i}"),
                ]
            )
            base = base or mib
            gx, gy = (int(v) for v in name.split(" x "))
            n = gx * gy * runs
            print(f"{name:>8} {runs:6d} {n:13d} {mib:9.1f} {mib / base:6.2f} {wall:7.1f}")


if __name__ == "__main__":
    main()
