"""``flexobs tune``: Kalman covariances from a log (the paper's future work 3; the numerics are
``flexobs.identify.tuning``). ``flexobs.cli.app`` calls ``register(subparsers)``."""

from __future__ import annotations

import argparse
import json
import math

from flexobs.cli import types
from flexobs.errors import InputError

__all__ = ["register", "cmd_tune", "format_tuning"]


def _positive_int(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be a positive integer")
    return value


def _row(label: str, before: object, after: object, fmt: str) -> str:
    return f"  {label:<34}{format(before, fmt):>16}{format(after, fmt):>16}"


def format_tuning(result, log: str, ticks: int, design_cmd: str) -> str:
    """The tuning's before/after table, its estimate and how to use the G file, as text."""
    b, a = result.before, result.after
    lines = [f"flexobs tune: {result.variant} from {log} ({ticks} ticks), {result.method}"]
    start = "start G" if result.start == "given" else "preset G"
    head = f"  {'':<34}{start:>16}{'tuned G':>16}"
    if result.method == "gyro":
        t0, t1 = b["train_ticks"]
        h0, h1 = b["held_out_ticks"]
        lines += [
            head,
            _row(f"fit of dq2 %, train  (ticks {t0}-{t1})", b["train"], a["train"], ".3f"),
            _row(f"fit of dq2 %, held out ({h0}-{h1})", b["held_out"], a["held_out"], ".3f"),
            f"  Nelder-Mead from the {result.start} G: {result.evaluations} evaluations, "
            "log row scales: " + " ".join(f"{v:+.3f}" for v in result.estimate.values()),
        ]
    else:
        est = result.estimate
        lines += [
            f"  ALS estimate: motor-torque noise {est['torque_noise_std']:.4g} N m rms per tick, "
            f"R = {est['R']:.4g} rad^2 (rms {math.sqrt(est['R']):.3g} rad)"
            + "".join(
                f", {k} {v:.4g} per tick^2"
                for k, v in est.items()
                if k not in ("motor_torque", "R", "torque_noise_std")
            ),
            head,
            _row("innovation rms [rad]", b["rms"], a["rms"], ".4g"),
            _row(
                f"autocorrelations outside 95 % ({b['lags']})",
                b["outside"],
                a["outside"],
                ".3f",
            ),
            _row(f"Ljung-Box Q ({b['lags']} lags)", b["ljung_box"], a["ljung_box"], ".1f"),
            _row("Ljung-Box p-value (white: > 0.05)", b["p_value"], a["p_value"], ".3g"),
        ]
    lines.append(f"  G is normalised to R = {result.R_design:.4g} rad^2; design with: {design_cmd}")
    return "\n".join(lines)


def cmd_tune(args: argparse.Namespace) -> int:
    """Read the log, tune, write the G file, print the statistics (text or one JSON object)."""
    import numpy as np

    from flexobs.constants import TS
    from flexobs.cosim.csvlog import read_csv_columns
    from flexobs.identify.tuning import tune_from_gyro, tune_from_innovations
    from flexobs.model.variants import Variant
    from flexobs.outputs import write_atomic
    from flexobs.ssp.parameters import get_params

    G0 = None
    if args.start_g:
        from flexobs.cli.command import load_g

        G0 = load_g(args.start_g)
    columns = [args.current, args.position] + ([args.gyro] if args.gyro else [])
    if len(set(columns)) != len(columns):
        raise InputError(f"the current, position and gyro columns must differ: {columns}")
    cols = read_csv_columns(args.log, columns, time_column=args.time, tick=TS)
    params = get_params(args.params)
    preset = args.preset or ("identified" if args.params == "identified" else "simulation")
    variant = Variant(
        args.model, "K", args.coulomb or args.coulomb_enc, False, False, args.coulomb_enc
    )
    common = {
        "G0": G0,
        "preset": preset,
        "encoder_bits": args.encoder_bits,
        "noise_std": args.noise_std,
    }
    if args.gyro:
        result = tune_from_gyro(
            variant,
            params,
            cols[args.current],
            cols[args.position],
            cols[args.gyro],
            train_fraction=args.train_fraction,
            max_evaluations=args.max_evaluations,
            **common,
        )
    else:
        result = tune_from_innovations(
            variant, params, cols[args.current], cols[args.position], lags=args.lags, **common
        )
    G = np.asarray(result.G, dtype=float)
    write_atomic(args.out, (json.dumps(G.tolist()) + "\n").encode(), "the G file")
    design_cmd = (
        f"flexobs design --model {args.model} --observer kalman"
        + (" --coulomb" if args.coulomb else "")
        + (" --coulomb-enc" if args.coulomb_enc else "")
        + f" --params {args.params} --kalman-g {args.out} --encoder-bits {args.encoder_bits}"
        + (f" --noise-std {args.noise_std:g}" if args.noise_std else "")
    )
    if args.json:
        print(
            json.dumps(
                {
                    "variant": result.variant,
                    "method": result.method,
                    "log": str(args.log),
                    "ticks": len(cols[args.current]),
                    "G_file": str(args.out),
                    "R_design": result.R_design,
                    "before": result.before,
                    "after": result.after,
                    "estimate": result.estimate,
                    "evaluations": result.evaluations,
                    "L": result.design.L.tolist(),
                }
            )
        )
    else:
        print(format_tuning(result, args.log, len(cols[args.current]), design_cmd))
        print(f"wrote {args.out}")
    return 0


def register(subparsers) -> None:
    """Add the ``tune`` sub-parser (``func=cmd_tune``); imports nothing heavy (--help)."""
    p = subparsers.add_parser(
        "tune",
        help="tune the Kalman covariances (G of Q = G G^T, R) from a CSV log",
        description=(
            "Choose the Kalman observer's covariances from a log of Iref2 and the encoder "
            "(the paper's future work 3). With --gyro COL (a link-velocity reference): scale "
            "the rows of the start G to maximise the dq2 fit on the first --train-fraction of "
            "the log, and report it on the held-out rest. Without: the autocovariance "
            "least-squares estimate of the motor-torque noise and R from the innovations, and "
            "their whiteness before and after. Writes G (normalised to the R of "
            "--encoder-bits/--noise-std) as JSON for `flexobs design --kalman-g`."
        ),
    )
    p.add_argument("log", help="CSV log, one row per tick (Ts = 400 us), with a header row")
    p.add_argument("--model", type=int, choices=(4, 5, 6, 7), required=True)
    p.add_argument(
        "--observer", choices=("kalman",), required=True, help="kalman (a Luenberger has no Q, R)"
    )
    types.add_coulomb_options(p)
    p.add_argument("--out", required=True, metavar="G.json", help="where the tuned G goes")
    p.add_argument("--time", default="time", metavar="COL", help="time column [s] (k Ts)")
    p.add_argument("--current", default="Iref2", metavar="COL", help="current reference [A]")
    p.add_argument("--position", default="q2m", metavar="COL", help="motor encoder [rad]")
    p.add_argument("--gyro", metavar="COL", help="link-2 velocity reference [rad/s]")
    p.add_argument("--params", default="nominal", help="nominal | identified | FILE.json/.ssv")
    p.add_argument(
        "--preset",
        choices=("simulation", "identified"),
        help="start G: Table 6 (simulation) or 9 (identified); default follows --params",
    )
    p.add_argument("--start-g", metavar="G.json", help="start G instead of the preset")
    p.add_argument(
        "--encoder-bits", type=types.encoder_bits, default=20, help="design R: encoder bits"
    )
    p.add_argument(
        "--noise-std", type=types.finite_float, default=0.0, help="design R: encoder noise [rad]"
    )
    p.add_argument(
        "--train-fraction",
        type=types.finite_float,
        default=0.5,
        help="--gyro: share of the log (after 0.2 s) to train on (default 0.5)",
    )
    p.add_argument(
        "--max-evaluations",
        type=_positive_int,
        default=300,
        help="--gyro: Nelder-Mead's budget of designs (default 300)",
    )
    p.add_argument(
        "--lags", type=_positive_int, default=40, help="innovations: autocovariance lags"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_tune, outputs={"out": "file"})
