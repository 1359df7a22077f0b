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
the FMU, in the design, or a worker that cannot load the FMUs) is a row with its reason.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.batch.spec import Run, SweepSpec
from flexobs.batch.trajectory import trajectory_iref2
from flexobs.batch.worker import SspBlob, execute_run, execute_runs, trajectory_task
from flexobs.errors import InputError, SSPError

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
    job = _Sweep(
        spec, results, ssp, ssp_path, workers, scheduler, retry_failed, progress, on_row,
        client, engine, t0,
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
            n_workers = _run_dask(todo, job.ssp_path, record, job.client, job.engine)
        elif todo and job.scheduler is None and job.workers == 0:
            _run_inline(todo, str(job.ssp_path), record, job.engine)
        elif todo:
            with cluster_client(job.workers, job.scheduler) as c:
                n_workers = _run_dask(todo, job.ssp_path, record, c, job.engine)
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


#: dask settings of a sweep's LocalCluster (which serves no dashboard) for dask's diagnostics
#: and memory guard. By default every worker samples its running task's stack every 10 ms
#: (the statistical profiler) and every dask process wakes every 20 ms to time its event loop,
#: every 100 ms to read its workers' memory, every 500 ms to sample its CPU, memory and disk
#: counters: ~0.05 CPU s per second in each of the client (scheduler and nannies) and the
#: workers, measured idle, taken from the runs when the workers use every core. Off, or at
#: about a second: a blocked event loop is still reported (after 3 s), memory still guarded
#: (and the runs check their own need, ``flexobs.memory``).
QUIET_DASK: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "500ms",
    "distributed.admin.system-monitor.interval": "1s",
    "distributed.admin.system-monitor.disk": False,
}


def quiet_dask_environ() -> dict[str, str]:
    """:data:`QUIET_DASK` as environment variables (dask's ``DASK_...`` names) for the processes
    of a cluster started by dask's CLI (``dask scheduler``, ``dask worker``), whose settings a
    sweep cannot set: for workers that use every core of their machine."""
    return {
        "DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
        for key, value in QUIET_DASK.items()
    }


def local_cluster_config() -> dict[str, Any]:
    """The dask settings of a sweep's LocalCluster: :data:`QUIET_DASK`, and its workers
    started by ``forkserver`` on Linux where dask's default ``spawn`` is configured.

    A spawned worker is a new interpreter that imports dask, numpy and flexobs again (~1 CPU s
    each, measured; W workers at once on W cores, beside the client) and tears them down at
    the end (~0.25 s). A forkserver imports them once per process (dask preloads distributed
    and its packages there) and forks each worker from that single-threaded server: measured
    on 2 workers, 1.1 s for the first cluster of a process, then 0.24 s to start and 0.05 s to
    close, as fast as ``fork``, which would fork the sweep's own process while dask's event
    loop thread runs (unsafe with threads: Python 3.12 warns, 3.14 stopped defaulting to it).
    The server also preloads :data:`WORKER_MODULES` (scipy, fmpy, flexobs's designs and loop):
    measured, a worker's first run then takes 0.12-0.19 s instead of 0.19-0.32 s, in every
    sweep. Elsewhere (macOS, Windows) dask's default stays; a configured start method is kept."""
    import multiprocessing
    import sys

    import dask

    cfg = dict(QUIET_DASK)
    method = dask.config.get("distributed.worker.multiprocessing-method", "spawn")
    if (
        method == "spawn"
        and sys.platform.startswith("linux")
        and "forkserver" in multiprocessing.get_all_start_methods()
    ):
        cfg["distributed.worker.multiprocessing-method"] = "forkserver"
    return cfg


#: what a worker imports for its runs (designs, loading the .ssp, the native loop): preloaded
#: in dask's forkserver with dask's own list, so that each worker forked from it starts with
#: them instead of importing them again in every cluster (:func:`local_cluster_config`)
WORKER_MODULES = (
    "scipy.linalg",
    "fmpy",
    "flexobs.batch.worker",
    "flexobs.ssp.simulation",
    "flexobs.design",
    "flexobs.design.lpv",
    "flexobs.design.fmu_parameters",
    "flexobs.cosim.native",
)


def _preload_worker_modules() -> None:
    """Add :data:`WORKER_MODULES` to the forkserver's preload list (kept if the server already
    runs: then it has them, or they are imported at a worker's first run as before)."""
    import multiprocessing.forkserver

    from distributed.utils import get_mp_context

    ctx = get_mp_context()  # sets dask's own preload list, once per process
    if ctx.get_start_method() != "forkserver":
        return
    server = multiprocessing.forkserver._forkserver
    have = list(getattr(server, "_preload_modules", None) or ["distributed"])
    ctx.set_forkserver_preload(have + [m for m in WORKER_MODULES if m not in have])


@contextmanager
def cluster_client(workers: int = 2, scheduler: str | None = None) -> Iterator[Any]:
    """A dask ``Client``: on a new LocalCluster of ``workers`` processes (1 thread each), closed
    on exit, or connected to the existing ``scheduler``. Share one between sweeps with
    ``run_sweep(..., client=c)`` (the workers start, and import, once)."""
    import logging

    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InputError("sweeps need dask.distributed: pip install 'dask[distributed]'") from None

    cluster = None
    if scheduler is None:
        import dask

        try:
            with dask.config.set(local_cluster_config()):
                _preload_worker_modules()
                cluster = LocalCluster(
                    n_workers=max(1, workers),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,  # shutdown heartbeats log errors
                )
                client = Client(cluster)
        except RuntimeError as exc:
            if cluster is not None:
                cluster.close()
            raise InputError(
                f"could not start {workers} local worker processes ({exc}); dask starts them "
                "with 'spawn' (by a 'forkserver' on Linux), which re-imports the main script: "
                "call run_sweep under `if __name__ == '__main__':` (or use workers=0)"
            ) from None
    else:
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, ValueError, TypeError) as exc:
            raise InputError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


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
    todo: Sequence[Run],
    ssp_path: Path,
    record: Callable[[dict[str, Any]], None],
    client: Any,
    engine: str,
) -> int:
    from dask.distributed import as_completed

    n = len(client.scheduler_info(n_workers=-1)["workers"])
    data = ssp_path.read_bytes()
    blob = SspBlob(ssp_path.name, hashlib.sha256(data).hexdigest(), data)
    # a task, not client.scatter: the scheduler keeps the recipe, so when the only worker that
    # holds the bytes dies they are made again on another; scattered data would die with it
    # and take the sweep along ("ConnectionPool.scatter ... Stream is closed", issue 16)
    blob_f = client.submit(_ssp_task, blob, pure=False)
    traj_f: dict[str, Any] = {}
    groups = chunks(todo, n)
    deps = []
    for group in groups:
        tk = group[0].trajectory_key
        if tk is not None and tk not in traj_f:
            traj_f[tk] = client.submit(trajectory_task, group[0], key=tk, pure=False)
        deps.append(traj_f[tk] if tk is not None else None)
    # one call for all chunks (client.submit per task costs ~1 ms each on the client)
    fs = client.map(
        execute_runs,
        groups,
        [blob_f] * len(groups),
        deps,
        [engine] * len(groups),
        key=[f"runs-{g[0].key}-{len(g)}" for g in groups],
        pure=False,
    )
    futures = dict(zip(fs, groups, strict=True))
    try:
        # results gathered on dask's event loop as each chunk finishes: ``f.result()`` here
        # would cost a round trip between this thread and the loop's per chunk (measured: the
        # client process's CPU per task 4.2 ms -> 2.6 ms, on the second core beside 2 workers)
        for f, result in as_completed(fs, with_results=True, raise_errors=False):
            group = futures.pop(f)
            if f.status == "finished":
                rows = result
            else:  # the chunk's workers died, or its trajectory failed: (type, exc, tb)
                exc = result[1] if isinstance(result, tuple) else result
                rows = []
                for run in group:
                    row = run.row_inputs()
                    row.update(
                        engine=engine,
                        status="failed",
                        error_type=type(exc).__name__,
                        error=str(exc) or repr(exc),
                        finished=time.time(),
                    )
                    rows.append(row)
            f.release()  # its rows are here: the worker may forget them
            for row in rows:
                record(row)
    finally:
        client.cancel([*futures, *traj_f.values(), blob_f])
    return n
