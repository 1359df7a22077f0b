"""Cost of one tick of each FMU, called from Python through fmpy's FMI API.

Usage: python benchmarks/fmu_tick_cost.py [BUILD_DIR]   (builds the FMUs if missing)

Each FMU is driven alone, as a master would per tick: FMI 3 enterEventMode, setClock, set the
inputs, get the outputs, updateDiscreteStates, enterStepMode, doStep; FMI 2 set, get, doStep.
The pythonfmu flavour is measured in a child process (one instance per process).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fmu_driver import Driver, Unzipped  # noqa: E402

INPUTS = {
    "Excitation": {},
    "Plant": {"Iref2": 0.3},
    "Observer": {"Iref2": 0.3, "q2m": 0.01, "d_hat": 0.0},
    "DisturbanceObserver": {"e": 1e-6},
}
N = 4000


def measure(fmu: Path, name: str) -> float:
    d = Driver(Unzipped(fmu, Path(tempfile.mkdtemp())), outputs=None)
    d.initialize()
    inputs = INPUTS[name]
    for _ in range(200):
        d.tick(inputs)
    t0 = time.perf_counter()
    for _ in range(N):
        d.tick(inputs)
    us = (time.perf_counter() - t0) / N * 1e6
    d.free()
    return us


def main() -> None:
    if len(sys.argv) == 4:  # child: one pythonfmu measurement
        print(measure(Path(sys.argv[2]), sys.argv[3]))
        return
    from flexobs.ssp.product import build_all

    build = Path(sys.argv[1] if len(sys.argv) > 1 else "build")
    build_all(build)
    cpu = next(
        (
            ln.split(":", 1)[1].strip()
            for ln in open("/proc/cpuinfo")
            if ln.startswith("model name")
        ),
        "unknown CPU",
    )
    print(f"us per tick of one FMU from Python (fmpy, median of 3 x {N} ticks), {cpu}")
    print(f"{'FMU':<22}{'FMI 3':>10}{'FMI 2':>10}{'pythonfmu':>12}")
    for name in INPUTS:
        row = []
        for flavour in ("fmi3", "fmi2"):
            row.append(
                np.median([measure(build / flavour / f"{name}.fmu", name) for _ in range(3)])
            )
        py = [
            float(
                subprocess.run(
                    [
                        sys.executable,
                        __file__,
                        "child",
                        str(build / "pythonfmu" / f"{name}.fmu"),
                        name,
                    ],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
            )
            for _ in range(3)
        ]
        row.append(np.median(py))
        print(f"{name:<22}{row[0]:>10.1f}{row[1]:>10.1f}{row[2]:>12.1f}")


if __name__ == "__main__":
    main()
