"""The worker side of a sweep: one run's table row, and what a worker thread keeps between runs.

A run of a sweep is one SSP co-simulation (``flexobs.ssp.simulation.simulate_ssp``).  What does
not change from run to run is done once per worker thread, so that a run costs little more
than its ticks (issue 16: ~0.5 s of set-up against 12 ms of native ticks for a 2-s run):

* the .ssp comes as bytes (:class:`SspBlob`, no shared file system needed), is written once to
  the user's cache folder under its full SHA-256 (:func:`materialise`) and loaded once
  (:class:`~flexobs.ssp.simulation.LoadedSystem`: validated, unpacked, its parameter sets
  parsed);
* its FMU instances are kept between runs and reset (``fmi3Reset``/``fmi2Reset``) instead of
  unpacked, loaded and instantiated again (:mod:`flexobs.cosim.pool`); an instance that
  reached a fatal state is freed and replaced.  One set of instances per worker thread
  (threads of a worker never share an instance);
* designs are cached by their inputs (``flexobs.ssp.simulation._design``).

The results are those of a fresh process per run, bit for bit (``tests/test_sweep.py``).  Only
the native C flavours run here: the pythonfmu FMUs can be instantiated once per process
(pythonfmu 0.6.9/0.7.0), so they are neither swept nor reused (``runner.resolve_ssp``).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from flexobs.batch.spec import Run
from flexobs.batch.trajectory import trajectory_iref2
from flexobs.constants import FIT_START, TS
from flexobs.errors import FlexobsError, FMUError, InfrastructureError, SSPError

if TYPE_CHECKING:
    from flexobs.ssp.simulation import LoadedSystem

__all__ = [
    "SspBlob",
    "execute_run",
    "execute_runs",
    "loaded_system",
    "materialise",
    "prepare_worker",
    "trajectory_task",
]


@dataclass(frozen=True)
class SspBlob:
    """The .ssp's bytes, shipped once to every worker (no shared file system needed)."""

    name: str
    sha256: str
    data: bytes


#: .ssp copies a worker keeps (the newest); older ones are removed when a new one is written
_SSP_CACHE_ENTRIES = 8

#: loaded systems a worker thread keeps (a sweep uses one .ssp; a report two at most)
_LOADED_PER_THREAD = 2

_local = threading.local()


def materialise(blob: SspBlob | str) -> str:
    """The worker's file of the shipped .ssp: named by its full SHA-256 in this user's cache
    folder and used only if its content hashes to that name (else written anew), so a stale,
    corrupt or planted file is never run."""
    if isinstance(blob, str):
        return blob
    from flexobs.toolchain import cache_dir, private_dir, sha256_file

    folder = private_dir(cache_dir() / "sweep")
    path = folder / f"{blob.sha256}-{blob.name}"
    try:
        intact = path.is_file() and sha256_file(path) == blob.sha256
    except OSError:
        intact = False
    if not intact:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_bytes(blob.data)
        os.replace(tmp, path)
        kept = sorted(folder.glob("*.ssp"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in kept[_SSP_CACHE_ENTRIES:]:
            old.unlink(missing_ok=True)
    return str(path)


def loaded_system(ssp: SspBlob | str) -> LoadedSystem:
    """This thread's :class:`~flexobs.ssp.simulation.LoadedSystem` of ``ssp``, loaded at its
    first run: a shipped .ssp by its SHA-256, a path by its path, size and modification time
    (so that a rebuilt file is loaded again)."""
    from flexobs.ssp.simulation import LoadedSystem

    systems: OrderedDict[tuple[Any, ...], LoadedSystem] | None = getattr(_local, "systems", None)
    if systems is None:
        systems = _local.systems = OrderedDict()
    if isinstance(ssp, SspBlob):
        key: tuple[Any, ...] = ("sha256", ssp.sha256)
    else:
        try:
            st = os.stat(ssp)
        except OSError:
            raise SSPError(f"{ssp}: no such .ssp file (run `flexobs build` first)") from None
        key = ("path", os.path.abspath(ssp), st.st_size, st.st_mtime_ns)
    system = systems.get(key)
    if system is None:
        system = LoadedSystem(materialise(ssp))
        systems[key] = system
        while len(systems) > _LOADED_PER_THREAD:
            systems.popitem(last=False)[1].close()
    systems.move_to_end(key)
    return system


def execute_run(
    run: Run, ssp: SspBlob | str, iref2: np.ndarray | None = None, engine: str = "python"
) -> dict[str, Any]:
    """Run one co-simulation and return its table row; never raises for a failed run (its row
    has ``status = "failed"`` and the reason).

    ``engine``: the master's tick loop, ``"python"`` or ``"native"`` (the same results to the
    bit, so not part of the run's key; the row records it beside ``us_per_tick``)."""
    from flexobs.model.metrics import rms
    from flexobs.ssp.simulation import simulate_ssp

    row: dict[str, Any] = run.row_inputs()
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["engine"] = engine
    t0 = time.perf_counter()
    try:
        if run.trajectory_def is not None and iref2 is None:
            iref2 = trajectory_iref2(run)
        r = simulate_ssp(loaded_system(ssp), engine=engine, **run.simulate_kwargs(iref2))
        k0 = int(round(FIT_START / TS))
        err = r.signals["dq2"][k0:] - r.signals["dq2_hat"][k0:]
        row.update(
            status="ok",
            fit=r.fit,
            err_rms=rms(err) if err.size else None,
            ref_rms=rms(r.signals["dq2"][k0:]) if err.size else None,
            us_per_tick=r.us_per_tick,
            error_type=None,
            error=None,
        )
    except Exception as exc:  # a failed run is a row, not a lost batch
        row.update(
            status="failed",
            fit=None,
            err_rms=None,
            ref_rms=None,
            us_per_tick=None,
            error_type=type(exc).__name__,
            error=str(exc) or repr(exc),
        )
        if not isinstance(exc, FlexobsError):
            import traceback

            row["error"] += " | " + traceback.format_exc(limit=-3).replace("\n", " ")[-600:]
    row["wall_s"] = time.perf_counter() - t0
    row["finished"] = time.time()
    return row


def prepare_worker(ssp: SspBlob | str, engine: str = "python") -> None:
    """What every run of this worker needs besides itself: the shipped .ssp in the cache
    folder and, for the native engine, the compiled tick loop. A failure here (a cache or disk
    that cannot be written, no compiler) is the worker's, not a run's: an
    :class:`~flexobs.errors.InfrastructureError`, which stops the sweep rather than becoming
    a failed row of every run (ARCHITECTURE Sec. 5). Checked once per worker thread."""
    done: set[tuple[str, str]] | None = getattr(_local, "prepared", None)
    if done is None:
        done = _local.prepared = set()
    key = (ssp.sha256 if isinstance(ssp, SspBlob) else ssp, engine)
    if key in done:
        return
    try:
        materialise(ssp)
        if engine == "native":
            from flexobs.cosim.native import build_native

            build_native()
    except (OSError, FMUError) as exc:
        where = f"{socket.gethostname()}:{os.getpid()}"
        reason = getattr(exc, "strerror", None) or str(exc)
        if isinstance(exc, OSError) and getattr(exc, "filename", None):
            reason = f"{exc.filename}: {reason}"
        raise InfrastructureError(f"worker {where} cannot run the sweep: {reason}") from None
    done.add(key)


def execute_runs(
    runs: Sequence[Run],
    ssp: SspBlob | str,
    iref2: np.ndarray | None = None,
    engine: str = "python",
) -> list[dict[str, Any]]:
    """:func:`execute_run` for each of ``runs`` (one task of a sweep: a chunk of runs that
    share the generated input ``iref2``, or need none), their rows in order; an
    InfrastructureError when the worker cannot run any (:func:`prepare_worker`)."""
    prepare_worker(ssp, engine)
    return [execute_run(run, ssp, iref2, engine) for run in runs]


def trajectory_task(run: Run) -> np.ndarray:
    """The generated Iref2 of a run with a trajectory (a task shared by the runs that use it)."""
    return trajectory_iref2(run)
