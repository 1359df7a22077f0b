"""Any system (issue 24): the cost of a vendor FMU beside ours, of one FMU alone, and memory.

(a) Multi-rate in the native engine: flexobs-fmi3.ssp alone vs the same system with a C FMU of
    2 ms (``tests/cosim_fixtures/rate.c`` as a sample-and-hold, i.e. a unity gain at its step)
    on the Iref2 wire (Excitation.Iref2 -> Hold.u, Hold.y -> Plant.Iref2 and Observer.Iref2):
    us per 400 us step, the loop's wall clock and the thread's CPU time, medians of
    interleaved repetitions, and their ratio (goal <= 1.1).
(b) One third-party FMU (the same C FMU, 1 ms step) for 1e5 steps, as whole processes:
    ``flexobs simulate Rate.fmu`` (python and native engines, every output recorded, no file
    written) vs ``fmpy.simulate_fmu`` with the same step (it records every output too): wall
    seconds of the process, median, and the ratio (goal <= 1).  The processes may write
    bytecode caches (PYTHONDONTWRITEBYTECODE unset), as an installed package has them: else
    every run compiles flexobs's modules again while fmpy's come precompiled.
(c) Memory: the peak resident memory (VmHWM: of the process's own image, which ru_maxrss of
    a child forked from this big process is not) of ``flexobs simulate`` processes of 1e3,
    1e5 and 1e6 steps recording 1 or all (2) outputs, beside the bytes of the recorded
    signals (8 per value, time included): the growth over the 1e3-step run follows those.

Run from the repository: ``python benchmarks/any_system.py [--reps 5] [--stop-time 10]``.
It builds flexobs-fmi3.ssp with ``build_all("build", pythonfmu=False, cross=False)``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import zipfile  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # cosim_fixtures.rate: the C test FMU and its builder

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"


def with_hold(ssp: Path, fmu: Path, dest: Path) -> Path:
    """``ssp`` with component Hold (``fmu``, hold = 1) inserted on the Iref2 wire."""
    from cosim_fixtures.support import write_ssp
    from lxml import etree

    q = f"{{{SSD_NS}}}"
    with zipfile.ZipFile(ssp) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist() if not i.is_dir()}
    root = etree.fromstring(members.pop("SystemStructure.ssd"))
    elements = root.find(f"{q}System/{q}Elements")
    comp = etree.SubElement(elements, f"{q}Component", name="Hold", source="resources/Hold.fmu")
    cons = etree.SubElement(comp, f"{q}Connectors")
    for name, kind in (("u", "input"), ("y", "output")):
        etree.SubElement(cons, f"{q}Connector", name=name, kind=kind)
    connections = root.find(f"{q}System/{q}Connections")
    for c in connections:
        if c.get("startElement") == "Excitation" and c.get("startConnector") == "Iref2":
            c.set("startElement", "Hold")
            c.set("startConnector", "y")
    etree.SubElement(connections, f"{q}Connection", startElement="Excitation",
                     startConnector="Iref2", endElement="Hold", endConnector="u")  # fmt: skip
    text = etree.tostring(root, xml_declaration=True, encoding="UTF-8").decode()
    return write_ssp(dest, text, {**members, "resources/Hold.fmu": fmu})


def multirate(ssp: Path, held: Path, stop_time: float, reps: int) -> None:
    from flexobs.cosim import Master
    from flexobs.ssp.simulation import SIGNALS

    record = list(SIGNALS.values())
    masters = {
        "ours alone": Master(ssp, record=record),
        "+ 2 ms C FMU on Iref2": Master(
            held, record=record, extra_parameters={"Hold": {"hold": 1}}
        ),
    }
    wall: dict[str, list[float]] = {k: [] for k in masters}
    cpu: dict[str, list[float]] = {k: [] for k in masters}
    for m in masters.values():  # compile the loop, warm the caches
        m.run(0.04, engine="native")
    for _ in range(reps):
        for name, m in masters.items():
            m.run(stop_time, engine="native")
            s = m.last_run
            wall[name].append(1e6 * s.seconds / s.ticks)
            cpu[name].append(1e6 * s.cpu_seconds / s.ticks)
    print(f"(a) native engine, {stop_time:g} s = {round(stop_time / 4e-4)} steps of 400 us, "
          f"{len(record)} signals, medians of {reps}")  # fmt: skip
    print(f"    {'system':<24} {'us/step':>8} {'cpu us':>8} {'vs alone':>9} {'cpu vs':>7}")
    w0, c0 = statistics.median(wall["ours alone"]), statistics.median(cpu["ours alone"])
    for name in masters:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        print(f"    {name:<24} {w:8.2f} {c:8.2f} {w / w0:9.3f} {c / c0:7.3f}")
    for m in masters.values():
        m.close()


ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def process(cmd: list[str]) -> float:
    """Wall seconds of one process."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=ENV)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {p.stderr.decode()}")
    return wall


FMPY = "import fmpy, sys; fmpy.simulate_fmu(sys.argv[1], step_size=1e-3, stop_time=100.0)"


def single(fmu: Path, reps: int) -> None:
    py = sys.executable
    runs = {
        "flexobs simulate (python)": [py, "-m", "flexobs.cli", "simulate", str(fmu),
                                      "--stop-time", "100", "--step-size", "0.001",
                                      "--engine", "python"],
        "flexobs simulate (native)": [py, "-m", "flexobs.cli", "simulate", str(fmu),
                                      "--stop-time", "100", "--step-size", "0.001",
                                      "--engine", "native"],
        "fmpy.simulate_fmu": [py, "-c", FMPY, str(fmu)],
    }  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in runs}
    for cmd in runs.values():
        process(cmd)  # warm: the native loop compiled, the files in the page cache
    for _ in range(reps):
        for name, cmd in runs.items():
            times[name].append(process(cmd))
    print(f"(b) one C FMU, 1e5 steps of 1 ms, whole process, medians of {reps}")
    ref = statistics.median(times["fmpy.simulate_fmu"])
    for name in runs:
        t = statistics.median(times[name])
        print(f"    {name:<28} {t:7.3f} s   vs fmpy {t / ref:6.3f}")


# the CLI in a process that reports its own peak resident memory on stderr at exit
PEAK = (
    "import atexit, runpy, sys\n"
    "def peak():\n"
    "    hwm = [x for x in open('/proc/self/status') if x.startswith('VmHWM')]\n"
    "    print('PEAK', hwm[0].split()[1], file=sys.stderr)\n"
    "atexit.register(peak)\n"
    "sys.argv = ['flexobs', *sys.argv[1:]]\n"
    "runpy.run_module('flexobs.cli', run_name='__main__')\n"
)


def peak_mb(args: list[str]) -> float:
    cmd = [sys.executable, "-c", PEAK, *args]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
    if p.returncode != 0:
        raise SystemExit(f"flexobs {' '.join(args)} failed: {p.stderr}")
    (line,) = [x for x in p.stderr.splitlines() if x.startswith("PEAK ")]
    return int(line.split()[1]) / 1024


def memory(fmu: Path) -> None:
    print("(c) peak resident memory of `flexobs simulate` (python engine) vs the recorded bytes")
    print(f"    {'steps':>9} {'signals':>8} {'recorded MB':>12} {'peak MB':>8} {'growth MB':>10}")
    base = None
    for steps in (10**3, 10**5, 10**6):
        for record in (["Rate.y"], []):
            args = ["simulate", str(fmu), "--stop-time", str(steps * 1e-3), "--step-size",
                    "0.001", "--engine", "python"]  # fmt: skip
            if record:
                args += ["--record", *record]
            signals = len(record) or 2
            peak = peak_mb(args)
            base = peak if base is None else base
            mb = 8 * steps * (signals + 1) / 1e6
            print(f"    {steps:9d} {signals:8d} {mb:12.2f} {peak:8.1f} {peak - base:10.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--stop-time", type=float, default=10.0, help="(a)'s simulated seconds")
    args = ap.parse_args()
    from cosim_fixtures.rate import build_rate_fmu

    from flexobs.ssp.product import build_all

    ssp = build_all(REPO / "build", pythonfmu=False, cross=False)["fmi3"]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        hold = build_rate_fmu(d / "Hold.fmu", 0.002)
        rate = build_rate_fmu(d / "Rate.fmu", 0.001, stop_time=100.0)
        multirate(ssp, with_hold(ssp, hold, d / "held.ssp"), args.stop_time, args.reps)
        single(rate, args.reps)
        memory(rate)


if __name__ == "__main__":
    main()
