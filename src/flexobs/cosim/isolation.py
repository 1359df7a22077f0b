"""A run in a child process (issue 24 part 6): FMUs that crash or hang cost one line, not the
process, and the results up to the last completed step survive.

The parent builds the :class:`~.master.Master` (the system loaded and checked, nothing
instantiated), allocates the recording buffers and a small header in anonymous shared memory
and forks; the child instantiates the FMUs and runs the ticks with either engine, its
recorders writing straight into the shared buffers and every FMI call first writing (tick,
component, call) into the header (:meth:`.loop.PythonRun._watch_calls`; the native loop's
``WATCH``).  The parent waits,
for at most ``timeout`` seconds: a child killed by a signal (a segfault in an FMU) or still
running at the deadline (then killed: nothing is left running) is reported in one line naming
the component, the FMI call and the simulated time, and the rows recorded before that call
are kept.  FMU files the child unpacks go to a temporary folder the parent removes.
Needs ``os.fork`` (Linux, macOS).
"""

from __future__ import annotations

import faulthandler
import mmap
import os
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from flexobs.cosim.fmu import _FMI2_TYPES, _FMI3_TYPES
from flexobs.cosim.master import Master
from flexobs.cosim.plan import RECORD_DTYPES
from flexobs.errors import FlexobsError, InputError
from flexobs.memory import check_fits

__all__ = ["CALLS", "IsolatedRun", "call_code", "run_isolated"]

_MODES = ("fmi3EnterEventMode", "fmi3SetClock", "fmi3UpdateDiscreteStates", "fmi3EnterStepMode")
_STEPS = ("fmi3DoStep", "fmi2DoStep")
#: the FMI calls of a tick, by code (0: the set-up before the first tick)
CALLS: tuple[str, ...] = (
    "instantiation and initialisation",
    *_MODES,
    *_STEPS,
    *sorted({f"fmi2{d}{s}" for _, s in _FMI2_TYPES.values() for d in ("Get", "Set")}),
    *sorted({f"fmi3{d}{s}" for _, s in _FMI3_TYPES.values() for d in ("Get", "Set")}),
)
_CODES = {c: i for i, c in enumerate(CALLS)}
#: calls after a tick's recorders: a crash in one of them keeps that tick's row
_AFTER_RECORDING = frozenset({"fmi3UpdateDiscreteStates", "fmi3EnterStepMode", *_STEPS})

_HEADER = 64  # int64 slots: tick, component, call, state, rows, seconds (float64 bits)
_TEXT = 4096  # bytes of the child's one-line message
_RUNNING, _DONE, _FAILED = 0, 1, 2


def call_code(call: str) -> int:
    """The code of an FMI call in :data:`CALLS`."""
    return _CODES.get(call, 0)


@dataclass
class IsolatedRun:
    """What a child run left: the rows recorded, the FMU's request to terminate (one line),
    or the one-line reason it did not finish (crash, hang); and the loop's cost."""

    results: dict[str, np.ndarray]
    terminated: str | None
    failure: str | None
    seconds: float


def run_isolated(
    master: Master, stop_time: float, *, timeout: float | None, engine: str = "python"
) -> IsolatedRun:
    """Run ``master`` for [t0, stop_time) in a forked child (see the module docstring)."""
    if not hasattr(os, "fork"):
        raise InputError("--isolate and --timeout need os.fork (Linux, macOS)")
    if timeout is not None and not timeout > 0:
        raise InputError(f"--timeout {timeout!r}: must be positive [s]")
    n = master.time_base.ticks(float(stop_time), master.start_time)
    names = [str(ep) for ep in master.record]
    check_fits(
        8.0 * n * (len(names) + 1),
        f"a run of {n} steps with {len(names)} recorded signals",
        "shorten the stop time or record fewer signals",
    )
    size = 8 * _HEADER + _TEXT + 8 * n * max(1, len(names))
    shared = mmap.mmap(-1, size)  # anonymous and MAP_SHARED: the child's writes are seen here
    header = np.frombuffer(shared, dtype=np.int64, count=_HEADER)
    header[:] = 0
    header[0] = -1
    buffers = {}
    for i, name in enumerate(names):
        ep = master.record[i]
        dtype = RECORD_DTYPES[master.fmus[ep.component].variables[ep.variable].ssp_type]
        offset = 8 * _HEADER + _TEXT + 8 * n * i
        buffers[name] = np.frombuffer(shared, dtype=dtype, count=n, offset=offset)
    scratch = tempfile.mkdtemp(prefix="flexobs-isolated-")
    pid = os.fork()
    if pid == 0:  # the child: never returns
        _child(master, stop_time, engine, buffers, header, shared, scratch)
    try:
        signalled, timed_out = _wait(pid, timeout)
        return _outcome(master, n, names, buffers, header, shared, signalled, timed_out, timeout)
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        shutil.rmtree(scratch, ignore_errors=True)


def _child(
    master: Master,
    stop_time: float,
    engine: str,
    buffers: dict[str, np.ndarray],
    header: np.ndarray,
    shared: mmap.mmap,
    scratch: str,
) -> None:  # pragma: no cover - runs in the forked child, which leaves by os._exit
    state, text = _FAILED, ""
    # the parent reports a crash in one line; faulthandler (on under pytest, or -X
    # faulthandler) would add a dump of this child's Python stack to the same stderr
    faulthandler.disable()
    try:
        tempfile.tempdir = scratch  # the FMUs unpack here; the parent removes it
        master.pool = None
        watch = header[:3]
        t0 = time.perf_counter()
        results = master.run(stop_time, engine=engine, buffers=buffers, watch=watch)
        header[5] = np.float64(time.perf_counter() - t0).view(np.int64)
        header[4] = len(results["time"])
        last = master.last_run
        text = (last.terminated if last is not None else None) or ""
        state = _DONE
    except FlexobsError as exc:  # the same message as in this process, the FMU's log too
        text = str(exc)
    except BaseException as exc:
        text = f"{type(exc).__name__}: {exc}"
    data = text.encode("utf-8", "replace")[: _TEXT - 1]
    shared[8 * _HEADER : 8 * _HEADER + len(data)] = data
    header[3] = state
    os._exit(0)


def _wait(pid: int, timeout: float | None) -> tuple[int | None, bool]:
    """(the signal that killed the child or None, whether the deadline passed)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    pause = 0.0005
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return (os.WTERMSIG(status) if os.WIFSIGNALED(status) else None), False
        if deadline is not None and time.monotonic() >= deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None, True
        time.sleep(pause)
        pause = min(2 * pause, 0.02)


def _outcome(
    master: Master,
    n: int,
    names: list[str],
    buffers: dict[str, np.ndarray],
    header: np.ndarray,
    shared: mmap.mmap,
    signalled: int | None,
    timed_out: bool,
    timeout: float | None,
) -> IsolatedRun:
    """The child's results and one-line outcome, read from the shared memory."""
    tick, comp, call = int(header[0]), int(header[1]), CALLS[int(header[2])]
    text = bytes(shared[8 * _HEADER : 8 * _HEADER + _TEXT]).split(b"\0", 1)[0].decode()
    state = int(header[3])
    seconds = float(header[5:6].view(np.float64)[0])

    def results(rows: int) -> dict[str, np.ndarray]:
        out = {"time": master.start_time + np.arange(rows) * master.tick}
        out.update({name: np.array(buffers[name][:rows]) for name in names})
        return out

    if not timed_out and signalled is None:
        if state == _DONE:
            rows = int(header[4])
            return IsolatedRun(results(rows), text or None, None, seconds)
        raise FlexobsError(text or "the isolated run's child process ended without a result")
    components = list(master.fmus)
    if tick < 0:
        who, rows = f"{master.ssp.path.name}: the FMUs' {CALLS[0]}", 0
    else:
        t = master.start_time + tick * master.tick
        who = f"{components[comp]}: {call} at t = {t:.9g} s"
        rows = tick + 1 if call in _AFTER_RECORDING else tick
    if timed_out:
        what = f"had not returned when the --timeout of {timeout:g} s ran out (stopped)"
    else:
        what = f"crashed ({signal.Signals(signalled).name})"
    kept = f"the results up to t = {master.start_time + (rows - 1) * master.tick:.9g} s kept"
    return IsolatedRun(results(rows), None, f"{who} {what}; {kept if rows else 'no results'}", 0.0)
