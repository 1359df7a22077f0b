"""The dask side of a sweep: the cluster a sweep runs on and its settings.

A ``LocalCluster`` of single-threaded worker processes (started by a forkserver on Linux, with
flexobs's worker modules preloaded, and ignoring the terminal's Ctrl-C, which the sweep's own
process handles), or a ``Client`` of an existing scheduler (``flexobs.batch.runner``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from flexobs.errors import InputError

__all__ = [
    "QUIET_DASK",
    "WORKER_MODULES",
    "cluster_client",
    "local_cluster_config",
    "quiet_dask_environ",
]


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


def _forkserver_ignoring_sigint() -> None:
    """Start dask's forkserver with SIGINT ignored, so that the workers forked from it inherit
    that: a terminal's Ctrl-C reaches the whole process group, and each worker's event loop
    printed a KeyboardInterrupt traceback (~70 lines, issue 26 item 4) while the sweep's own
    process, which closes the cluster, prints its one line. (Python keeps an inherited ignored
    SIGINT; asyncio then installs no handler.) Only where the server is not yet running and
    from the main thread, which alone may set signal handlers."""
    import multiprocessing.forkserver
    import signal
    import threading

    from distributed.utils import get_mp_context

    if (
        get_mp_context().get_start_method() != "forkserver"
        or threading.current_thread() is not threading.main_thread()
    ):
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, old)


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
                _forkserver_ignoring_sigint()
                cluster = LocalCluster(
                    n_workers=max(1, workers),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    # no dashboard, but the scheduler's HTTP server (health, metrics) would
                    # take port 8787 and warn when it is busy (issue 26): any free port
                    scheduler_kwargs={"dashboard_address": ":0"},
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
    # a lost scheduler is the sweep's one line (InfrastructureError), not also dask's log
    quiet = logging.getLogger("distributed.client")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        yield client
    finally:
        try:
            client.close()
            if cluster is not None:
                cluster.close()
        finally:
            quiet.setLevel(level)
