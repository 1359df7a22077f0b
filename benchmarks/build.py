"""The first minute (issue 28): `flexobs demo` and `flexobs build` from an empty cache.

Each run is a whole process with its own fresh folders: FLEXOBS_CACHE_DIR (so no compiled
binary is reused), the build and the output folder. Prints

* `flexobs demo`: wall time per run, and the part its build took (the "(x s)" it prints);
  goal <= 15 s on a 2-core machine, co-simulation and table included;
* `flexobs build` with `--jobs 1` (one compilation after the other) and with its default pool
  (one per CPU), alternated in the same run so that both see the same machine; wall and CPU
  time of each and the ratio pool/serial (goal <= 0.60 on 2 cores);

and, with `--compiles`, the compilations alone (every Co-Simulation and Model Exchange plan
of `flexobs build` through `execute_plans`, the binary cache off), serial and in the pool, in a
process of their own each; with the load average before and after, since a shared machine's
load moves the figures.
zig keeps its own cache of each target's C runtime (~/.cache/zig); `--cold-zig` points it at a
fresh folder too (a machine that never cross-compiled).

    python benchmarks/build.py [--reps N] [--demo-reps M] [--host-only] [--cold-zig] [--compiles]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from machine import cpu_model, flexobs_command, load_average


def run(argv: list[str], cold_zig: bool) -> tuple[float, float, str]:
    """(wall [s], CPU of the process and its children [s], stdout) of ``argv`` run in a fresh
    folder with a fresh FLEXOBS_CACHE_DIR."""
    with tempfile.TemporaryDirectory(prefix="flexobs-bench-") as tmp:
        env = {**os.environ, "FLEXOBS_CACHE_DIR": f"{tmp}/cache"}
        env.pop("FLEXOBS_BUILD_CACHE", None)
        if cold_zig:
            env["ZIG_GLOBAL_CACHE_DIR"] = env["ZIG_LOCAL_CACHE_DIR"] = f"{tmp}/zig"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(argv, cwd=tmp, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(argv)} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout


def compile_only(jobs: int | None, cross: bool) -> int:
    """(In its own process.) Every compilation of `flexobs build`, nothing else; prints the
    wall time [s]."""
    os.environ["FLEXOBS_BUILD_CACHE"] = "0"
    from flexobs.fmu.build import cs_plans, execute_plans
    from flexobs.fmu.model_exchange import me_plans

    me = [p._replace(key=p.folder) for p in me_plans()]  # as build_all does
    with tempfile.TemporaryDirectory(prefix="flexobs-bench-") as tmp:
        t0 = time.perf_counter()
        execute_plans(tmp, [*cs_plans(), *me], cross=cross, jobs=jobs)
        print(f"{time.perf_counter() - t0:.2f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2, help="runs of each build (2)")
    ap.add_argument("--demo-reps", type=int, default=3, help="runs of the demo (3)")
    ap.add_argument("--host-only", action="store_true", help="flexobs build --host-only")
    ap.add_argument("--cold-zig", action="store_true", help="zig's own cache empty as well")
    ap.add_argument("--compiles", action="store_true", help="also the compilations alone")
    ap.add_argument("--compile-run", type=int, help=argparse.SUPPRESS)  # 0: the pool
    args = ap.parse_args()
    if args.compile_run is not None:
        return compile_only(args.compile_run or None, not args.host_only)
    exe = flexobs_command()
    print(f"{cpu_model()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, {exe}")
    print(f"load average before: {load_average()}")

    demo = [exe, "demo", "--build-dir", "build", "--out-dir", "out"]
    walls, builds = [], []
    for i in range(args.demo_reps):
        wall, cpu_s, out = run(demo, args.cold_zig)
        part = re.search(r"and its FMUs \(([\d.]+) s\)", out)
        walls.append(wall)
        builds.append(float(part.group(1)) if part else float("nan"))
        print(f"demo run {i + 1}: {wall:6.1f} s wall ({cpu_s:5.1f} s CPU), build {builds[-1]} s")
    if walls:  # --demo-reps 0: the builds only
        print(
            f"flexobs demo, empty cache: median {statistics.median(walls):.1f} s "
            f"(its build {statistics.median(builds):.1f} s); goal <= 15 s"
        )

    build = [exe, "build", "--out", "b"] + (["--host-only"] if args.host_only else [])
    serial, pool = [], []
    for i in range(args.reps):  # alternated: both see the same minutes of the machine
        serial.append(run([*build, "--jobs", "1"], args.cold_zig)[:2])
        pool.append(run(build, args.cold_zig)[:2])
        print(
            f"build run {i + 1}: serial {serial[-1][0]:6.1f} s wall ({serial[-1][1]:5.1f} s CPU)"
            f"   pool {pool[-1][0]:6.1f} s wall ({pool[-1][1]:5.1f} s CPU)"
        )
    s = statistics.median(w for w, _ in serial)
    p = statistics.median(w for w, _ in pool)
    print(
        f"flexobs build{' --host-only' if args.host_only else ''}, empty cache: "
        f"serial {s:.1f} s, pool of {os.cpu_count()} {p:.1f} s: pool/serial = {p / s:.2f} "
        "(goal <= 0.60)"
    )
    if args.compiles:
        me = [sys.executable, os.path.abspath(__file__)]
        me += ["--host-only"] if args.host_only else []
        one, pool = [], []
        for i in range(args.reps):
            one.append(float(run([*me, "--compile-run", "1"], args.cold_zig)[2]))
            pool.append(float(run([*me, "--compile-run", "0"], args.cold_zig)[2]))
            print(f"compiles only, run {i + 1}: serial {one[-1]:6.1f} s  pool {pool[-1]:6.1f} s")
        s1, p1 = statistics.median(one), statistics.median(pool)
        print(f"compilations alone: serial {s1:.1f} s, pool {p1:.1f} s: pool/serial {p1 / s1:.2f}")
    print(f"load average after: {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
