"""The ``flexobs`` command line: argument parsing and printing only (the library raises typed
errors; ``main`` turns them into one line and exit status 2)."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

__all__ = ["main", "run"]


def main(argv: Sequence[str] | None = None) -> int:
    """The ``flexobs`` command (imports the heavy libraries only for the command that runs)."""
    from flexobs.cli.app import main as _main

    return _main(argv)


def run() -> None:
    """The ``flexobs`` executable: ``main``, then the process's exit.

    pythonfmu 0.6/0.7 now and then crash the process while the interpreter shuts down after
    one of their FMUs ran in it (a segfault after the results are written; its instances were
    freed; upstream NTNU-IHB/PythonFMU#213). Every output is written and renamed into place by
    then, and the master has removed its unpacked files, so such a process ends without the
    interpreter's shutdown: the exit status is the command's, not the crash's.
    """
    status = main()
    if "pythonfmu" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)
