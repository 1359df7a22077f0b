"""Batch runs of the flexobs SSP: sweeps and Monte-Carlo over processes.

Each run of a sweep spec (``flexobs.batch.spec``) is one SSP co-simulation through our master
(``flexobs.ssp.simulation.simulate_ssp``) in a worker process of a dask.distributed cluster: a
``LocalCluster`` of N single-threaded worker processes by default, or an existing scheduler's
address to go beyond one machine. The results go to a tidy table (Parquet, one row per run)
keyed by a stable run key, so a rerun skips what is done and a failed run (an infeasible
design, a refused parameter) is a row with its reason.

The worker side (:mod:`flexobs.batch.worker`) keeps the .ssp loaded and its FMU instances
between runs (reset, not instantiated again), so a run costs little more than its ticks; the
native tick loop is the default engine where a C compiler is found.  Only the native C
flavours can be swept: the pythonfmu FMUs cannot be instantiated twice in one process, so
they are neither swept nor reused.

Faults: the .ssp's bytes reach the workers as the result of a task (not scattered data), so
the scheduler can make them again when a worker dies; the runs that worker held are run again
on the others (dask reschedules them), and every run is recorded once.  A run that fails (in
the FMU, in the design, or a worker that cannot load the FMUs) is a row with its reason.  The
table holds only what the runs produced (ARCHITECTURE Sec. 5): a failure of the machinery (the
scheduler lost, no worker left, a worker that cannot write its cache) is never a row; the
sweep stops with an InfrastructureError and a plain rerun resumes.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.batch.cluster import (  # noqa: F401 -- re-exported: the runner's public names
    QUIET_DASK,
    WORKER_MODULES,
    cluster_client,
    local_cluster_config,
    quiet_dask_environ,
)
from flexobs.batch.spec import Run, SweepSpec
from flexobs.batch.trajectory import trajectory_iref2
from flexobs.batch.worker import SspBlob, execute_run, execute_runs, trajectory_task
from flexobs.constants import WORKER_TIMEOUT
from flexobs.errors import InfrastructureError, InputError, SSPError

__all__ = [
    "SweepOutcome",
    "ResultsTable",
    "run_sweep",
    "execute_run",
    "resolve_ssp",
    "cluster_client",
]


# -------------------------------------------------------------------------------- results

_COLUMNS: dict[str, str] = {
    "key": "string",
    "experiment": "string",
    "variant": "string",
    "observer": "string",
    "compensation": "string",
    "params": "string",
    "design": "string",
    "preset": "string",
    "seed": "int64",
    "excitation": "string",
    "trajectory": "string",
    "stop_time": "float64",
    "poles_hz": "string",
    "kalman_g": "string",
    "kalman_bits": "int64",
    "kalman_noise_std": "float64",
    "do_order": "int64",
    "do_pole_hz": "float64",
    "friction_scale": "float64",
    "plant": "string",
    "observer_params": "string",
    "ssp": "string",
    "status": "string",
    "fit": "float64",
    "err_rms": "float64",
    "ref_rms": "float64",
    "wall_s": "float64",
    "us_per_tick": "float64",
    "engine": "string",
    "error_type": "string",
    "error": "string",
    "worker": "string",
    "finished": "float64",
}


def _schema():
    import pyarrow as pa

    return pa.schema([(name, getattr(pa, t)()) for name, t in _COLUMNS.items()])


class ResultsTable:
    """The tidy results table (Parquet): one row per run key; rewritten atomically."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            try:
                import pyarrow.parquet as pq

                for row in pq.read_table(self.path).to_pylist():
                    self.rows[row["key"]] = {c: row.get(c) for c in _COLUMNS}
            except Exception as exc:
                raise InputError(f"{self.path}: not a readable results table: {exc}") from None
        self._dirty = False

    def __contains__(self, key: str) -> bool:
        return key in self.rows

    def add(self, row: Mapping[str, Any]) -> None:
        self.rows[row["key"]] = {c: row.get(c) for c in _COLUMNS}
        self._dirty = True

    def flush(self) -> None:
        if not self._dirty and self.path.exists():
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        from flexobs.outputs import write_atomic

        self.path.parent.mkdir(parents=True, exist_ok=True)
        table = pa.Table.from_pylist(list(self.rows.values()), schema=_schema())
        write_atomic(self.path, lambda tmp: pq.write_table(table, tmp), "the results table")
        self._dirty = False


# --------------------------------------------------------------------------------- driver


@dataclass
class SweepOutcome:
    """What a sweep did: ``rows`` are the spec's runs' rows (in spec order), also the skipped
    ones read back from the table."""

    spec: SweepSpec
    rows: list[dict[str, Any]]
    executed: int
    skipped: int
    wall_seconds: float
    workers: int
    scheduler: str | None
    results: Path

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] != "ok"]

    @property
    def errored(self) -> list[dict[str, Any]]:
        """The failed runs that are errors, not refusals (see :func:`refused`)."""
        return [r for r in self.failed if not refused(r)]


#: a failed run whose error is one of these was refused by the library (an infeasible design,
#: e.g. the 5- and 7-state DO, or an unphysical parameter): an answer, not an error
REFUSALS = ("DesignError", "ParameterError")


def refused(row: Mapping[str, Any]) -> bool:
    """Whether a failed row is a refusal by design rather than an error."""
    return row["status"] != "ok" and row["error_type"] in REFUSALS


#: a sweep whose cluster has had no worker this long says so (``on_note``); it stops after
#: ``run_sweep(worker_timeout=...)``, default :data:`flexobs.constants.WORKER_TIMEOUT`
WORKERLESS_NOTE = 10.0


def resolve_ssp(ssp: str, build_dir: str | os.PathLike[str] = "build") -> Path:
    """A flavour name (``fmi3``/``fmi2``/``fmi3-fixed``: DIR/flexobs-<flavour>.ssp) or a path
    to an .ssp."""
    if ssp == "pythonfmu" or ssp.endswith("pythonfmu.ssp"):
        raise SSPError(
            "sweeps need the native C flavours (fmi3, fmi2, fmi3-fixed): the pythonfmu FMUs can be "
            "instantiated only once per process"
        )
    from flexobs.ssp.product import NATIVE_FLAVOURS

    path = Path(build_dir) / f"flexobs-{ssp}.ssp" if ssp in NATIVE_FLAVOURS else Path(ssp)
    if not path.is_file():
        raise SSPError(f"{path}: no such .ssp file (run `flexobs build` first)")
    return path


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike[str] | None = None,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    build_dir: str | os.PathLike[str] = "build",
    ssp: str | os.PathLike[str] | None = None,
    retry_failed: bool = False,
    progress: bool | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    client: Any = None,
    engine: str | None = None,
    worker_timeout: float = WORKER_TIMEOUT,
    on_note: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run the spec's runs not yet in the results table ``out`` (default ``<name>.parquet``).

    ``workers`` processes of a LocalCluster (1 thread each), or the cluster at ``scheduler``;
    ``workers = 0`` runs in this process (no dask: debugging, profiling). ``ssp`` overrides
    the spec's .ssp; ``client``: an existing dask Client (see ``cluster_client``) instead of a
    new cluster. Runs already in the table are skipped (failed ones too, unless
    ``retry_failed``). The table is rewritten as results arrive (atomically, at most about
    once a second), so an interrupted sweep keeps what it finished. ``engine``: the master's
    tick loop in every run, ``"python"`` or ``"native"`` (the compiled loop; equal results,
    see :func:`execute_run`); default :func:`flexobs.cosim.engines.default_engine` (native
    where a C compiler is found).

    The table holds only what the runs produced (ARCHITECTURE Sec. 5): when the machinery
    fails (the scheduler lost, no worker left for ``worker_timeout`` seconds, a worker that
    cannot write its cache) the sweep stops with an :class:`InfrastructureError`, keeping the
    rows that finished, and a plain rerun resumes. ``on_note``: told (one line) when the
    cluster has had no worker for :data:`WORKERLESS_NOTE` seconds.
    """
    from flexobs.cosim.engines import ENGINES, default_engine
    from flexobs.outputs import check_output, exclusive_lock

    t0 = time.perf_counter()
    ssp_path = resolve_ssp(str(ssp) if ssp is not None else spec.ssp, build_dir)
    results = check_output(
        Path(out) if out is not None else Path(f"{spec.name}.parquet"), "results table"
    )
    if workers < 0:
        raise InputError(f"workers={workers} must be >= 0")
    if engine is None:
        engine = default_engine()
    if engine not in ENGINES:
        raise InputError(f"engine={engine!r} must be one of {', '.join(ENGINES)}")
    if client is None and scheduler is None:  # this machine's workers: check their needs now
        check_local_machinery(engine, cluster=workers > 0)
    job = _Sweep(
        spec, results, ssp, ssp_path, workers, scheduler, retry_failed, progress, on_row,
        client, engine, t0, on_note, worker_timeout,
    )  # fmt: skip
    # one writer per table: a second sweep into it would replace this one's rows with its own
    with exclusive_lock(results, "the results table"):
        return _sweep_locked(job)


@dataclass(frozen=True)
class _Sweep:
    """One sweep's settings, as :func:`run_sweep` resolved them."""

    spec: SweepSpec
    results: Path
    ssp: str | os.PathLike[str] | None  # the override of the spec's .ssp (part of run keys)
    ssp_path: Path
    workers: int
    scheduler: str | None
    retry_failed: bool
    progress: bool | None
    on_row: Callable[[dict[str, Any]], None] | None
    client: Any
    engine: str
    t0: float  # when run_sweep was called: the sweep's wall time starts there
    on_note: Callable[[str], None] | None = None
    worker_timeout: float = WORKER_TIMEOUT


#: the table is rewritten at most once per this many seconds, and so that rewriting takes at
#: most 1/_FLUSH_SHARE of the sweep's time (a large table costs more to write)
_FLUSH_EVERY = 1.0
_FLUSH_SHARE = 20.0


def _sweep_locked(job: _Sweep) -> SweepOutcome:
    from flexobs.cosim.progress import Progress

    spec = job.spec
    table = ResultsTable(job.results)
    # an overriding .ssp is part of the runs' identity (their keys)
    runs = spec.runs if job.ssp is None else [replace(r, ssp=str(job.ssp)) for r in spec.runs]
    todo = [
        r
        for r in runs
        if r.key not in table or (job.retry_failed and table.rows[r.key]["status"] != "ok")
    ]
    skipped = len(runs) - len(todo)
    bar = Progress(len(todo), job.progress, delay=0.5, label=f"sweep {spec.name}")
    done = 0
    last_flush, flush_cost = time.perf_counter(), 0.0

    def record(row: dict[str, Any]) -> None:
        nonlocal done, last_flush, flush_cost
        row["experiment"] = spec.name
        table.add(row)
        done += 1
        bar.update(done)
        if job.on_row is not None:
            job.on_row(row)
        now = time.perf_counter()
        if now - last_flush > max(_FLUSH_EVERY, _FLUSH_SHARE * flush_cost):
            table.flush()
            last_flush = time.perf_counter()
            flush_cost = last_flush - now

    n_workers = job.workers
    try:
        if todo and job.client is not None:
            n_workers = _run_dask(todo, job, record, job.client)
        elif todo and job.scheduler is None and job.workers == 0:
            _run_inline(todo, str(job.ssp_path), record, job.engine)
        elif todo:
            with cluster_client(job.workers, job.scheduler) as c:
                n_workers = _run_dask(todo, job, record, c)
    except BaseException:
        bar.close()
        if done:  # keep what finished; a sweep that never started leaves no table behind
            table.flush()
        raise
    bar.close()
    table.flush()
    rows = [table.rows[r.key] for r in runs]
    return SweepOutcome(
        spec,
        rows,
        done,
        skipped,
        time.perf_counter() - job.t0,
        n_workers,
        job.scheduler,
        job.results,
    )


def _run_inline(
    todo: Sequence[Run], ssp: str, record: Callable[[dict[str, Any]], None], engine: str
) -> None:
    cache: dict[str, np.ndarray] = {}
    for run in todo:
        iref2 = None
        tk = run.trajectory_key
        if tk is not None:
            if tk not in cache:
                try:
                    cache[tk] = trajectory_iref2(run)
                except Exception:
                    cache.pop(tk, None)  # execute_run generates it again and records why
            iref2 = cache.get(tk)
        record(execute_run(run, ssp, iref2, engine))


def _ssp_task(blob: SspBlob) -> SspBlob:
    """The .ssp's bytes as a task's result (see :func:`_run_dask`)."""
    return blob


#: a task of a sweep simulates at most this many seconds (about 0.5 s of native ticks) ...
CHUNK_SIMULATED_SECONDS = 60.0
#: ... and every worker gets at least this many tasks (balance; little to redo if one dies) ...
CHUNKS_PER_WORKER = 8
#: ... and a task holds at most 1/(this x workers) of the simulated time not yet in a task
GUIDED_SHARE = 2


def chunks(todo: Sequence[Run], workers: int) -> list[list[Run]]:
    """The runs grouped into the tasks of a sweep, in order: dask's cost per task (scheduling,
    messages, gathering: measured 2.6-5 ms of the client process's CPU on this 2-core machine
    under load, on the cores the workers use) is paid once per chunk instead of once per run,
    whose ticks may take only ~12 ms. A chunk holds runs of one generated input (or of none),
    at most :data:`CHUNK_SIMULATED_SECONDS` simulated, at most 1/:data:`CHUNKS_PER_WORKER` of
    a worker's share of the runs, and at most 1/(:data:`GUIDED_SHARE` x workers) of what is
    left to chunk: large chunks first (few tasks), then smaller ones (guided
    self-scheduling: Polychronopoulos & Kuck 1987), so that the workers finish together."""
    w = max(1, workers)
    cap = max(1, -(-len(todo) // (CHUNKS_PER_WORKER * w)))
    left = sum(float(run.inputs["stop_time"]) for run in todo)  # simulated s not yet chunked
    out: list[list[Run]] = []
    open_: dict[str | None, tuple[list[Run], float, float]] = {}
    for run in todo:
        tk = run.trajectory_key
        chunk, seconds, limit = open_.get(tk, ([], 0.0, 0.0))
        t = float(run.inputs["stop_time"])
        if chunk and (len(chunk) >= cap or seconds + t > limit):
            chunk = []
        if not chunk:
            seconds, limit = 0.0, min(CHUNK_SIMULATED_SECONDS, left / (GUIDED_SHARE * w))
            out.append(chunk)
        chunk.append(run)
        left -= t
        open_[tk] = (chunk, seconds + t, limit)
    return out


def _run_dask(
    todo: Sequence[Run], job: _Sweep, record: Callable[[dict[str, Any]], None], client: Any
) -> int:
    from dask.distributed import as_completed

    ssp_path, engine = job.ssp_path, job.engine
    n = len(client.scheduler_info(n_workers=-1)["workers"])
    data = ssp_path.read_bytes()
    blob = SspBlob(ssp_path.name, hashlib.sha256(data).hexdigest(), data)
    # a task, not client.scatter: the scheduler keeps the recipe, so when the only worker that
    # holds the bytes dies they are made again on another; scattered data would die with it
    # and take the sweep along ("ConnectionPool.scatter ... Stream is closed", issue 16)
    blob_f = client.submit(_ssp_task, blob, pure=False)
    traj_f: dict[str, Any] = {}
    groups = chunks(todo, n)
    # this sweep's task keys: a stopped sweep cancels its tasks as it leaves, and a rerun on
    # the same client must not submit keys the scheduler is still cancelling
    sweep = os.urandom(4).hex()
    deps = []
    for group in groups:
        tk = group[0].trajectory_key
        if tk is not None and tk not in traj_f:
            traj_f[tk] = client.submit(trajectory_task, group[0], key=f"{tk}-{sweep}", pure=False)
        deps.append(traj_f[tk] if tk is not None else None)
    # one call for all chunks (client.submit per task costs ~1 ms each on the client)
    fs = client.map(
        execute_runs,
        groups,
        [blob_f] * len(groups),
        deps,
        [engine] * len(groups),
        key=[f"runs-{g[0].key}-{len(g)}-{sweep}" for g in groups],
        pure=False,
    )
    futures = dict(zip(fs, groups, strict=True))
    watch = _WorkerWatch(client, job, len(todo))
    try:
        # results gathered on dask's event loop as each chunk finishes: ``f.result()`` here
        # would cost a round trip between this thread and the loop's per chunk (measured: the
        # client process's CPU per task 4.2 ms -> 2.6 ms, on the second core beside 2 workers);
        # polled, so that a cluster without workers is noticed (it would wait forever)
        ac = as_completed(fs, with_results=True, raise_errors=False)
        while True:
            batch = ac.next_batch(block=False)
            if not batch:
                if ac.is_empty():
                    break
                watch.idle()
                continue
            watch.busy()
            for f, result in batch:
                group = futures.pop(f)
                if f.status == "finished":
                    rows = result
                else:
                    rows = _failed_chunk(f, result, group, traj_f, engine, watch)
                f.release()  # its rows are here: the worker may forget them
                for row in rows:
                    watch.recorded += 1
                    record(row)
    finally:
        client.cancel([*futures, *traj_f.values(), blob_f])
    return n


#: how often a waiting sweep looks at its results (and, when idle, at the cluster's workers)
_POLL = 0.05
_WORKER_CHECK = 1.0


class _WorkerWatch:
    """The sweep's view of its cluster while it waits: how long it has had no worker."""

    def __init__(self, client: Any, job: _Sweep, runs: int) -> None:
        self.client, self.job, self.runs = client, job, runs
        self.recorded = 0
        self.checked = self.since = time.monotonic()
        self.workerless: float | None = None
        self.noted = False

    def busy(self) -> None:
        self.since = time.monotonic()

    def idle(self) -> None:
        time.sleep(_POLL)
        now = time.monotonic()
        if now - self.since < _WORKER_CHECK or now - self.checked < _WORKER_CHECK:
            return
        self.checked = now
        try:
            workers = len(self.client.scheduler_info(n_workers=-1)["workers"])
        except Exception as exc:  # the scheduler itself is gone: the futures say so next
            self.stop(f"the dask scheduler is unreachable ({type(exc).__name__})")
            return
        if workers:
            self.workerless = None
            return
        if self.workerless is None:
            self.workerless = now
        lost = now - self.workerless
        if lost >= WORKERLESS_NOTE and not self.noted and self.job.on_note is not None:
            self.noted = True
            self.job.on_note(
                f"the dask cluster has had no worker for {lost:.0f} s; the sweep waits up to "
                f"{self.job.worker_timeout:g} s for one"
            )
        if lost >= self.job.worker_timeout:
            self.stop(f"the dask cluster has had no worker for {lost:.0f} s")

    def stop(self, reason: str) -> None:
        """Stop the sweep for ``reason`` (an infrastructure's failure, not a run's)."""
        raise InfrastructureError(
            f"sweep {self.job.spec.name} stopped: {reason}; {self.recorded} of {self.runs} runs "
            f"are in {self.job.results}, the other {self.runs - self.recorded} were not run "
            "(rerun to resume)"
        )


def _failed_chunk(
    f: Any,
    result: Any,
    group: Sequence[Run],
    traj_f: Mapping[str, Any],
    engine: str,
    watch: _WorkerWatch,
) -> list[dict[str, Any]]:
    """The rows of a chunk whose task did not finish: its runs' failed rows when its generated
    input failed (that error is theirs); otherwise the machinery failed (scheduler or workers
    lost, a worker that cannot write its cache, a task cancelled), which no row records:
    the sweep stops (:meth:`_WorkerWatch.stop`)."""
    from concurrent.futures import CancelledError

    exc = result[1] if isinstance(result, tuple) else result
    tk = group[0].trajectory_key
    if isinstance(exc, CancelledError):
        lost = "scheduler-connection-lost" in str(exc)
        watch.stop("the connection to the dask scheduler was lost" if lost else "a task cancelled")
    if tk is None or traj_f[tk].status != "error":
        reason = one_line(str(exc) or repr(exc))
        watch.stop(f"{type(exc).__name__}: {reason}" if reason else type(exc).__name__)
    rows = []
    for run in group:
        row = run.row_inputs()
        row.update(
            engine=engine,
            status="failed",
            error_type=type(exc).__name__,
            error=one_line(str(exc) or repr(exc)),
            finished=time.time(),
        )
        rows.append(row)
    return rows


def one_line(text: str) -> str:
    """``text`` on one line (a reason in a table cell, or in the sweep's one-line error)."""
    return " ".join(text.split())


def check_local_machinery(engine: str, *, cluster: bool) -> None:
    """Before a sweep on this machine (in process, or a LocalCluster): the cache folder its
    workers write the .ssp to is writable and, for the native engine, the tick loop is
    built; an FMUError now (one line, exit status 2) instead of a failed row of every run."""
    import tempfile

    from flexobs.errors import FMUError
    from flexobs.toolchain import cache_dir, private_dir

    if cluster:
        folder = private_dir(cache_dir() / "sweep")
        try:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
                pass
        except OSError as exc:
            raise FMUError(f"cannot write the cache folder {folder}: {exc.strerror}") from None
    if engine == "native":
        from flexobs.cosim.native import build_native

        build_native()
