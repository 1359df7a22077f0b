"""Start-up of the command line: whole-process wall time of `flexobs [cmd] --help`.

Prints, for each command, the median of N runs (default 7) beside `python3 -c pass` and
`python3 -c "import numpy, fmpy"` measured in the same run, so that the figures can be
compared on a machine whose speed drifts. Goal (issue 12): `flexobs --help` and
`flexobs <cmd> --help` <= 0.3 s.

    python benchmarks/startup.py [--runs N]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

from machine import cpu_model, flexobs_command, load_average

COMMANDS = (
    [],
    ["build"],
    ["simulate"],
    ["design"],
    ["table"],
    ["demo"],
    ["sweep"],
    ["report"],
    ["identify"],
    ["experiment"],
    ["tune"],
)


def wall(argv: list[str], runs: int) -> float:
    """Median whole-process wall time [s] of ``argv`` over ``runs`` runs (one warm-up)."""
    subprocess.run(argv, capture_output=True, check=True)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    exe = flexobs_command()
    print(f"CPU: {cpu_model()}; {os.cpu_count()} logical cores; Python {platform.python_version()}")
    print(f"load average at start: {load_average()}")
    print(f"median of {args.runs} runs, whole-process wall time")
    base = wall([sys.executable, "-c", "pass"], args.runs)
    heavy = wall([sys.executable, "-c", "import numpy, fmpy"], args.runs)
    print(f"{'python3 -c pass':<32}{base:>8.3f} s")
    label = 'python3 -c "import numpy, fmpy"'
    print(f"{label:<32}{heavy:>8.3f} s")
    worst = 0.0
    for sub in COMMANDS:
        s = wall([exe, *sub, "--help"], args.runs)
        worst = max(worst, s)
        label = " ".join(["flexobs", *sub, "--help"])
        print(f"{label:<32}{s:>8.3f} s   (+{s - base:.3f} s over python3 -c pass)")
    print(f"slowest: {worst:.3f} s (goal <= 0.3 s)")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
