"""Co-simulation throughput: one scenario through every engine we have, in simulated seconds per
wall-clock second ("N x real time").

Scenario: 10 s of the default multisine (seed 0), nominal plant (20-bit encoder), observer
variant 6L+do, Ts = 400 us (25 000 ticks), the nine signals of flexobs.ssp.simulation.SIGNALS
recorded where the engine records.

    (a) the numpy reference (flexobs.reference.simulate): one Python loop, no FMUs
    (b) our master, Python tick loop, on flexobs-fmi3.ssp (clocked FMI 3)   <- the yardstick
    (c) our master, Python tick loop, on flexobs-fmi2.ssp
    (d) our master, Python tick loop, on flexobs-pythonfmu.ssp (one fresh process per run:
        pythonfmu FMUs can be instantiated once per process)
    (e) fmpy.ssp.simulation.simulate_ssp on flexobs-fmi2.ssp (Jacobi; ignores the SSD's
        bindings, so it runs the FMUs' start values; records every connector)
    (f) our master, native (C) tick loop, on flexobs-fmi3.ssp, flexobs-fmi2.ssp and (fresh
        process) flexobs-pythonfmu.ssp
    (g) independent importers of flexobs-fmi2.ssp where installed: OMSimulator, ecos (ecospy),
        libcosim (libcosimpy); they step in one native call and record nothing here

Columns, all "N x real time" = simulated seconds per second, medians of the repetitions:
"loop" the wall-clock time of the stepping only (our RunStats.seconds; the importers' step
call), "cpu" the CPU time of that stepping (our RunStats.cpu_seconds, the calling thread; the
importers: process CPU time, all threads; fmpy and the reference: of the whole call), "e2e"
the wall-clock time of the whole call (unpacking, loading, instantiation, parameters,
initialisation, stepping, freeing). "us/tick" and "cpu us" are loop (fmpy: e2e) and cpu per
tick; "vs (b)" and "cpu vs" divide loop and cpu x real time by (b)'s. On a machine shared with
other processes the wall-clock columns include waiting for the core; cpu does not.

Run from the repository: ``python benchmarks/cosim.py [--reps 5] [--stop-time 10]``.
It builds what it needs with ``build_all("build")``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no BLAS threads spinning on the other core

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from flexobs.constants import TS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # support.importers: the third-party importer drivers
VARIANT = "6L+do"

# one run of our master in a fresh process (pythonfmu); prints one JSON line
CHILD = """
import json, sys
sys.path.insert(0, sys.argv[5])
from cosim import run_ours
print(json.dumps(run_ours(sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4])))
"""


@dataclass
class Row:
    key: str
    label: str
    loop: list[float] = field(default_factory=list)  # wall-clock seconds of the stepping
    cpu: list[float] = field(default_factory=list)  # CPU seconds of the stepping
    e2e: list[float] = field(default_factory=list)  # wall-clock seconds of the whole call
    fit: float | None = None
    note: str = ""
    skipped: str = ""


def machine() -> list[str]:
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    import fmpy
    import numpy

    from flexobs.toolchain import find_compiler

    cc = find_compiler().version
    return [
        f"CPU: {model}; {os.cpu_count()} logical cores ({usable} usable by this process)",
        f"{platform.system()} {platform.release()}, Python {platform.python_version()}, "
        f"numpy {numpy.__version__}, fmpy {fmpy.__version__}, "
        f"{cc.splitlines()[0] if cc else 'gcc ?'}",
        f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}",
    ]


def timed(fn: Callable[[], object]) -> tuple[object, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def run_ours(ssp: str | Path, engine: str, stop: float, variant: str = VARIANT) -> dict:
    """One run of our master as simulate_ssp sets it up (nominal plant, the variant's .ssv
    files, the SIGNALS recorded); loop wall/CPU time from RunStats, e2e around everything."""
    from flexobs.constants import FIT_START
    from flexobs.cosim import Master
    from flexobs.model.metrics import fit_percent
    from flexobs.ssp.simulation import SIGNALS

    t0 = time.perf_counter()
    extra = {  # the .ssp's stored design, as simulate_ssp uses it
        "Plant": "resources/nominal.ssv",
        "Observer": f"resources/{variant}.Observer.ssv",
        "DisturbanceObserver": f"resources/{variant}.DisturbanceObserver.ssv",
    }
    with Master(ssp, extra_parameters=extra, record=list(SIGNALS.values()), progress=False) as m:
        r = m.run(stop, engine=engine)
        st = m.last_run
    e2e = time.perf_counter() - t0
    k0 = int(round(FIT_START / TS))
    fit = fit_percent(r["Plant.dq2"][k0:], r["Observer.dq2_hat"][k0:])
    assert st is not None
    return {"loop": st.seconds, "cpu": st.cpu_seconds, "e2e": e2e, "fit": fit}


def ours(row: Row, ssp: Path, engine: str, stop: float, reps: int) -> None:
    for _ in range(reps):
        add(row, run_ours(ssp, engine, stop))


def add(row: Row, d: dict) -> None:
    row.loop.append(d["loop"])
    row.cpu.append(d["cpu"])
    row.e2e.append(d["e2e"])
    row.fit = d.get("fit")


def ours_fresh_process(row: Row, ssp: Path, engine: str, stop: float, reps: int) -> None:
    here = str(Path(__file__).resolve().parent)
    for _ in range(reps):
        p = subprocess.run(
            [sys.executable, "-c", CHILD, str(ssp), engine, repr(stop), VARIANT, here],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=3600,
        )
        if p.returncode != 0:
            raise RuntimeError(f"child failed: {p.stderr[-1500:]}")
        add(row, json.loads(p.stdout.strip().splitlines()[-1]))


def reference(row: Row, stop: float, reps: int) -> None:
    from flexobs.design import design_observer
    from flexobs.model.params import NOMINAL
    from flexobs.reference import simulate

    design = design_observer(VARIANT, NOMINAL)  # not timed: the FMU runs get it from an .ssv
    for _ in range(reps):
        (pr, obs), e2e, cpu = timed(lambda: simulate(design, stop_time=stop))  # type: ignore[misc]
        add(row, {"loop": e2e, "cpu": cpu, "e2e": e2e, "fit": obs.fit(pr)})


def fmpy_ssp(row: Row, ssp: Path, stop: float, reps: int) -> None:
    from fmpy.ssp.simulation import simulate_ssp

    for _ in range(reps):
        _, e2e, cpu = timed(lambda: simulate_ssp(str(ssp), stop_time=stop, step_size=TS))
        row.e2e.append(e2e)
        row.cpu.append(cpu)  # of the whole call: the loop is not separable


def bound_ssp(ssp: Path, out: Path, **kw: object) -> Path:
    """The FMI 2 .ssp with the 6L+do design bound (the .ssp binds 6L+coulomb+do)."""
    from support.importers import rebind_ssp

    return rebind_ssp(
        ssp,
        out,
        {
            "Observer": f"resources/{VARIANT}.Observer.ssv",
            "DisturbanceObserver": f"resources/{VARIANT}.DisturbanceObserver.ssv",
        },
        **kw,  # type: ignore[arg-type]
    )


def _timed_runs(
    row: Row,
    reps: int,
    start: Callable[[], Any],
    run: Callable[[Any], None],
    close: Callable[[Any], None],
) -> None:
    """``reps`` runs of a third-party importer: e2e from ``start`` (loading, instantiating) to
    the end of ``close``; loop and cpu of ``run`` alone."""
    for _ in range(reps):
        t0 = time.perf_counter()
        sim = start()
        try:
            t1, c1 = time.perf_counter(), time.process_time()
            run(sim)
            t2, c2 = time.perf_counter(), time.process_time()
        finally:
            close(sim)
        add(row, {"loop": t2 - t1, "cpu": c2 - c1, "e2e": time.perf_counter() - t0})


def _importer(row: Row, loader: str) -> Any:
    """The importer module from ``support.importers.<loader>``, or None with the row skipped."""
    import support.importers as imp

    try:
        return getattr(imp, loader)()
    except imp.ImporterUnavailable as e:
        row.skipped = str(e)
        return None


def libcosim(row: Row, ssp: Path, stop: float, reps: int, tmp: Path) -> None:
    execution = _importer(row, "load_libcosimpy")
    if execution is None:
        return
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    bound = bound_ssp(ssp, tmp / "libcosim.ssp")
    n = int(round(stop / TS))

    def run(ex: Any) -> None:
        if not ex.step(n):
            raise RuntimeError("libcosim: step failed")

    _timed_runs(
        row,
        reps,
        lambda: execution.CosimExecution.from_ssp_file(str(bound), step_size=400_000),
        run,
        lambda ex: None,  # freed when the last reference goes
    )
    row.note = "libcosimpy: Jacobi, the SSD's bindings applied; no observer attached"


def ecos(row: Row, ssp: Path, stop: float, reps: int, tmp: Path) -> None:
    ecospy = _importer(row, "load_ecospy")
    if ecospy is None:
        return
    ecospy.EcosLib.set_log_level("warn")
    bound = bound_ssp(ssp, tmp / "ecos.ssp", set_name="flexobs")
    n = int(round(stop / TS))

    def start() -> Any:
        sim = ecospy.EcosSimulation(step_size=TS, ssp_path=str(bound))
        if not sim.init(parameter_set="flexobs"):
            sim.free()
            raise RuntimeError(f"ecos: init failed: {ecospy.EcosLib.get_last_error()}")
        return sim

    def close(sim: Any) -> None:
        sim.terminate()
        sim.free()

    _timed_runs(row, reps, start, lambda sim: sim.step(n), close)
    row.note = "ecospy: Jacobi, all bound sets applied (one set name); records nothing"


def omsimulator(row: Row) -> None:
    try:
        import OMSimulator  # noqa: F401
    except ImportError as e:
        row.skipped = (
            f"OMSimulator is not installed ({e}); `pip install OMSimulator` fails here: its "
            "sdist downloads the native build from build.openmodelica.org at install time, "
            "which this machine cannot reach"
        )
        return
    row.skipped = "OMSimulator is installed, but this script has no runner for it yet"


def fmt(x: float, width: int = 9) -> str:
    return f"{x:>{width}.1f}" if x >= 10 else f"{x:>{width}.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5, help="repetitions of the fast engines")
    ap.add_argument("--slow-reps", type=int, default=3, help="of the slow ones (a, d, e)")
    ap.add_argument("--stop-time", type=float, default=10.0)
    args = ap.parse_args()
    stop, reps, slow = args.stop_time, args.reps, args.slow_reps

    from flexobs.cosim.native import build_native
    from flexobs.ssp.product import build_all

    ssps = build_all(REPO / "build")
    build_native()
    print("\n".join(machine()))
    print(
        f"scenario: {stop:g} s simulated ({int(round(stop / TS))} ticks of 400 us), variant "
        f"{VARIANT}, nominal plant, multisine seed 0; medians of {reps} runs ({slow} for a, d, e)"
    )
    print()

    rows = [
        Row("a", "numpy reference (flexobs.reference)"),
        Row("b", "master, Python loop, FMI 3 (clocked)"),
        Row("c", "master, Python loop, FMI 2"),
        Row("d", "master, Python loop, pythonfmu [*]"),
        Row("e", "fmpy simulate_ssp, FMI 2 (Jacobi)"),
        Row("f3", "master, native loop, FMI 3 (clocked)"),
        Row("f2", "master, native loop, FMI 2"),
        Row("fp", "master, native loop, pythonfmu [*]"),
        Row("g-oms", "OMSimulator, FMI 2"),
        Row("g-ecos", "ecos (ecospy), FMI 2"),
        Row("g-cosim", "libcosim (libcosimpy), FMI 2"),
    ]
    by = {r.key: r for r in rows}
    with tempfile.TemporaryDirectory(prefix="flexobs-bench-") as t:
        tmp = Path(t)
        jobs: list[tuple[str, Callable[[], None]]] = [
            ("a", lambda: reference(by["a"], stop, slow)),
            ("b", lambda: ours(by["b"], ssps["fmi3"], "python", stop, reps)),
            ("c", lambda: ours(by["c"], ssps["fmi2"], "python", stop, reps)),
            ("d", lambda: ours_fresh_process(by["d"], ssps["pythonfmu"], "python", stop, slow)),
            ("e", lambda: fmpy_ssp(by["e"], ssps["fmi2"], stop, slow)),
            ("f3", lambda: ours(by["f3"], ssps["fmi3"], "native", stop, reps)),
            ("f2", lambda: ours(by["f2"], ssps["fmi2"], "native", stop, reps)),
            ("fp", lambda: ours_fresh_process(by["fp"], ssps["pythonfmu"], "native", stop, slow)),
            ("g-oms", lambda: omsimulator(by["g-oms"])),
            ("g-ecos", lambda: ecos(by["g-ecos"], ssps["fmi2"], stop, reps, tmp)),
            ("g-cosim", lambda: libcosim(by["g-cosim"], ssps["fmi2"], stop, reps, tmp)),
        ]
        for key, job in jobs:
            print(f"running ({key}) {by[key].label} ...", file=sys.stderr, flush=True)
            try:
                job()
            except Exception as e:  # a failing engine is reported, not fatal
                by[key].skipped = f"failed: {type(e).__name__}: {e}"

    def rt(xs: list[float]) -> float | None:
        return stop / statistics.median(xs) if xs else None

    base_wall, base_cpu = rt(by["b"].loop), rt(by["b"].cpu)
    head = (
        f"{'':9}{'engine':<40}{'loop':>8}{'cpu':>8}{'e2e':>8}{'us/tick':>9}{'cpu us':>8}"
        f"{'vs (b)':>8}{'cpu vs':>8}{'fit %':>8}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        tag = f"({r.key})"
        if r.skipped:
            print(f"{tag:<9}{r.label:<40}  skipped: {r.skipped}")
            continue
        loop, cpu, e2e = rt(r.loop), rt(r.cpu), rt(r.e2e)
        wall = loop if loop is not None else e2e  # fmpy: only the whole call
        cells = "".join(fmt(v, 8) if v is not None else f"{'-':>8}" for v in (loop, cpu, e2e))
        us = f"{1e6 * stop / wall / (stop / TS):>9.2f}" if wall else f"{'-':>9}"
        cus = f"{1e6 * stop / cpu / (stop / TS):>8.2f}" if cpu else f"{'-':>8}"
        vs = f"{wall / base_wall:>7.2f}x" if base_wall and wall else f"{'':>8}"
        cvs = f"{cpu / base_cpu:>7.2f}x" if base_cpu and cpu else f"{'':>8}"
        fit = f"{r.fit:>8.3f}" if r.fit is not None else f"{'-':>8}"
        print(f"{tag:<9}{r.label:<40}{cells}{us}{cus}{vs}{cvs}{fit}")
    print()
    print(
        "[*] a fresh process per run (pythonfmu FMUs can be instantiated once per process); "
        "e2e/cpu count from the call in that process, not the interpreter's start-up."
    )
    for r in rows:
        if r.note and not r.skipped:
            print(f"({r.key}) {r.note}")
    if by["e"].e2e:
        print("(e) fmpy: loop not separable from loading; its ratio uses e2e.")
    if by["f3"].cpu:
        decompose(
            statistics.median(by["f3"].loop) / (stop / TS),
            statistics.median(by["f3"].cpu) / (stop / TS),
            ssps["fmi3"],
        )
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def decompose(wall_s_per_tick: float, cpu_s_per_tick: float, ssp: Path) -> None:
    """Where the native FMI 3 tick goes: each model's arithmetic alone (the C harness of
    observer_cost.py: model_outputs + model_tick + sub-steps, no FMI) vs the measured tick."""
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import observer_cost as oc

    from flexobs.cosim import Master
    from flexobs.design import design_observer
    from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
    from flexobs.model.params import NOMINAL
    from flexobs.reference import Excitation, Plant, run_observer, run_plant

    d = design_observer(VARIANT, NOMINAL)
    pr = run_plant(Plant(NOMINAL), Excitation().current(np.arange(2000)))
    ob = run_observer(d, pr.Iref2, pr.q2m)
    cases = [
        ("Excitation", "excitation", {}, {}),
        ("Plant", "plant", {}, {"Iref2": pr.Iref2}),
        ("Observer", "observer", observer_parameters(d),
         {"Iref2": pr.Iref2, "q2m": pr.q2m, "d_hat": ob.d_hat}),
        ("DisturbanceObserver", "disturbance_observer", disturbance_parameters(d), {"e": ob.e}),
    ]  # fmt: skip
    alone: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="flexobs-bench-") as t:
        tmp = Path(t)
        for comp, model, params, inputs in cases:
            exe = oc.build_harness(model, tmp)
            alone[comp] = oc.time_model(exe, params, inputs, tmp, 20_000, 7)[0]
    extra = {
        "Plant": "resources/nominal.ssv",
        "Observer": f"resources/{VARIANT}.Observer.ssv",
        "DisturbanceObserver": f"resources/{VARIANT}.DisturbanceObserver.ssv",
    }
    prof: dict[str, list[float]] = {}
    with Master(ssp, extra_parameters=extra, record=["Plant.q2m"], progress=False) as m:
        for _ in range(5):
            m.run(2.0, engine="native", profile=True)
            for k, v in m.last_run.profile.items():  # type: ignore[union-attr]
                prof.setdefault(k, []).append(v)
    total = sum(alone.values())
    tick_ns, wall_ns = 1e9 * cpu_s_per_tick, 1e9 * wall_s_per_tick
    print()
    print("Where the native FMI 3 tick goes (ns per tick):")
    print(f"  {'component':<22}{'model arithmetic alone':>24}{'inside its FMI calls':>22}")
    for comp in alone:
        print(f"  {comp:<22}{alone[comp]:>24.0f}{statistics.median(prof[comp]):>22.0f}")
    print(f"  {'(master loop)':<22}{'':>24}{statistics.median(prof['(master)']):>22.0f}")
    print(
        f"  models alone: {total:.0f} ns per tick, i.e. at most {4e5 / total:.0f}x real time for "
        f"any master on this CPU"
    )
    print(
        f"  native FMI 3 tick, (f3) medians: {tick_ns:.0f} ns CPU ({wall_ns:.0f} ns wall); "
        f"CPU minus the models alone = FMI layer + master loop = {tick_ns - total:.0f} ns"
    )
    print(
        "  model arithmetic: C harness (src/flexobs/fmu/model_step_harness.c), FMU start "
        "values for Plant/Excitation, min of 7 x 20000 ticks; FMI calls: native engine profile "
        f"(medians of 5 runs of 2 s, timer cost "
        f"{statistics.median(prof['(timer per call)']):.0f} ns per call taken off)"
    )


if __name__ == "__main__":
    main()
