"""The ``flexobs`` command line: argument parsing and printing only (the library raises typed
errors; ``main`` turns them into one line and exit status 2)."""

from __future__ import annotations

import atexit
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
    interpreter's shutdown: the exit status is the command's, not the crash's. Other
    processes run their exit handlers and end without the interpreter's teardown, which only
    costs time once every output is closed.
    """
    status = main()
    if "pythonfmu" not in sys.modules:
        # The exit handlers (weakref finalizers that remove unpacked folders, logging, dask)
        # run as usual; the interpreter's teardown after them (module by module, a last
        # garbage collection) is skipped: it changes nothing outside the process and cost
        # 0.1-0.25 s of a 1-s `flexobs simulate` (issue 16, measured with strace)
        atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
