"""The controller's compute budget: cost of one observer (and DO) update per variant, in C.

What is measured, and why this way: the quantity of interest is what a drive controller would
spend per 400 us tick on the estimator, i.e. the observer's and the DO's per-tick arithmetic.
That is exactly ``model_outputs()`` + ``model_tick()`` of ``fmus/observer/model.c`` and
``fmus/disturbance_observer/model.c`` -- the code the FMUs run -- so a small C harness
(``src/flexobs/fmu/model_step_harness.c``, driven by ``flexobs.fmu.step_cost``, which ``flexobs
report`` uses for its Table 1) is compiled against those files and the generated ``model_vars``
with the FMUs' flags (-O2 -ffp-contract=off, no LTO: nothing is inlined or hoisted) and times
millions of ticks with realistic inputs (a recorded multisine run, cycled). The minimum over
repetitions is reported (the least disturbed by other processes); the FMI layer is not part of a
controller, so it is excluded here and shown separately: the "via FMI" columns are the time
spent inside the Observer's and DO's FMI 3 calls per tick (setClock, set/get, update,
enterStepMode, doStep, enterEventMode) in the full clocked co-simulation with the native
engine's profile (which adds ~2 timer reads per call).

The multiply-add counts (MAC) are read off the C code: see ``flexobs.fmu.step_cost``.

The LPV observer (issue 18) follows: the cost of one schedule update (``model_schedule()``
alone: interpolating the n^2 + 7n scheduled entries) and of a tick of the LPV observer (with
the spring anchor, the schedule before every 25th tick included), on the two-axis run's inputs.

Run from the repository: ``python benchmarks/observer_cost.py [--iterations 2000000]
[--lpv-only]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from flexobs.fmu.step_cost import (  # noqa: E402
    build_harness,
    lpv_step_costs,
    mac_count,
    time_model,
)
from flexobs.toolchain import PORTABLE_FLAGS, find_compiler  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BUDGET_NS = 400_000.0
BASES = ("4L", "5L", "6L", "5K", "6K", "7K")
LPV_VARIANTS = ("4L+coulomb", "6L+coulomb", "6K+coulomb")
SUFFIXES = ("", "+coulomb", "+do", "+coulomb+do")
FLAGS = PORTABLE_FLAGS  # the FMUs' flags (flexobs.toolchain), for an executable


def via_fmi(ssp: Path, variant: str, obs: dict, do: dict) -> tuple[float, float]:
    """ns per tick inside the Observer's and the DO's FMI 3 calls (native engine profile)."""
    from flexobs.cosim import Master

    extra = {"Plant": "resources/nominal.ssv", "Observer": obs, "DisturbanceObserver": do}
    best = (float("inf"), float("inf"))
    with Master(ssp, extra_parameters=extra, record=["Observer.dq2_hat"], progress=False) as m:
        for _ in range(3):
            m.run(1.0, engine="native", profile=True)
            p = m.last_run.profile  # type: ignore[union-attr]
            best = (min(best[0], p["Observer"]), min(best[1], p["DisturbanceObserver"]))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2_000_000, help="ticks per repetition")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--no-fmi", action="store_true", help="skip the via-FMI columns")
    ap.add_argument("--lpv-only", action="store_true", help="only the LPV observer's costs")
    args = ap.parse_args()

    model = "unknown"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            model = line.split(":", 1)[1].strip()
            break
    cc = find_compiler()
    print(f"CPU: {model}; {os.cpu_count()} logical cores; {platform.system()} {platform.release()}")
    print(f"compiler: {cc.version.splitlines()[0]}; flags {' '.join(FLAGS)}")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(
        f"harness: model_outputs() + model_tick() per tick, {args.iterations} ticks x "
        f"{args.reps} repetitions, minimum (median in brackets); budget Ts = 400 us"
    )

    if not args.lpv_only:
        fixed_designs(args)
    lpv_costs(args)
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    sys.stdout.flush()


def lpv_costs(args: argparse.Namespace) -> None:
    """The LPV observer: a schedule update and a tick, MACs and ns beside the budget."""
    head = (
        f"{'LPV variant':<15}{'interp':>8}{'n':>3}{'MAC sched':>11}{'sched ns':>10}"
        f"{'MAC tick':>10}{'tick ns':>9}{'% of Ts':>9}"
    )
    print()
    print(head)
    print("-" * len(head))
    for c in lpv_step_costs(LPV_VARIANTS, iterations=args.iterations, reps=args.reps):
        print(
            f"{c.variant:<15}{c.interpolation:>8}{c.n:>3}{c.mac_schedule:>11}"
            f"{c.ns_schedule:>10.1f}{c.mac_tick:>10}{c.ns_tick:>9.1f}"
            f"{100 * c.share_of_ts:>8.3f}%",
            flush=True,
        )
    print()
    print(
        "sched: model_schedule() alone (2 divisions locate q3 on the grid, then n^2 + 7n "
        "entries a + w (b - a), or copies for nearest); tick: model_outputs() + model_tick() "
        "with the spring anchor (2n + 2 MAC, 2 divisions), the schedule run before every 25th "
        "tick included; % of Ts: a tick that also runs the schedule, of the 400 us budget."
    )


def fixed_designs(args: argparse.Namespace) -> None:
    """The fixed designs' table (every variant, via FMI unless --no-fmi)."""
    from flexobs.design import design_observer
    from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
    from flexobs.errors import DesignError
    from flexobs.model.params import NOMINAL
    from flexobs.reference import Plant, run_observer, run_plant

    ssp = None
    if not args.no_fmi:
        from flexobs.ssp.product import build_all

        ssp = build_all(REPO / "build", pythonfmu=False)["fmi3"]

    pr = run_plant(Plant(NOMINAL), stop_time=0.8)  # realistic inputs, 2000 ticks, cycled
    with tempfile.TemporaryDirectory(prefix="flexobs-obscost-") as t:
        tmp = Path(t)
        obs_exe = build_harness("observer", tmp)
        do_exe = build_harness("disturbance_observer", tmp)
        head = (
            f"{'variant':<15}{'n':>3}{'n_do':>5}{'MAC obs':>9}{'MAC DO':>8}{'MAC sum':>9}"
            f"{'obs ns':>16}{'DO ns':>16}{'sum ns':>9}{'% of Ts':>9}"
            + ("" if args.no_fmi else f"{'via FMI: obs':>14}{'DO':>7}")
        )
        print()
        print(head)
        print("-" * len(head))
        empties = []
        for base in BASES:
            for suffix in SUFFIXES:
                variant = base + suffix
                try:
                    d = design_observer(variant, NOMINAL)
                except DesignError as e:
                    reason = str(e).split(":")[0][:60]
                    print(f"{variant:<15}  infeasible: {reason}")
                    continue
                n = d.n
                n_do = 0 if d.disturbance is None else d.disturbance.n_do
                obs_p, do_p = observer_parameters(d), disturbance_parameters(d)
                run = run_observer(d, pr.Iref2, pr.q2m)
                obs_ns, obs_med, e1 = time_model(
                    obs_exe,
                    obs_p,
                    {"Iref2": pr.Iref2, "q2m": pr.q2m, "d_hat": run.d_hat},
                    tmp,
                    args.iterations,
                    args.reps,
                )
                empties.append(e1)
                mac_obs, mac_do = mac_count(d)
                do_ns, do_med = 0.0, 0.0
                if n_do:
                    do_ns, do_med, e2 = time_model(
                        do_exe, do_p, {"e": run.e}, tmp, args.iterations, args.reps
                    )
                    empties.append(e2)
                total = obs_ns + do_ns
                do_cell = f"{do_ns:7.1f} ({do_med:5.1f})" if n_do else f"{'-':>16}"
                line = (
                    f"{variant:<15}{n:>3}{n_do:>5}{mac_obs:>9}{mac_do:>8}{mac_obs + mac_do:>9}"
                    f"{obs_ns:7.1f} ({obs_med:5.1f}){do_cell}{total:>9.1f}"
                    f"{100 * total / BUDGET_NS:>8.3f}%"
                )
                if ssp is not None:
                    fo, fd = via_fmi(ssp, variant, obs_p, do_p)
                    line += f"{fo:>14.0f}{fd:>7.0f}"
                print(line, flush=True)
        print()
        print(
            f"harness loop without the model calls (input stores, row counter): "
            f"{min(empties):.1f}-{max(empties):.1f} ns per tick, included above"
        )
        print(
            "MAC obs includes 1 + ~10 for the Coulomb term (fx_atan at |x| > 16, plus one "
            "division); the DO's n_do = n + m (m = 2 for 4L: flexobs.design.disturbance)."
        )
        if ssp is not None:
            print(
                "via FMI: ns per tick inside that FMU's FMI 3 calls in the full clocked system "
                "(native engine, profile=True; min of 3 runs of 1 s); the DO FMU is called "
                "also when n_do = 0."
            )


if __name__ == "__main__":
    main()
