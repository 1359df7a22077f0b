"""Running a parsed command, for every entry point: its outputs checked before it runs, a
FlexobsError as one line and exit status 2, Ctrl-C as exit status 130 (ARCHITECTURE Sec. 7);
the one reader of a Kalman G file (``--kalman-g``, ``--start-g``) and the design options
keyword arguments (``design``, ``export-c``). Below ``app`` and the
command modules, which all use it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flexobs.errors import FlexobsError, InfrastructureError, InputError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["design_options", "load_g", "one_line", "check_outputs", "run_command"]


def load_g(path: str) -> np.ndarray:
    """The matrix G of Q = G G^T from a JSON list of rows."""
    import numpy as np

    try:
        G = np.array(json.loads(Path(path).read_text()), dtype=float)
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(f"cannot read the Kalman G matrix from {path}: {exc}") from None
    if G.ndim != 2:
        raise InputError(f"{path}: G must be a JSON list of rows (a 2-D matrix)")
    return G


def design_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of ``design_observer`` that ``_add_design_options`` parsed."""
    preset = args.preset or ("identified" if args.params == "identified" else "simulation")
    return dict(
        poles_hz=args.poles_hz,
        preset=preset,
        kalman_G=load_g(args.kalman_g) if args.kalman_g else None,
        encoder_bits=args.encoder_bits,
        noise_std=args.noise_std,
        do_order=args.do_order,
        do_pole_hz=args.do_pole_hz,
    )


def one_line(exc: BaseException) -> str:
    """An error's message as one line: a multi-line message (an FMU's error with its log, a
    list of description problems) keeps its first line and its last detail."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    if len(lines) == 1:
        return lines[0]
    return f"{lines[0].rstrip(':')}: {lines[-1]}" + (
        f" (+{len(lines) - 2} more lines)" if len(lines) > 2 else ""
    )


def check_outputs(args: argparse.Namespace) -> None:
    """Check every output path the command will write, before it runs (``set_defaults(
    outputs={dest: "file" | "plot" | "folder"})``): one line and exit status 2, not a traceback
    after the run."""
    from flexobs.outputs import check_output

    for dest, kind in getattr(args, "outputs", {}).items():
        value = getattr(args, dest, None)
        if value is not None:
            flag = "--" + dest.replace("_", "-")
            check_output(value, flag, folder=kind == "folder", plot=kind == "plot")


def run_command(args: argparse.Namespace) -> int:
    """Run the parsed command: its exit status; a FlexobsError is one line on stderr and exit
    status 2 (a sweep stopped by its machinery, InfrastructureError, exit status 1: a rerun
    resumes), an interrupt (Ctrl-C) one line and exit status 130."""
    import warnings

    # warnings (numpy's RuntimeWarnings, dask's) are held back: a failing command prints its
    # one line alone, a successful one its warnings after, one line each (issue 26)
    with warnings.catch_warnings(record=True) as caught:  # the filters as they are
        try:
            check_outputs(args)
            status = int(args.func(args) or 0)
        except InfrastructureError as exc:  # a sweep stopped by its machinery: rerun resumes
            print(f"flexobs: error: {one_line(exc)}", file=sys.stderr)
            return 1
        except FlexobsError as exc:
            print(f"flexobs: error: {one_line(exc)}", file=sys.stderr)
            return 2
        except MemoryError:
            print("flexobs: error: out of memory (the run needs more than this process may "
                  "use)", file=sys.stderr)  # fmt: skip
            return 2
        except KeyboardInterrupt:
            print("flexobs: error: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:  # pragma: no cover
            return 0
    if status == 0:  # after exit 1 (runs that errored) the one line says what counts
        for message in dict.fromkeys(one_line(w.message) for w in caught):
            print(f"flexobs: warning: {message}", file=sys.stderr)
    return status
