"""``flexobs check``: co-simulation scenarios with acceptance criteria (docs/check.md).

Exit status 0: every criterion passed; 1: a criterion failed; 2: a scenario could not run
(or a file is wrong: one line, before any run).
"""

from __future__ import annotations

import argparse
import math
import sys

from flexobs.cli.types import positive_float

__all__ = ["register"]


#: how the bound of a criterion without a comparison reads in the table
_BOUND = {"tube": "0 outside", "bit_equal": "0 differ"}


def _value(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else str(x)


def _cmd_check(args: argparse.Namespace) -> int:
    from flexobs.check.session import load_checked, run_check

    scenarios = load_checked(args.scenarios, args.only or (), args.update_golden)
    rows: list[tuple[str, ...]] = []

    def report(r) -> None:
        for g in r.updated:
            print(f"{r.scenario.name}: wrote golden {g}")
        if r.error is not None:
            rows.append((r.scenario.name, "ERROR", "", "", "(the run)"))
            print(f"{r.scenario.name}: error: {r.error}", file=sys.stderr)
        for c, o in r.outcomes:
            bound = f"{c.op} {c.bound:g}" if c.op else _BOUND.get(c.kind, f"<= {o.bound:g} s")
            rows.append(
                (r.scenario.name, "pass" if o.passed else "FAIL", _value(o.value), bound, c.name)
            )
        if args.artifacts and not r.passed:
            from flexobs.check.artifacts import write_artifacts

            for p in write_artifacts(args.artifacts, r):
                print(f"{r.scenario.name}: wrote {p}")

    results = run_check(
        scenarios,
        workers=args.workers,
        update_golden=args.update_golden,
        timeout=args.timeout,
        isolate=args.isolate,
        on_result=report,
    )
    head = ("scenario", "result", "value", "bound", "criterion")
    widths = [max(len(x[i]) for x in (head, *rows)) for i in range(len(head))]
    for row in (head, *rows):
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    passed = sum(o.passed for r in results for _, o in r.outcomes)
    failed = sum(not o.passed for r in results for _, o in r.outcomes)
    errors = sum(r.error is not None for r in results)
    total = sum(len(r.scenario.criteria) for r in results)
    print(f"{passed} of {total} criteria passed, {errors} scenario(s) could not run")
    if args.junit:
        from flexobs.check.junit import write_junit

        print(f"wrote {write_junit(args.junit, results)}")
    return 2 if errors else 1 if failed else 0


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"workers {text!r} is not an integer") from None
    if not 1 <= n <= 256:
        raise argparse.ArgumentTypeError(f"workers {n} must be in 1..256")
    return n


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="run co-simulation scenarios (TOML) and check their criteria; exit 1 if one fails",
    )
    p.add_argument("scenarios", nargs="+", help="scenario files (docs/check.md)")
    p.add_argument("--workers", type=_workers, default=1, help="scenarios run at once")
    p.add_argument("--junit", help="write a JUnit XML report here (one testcase per criterion)")
    p.add_argument(
        "--artifacts", help="folder for each failure's PNG (signal, tube or bound) and CSV"
    )
    p.add_argument(
        "--update-golden",
        action="store_true",
        help="write the golden files of the scenarios run (all, or those of --only) first",
    )
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=None,
        metavar="SECONDS",
        help="bound each run's wall-clock time (it goes to a child process); a scenario's "
        "'timeout' key wins",
    )
    p.add_argument(
        "--isolate",
        action="store_true",
        help="run each scenario's FMUs in a child process: a crash or hang is that scenario's "
        "error; a scenario's 'isolate' key wins",
    )
    p.add_argument(
        "--only", action="append", metavar="NAME", help="run only this scenario (repeatable)"
    )
    p.set_defaults(func=_cmd_check, outputs={"junit": "file", "artifacts": "folder"})
