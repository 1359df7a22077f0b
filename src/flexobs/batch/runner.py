"""Batch runs of the flexobs SSP: sweeps and Monte-Carlo over processes.

Each run of a sweep spec (``flexobs.batch.spec``) is one SSP co-simulation through our master
(``flexobs.ssp.simulation.simulate_ssp``) in a worker process of a dask.distributed cluster: a
``LocalCluster`` of N single-threaded worker processes by default, or an existing scheduler's
address to go beyond one machine. The results go to a tidy table (Parquet, one row per run)
keyed by a stable run key, so a rerun skips what is done and a failed run (an infeasible
design, a refused parameter) is a row with its reason.

Only the native C flavours can be swept: the pythonfmu FMUs cannot be instantiated twice in
one process.
"""

from __future__ import annotations

import hashlib
import os
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.batch.spec import Run, SweepSpec
from flexobs.batch.trajectory import trajectory_iref2
from flexobs.constants import FIT_START, TS
from flexobs.errors import FlexobsError, InputError, SSPError

__all__ = [
    "SweepOutcome",
    "ResultsTable",
    "run_sweep",
    "execute_run",
    "resolve_ssp",
    "cluster_client",
]


# ---------------------------------------------------------------------------- worker side


@dataclass(frozen=True)
class _SspBlob:
    """The .ssp's bytes, shipped once to every worker (no shared file system needed)."""

    name: str
    sha256: str
    data: bytes


#: .ssp copies a worker keeps (the newest); older ones are removed when a new one is written
_SSP_CACHE_ENTRIES = 8


def _materialise(blob: _SspBlob | str) -> str:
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
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(blob.data)
        os.replace(tmp, path)
        kept = sorted(folder.glob("*.ssp"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in kept[_SSP_CACHE_ENTRIES:]:
            old.unlink(missing_ok=True)
    return str(path)


def execute_run(
    run: Run, ssp: _SspBlob | str, iref2: np.ndarray | None = None, engine: str = "python"
) -> dict[str, Any]:
    """Run one co-simulation and return its table row; never raises for a failed run.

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
        r = simulate_ssp(_materialise(ssp), engine=engine, **run.simulate_kwargs(iref2))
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


def _trajectory_task(run: Run) -> np.ndarray:
    return trajectory_iref2(run)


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
    engine: str = "python",
) -> SweepOutcome:
    """Run the spec's runs not yet in the results table ``out`` (default ``<name>.parquet``).

    ``workers`` processes of a LocalCluster (1 thread each), or the cluster at ``scheduler``;
    ``workers = 0`` runs in this process (no dask: debugging, profiling). ``ssp`` overrides
    the spec's .ssp; ``client``: an existing dask Client (see ``cluster_client``) instead of a
    new cluster. Runs already in the table are skipped (failed ones too, unless
    ``retry_failed``). The table is rewritten as results arrive, so an interrupted sweep keeps
    what it finished. ``engine``: the master's tick loop in every run, ``"python"`` or
    ``"native"`` (the compiled loop; equal results, see :func:`execute_run`).
    """
    from flexobs.cosim.engines import ENGINES
    from flexobs.outputs import check_output, exclusive_lock

    t0 = time.perf_counter()
    ssp_path = resolve_ssp(str(ssp) if ssp is not None else spec.ssp, build_dir)
    results = check_output(
        Path(out) if out is not None else Path(f"{spec.name}.parquet"), "results table"
    )
    if workers < 0:
        raise InputError(f"workers={workers} must be >= 0")
    if engine not in ENGINES:
        raise InputError(f"engine={engine!r} must be one of {', '.join(ENGINES)}")
    # one writer per table: a second sweep into it would replace this one's rows with its own
    with exclusive_lock(results, "the results table"):
        return _sweep_locked(
            spec,
            results,
            ssp,
            ssp_path,
            workers,
            scheduler,
            retry_failed,
            progress,
            on_row,
            client,
            engine,
            t0,
        )


def _sweep_locked(
    spec: SweepSpec,
    results: Path,
    ssp: str | os.PathLike[str] | None,
    ssp_path: Path,
    workers: int,
    scheduler: str | None,
    retry_failed: bool,
    progress: bool | None,
    on_row: Callable[[dict[str, Any]], None] | None,
    client: Any,
    engine: str,
    t0: float,
) -> SweepOutcome:
    from flexobs.cosim.progress import Progress

    table = ResultsTable(results)
    # an overriding .ssp is part of the runs' identity (their keys)
    runs = spec.runs if ssp is None else [replace(r, ssp=str(ssp)) for r in spec.runs]
    todo = [
        r
        for r in runs
        if r.key not in table or (retry_failed and table.rows[r.key]["status"] != "ok")
    ]
    skipped = len(runs) - len(todo)
    bar = Progress(len(todo), progress, delay=0.5, label=f"sweep {spec.name}")
    done = 0
    last_flush = time.perf_counter()

    def record(row: dict[str, Any]) -> None:
        nonlocal done, last_flush
        row["experiment"] = spec.name
        table.add(row)
        done += 1
        bar.update(done)
        if on_row is not None:
            on_row(row)
        if time.perf_counter() - last_flush > 1.0:
            table.flush()
            last_flush = time.perf_counter()

    n_workers = workers
    try:
        if todo and client is not None:
            n_workers = _run_dask(todo, ssp_path, record, client, engine)
        elif todo and scheduler is None and workers == 0:
            _run_inline(todo, str(ssp_path), record, engine)
        elif todo:
            with cluster_client(workers, scheduler) as c:
                n_workers = _run_dask(todo, ssp_path, record, c, engine)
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
        time.perf_counter() - t0,
        n_workers,
        scheduler,
        results,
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
        try:
            cluster = LocalCluster(
                n_workers=max(1, workers),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.CRITICAL,  # shutdown heartbeats log errors
            )
        except RuntimeError as exc:
            raise InputError(
                f"could not start {workers} local worker processes ({exc}); dask starts them "
                "with 'spawn', which re-imports the main script: call run_sweep under "
                "`if __name__ == '__main__':` (or use workers=0)"
            ) from None
        client = Client(cluster)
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
    blob = _SspBlob(ssp_path.name, hashlib.sha256(data).hexdigest(), data)
    blob_f = client.scatter(blob, broadcast=True)
    traj_f: dict[str, Any] = {}
    futures = {}
    for run in todo:
        tk = run.trajectory_key
        dep = None
        if tk is not None:
            if tk not in traj_f:
                traj_f[tk] = client.submit(_trajectory_task, run, key=tk, pure=False)
            dep = traj_f[tk]
        f = client.submit(execute_run, run, blob_f, dep, engine, key=f"run-{run.key}", pure=False)
        futures[f] = run
    try:
        for f in as_completed(list(futures)):
            run = futures[f]
            try:
                row = f.result()
            except Exception as exc:  # the worker died, or the trajectory failed
                row = run.row_inputs()
                row.update(
                    engine=engine,
                    status="failed",
                    error_type=type(exc).__name__,
                    error=str(exc) or repr(exc),
                    finished=time.time(),
                )
            record(row)
    finally:
        client.cancel(list(futures) + list(traj_f.values()))
    return n
