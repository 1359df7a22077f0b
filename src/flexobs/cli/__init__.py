"""The ``flexobs`` command line: argument parsing and printing only (the library raises typed
errors; ``main`` turns them into one line and exit status 2)."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """The ``flexobs`` entry point (imports the heavy libraries only for the command that runs)."""
    from flexobs.cli.app import main as _main

    return _main(argv)
