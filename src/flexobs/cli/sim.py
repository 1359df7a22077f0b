"""``flexobs build`` and ``flexobs simulate``: the FMUs, the SSPs and runs through our master."""

from __future__ import annotations

import argparse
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


def _cmd_simulate(args: argparse.Namespace) -> int:
    from flexobs.ssp.simulation import simulate_ssp, write_signals_csv

    if args.input and args.seed is not None:
        raise InputError("--seed draws the Excitation's signal, which --input replaces: give one")
    r = simulate_ssp(
        args.ssp,
        variant=args.variant,
        params=args.params,
        stop_time=args.stop_time,
        excitation=args.excitation,
        seed=args.seed,
        input_csv=args.input,
        engine=args.engine,
    )
    src = f"input {args.input}" if args.input else f"excitation {args.excitation or 'default'}"
    title = (
        f"{Path(args.ssp).name}: {r.variant}, plant {args.params or 'as bound'}, {src}, seed "
        f"{args.seed if args.seed is not None else 'default'}, {args.stop_time:g} s"
    )
    print(title)
    fit = "n/a (the run ends before 0.2 s)" if r.fit is None else f"{r.fit:.3f} %"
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

    p = sub.add_parser("simulate", help="co-simulate an .ssp with our master on fmpy")
    p.add_argument("ssp", help="e.g. build/flexobs-fmi3.ssp")
    p.add_argument("--variant", default="6L+coulomb+do", help="observer variant, e.g. 6L+do")
    p.add_argument(
        "--params",
        default=None,
        help="nominal | identified | two-axis | PLANT.ssv (default: the plant set the .ssp binds)",
    )
    p.add_argument("--stop-time", type=types.finite_float, default=4.0)
    source = p.add_mutually_exclusive_group()
    source.add_argument("--input", help="CSV log whose Iref2 column replaces the Excitation")
    source.add_argument("--excitation", choices=("multisine", "slow", "two-axis"))
    p.add_argument("--seed", type=types.seed, help="excitation seed (not with --input)")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="python",
        help="tick loop: python (default) or native (the same loop compiled to C at first use; "
        "same results bit for bit)",
    )
    p.add_argument("--out", help="write the signals to this CSV")
    p.add_argument("--plot", help="write a PNG of dq2 vs dq2_hat, friction and current")
    p.set_defaults(func=_cmd_simulate, outputs={"out": "file", "plot": "plot"})
