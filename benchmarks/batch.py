"""Batch runs: sweep throughput against the native tick loop's limit, scaling over workers,
and the end-to-end cost of one `flexobs simulate --engine native` (issue 16).

Prints, in one run (the machine's speed drifts up to ~2x within minutes, so every figure is
a median over interleaved repeats, and each ratio compares figures of the same minutes):

1. the native loop's time for one 2-s run of the sweep's mix (in this process, medians) and
   the limit it sets: workers / loop time per run;
2. sweeps of N 2-s runs on a LocalCluster of 1 and of 2 workers (the cluster's start
   included: `run_sweep(workers=W)` starts it), 1- and 2-worker repeats interleaved: runs/s,
   the ratio to the limit (goal >= 50 %) and the efficiency rate(2) / (2 rate(1)) (goal
   >= 90 %);
3. the same with 4-s runs on workers started by dask's CLI (`dask scheduler`, `dask worker
   ... --nthreads 1`; one cluster of 1 worker and one of 2, already running, the other one
   stopped (SIGSTOP) while one is measured, as a user would have only one; with docs/sweeps.md's
   DASK_ environment, `--dask-defaults` without);

beside 2 and 3, the machine's own scaling of the same runs without dask, interleaved with the
sweeps: the runs in one plain process (`simulate_ssp` in a loop: no rows, statistics or
table), then the same runs in each of two processes at once (their rates summed: what a
perfect dynamic balancing of two workers would reach). On a VM the second vCPU slows the
first (shared caches, the host's other tenants): these say how much in those minutes, and
what share of two plain processes' throughput the two workers reach;

with each sweep figure the CPU ms per run (medians) of the sweep's loop in this process, of
its dask threads (a LocalCluster's scheduler and nannies run there), of the CLI scheduler and
of the workers: per-process CPU seconds, which the machine's other load changes far less
than it changes wall time;
4. `flexobs simulate SSP --variant 6L+do --stop-time 10 --engine native` from process start
   against its loop time plus `python3 -c "import numpy, fmpy"` (goal: <= loop + 0.3 s over
   that baseline).

    python benchmarks/batch.py [--runs N] [--cli-runs N] [--reps R] [--dask-defaults]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from machine import cpu_model

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no BLAS threads spinning on the other core

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ["4L", "5L", "6L", "5K", "6K", "7K"]
COMPENSATIONS = ["none", "coulomb", "do", "coulomb+do"]


def spec(ssp: Path, n: int, stop: float):
    """n runs of ``stop`` s: the feasible Table 7 variants (18 of the 24), seeds 0, 1, ..."""
    from flexobs.batch.spec import parse_spec

    cases = [
        {"variant": v, "compensation": c}
        for v in VARIANTS
        for c in COMPENSATIONS
        if not (v in ("5L", "5K", "7K") and "do" in c)  # the infeasible DO designs
    ]
    seeds = list(range(-(-n // len(cases))))
    s = parse_spec(
        {
            "experiment": {"name": "bench", "ssp": str(ssp)},
            "defaults": {"stop_time": stop, "excitation": "multisine"},
            "grid": {"seed": seeds},
            "cases": cases,
        }
    )
    s.runs = s.runs[:n]
    return s


def loop_seconds(ssp: Path, sweep, sample: int = 36) -> float:
    """Median native loop time [s] of one run of the sweep's mix, in this process."""
    from flexobs.ssp.simulation import LoadedSystem, simulate_ssp

    system = LoadedSystem(ssp)
    try:
        times = []
        runs = sweep.runs[:: max(1, len(sweep.runs) // sample)]
        for r in runs:
            times.append(simulate_ssp(system, engine="native", **r.simulate_kwargs()).wall_seconds)
        return statistics.median(times)
    finally:
        system.close()


def cpu_seconds(procs) -> dict[int, float]:
    """CPU seconds (user + system) of each of ``procs`` and of their descendants, by pid."""
    import psutil

    out: dict[int, float] = {}
    for p in procs:
        try:
            for q in [p, *p.children(recursive=True)]:
                t = q.cpu_times()
                out[q.pid] = t.user + t.system
        except psutil.Error:  # exited meanwhile
            pass
    return out


def main_thread_seconds() -> float:
    import threading

    import psutil

    tid = threading.main_thread().native_id
    return next(t.user_time + t.system_time for t in psutil.Process().threads() if t.id == tid)


def sweep_rate(sweep, folder: Path, cli: list | None = None, **where):
    """Executed runs per second of the sweep's wall time (run_sweep's own clock), and the CPU
    seconds per run of each process role: this process's main thread (the sweep's loop: rows,
    table writes, progress) and its other threads (dask's event loop: the client's messages,
    and a LocalCluster's scheduler and nannies), or with the CLI cluster ``cli`` (scheduler
    first) the scheduler's process; the workers' processes (nannies included). The machine's
    other load is in none of these, so they depend far less on it than the rate does."""
    import psutil

    from flexobs.batch.runner import run_sweep

    me = psutil.Process()
    cluster = [psutil.Process(p.pid) for p in cli or []]
    out = Path(tempfile.mkdtemp(dir=folder)) / "r.parquet"
    end: dict[int, float] = {}  # sampled at the last row: a LocalCluster's workers exit with it
    count = [0]

    def last_row(row) -> None:
        count[0] += 1
        if count[0] == len(sweep.runs):
            end.update(cpu_seconds(me.children(recursive=True) if cli is None else cluster))

    start = cpu_seconds(cluster)
    own, main = sum(me.cpu_times()[:2]), main_thread_seconds()
    o = run_sweep(sweep, out, engine="native", progress=False, on_row=last_row, **where)
    own, main = sum(me.cpu_times()[:2]) - own, main_thread_seconds() - main
    bad = [r for r in o.rows if r["status"] != "ok"]
    if bad:
        raise SystemExit(f"benchmark sweep failed: {bad[0]['error']}")
    used = {pid: t - start.get(pid, 0.0) for pid, t in end.items()}
    scheduler = set(cpu_seconds(cluster[:1])) if cli else set()
    n = o.executed
    cpu = {
        "client loop": main / n,
        "client dask" if cli else "client dask, scheduler, nannies": (own - main) / n,
        "workers": sum(t for pid, t in used.items() if pid not in scheduler) / n,
    }
    if cli:
        cpu["scheduler"] = sum(used.get(pid, 0.0) for pid in scheduler) / n
    return n / o.wall_seconds, cpu


def cpu_line(cpus: list[dict[str, float]], loop: float) -> str:
    """Median CPU ms per run by role, and the workers' share beyond the loop's time."""
    med = {k: statistics.median(c[k] for c in cpus) for k in cpus[0]}
    parts = ", ".join(f"{k} {1e3 * v:.2f}" for k, v in med.items())
    return f"CPU ms per run: {parts}  (loop {1e3 * loop:.1f})"


def start_cli_cluster(
    folder: Path, n_workers: int, quiet_cli: bool
) -> tuple[str, list[subprocess.Popen]]:
    """A `dask scheduler` and `dask worker --nthreads 1` processes, each worker in its own
    folder; with ``quiet_cli`` the environment of docs/sweeps.md's commands (dask's dashboard-only
    polling off: ``flexobs.batch.runner.quiet_dask_environ``)."""
    dask = Path(sys.executable).with_name("dask")
    folder.mkdir(parents=True)
    info = folder / "scheduler.json"
    log = open(folder / "log", "wb")  # noqa: SIM115
    common = {"stdout": log, "stderr": subprocess.STDOUT, "start_new_session": True}
    quiet = dict(os.environ)
    if quiet_cli:
        from flexobs.batch.runner import quiet_dask_environ

        quiet.update(quiet_dask_environ())
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)], cwd=folder, env=quiet, **common,
        )
    ]  # fmt: skip
    while not info.is_file():
        time.sleep(0.1)
    address = json.loads(info.read_text())["address"]
    for i in range(n_workers):
        wdir = folder / f"w{i}"
        wdir.mkdir()
        env = {**quiet, "FLEXOBS_CACHE_DIR": str(wdir / "cache")}
        procs.append(
            subprocess.Popen(
                [dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                cwd=wdir, env=env, **common,
            )
        )  # fmt: skip
    from dask.distributed import Client

    with Client(address, timeout=60) as c:
        c.wait_for_workers(n_workers, timeout=120)
    return address, procs


def plain_worker(n: int, stop: float) -> int:
    """``--plain-worker N STOP``: load the .ssp, warm up, say "ready", then on a line of stdin
    run the sweep's first N runs of STOP s in this process and print the seconds taken."""
    from flexobs.ssp.simulation import LoadedSystem, simulate_ssp

    runs = spec(ROOT / "build" / "flexobs-fmi3.ssp", n, stop).runs
    system = LoadedSystem(ROOT / "build" / "flexobs-fmi3.ssp")
    for r in runs[:4]:
        simulate_ssp(system, engine="native", **r.simulate_kwargs())
    print("ready", flush=True)
    sys.stdin.readline()
    t0 = time.perf_counter()
    for r in runs:
        simulate_ssp(system, engine="native", **r.simulate_kwargs())
    print(time.perf_counter() - t0, flush=True)
    system.close()
    return 0


def plain_rate(n: int, stop: float, processes: int) -> float:
    """Runs per second of ``processes`` plain processes (no dask), each running the same n runs
    at once after all are loaded and warm: the sum of their own rates."""
    argv = [sys.executable, __file__, "--plain-worker", str(n), str(stop)]
    ps = [subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
          for _ in range(processes)]  # fmt: skip
    try:
        for p in ps:
            if p.stdout.readline().strip() != "ready":
                raise SystemExit("a plain benchmark process failed to start")
        for p in ps:
            p.stdin.write("\n")
            p.stdin.flush()
        return sum(n / float(p.stdout.readline()) for p in ps)
    finally:
        for p in ps:
            p.wait()


@contextmanager
def stopped(procs: list[subprocess.Popen]):
    """A CLI cluster's processes (their whole process groups) stopped meanwhile."""
    for p in procs:
        os.killpg(p.pid, signal.SIGSTOP)
    try:
        yield
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGCONT)


def print_machine(plain: dict[int, list[float]], rates: tuple[float, float]) -> None:
    """The plain processes' rates and scaling (medians), and the sweeps' share of their rates."""
    m1, m2 = statistics.median(plain[1]), statistics.median(plain[2])
    for w, m, r in ((1, m1, rates[0]), (2, m2, rates[1])):
        print(f"  machine, {w} plain process{'es' if w > 1 else '  '} {m:7.1f} runs/s   "
              f"[{', '.join(f'{x:.1f}' for x in plain[w])}]   the sweep's {w} "
              f"worker{'s' if w > 1 else ' '} reach {100 * r / m:5.1f} % of it")  # fmt: skip
    print(f"  machine's own scaling {100 * m2 / (2 * m1):5.1f} %  (2 plain / 2 x 1 plain, no dask)")


def e2e(ssp: Path, reps: int) -> tuple[float, float, float]:
    """Medians: `flexobs simulate` wall time, its loop time, the import baseline [s]."""
    exe = shutil.which("flexobs")
    argv = [exe, "simulate", str(ssp), "--variant", "6L+do", "--stop-time", "10",
            "--engine", "native"]  # fmt: skip
    base = [sys.executable, "-c", "import numpy, fmpy"]
    # Python's default: bytecode cached in __pycache__ (pip compiles a wheel's at install). With
    # PYTHONDONTWRITEBYTECODE set, an editable install recompiles flexobs's ~35 modules in every
    # process (~0.1 s here), which no user's installed flexobs pays; numpy's and fmpy's .pyc
    # came with their install either way.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    subprocess.run(argv, capture_output=True, check=True, env=env)  # warm: loop built, .pyc
    walls, loops, bases = [], [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        subprocess.run(base, check=True, env=env)
        bases.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out = subprocess.run(argv, capture_output=True, check=True, text=True, env=env).stdout
        walls.append(time.perf_counter() - t0)
        us = float(re.search(r"([\d.]+) us per tick", out).group(1))
        loops.append(us * 1e-6 * 25000)
    return statistics.median(walls), statistics.median(loops), statistics.median(bases)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=600, help="2-s runs per sweep (>= 100)")
    ap.add_argument("--cli-runs", type=int, default=300, help="4-s runs per CLI sweep")
    ap.add_argument("--reps", type=int, default=3, help="interleaved repeats per figure")
    ap.add_argument(
        "--dask-defaults",
        action="store_true",
        help="start the CLI cluster with dask's default settings, not docs/sweeps.md's environment",
    )
    ap.add_argument("--plain-worker", nargs=2, metavar=("N", "STOP"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.plain_worker:
        return plain_worker(int(args.plain_worker[0]), float(args.plain_worker[1]))
    from flexobs.ssp.product import build_all

    build = ROOT / "build"
    build_all(build, pythonfmu=False)
    ssp = build / "flexobs-fmi3.ssp"
    print(f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f} at start")  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="flexobs-bench-"))
    procs: list[subprocess.Popen] = []
    try:
        two = spec(ssp, args.runs, 2.0)
        # once per process: the first local cluster starts dask's forkserver on Linux (~1 s,
        # the imports every later cluster's workers are forked with); a user's batch script
        # pays it once too, not per sweep
        sweep_rate(spec(ssp, 4, 0.4), tmp, workers=2)
        rates: dict[int, list[float]] = {1: [], 2: []}
        cpus: dict[int, list[dict[str, float]]] = {1: [], 2: []}
        plain: dict[int, list[float]] = {1: [], 2: []}
        loops = []
        for _ in range(args.reps):
            loops.append(loop_seconds(ssp, two))
            for w in (1, 2):
                rate, cpu = sweep_rate(two, tmp, workers=w)
                rates[w].append(rate)
                cpus[w].append(cpu)
            for w in (1, 2):
                plain[w].append(plain_rate(len(two.runs), 2.0, w))
        loop = statistics.median(loops)
        print(f"\n2-s runs ({len(two.runs)} per sweep; LocalCluster started by each sweep, "
              "its start included, after one warm-up sweep that starts the forkserver; "
              f"medians of {args.reps} interleaved repeats)")  # fmt: skip
        print(f"  native loop per run          {1e3 * loop:7.1f} ms   "
              f"(limit {1 / loop:6.1f} runs/s per worker)")  # fmt: skip
        r1, r2 = statistics.median(rates[1]), statistics.median(rates[2])
        for w, r in ((1, r1), (2, r2)):
            print(f"  {w} worker{'s' if w > 1 else ' '}  {r:7.1f} runs/s   "
                  f"{100 * r * loop / w:5.1f} % of the limit (goal >= 50 %)   "
                  f"[{', '.join(f'{x:.1f}' for x in rates[w])}]")  # fmt: skip
            print(f"              {cpu_line(cpus[w], loop)}")
        print(f"  efficiency {100 * r2 / (2 * r1):5.1f} %  (2-worker / 2 x 1-worker; goal >= 90 %)")
        print_machine(plain, (r1, r2))

        four = spec(ssp, args.cli_runs, 4.0)
        a1, p1 = start_cli_cluster(tmp / "cli1", 1, not args.dask_defaults)
        procs += p1
        a2, p2 = start_cli_cluster(tmp / "cli2", 2, not args.dask_defaults)
        procs += p2
        for address in (a1, a2):  # first contact: the workers load the .ssp, compile the loop
            sweep_rate(spec(ssp, 4, 0.4), tmp, scheduler=address)
        cli: dict[int, list[float]] = {1: [], 2: []}
        cli_cpus: dict[int, list[dict[str, float]]] = {1: [], 2: []}
        plain4: dict[int, list[float]] = {1: [], 2: []}
        loops4 = []
        for _ in range(args.reps):
            with stopped(p1 + p2):
                loops4.append(loop_seconds(ssp, four))
                for w in (1, 2):
                    plain4[w].append(plain_rate(len(four.runs), 4.0, w))
            for w, address, ps, other in ((1, a1, p1, p2), (2, a2, p2, p1)):
                with stopped(other):
                    rate, cpu = sweep_rate(four, tmp, cli=ps, scheduler=address)
                cli[w].append(rate)
                cli_cpus[w].append(cpu)
        loop4 = statistics.median(loops4)
        c1, c2 = statistics.median(cli[1]), statistics.median(cli[2])
        env = "dask's defaults" if args.dask_defaults else "docs/sweeps.md's DASK_ environment"
        print(f"\n4-s runs ({len(four.runs)} per sweep; workers started by `dask worker "
              f"--nthreads 1`, already running, {env}; medians of {args.reps} "
              "interleaved)")  # fmt: skip
        print(f"  native loop per run          {1e3 * loop4:7.1f} ms")
        for w, r in ((1, c1), (2, c2)):
            print(f"  {w} worker{'s' if w > 1 else ' '}  {r:7.1f} runs/s   "
                  f"{100 * r * loop4 / w:5.1f} % of the limit   "
                  f"[{', '.join(f'{x:.1f}' for x in cli[w])}]")  # fmt: skip
            print(f"              {cpu_line(cli_cpus[w], loop4)}")
        print(f"  efficiency {100 * c2 / (2 * c1):5.1f} %  (goal >= 90 %)")
        print_machine(plain4, (c1, c2))

        wall, loop10, base = e2e(ssp, 2 * args.reps + 1)
        over = wall - loop10 - base
        print(f"\nflexobs simulate --stop-time 10 --engine native, from process start "
              f"(medians of {2 * args.reps + 1})")  # fmt: skip
        print(f"  end to end {wall:.3f} s = loop {loop10:.3f} s + import baseline "
              f"{base:.3f} s + {over:.3f} s (goal <= 0.3 s)")  # fmt: skip
        print(f"\nload average {os.getloadavg()[0]:.1f} at the end")
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
