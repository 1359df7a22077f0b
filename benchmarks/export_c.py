"""The cost of an exported observer (`flexobs export-c`, issue 29 item 4) per variant, beside the
FMU's model code and the 400 us tick.

What is measured: ``NAME_step`` of the generated library (double and float32), compiled by the
machine's C compiler with the export's strict flags (-std=c99 -O2, no LTO: the step is its own
translation unit), called once per tick over 10^6 ticks of the default scenario's inputs (2 s,
cycled; two axes moving for +lpv), each step timed alone with clock_gettime: the median, the
99.9th percentile and the maximum over the 10^6, so that the worst case shows (on a shared,
non-real-time machine the maximum is a preemption, not the code; a controller's real-time task
sees the median plus its cache misses). These include the clock's own cost, printed as "timer"
(an empty timed interval's median). The mean is that of the same steps run again in 10 timed
loops, the least disturbed (no clock per step: finer than the clock's resolution, 10 ns on
some machines). Beside it, the FMU's model code per tick (``flexobs.fmu.step_cost``: the
Observer's and DO's model_outputs + model_tick in a harness, the mean per tick, best of the
repetitions), and the multiply-adds per step read off the C code (step_cost's counts; +lpv:
the tick's plus 1/25 of a schedule). The share is the export's maximum over Ts = 400 us.

Run from the repository: ``python benchmarks/export_c.py [--iterations 1000000]
[--fmu-iterations 500000] [--variants 6K+coulomb 6L+do+lpv ...]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402

from flexobs.constants import TS  # noqa: E402
from flexobs.errors import DesignError  # noqa: E402
from flexobs.export import default_prefix, design_export, export_c  # noqa: E402
from flexobs.export.cost import time_exports  # noqa: E402
from flexobs.export.float32 import grid_variants  # noqa: E402
from flexobs.export.runner import STRICT_FLAGS  # noqa: E402
from flexobs.fmu.step_cost import lpv_step_costs, observer_step_costs  # noqa: E402
from flexobs.model.params import NOMINAL  # noqa: E402
from flexobs.toolchain import find_compiler  # noqa: E402


def fmu_costs(designs, iterations: int, reps: int) -> dict[str, float]:
    """ns per tick of the FMUs' model code per variant (LPV +do: the observer's alone)."""
    fixed = [str(d.variant) for d in designs if d.lpv is None]
    out = {c.variant: c.ns for c in observer_step_costs(fixed, iterations=iterations, reps=reps)}
    lpv = sorted({str(d.variant.without_do()) for d in designs if d.lpv is not None})
    for c in lpv_step_costs(lpv, ("linear",), iterations=iterations, reps=reps, stop_time=2.0):
        out[c.variant] = c.ns_tick
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=1_000_000, help="timed steps per build")
    ap.add_argument("--fmu-iterations", type=int, default=500_000)
    ap.add_argument("--reps", type=int, default=5, help="repetitions of the FMU harness")
    ap.add_argument("--variants", nargs="+", help="default: the Table 7 grid, +coulomb-enc, +lpv")
    args = ap.parse_args()

    designs = []
    for v in args.variants or grid_variants():
        try:
            designs.append(design_export(v, NOMINAL))
        except DesignError:
            pass
    cc = find_compiler()
    print(f"{platform.machine()} {platform.processor() or ''} {cc.version.splitlines()[0]}")
    print(f"flags: {' '.join(STRICT_FLAGS)}; {args.iterations} steps per build")
    exports = []
    for d in designs:
        p = default_prefix(d.variant)
        exports.append(export_c(d, p, [], NOMINAL, "double", test=False))
        exports.append(export_c(d, p + "_f32", [], NOMINAL, "float", test=False))
    fmu = fmu_costs(designs, args.fmu_iterations, args.reps)
    budget = TS * 1e9
    head = (
        f"{'variant':<20}{'MAC':>5}{'double: mean':>13}{'med':>5}{'p99.9':>7}{'max':>9}"
        f"{'float32: mean':>14}{'med':>5}{'p99.9':>7}{'max':>9}{'FMU model':>10}{'max/Ts':>9}"
    )
    print(f"ns per step; Ts = {budget:.0f} ns")
    print(head)
    costs = time_exports(exports, NOMINAL, args.iterations, cc.path)
    timer = 0.0
    for i in range(0, len(costs), 2):
        a, b = costs[i].times, costs[i + 1].times
        d = exports[i].design
        timer = a.timer
        key = str(d.variant.without_do()) if d.lpv is not None else str(d.variant)
        f = fmu.get(key, float("nan"))
        print(
            f"{str(d.variant):<20}{costs[i].mac:>5.0f}{a.mean:>13.1f}{a.median:>5.0f}"
            f"{a.p999:>7.0f}{a.max:>9.0f}{b.mean:>14.1f}{b.median:>5.0f}{b.p999:>7.0f}"
            f"{b.max:>9.0f}{f:>10.1f} {max(a.max, b.max) / budget:>8.1%}"
        )
    print(f"timer: {timer:.0f} ns per empty timed interval (inside the medians and maxima)")
    print("FMU model: observer + DO model code per tick (mean, best of the repetitions); LPV +do:")
    print("the scheduled observer's alone (the DO's n_do^2 + 2 n_do MACs not included)")


if __name__ == "__main__":
    main()
