"""What the benchmarks print about the machine beside their figures: its CPU and its load."""

from __future__ import annotations

import os
import platform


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
