"""The ``flexobs`` command line. It alone parses arguments and prints (ARCHITECTURE Sec. 7)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from flexobs.cli import types
from flexobs.cli.command import design_options, run_command
from flexobs.constants import FIT_START

if TYPE_CHECKING:
    import numpy as np

__all__ = ["main"]


def _complex_list(z: np.ndarray) -> list[list[float]]:
    import numpy as np

    return [[float(np.real(v)), float(np.imag(v))] for v in np.sort_complex(np.asarray(z))]


def _design_from_args(args: argparse.Namespace, variant: str):
    from flexobs.design import design_observer
    from flexobs.ssp.parameters import get_params

    return design_observer(variant, get_params(args.params), **design_options(args))


def _cmd_design(args: argparse.Namespace) -> int:
    from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
    from flexobs.model.variants import Variant
    from flexobs.ssp.ssv import write_ssv

    kind = "L" if args.observer == "luenberger" else "K"
    coulomb = args.coulomb or args.coulomb_enc
    v = Variant(args.model, kind, coulomb, args.disturbance_observer, False, args.coulomb_enc)
    d = _design_from_args(args, str(v))
    m = d.dm.model
    out: dict = {
        "variant": str(v),
        "params": d.params.to_dict(),
        "states": list(m.state_names),
        "Ts": d.dm.Ts,
        "delay": d.dm.delay,
        "A": m.A.tolist(),
        "B": m.B.tolist(),
        "B1": m.B1.tolist(),
        "C": m.C.tolist(),
        "Phi": d.dm.Phi.tolist(),
        "Gamma1": d.dm.Gamma1.tolist(),
        "Gamma2": d.dm.Gamma2.tolist(),
        "Gamma_d": d.dm.Gamma_d.tolist(),
        "Gamma_p": d.dm.Gamma_p.tolist(),
        "L": d.L.tolist(),
        "observer_poles": _complex_list(d.poles),
        "coulomb": v.coulomb,
        "coulomb_velocity": "encoder" if v.coulomb_encoder else "estimate",
        "Cw": d.Cw,
        "comp_index": d.comp_index + 1,
        "rest_radius": d.rest_radius,
    }
    if d.R is not None:
        out["kalman"] = {"G": d.G.tolist(), "R": d.R}
    if d.disturbance is not None:
        do = d.disturbance
        out["do"] = {
            "m": do.m,
            "p": do.p,
            "pole_hz": do.pole_hz,
            "Pv1": do.Pv1,
            "noise_gain": do.noise_gain,
            "noise_gain_hz": do.noise_gain_hz,
            "encoder_gain": do.encoder_gain,
            "rejected": [list(r) for r in do.rejected],
            "A": do.A.tolist(),
            "B": do.B.tolist(),
            "C": do.C.tolist(),
            "poles": _complex_list(do.poles),
        }
    if args.ssv:
        folder = Path(args.ssv)
        write_ssv(folder / f"{v}.Observer.ssv", observer_parameters(d), f"{v}.Observer")
        write_ssv(
            folder / f"{v}.DisturbanceObserver.ssv",
            disturbance_parameters(d),
            f"{v}.DisturbanceObserver",
        )
    if args.json or not args.ssv:
        print(json.dumps(out, indent=None if args.json else 1))
    return 0


def _excitation(args: argparse.Namespace):
    from flexobs.reference import ExcitationConfig

    return ExcitationConfig(kind=args.excitation, seed=args.seed)


def fit_table(args: argparse.Namespace) -> tuple[dict[str, dict[str, float | None]], float]:
    """The Table 7 analogue of the command's scenario and its wall time [s]."""
    from flexobs.reference import Excitation, Plant
    from flexobs.reference.table import fit_table as reference_fit_table
    from flexobs.ssp.parameters import get_params

    t0 = time.perf_counter()
    plant = Plant(
        get_params(args.params), encoder_bits=args.plant_encoder_bits, noise_std=0.0, seed=args.seed
    )
    table = reference_fit_table(
        plant,
        Excitation(_excitation(args)),
        args.stop_time,
        lambda variant: _design_from_args(args, variant),
    )
    return table, time.perf_counter() - t0


def format_table(table: dict[str, dict[str, float | None]], title: str) -> str:
    from flexobs.model.variants import COMPENSATIONS

    lines = [title, f"{'observer':<9}" + "".join(f"{c:>13}" for c in COMPENSATIONS)]
    for base, row in table.items():
        cells = "".join(
            f"{'infeasible':>13}" if row[c] is None else f"{row[c]:>13.3f}" for c in COMPENSATIONS
        )
        lines.append(f"{base:<9}{cells}")
    return "\n".join(lines)


def _scenario_title(args: argparse.Namespace) -> str:
    return (
        f"fit % of dq2 (after {FIT_START:g} s) -- excitation {args.excitation}, seed {args.seed}, "
        f"{args.stop_time:g} s, plant {args.params}, encoder {args.plant_encoder_bits} bits"
    )


def _cmd_table(args: argparse.Namespace) -> int:
    table, elapsed = fit_table(args)
    if args.json:
        print(json.dumps(table))
    else:
        print(format_table(table, _scenario_title(args)))
        print(f"({elapsed:.1f} s)")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job: build what it runs if missing (the FMI 3 system for this platform; the
    whole product is ``flexobs build``), co-simulate it through our master, and print the
    reference's Table 7 analogue beside it."""
    from flexobs.cli.sim import plot_signals
    from flexobs.ssp.product import build_demo
    from flexobs.ssp.simulation import simulate_ssp, write_signals_csv
    from flexobs.ssp.system import DEFAULT_VARIANT

    t0 = time.perf_counter()
    ssp = build_demo(args.build_dir)
    print(f"{ssp} and its FMUs ({time.perf_counter() - t0:.1f} s)")
    r = simulate_ssp(
        ssp,
        variant=DEFAULT_VARIANT,
        params=args.params,
        stop_time=args.stop_time,
        excitation=args.excitation,
        seed=args.seed,
    )
    title = (
        f"{ssp.name} through our master: {r.variant}, plant {args.params}, "
        f"excitation {args.excitation}, seed {args.seed}, {args.stop_time:g} s"
    )
    print(title)
    fit = "n/a" if r.fit is None else f"{r.fit:.3f} %"
    print(f"  fit of dq2 (after {FIT_START:g} s): {fit}  ({r.realtime_factor:.3g}x real time)")
    out = Path(args.out_dir)
    print(f"  wrote {write_signals_csv(out / 'demo.csv', r.signals)}")
    print(f"  wrote {plot_signals(out / 'demo_dq2.png', r, title)}")
    table, elapsed = fit_table(args)
    print()
    print(format_table(table, "numpy reference, " + _scenario_title(args)))
    print(f"({elapsed:.1f} s)")
    return 0


def _add_design_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", default="nominal", help="nominal | identified | FILE.json/.ssv")
    p.add_argument(
        "--preset",
        choices=("simulation", "identified"),
        help="gain preset: Table 5/6 (simulation) or 8/9 (identified); default follows --params",
    )
    p.add_argument("--poles-hz", type=float, nargs="+", help="Luenberger pole frequencies [Hz]")
    p.add_argument("--kalman-g", help="JSON file with the matrix G of Q = G G^T (n rows)")
    p.add_argument(
        "--encoder-bits", type=types.encoder_bits, default=20, help="Kalman R: encoder resolution"
    )
    p.add_argument("--noise-std", type=float, default=0.0, help="Kalman R: encoder noise [rad]")
    p.add_argument(
        "--do-order",
        type=int,
        choices=(1, 2, 3),
        help="DO pole multiplicity m (default: 1; more where m = 1 exceeds the noise-gain bound)",
    )
    p.add_argument(
        "--do-pole-hz",
        type=types.finite_float,
        help="DO pole frequency [Hz] (default: 10, lower where 10 exceeds the noise-gain bound)",
    )


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--excitation", choices=("multisine", "slow"), default="multisine")
    p.add_argument("--stop-time", type=types.finite_float, default=4.0, help="simulated time [s]")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument(
        "--plant-encoder-bits",
        type=types.encoder_bits,
        default=20,
        help="plant encoder (0 = ideal)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = types.Parser(
        prog="flexobs", description="Link-velocity observers for flexible-joint robots."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("design", help="design one observer and print it as JSON")
    p.add_argument("--model", type=int, choices=(4, 5, 6, 7), required=True)
    p.add_argument("--observer", choices=("luenberger", "kalman"), required=True)
    types.add_coulomb_options(p)
    p.add_argument("--disturbance-observer", action="store_true", help="add the DO (Sec. 5.2)")
    p.add_argument("--json", action="store_true", help="print compact JSON")
    p.add_argument("--ssv", metavar="DIR", help="write <variant>.Observer/.DisturbanceObserver.ssv")
    _add_design_options(p)
    p.set_defaults(func=_cmd_design, outputs={"ssv": "folder"})

    for name, func, help_ in (
        ("table", _cmd_table, "the Table 7 analogue (fit %% per observer and compensation)"),
        ("demo", _cmd_demo, "run the default scenario: table and a PNG of dq2 vs dq2_hat"),
    ):
        p = sub.add_parser(name, help=help_)
        _add_scenario_options(p)
        _add_design_options(p)
        if name == "table":
            p.add_argument("--json", action="store_true")
        else:
            p.add_argument("--out-dir", default="out", help="where the CSV and PNG go")
            p.add_argument("--build-dir", default="build", help="where the FMUs and SSPs go")
            p.set_defaults(outputs={"out_dir": "folder", "build_dir": "folder"})
        p.set_defaults(func=func)

    from flexobs.cli import batch as cli_batch
    from flexobs.cli import check as cli_check
    from flexobs.cli import export_c as cli_export_c
    from flexobs.cli import identify as cli_identify
    from flexobs.cli import sim as cli_sim
    from flexobs.cli import tune as cli_tune

    cli_identify.register(sub)
    cli_tune.register(sub)
    cli_sim.register(sub)
    cli_batch.register(sub)
    cli_check.register(sub)
    cli_export_c.register(sub, _add_design_options)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:
        print("flexobs: error: interrupted", file=sys.stderr)
        return 130
    return run_command(args)


if __name__ == "__main__":
    sys.exit(main())
