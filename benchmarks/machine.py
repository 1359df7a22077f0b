"""What the benchmarks need of the machine: its CPU and its load, printed beside their figures,
and the installed `flexobs` command they time."""

from __future__ import annotations

import os
import platform
import shutil
import sys


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else the platform's machine type."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def load_average() -> str:
    """The 1-, 5- and 15-minute load averages: other work on the machine moves every figure."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def flexobs_command() -> str:
    """The path of the installed ``flexobs``; exit status 2 and one line if it is not on PATH."""
    exe = shutil.which("flexobs")
    if exe is None:
        print("flexobs is not on PATH: install the package first", file=sys.stderr)
        raise SystemExit(2)
    return exe
