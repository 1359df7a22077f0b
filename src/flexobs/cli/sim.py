"""``flexobs build`` and ``flexobs simulate``: the FMUs, the SSPs and runs through our master."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from flexobs.cli import types
from flexobs.cosim.engines import ENGINES
from flexobs.errors import FlexobsError, InputError

__all__ = ["register"]


def _cmd_build(args: argparse.Namespace) -> int:
    from flexobs.ssp.product import build_all

    cross = False if args.host_only else None
    built = build_all(args.out, pythonfmu=not args.no_pythonfmu, cross=cross, jobs=args.jobs)
    for flavour, path in built.items():
        print(f"{flavour:<20} {path}")
    from flexobs.cosim.native import build_native

    # the native engine's tick loop (simulate --engine native), into the user's cache
    print(f"{'native':<20} {build_native()}")
    return 0


def plot_signals(png: str | Path, result, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.signals
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    axes[0].plot(s["time"], s["dq2"], lw=1, label="dq2 (truth)")
    axes[0].plot(
        s["time"],
        s["dq2_hat"],
        "--",
        lw=1,
        label="dq2_hat" + ("" if result.fit is None else f" (fit {result.fit:.2f} %)"),
    )
    axes[0].set_ylabel("rad/s")
    from flexobs.model.params import NOMINAL

    # the DO estimates the friction the model lacks: Kt d_hat ~ -(tau_f - beta_m dq2m)
    nonlinear = s["tau_f"] - NOMINAL.beta_m22 * s["dq2m"]
    axes[1].plot(s["time"], nonlinear, lw=1, label="tau_f - beta_m22 dq2m (truth)")
    axes[1].plot(s["time"], -NOMINAL.Kt2 * s["d_hat"], lw=1, label="-Kt2 d_hat (DO estimate)")
    axes[1].set_ylabel("N m")
    axes[2].plot(s["time"], s["Iref2"], lw=0.8, label="Iref2")
    axes[2].set_ylabel("A")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(title, fontsize=9)
    try:
        return save_figure(fig, png, dpi=110)
    finally:
        plt.close(fig)


def save_figure(fig, path: str | Path, dpi: int) -> Path:
    """Write a matplotlib figure atomically, in the format its suffix names."""
    from flexobs.outputs import write_atomic

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or None
    try:
        return write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt), "the plot")
    except ValueError as exc:
        if isinstance(exc, FlexobsError):
            raise
        raise InputError(f"cannot write the plot {path}: {exc}") from None


#: the components of flexobs's own system, and the options that only it has
OUR_COMPONENTS = frozenset({"Excitation", "Plant", "Observer", "DisturbanceObserver"})
OUR_OPTIONS = {"variant": "--variant", "excitation": "--excitation", "input": "--input",
               "seed": "--seed", "plot": "--plot"}  # fmt: skip
#: the options of any system: given for flexobs's own, it runs as any system (as its SSD binds
#: it, no designs, no fit)
GENERIC_OPTIONS = {"start_time": "--start-time", "step_size": "--step-size", "record": "--record",
                   "set": "--set", "lenient": "--lenient", "system": "--system", "ssd": "--ssd",
                   "timeout": "--timeout", "isolate": "--isolate"}  # fmt: skip


#: what --plot holds per byte of the run's recording (matplotlib's copies of the lines and
#: their paths): measured, peak RSS 390 MB with --plot against 136 MB without for a 400 s run
#: (1e6 ticks, 104 MB recorded), 245 against 93 MB at 200 s; 3.5, the issue-26 probe's figure
PLOT_FACTOR = 3.5


def _check_plot_fits(stop_time: float) -> None:
    """Refuse a --plot that would not fit before the run, not after it (issue 26 item 9)."""
    from flexobs.constants import TS
    from flexobs.memory import check_fits
    from flexobs.ssp.simulation import recording_bytes

    ticks = max(0, round(stop_time / TS)) if stop_time == stop_time else 0
    check_fits(
        (1.0 + PLOT_FACTOR) * recording_bytes(ticks),
        f"a run of {stop_time:g} s with --plot ({ticks} ticks, drawn)",
        "shorten the stop time or drop --plot",
    )


def _no_fit(time) -> str:
    """Why a run has no fit: too short, or a constant dq2 (a robot at rest, issue 26 item 3)."""
    from flexobs.constants import FIT_START, TS

    if len(time) <= int(round(FIT_START / TS)) + 1:
        return "n/a (the run ends before 0.2 s)"
    return "n/a (constant reference)"


def _cmd_simulate(args: argparse.Namespace) -> int:
    from flexobs.cosim.system import component_names

    names = component_names(args.ssp, args.ssd)
    if OUR_COMPONENTS <= set(names):
        generic, ours = _given(args, GENERIC_OPTIONS), _given(args, OUR_OPTIONS)
        if generic and ours:
            raise InputError(
                f"{ours[0]} runs flexobs's own system with its designs, {generic[0]} runs any "
                f"system as its SSD binds it: give one or the other"
            )
        if not generic:
            return _simulate_ours(args)
        return _simulate_any(args, names, ours=True)
    return _simulate_any(args, names)


def _given(args: argparse.Namespace, options: dict[str, str]) -> list[str]:
    return [flag for dest, flag in options.items() if getattr(args, dest) not in (None, False, [])]


def _simulate_ours(args: argparse.Namespace) -> int:
    from flexobs.ssp.simulation import simulate_ssp, write_signals_csv

    if args.input and args.seed is not None:
        raise InputError("--seed draws the Excitation's signal, which --input replaces: give one")
    stop_time = 4.0 if args.stop_time is None else args.stop_time
    args.engine = args.engine or "python"
    if args.plot:
        _check_plot_fits(stop_time)
    r = simulate_ssp(
        args.ssp,
        variant=args.variant or "6L+coulomb+do",
        params=args.params,
        stop_time=stop_time,
        excitation=args.excitation,
        seed=args.seed,
        input_csv=args.input,
        engine=args.engine,
    )
    src = f"input {args.input}" if args.input else f"excitation {args.excitation or 'default'}"
    title = (
        f"{Path(args.ssp).name}: {r.variant}, plant {args.params or 'as bound'}, {src}, seed "
        f"{args.seed if args.seed is not None else 'default'}, {stop_time:g} s"
    )
    print(title)
    fit = f"{r.fit:.3f} %" if r.fit is not None else _no_fit(r.signals["time"])
    print(
        f"fit of dq2 (after 0.2 s): {fit}   "
        f"({r.realtime_factor:.3g}x real time, {r.us_per_tick:.1f} us per tick, "
        f"{args.engine} engine)"
    )
    if args.out:
        print(f"wrote {write_signals_csv(args.out, r.signals)}")
    if args.plot:
        print(f"wrote {plot_signals(args.plot, r, title)}")
    return 0


def _step_sizes(items: list[str]) -> tuple[float | None, dict[str, float]]:
    """``--step-size H`` (the base step) and ``--step-size COMP=H`` (one component's)."""
    base, own = None, {}
    for item in items:
        comp, eq, text = item.rpartition("=")
        try:
            h = float(text)
        except ValueError:
            h = math.nan
        if not (math.isfinite(h) and h > 0):
            raise InputError(f"--step-size {item!r}: need a positive step [s] (H or COMP=H)")
        if eq:
            own[comp] = h
        else:
            base = h
    return base, own


def _simulate_any(args: argparse.Namespace, names: list[str], ours: bool = False) -> int:
    from flexobs.cosim.run import run_system

    given = _given(args, OUR_OPTIONS)
    if given and not ours:
        listed = ", ".join(names) or "none found"
        raise InputError(
            f"{given[0]}: only for flexobs's own system (Excitation, Plant, Observer, "
            f"DisturbanceObserver); {Path(args.ssp).name} has components {listed}"
        )
    from flexobs.results import check_results_path, write_results

    if args.out:
        check_results_path(args.out)
    base, own = _step_sizes(args.step_size or [])
    engine = args.engine
    if engine is None:
        from flexobs.cosim.engines import default_engine

        engine = default_engine()
    r = run_system(
        args.ssp,
        ssd=args.ssd,
        system=args.system,
        lenient=args.lenient,
        start_time=args.start_time,
        stop_time=args.stop_time,
        step_size=base,
        component_steps=own,
        record=args.record or (),
        assignments=args.set or (),
        params=args.params,
        engine=engine,
        timeout=args.timeout,
        isolate=args.isolate,
    )
    print(r.summary)
    if r.stopped:
        print(r.stopped)
    if args.out:
        print(f"wrote {write_results(args.out, r.results)}")
    if r.failure:
        raise FlexobsError(r.failure)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build", help="build the FMUs (FMI 3, FMI 2, pythonfmu) and the .ssp files")
    p.add_argument("--out", default="build", help="output folder (default build/)")
    p.add_argument("--no-pythonfmu", action="store_true", help="skip the pythonfmu flavour")
    p.add_argument(
        "--host-only",
        action="store_true",
        help="binaries for this platform only, with the system compiler (no zig cross builds)",
    )
    p.add_argument(
        "--jobs",
        type=types.jobs,
        metavar="N",
        help="compilations at once (default: one per CPU; 1: one after the other)",
    )
    p.set_defaults(func=_cmd_build, outputs={"out": "folder"})

    p = sub.add_parser(
        "simulate",
        help="co-simulate any .ssp or a single .fmu with our master on fmpy (multi-rate)",
    )
    p.add_argument("ssp", metavar="SYSTEM", help="an .ssp (e.g. build/flexobs-fmi3.ssp) or a .fmu")
    p.add_argument("--variant", default=None, help="flexobs's system: observer variant "
                   "(default 6L+coulomb+do)")  # fmt: skip
    p.add_argument(
        "--params",
        default=None,
        help="flexobs's system: nominal | identified | two-axis | PLANT.ssv (default: the "
        "plant set the .ssp binds); any other system: an .ssv of Component.variable values",
    )
    p.add_argument("--start-time", type=types.finite_float, default=None,
                   help="t0 [s] (default: the SSD's or the FMU's DefaultExperiment)")  # fmt: skip
    p.add_argument("--stop-time", type=types.finite_float, default=None,
                   help="[s] (default: the DefaultExperiment's; flexobs's system: 4)")  # fmt: skip
    p.add_argument("--step-size", action="append", metavar="H|COMP=H",
                   help="the base step [s], or one component's communication step (repeat); "
                   "default: the greatest common divisor of the FMUs' steps")  # fmt: skip
    p.add_argument("--record", nargs="+", metavar="PATTERN",
                   help="Component.variable patterns (fnmatch) to record; default: every "
                   "output")  # fmt: skip
    p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE",
                   help="a parameter or start value (repeat)")  # fmt: skip
    p.add_argument("--ssd", default=None, help="the SSD inside the .ssp (default "
                   "SystemStructure.ssd)")  # fmt: skip
    p.add_argument("--system", default=None, metavar="NAME", help="the system to run, where "
                   "the .ssp has several")  # fmt: skip
    p.add_argument("--lenient", action="store_true", help="modelDescription defects that do "
                   "not prevent a correct run are one warning each, not an error")  # fmt: skip
    p.add_argument("--timeout", type=types.finite_float, default=None, metavar="SECONDS",
                   help="bound the run's wall-clock time (the run goes to a child)")  # fmt: skip
    p.add_argument("--isolate", action="store_true", help="run the FMUs in a child process: an "
                   "FMU that crashes or hangs is one line, with the results so far")  # fmt: skip
    source = p.add_mutually_exclusive_group()
    source.add_argument("--input", help="flexobs's system: CSV log whose Iref2 column replaces "
                        "the Excitation")  # fmt: skip
    source.add_argument("--excitation", choices=("multisine", "slow", "two-axis"),
                        help="flexobs's system: the Excitation's parameter set")  # fmt: skip
    p.add_argument("--seed", type=types.seed, help="flexobs's system: excitation seed (not with "
                   "--input)")  # fmt: skip
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="tick loop: python or native (the same loop compiled to C at first use; same "
        "results bit for bit); default: python for flexobs's system, else native where a C "
        "compiler is found",
    )
    p.add_argument("--out", help="write the signals to this CSV (any other system: .csv or "
                   ".parquet)")  # fmt: skip
    p.add_argument("--plot", help="flexobs's system: a PNG of dq2 vs dq2_hat, friction and "
                   "current")  # fmt: skip
    p.set_defaults(func=_cmd_simulate, outputs={"out": "file", "plot": "plot"})
