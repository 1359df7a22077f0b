"""``flexobs identify`` and ``flexobs experiment``: friction identification (paper Sec. 5.3).

``flexobs.cli`` calls ``register(subparsers)``; the handlers return the exit status and raise
``FlexobsError`` subclasses, which the main CLI prints as one line with exit status 2.
``python -m flexobs.cli.identify`` runs the two sub-commands on their own (``main``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from flexobs.cli import types
from flexobs.errors import ParameterError

__all__ = ["register", "cmd_identify", "cmd_experiment", "format_result", "plot_result", "main"]


# --------------------------------------------------------------------------------- identify


def cmd_identify(args: argparse.Namespace) -> int:
    """Read the log, identify, print the estimates (text or one JSON object), plot."""
    from flexobs.identify.experiment import read_csv
    from flexobs.identify.friction import identify

    if (args.torque is None) == (args.current is None):
        raise ParameterError("give either --torque COL or --current COL with --kt K")
    if args.current is not None and args.kt is None:
        raise ParameterError("--current needs --kt K (torque constant, N m/A)")
    if args.torque is not None and args.kt is not None:
        raise ParameterError("--kt applies to --current only (--torque is already N m)")
    if args.kt is not None and not (math.isfinite(args.kt) and args.kt > 0):
        raise ParameterError(f"--kt {args.kt} must be > 0")
    ycol = args.torque if args.torque is not None else args.current
    cols = read_csv(args.log, list(dict.fromkeys([args.time, args.position, ycol])))
    torque = cols[ycol] if args.torque is not None else args.kt * cols[ycol]
    result = identify(
        cols[args.time],
        cols[args.position],
        torque,
        gear_ratio=args.gear_ratio,
        terms=args.terms,
        method=args.method,
        cutoff_hz=args.lowpass_hz,
        min_speed=args.min_speed,
        max_condition=args.max_condition,
    )
    if args.plot:
        plot_result(result, args.plot, title=f"{Path(args.log).name}: {result.method}")
    if args.json:
        out = {"log": str(args.log), **result.to_dict()}
        if args.plot:
            out["plot"] = str(args.plot)
        print(json.dumps(out))
    else:
        print(format_result(result, str(args.log)))
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def format_result(result, log: str = "") -> str:
    """The human-readable report of a ``FrictionIdentification``."""
    d = result.to_dict()
    lines = [
        f"friction identification of {log or 'the log'} -- method {result.method} "
        f"(paper Sec. 5.3), terms {','.join(result.terms)}",
        f"  low-pass {result.cutoff_hz:g} Hz, gear ratio {result.gear_ratio:g}, "
        f"samples with |v| >= {result.min_speed:.3g} rad/s",
    ]
    for name, p in d["parameters"].items():
        se = "n/a" if p["stderr"] is None else f"{p['stderr']:.2g}"
        lines.append(f"  {name:<14} {p['value']:>13.6g}  +- {se:<8}  {p['unit']}")
    lines.append(
        f"  condition number {result.condition_number:.3g} (columns scaled to unit norm), "
        f"residual rms {result.residual_rms:.3g} N m, {result.n_samples} "
        + ("samples" if result.method == "regression" else "curve points")
    )
    if result.gravity_condition_number is not None:
        lines.append(
            f"  gravity regression: condition number {result.gravity_condition_number:.3g}, "
            f"residual rms {result.gravity_residual_rms:.3g} N m"
        )
    lines.append(f"  {len(result.segments)} constant-velocity segment(s)")
    if "coulomb_level" in result.estimates:
        lines.append(
            "  note: coulomb_level is the level of sign(v); the atan coefficient beta_c22 of "
            "the plant/observer has level beta_c22*pi/2 -- use coulomb_atan to get it"
        )
    return "\n".join(lines)


def plot_result(result, path: str | Path, title: str = "") -> None:
    """Friction torque vs motor speed: the samples' friction part, the per-segment LS points,
    the curve averaged over both directions (method 2) and the fit (Figures 9, 11, 12)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(8, 5))
    ax.plot(
        result.sample_speed,
        result.sample_friction,
        ".",
        ms=1,
        color="0.7",
        label="samples (torque minus the non-friction terms)",
    )
    if result.segments:
        sv = [s.speed for s in result.segments]
        sf = [s.friction for s in result.segments]
        ax.plot(sv, sf, "o", color="red", label="per-segment LS value")
    if result.curve_speed.size:
        cv = np.concatenate([-result.curve_speed[::-1], result.curve_speed])
        cf = np.concatenate([-result.curve_friction[::-1], result.curve_friction])
        ax.plot(cv, cf, "--", color="red", lw=1, label="average over both directions")
    lim = float(np.max(np.abs(result.sample_speed))) if result.sample_speed.size else 1.0
    v = np.linspace(-lim, lim, 801)
    e = result.estimates
    label = ", ".join(
        f"{k} = {e[k].value:.4g}" for k in ("beta_m22", "coulomb_level", "beta_c22") if k in e
    )
    ax.plot(v, result.friction(v), color="green", lw=1.5, label=f"fit: {label}")
    ax.set_xlabel("motor speed [rad/s]")
    ax.set_ylabel("friction torque [N m, motor side]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    from flexobs.cli.sim import save_figure

    try:
        save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)


# ------------------------------------------------------------------------------- experiment


def cmd_experiment(args: argparse.Namespace) -> int:
    """Run the Sec. 5.3 movement program on the plant and write the CSV log."""
    import time

    from flexobs.identify.experiment import (
        FrictionExperimentConfig,
        run_friction_experiment,
        write_csv,
    )
    from flexobs.ssp.parameters import get_params

    if args.kind in ("multisine", "slow"):
        return _cmd_excitation_experiment(args)
    if args.kind != "friction":  # argparse's choices guard this; kept for direct callers
        raise ParameterError(f"unknown experiment {args.kind!r}: friction, multisine or slow")
    for flag in ("stop_time", "torque_noise_std"):
        if getattr(args, flag) is not None:
            raise ParameterError(
                f"--{flag.replace('_', '-')} applies to the multisine and slow experiments only"
            )
    kw = {
        k: getattr(args, k)
        for k in ("stroke", "hold", "accel", "dwell", "g_sin22", "g_cos22", "noise_std")
        if getattr(args, k) is not None
    }
    if args.speeds:
        kw["speeds"] = tuple(args.speeds)
    config = FrictionExperimentConfig(
        axis=args.axis, encoder_bits=args.encoder_bits, seed=args.seed, **kw
    )
    params = get_params(args.params)
    t0 = time.perf_counter()
    log = run_friction_experiment(params, config)
    elapsed = time.perf_counter() - t0
    write_csv(args.out, log.columns())
    p = log.params
    summary = {
        "out": str(args.out),
        "samples": int(log.time.size),
        "duration_s": float(log.time[-1]),
        "elapsed_s": elapsed,
        "params": str(args.params),
        "speeds_link": list(config.speeds),
        "speeds_motor": [s * p.Ntr2 for s in config.speeds],
        "encoder_bits": config.encoder_bits,
        "seed": config.seed,
        "truth": log.truth,
        "identify": (
            f"flexobs identify {args.out} --time time --position q2m --current Iref2 "
            f"--kt {p.Kt2:g} --gear-ratio {p.Ntr2:g}"
        ),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        speeds = ", ".join(f"{s:g}" for s in config.speeds)
        print(
            f"wrote {args.out}: {log.time.size} samples ({log.time[-1]:.2f} s simulated in "
            f"{elapsed:.1f} s), axis 2 at link speeds {speeds} rad/s, plant {args.params}, "
            f"encoder {config.encoder_bits} bits, seed {config.seed}"
        )
        print(
            f"truth: beta_m22={p.beta_m22:g} N m s/rad, beta_c22={p.beta_c22:g} N m, "
            f"g_sin22={p.g_sin22:g} N m, g_cos22={p.g_cos22:g} N m (link side), "
            f"Kt2={p.Kt2:g} N m/A, Ntr2={p.Ntr2:g}"
        )
        print(f"identify with: {summary['identify']}")
    return 0


def _cmd_excitation_experiment(args: argparse.Namespace) -> int:
    """The simulation scenario with known noise, logged for ``flexobs tune``."""
    import time

    from flexobs.constants import TS
    from flexobs.identify.experiment import run_excitation_experiment, write_csv
    from flexobs.ssp.parameters import get_params

    friction_only = ("speeds", "stroke", "hold", "accel", "dwell", "g_sin22", "g_cos22")
    given = [f"--{k.replace('_', '-')}" for k in friction_only if getattr(args, k) is not None]
    if given:
        raise ParameterError(f"{', '.join(given)}: friction experiment options, not {args.kind}")
    t0 = time.perf_counter()
    cols = run_excitation_experiment(
        get_params(args.params),
        args.kind,
        stop_time=4.0 if args.stop_time is None else args.stop_time,
        encoder_bits=args.encoder_bits,
        noise_std=args.noise_std or 0.0,
        torque_noise_std=args.torque_noise_std or 0.0,
        seed=args.seed,
    )
    elapsed = time.perf_counter() - t0
    write_csv(args.out, cols)
    summary = {
        "out": str(args.out),
        "samples": int(cols["time"].size),
        "simulated_s": cols["time"].size * TS,
        "elapsed_s": elapsed,
        "excitation": args.kind,
        "params": str(args.params),
        "encoder_bits": args.encoder_bits,
        "noise_std": args.noise_std or 0.0,
        "torque_noise_std": args.torque_noise_std or 0.0,
        "seed": args.seed,
        "columns": list(cols),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {args.out}: {cols['time'].size} ticks ({cols['time'].size * TS:g} s "
            f"simulated in {elapsed:.1f} s), {args.kind} "
            f"excitation, plant {args.params}, encoder {args.encoder_bits} bits + noise "
            f"{summary['noise_std']:g} rad, torque noise {summary['torque_noise_std']:g} N m, "
            f"seed {args.seed}; columns {', '.join(cols)} (dq2: the gyroscope)"
        )
    return 0


# ----------------------------------------------------------------------------------- parser


def register(subparsers) -> None:
    """Add the ``identify`` and ``experiment`` sub-parsers (each with ``func=handler``)."""
    from flexobs.identify.terms import DEFAULT_CUTOFF_HZ, MAX_CONDITION, METHODS, TERMS

    p = subparsers.add_parser(
        "identify",
        help="identify motor friction and gravity from a CSV log (paper Sec. 5.3)",
        description=(
            "Least-squares identification of motor friction, gravity, inertia and offset from "
            "a log of position and motor torque (or current), paper Sec. 5.3 and App. B. "
            "Method 'regression' fits all terms at once (method 1); 'constant-velocity' "
            "removes gravity, fits one value per constant-speed segment and the friction "
            "terms on the curve averaged over both directions (method 2)."
        ),
    )
    p.add_argument("log", help="CSV file with a header row of column names")
    p.add_argument("--time", required=True, metavar="COL", help="time column [s]")
    p.add_argument("--position", required=True, metavar="COL", help="motor position column [rad]")
    p.add_argument("--torque", metavar="COL", help="motor-side torque column [N m]")
    p.add_argument("--current", metavar="COL", help="motor current column [A] (needs --kt)")
    p.add_argument("--kt", type=float, metavar="K", help="torque constant [N m/A]")
    p.add_argument(
        "--gear-ratio",
        type=float,
        default=1.0,
        metavar="N",
        help="link angle = position / N for gravity; 1 (default) takes the position as it is",
    )
    p.add_argument(
        "--terms",
        metavar="LIST",
        help=(
            f"comma-separated from {','.join(TERMS)}; default inertia,viscous,coulomb_atan,"
            "gravity (regression) or viscous,coulomb_atan,gravity (constant-velocity)"
        ),
    )
    p.add_argument("--method", choices=METHODS, default="regression")
    p.add_argument(
        "--lowpass-hz",
        type=float,
        default=DEFAULT_CUTOFF_HZ,
        metavar="F",
        help=(
            f"zero-phase Butterworth cut-off [Hz] (default {DEFAULT_CUTOFF_HZ:g}: below the "
            "axis's first resonance, 17.8 Hz, so the rigid model holds)"
        ),
    )
    p.add_argument(
        "--min-speed",
        type=float,
        metavar="V",
        help="leave out samples with |v| below V rad/s (default 2 %% of the peak speed)",
    )
    p.add_argument(
        "--max-condition",
        type=float,
        default=MAX_CONDITION,
        metavar="C",
        help=f"refuse a regressor of scaled condition number above C (default {MAX_CONDITION:g})",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="plot the friction curve and the fit")
    p.set_defaults(func=cmd_identify, outputs={"plot": "plot"})

    e = subparsers.add_parser(
        "experiment",
        help="simulate an experiment on the plant and write its CSV log",
        description=(
            "friction: runs the plant (gravity on) under a PD position loop on the motor "
            "encoder along trapezoidal back-and-forth strokes, one pair per speed, and writes "
            "a CSV with columns time, q2m (encoder, rad motor side), Iref2 (A), and the truth "
            "dq2m, tau_f, q2m_ref. multisine, slow: the open-loop scenario of Sec. 6 with "
            "known encoder and torque noise, columns time, Iref2, q2m, dq2 (the gyroscope), "
            "dq2m: a log for `flexobs tune`."
        ),
    )
    e.add_argument(
        "kind",
        choices=("friction", "multisine", "slow"),
        help="friction (Sec. 5.3), or the open-loop multisine/slow scenario (Sec. 6) for tune",
    )
    e.add_argument("--axis", type=int, default=2, help="only 2: the plant brakes motor 3")
    e.add_argument(
        "--speeds",
        type=float,
        nargs="+",
        metavar="V",
        help="link speeds [rad/s] (default 0.04 0.1 0.2 0.4 0.8: motor 4.8 to 96 rad/s)",
    )
    e.add_argument("--params", default="nominal", help="nominal | identified | FILE.json/.ssv")
    e.add_argument(
        "--seed", type=types.seed, default=0, help="seed of the noise (and the multisine)"
    )
    e.add_argument(
        "--g-sin22", type=float, help="link-2 gravity sine coefficient [N m] (default 25)"
    )
    e.add_argument(
        "--g-cos22", type=float, help="link-2 gravity cosine coefficient [N m] (default 5)"
    )
    e.add_argument(
        "--stroke", type=float, help="longest constant-speed angle [rad link] (default 0.6)"
    )
    e.add_argument("--hold", type=float, help="longest constant-speed time [s] (default 1)")
    e.add_argument("--accel", type=float, help="ramp acceleration [rad/s^2 link] (default 4)")
    e.add_argument("--dwell", type=float, help="rest after each stroke [s] (default 0.25)")
    e.add_argument("--encoder-bits", type=types.encoder_bits, default=20, help="0 = ideal encoder")
    e.add_argument("--noise-std", type=float, help="encoder noise [rad] (default 0)")
    e.add_argument(
        "--torque-noise-std",
        type=types.finite_float,
        help="multisine/slow: motor-torque noise [N m] per tick (default 0)",
    )
    e.add_argument(
        "--stop-time", type=types.finite_float, help="multisine/slow: simulated time [s] (4)"
    )
    e.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    e.add_argument("--out", required=True, metavar="LOG.csv")
    e.set_defaults(func=cmd_experiment, outputs={"out": "file"})


def build_parser() -> argparse.ArgumentParser:
    parser = types.Parser(prog="flexobs", description="friction identification")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Standalone entry point; errors as in ``flexobs.cli``: one line, exit status 2."""
    from flexobs.cli.command import run_command

    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
