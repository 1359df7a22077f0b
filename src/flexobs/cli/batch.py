"""``flexobs sweep`` and ``flexobs report``: batch runs over processes and the paper report.

``flexobs.cli`` calls ``register(subparsers)``; the handlers return the exit status and raise
``FlexobsError`` subclasses, which the main CLI prints as one line with exit status 2; a sweep
or report whose runs failed with errors (not refusals by design) exits with status 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flexobs.cli import types
from flexobs.constants import WORKER_TIMEOUT
from flexobs.cosim.engines import ENGINES
from flexobs.errors import InputError

__all__ = ["register", "cmd_sweep", "cmd_report", "format_outcome"]


def format_outcome(outcome) -> str:
    """A few lines: counts, time, workers, and the failures grouped by reason."""
    rows = outcome.rows
    ok = sum(r["status"] == "ok" for r in rows)
    where = outcome.scheduler or (
        "in process" if outcome.workers == 0 else f"{outcome.workers} local worker processes"
    )
    rate = outcome.executed / outcome.wall_seconds if outcome.wall_seconds > 0 else 0.0
    lines = [
        f"sweep {outcome.spec.name}{' (quick)' if outcome.spec.quick else ''}: "
        f"{len(rows)} runs, {ok} ok, {len(rows) - ok} failed; ran {outcome.executed} "
        f"({where}), skipped {outcome.skipped} already in {outcome.results}; "
        f"{outcome.wall_seconds:.1f} s wall ({rate:.2f} runs/s)"
    ]
    groups: dict[tuple[str, str], list[str]] = {}
    for r in outcome.failed:
        msg = (r["error"] or "").split(" | ")[0].split(" (")[0][:140]
        groups.setdefault((r["error_type"] or "?", msg), []).append(r["variant"])
    for (etype, msg), variants in sorted(groups.items(), key=lambda kv: -len(kv[1]))[:8]:
        names = sorted(set(variants))
        more = f", +{len(names) - 6} more" if len(names) > 6 else ""
        lines.append(f"  failed x{len(variants)}: {etype}: {msg} [{', '.join(names[:6])}{more}]")
    fits = [r["fit"] for r in rows if r["status"] == "ok" and r["fit"] is not None]
    if fits:
        lines.append(f"  fit %: min {min(fits):.3f}, max {max(fits):.3f} over {len(fits)} runs")
    return "\n".join(lines)


def _check_workers(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 0:
        raise InputError(f"--workers {args.workers} must be >= 0 (0 = in this process)")


def _cluster_options(args: argparse.Namespace) -> dict:
    """Where and how the runs execute: the options sweep and report share."""
    return {
        "workers": 2 if args.workers is None else args.workers,
        "scheduler": args.scheduler,
        "build_dir": args.build_dir,
        "progress": args.progress,
        "engine": args.engine,
    }


def cmd_sweep(args: argparse.Namespace) -> int:
    from flexobs.batch.runner import run_sweep
    from flexobs.batch.spec import load_spec

    _check_workers(args)
    spec = load_spec(args.spec, quick=args.quick)
    outcome = run_sweep(
        spec,
        args.out,
        ssp=args.ssp,
        retry_failed=args.retry_failed,
        worker_timeout=args.worker_timeout,
        on_note=lambda note: print(f"flexobs: note: {note}", file=sys.stderr, flush=True),
        **_cluster_options(args),
    )
    print(format_outcome(outcome))
    return _errored_status([outcome])


def _errored_status(outcomes) -> int:
    """1 (with one stderr line per sweep) when a run failed with an error, else 0.

    Refusals by design (infeasible designs that a spec expects) are answers; errors are not.
    """
    status = 0
    for outcome in outcomes:
        errored = len(outcome.errored)
        if errored:
            print(
                f"flexobs: error: {outcome.spec.name}: {errored} of {len(outcome.rows)} runs "
                f"failed with an error (not refused by design); their reasons are in "
                f"{outcome.results}",
                file=sys.stderr,
            )
            status = 1
    return status


def cmd_report(args: argparse.Namespace) -> int:
    from flexobs.batch.report import make_report

    _check_workers(args)
    result = make_report(
        args.out,
        quick=args.quick,
        fresh=args.fresh,
        experiments_dir=args.experiments,
        **_cluster_options(args),
    )
    for outcome in result.outcomes.values():
        print(format_outcome(outcome))
    print(f"wrote {result.markdown} ({len(result.figures)} figures, {result.seconds:.1f} s)")
    return _errored_status(result.outcomes.values())


def _add_cluster_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--workers",
        type=int,
        help="local worker processes, 1 thread each (default 2; 0 = run in this process)",
    )
    g.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask scheduler, tcp://...")
    p.add_argument(
        "--build-dir", default="build", help="where flexobs-{fmi3,fmi2,fmi3-fixed}.ssp live"
    )
    p.add_argument("--quick", action="store_true", help="the specs' [quick] overrides")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default=None,
        help="the master's tick loop in every run: native (compiled; the default where a C "
        "compiler is found) or python; the same results bit for bit",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: on a terminal)",
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a sweep spec (TOML) over worker processes into a results table (Parquet)",
        description="Each run is one SSP co-simulation through our master in a dask worker; "
        "runs already in the table (by run key) are skipped, failed runs keep their reason.",
    )
    p.add_argument("spec", help="e.g. experiments/simulation.toml")
    p.add_argument("--out", help="results table (default <experiment name>.parquet)")
    p.add_argument(
        "--ssp", help="override the spec's .ssp (a flavour fmi3/fmi2/fmi3-fixed or a path)"
    )
    p.add_argument(
        "--retry-failed",
        action="store_true",
        help="run the runs whose rows say failed again (a plain rerun resumes the runs that "
        "did not finish)",
    )
    p.add_argument(
        "--worker-timeout",
        type=types.positive_float,
        default=WORKER_TIMEOUT,
        metavar="SECONDS",
        help=f"stop when the cluster has had no worker this long (default {WORKER_TIMEOUT:g})",
    )
    _add_cluster_options(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "report",
        help="run the shipped experiments and write figures and a Markdown report",
        description="Builds the C FMUs if needed, runs experiments/simulation.toml and "
        "experiments/robot.toml (resumable: their tables live in --out), and writes PNG "
        "figures (paper Figs. 2, 3, 7, 8, 13-19) and report.md beside the paper's numbers.",
    )
    p.add_argument("--out", default="report", help="output folder (default report/)")
    p.add_argument("--fresh", action="store_true", help="discard the tables of earlier runs")
    p.add_argument(
        "--experiments",
        type=Path,
        help="folder of simulation.toml and robot.toml (default: the shipped experiments)",
    )
    _add_cluster_options(p)
    p.set_defaults(func=cmd_report, outputs={"out": "folder"})
