"""``flexobs ...`` as a child process in a session of its own, for the tests that check that
nothing of a run is left behind (a hung or crashed FMU under --isolate/--timeout, issue 24)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def cli(
    *args: object, timeout: float = 120, tmp: Path | None = None
) -> tuple[int, list[str], list[str], int]:
    """(exit status, stdout lines, stderr lines, process group) of ``flexobs ...`` in a new
    session, so that the test can check that nothing of it is left running; ``tmp``: its
    TMPDIR."""
    env = dict(os.environ, TMPDIR=str(tmp)) if tmp is not None else None
    with subprocess.Popen(
        [sys.executable, "-m", "flexobs.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=env,
    ) as p:
        stdout, stderr = p.communicate(timeout=timeout)
    return p.returncode, stdout.splitlines(), stderr.strip().splitlines(), p.pid


def nothing_left(pgid: int) -> bool:
    """Whether the process group ``pgid`` is gone (no process of it is left running)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False
