"""What an importer pays per FMI variable (issue 27): load + a 10-s run of the FMI 2 Observer
with its LPV tables as 3,234 scalar parameters (as before issue 27: 3,354 variables) beside
today's, whose tables are packed into one String parameter (121 variables), in the same run,
as ratios. Both are built here from today's fmus/observer (the "before" one with the packed
tables declared back as scalar families, so that only the variable list differs).

Per importer, load + 25,000 ticks (10 s of Ts = 400 us), median of --reps runs, the two
Observers interleaved:

  fmpy     fmpy.simulate_fmu of the Observer alone (reads the modelDescription on every load,
           then steps it with its inputs at their start values)
  libcosim CosimExecution.from_ssp_file(flexobs-fmi2.ssp) + step(25,000): the whole system
  ecos     EcosSimulation(flexobs-fmi2.ssp) + init + step(25,000): the whole system

The system is the product's one-axis FMI 2 .ssp with no parameter set applied (the FMUs'
start values); only resources/Observer.fmu differs between the two columns. Importers that
do not load here (tests/support/importers.py says why) are skipped with the reason.

    python benchmarks/importer_variables.py [--reps 3] [--only fmpy,libcosim,ecos]
"""

from __future__ import annotations

import argparse
import platform
import re
import shutil
import statistics
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # support.importers: the third-party importer drivers

TICKS = 25_000  # 10 s of Ts
#: the LPV table families of fmus/observer/description.toml
TABLES = ("Phi", "Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "L", "Gamma_w", "Gamma_v")


def tables_as_scalars(description: str) -> str:
    """The Observer's description.toml with the String ``lpv_tables`` removed and the arrays it
    packs declared as scalar parameter families again (``Phi_lpv[g,i,j]``, ...), as before
    issue 27; model.c compiles unchanged (same fields, same names)."""
    blocks = re.split(r"(?m)^(?=\[\[)", description)
    out = []
    moved = 0
    for b in blocks:
        if b.startswith('[[variable]]\nname = "lpv_tables"'):
            continue
        m = re.match(
            r'\[\[internal\]\]\nname = "(\w+)_lpv"\ntype = "double"\nshape = (\[[^\]]*\])', b
        )
        if m and m.group(1) in TABLES:
            shape = m.group(2)
            index = "g,i,j" if shape.count(",") == 2 else "g,i"
            out.append(
                f'[[variable]]\nname = "{m.group(1)}_lpv[{index}]"\nshape = {shape}\n'
                f'causality = "parameter"\nstart = 0.0\n'
                f'description = "{m.group(1)} at grid point {{g}}, entry {{i}}"\n\n'
            )
            moved += 1
        else:
            out.append(b)
    if moved != len(TABLES):
        raise SystemExit(
            f"found {moved} of the {len(TABLES)} packed LPV tables in description.toml"
        )
    return "".join(out)


def build(work: Path) -> dict[str, Path]:
    """{"before": ssp, "today": ssp}: the FMI 2 system with either Observer."""
    from flexobs.fmu.build import build_fmus, fmus_root
    from flexobs.ssp.product import ssp_folder
    from flexobs.ssp.system import package_ssp

    today = build_fmus(work / "today", fmi_versions=(2,), cross=False)
    model = work / "observer-scalar-tables"
    shutil.copytree(fmus_root() / "observer", model)
    desc = model / "description.toml"
    desc.write_text(tables_as_scalars(desc.read_text()))
    before = build_fmus(work / "before", models=[model], fmi_versions=(2,), cross=False)
    fmu_dirs = {"before": work / "mixed", "today": work / "today" / "fmi2"}
    shutil.copytree(fmu_dirs["today"], fmu_dirs["before"])
    shutil.copy(before["Observer"][2], fmu_dirs["before"] / "Observer.fmu")
    assert today["Observer"][2].parent == fmu_dirs["today"]
    return {
        k: package_ssp(work / f"{k.replace(' ', '-')}.ssp", d, ssp_folder())
        for k, d in fmu_dirs.items()
    }


def variables(ssp: Path) -> int:
    """The number of ScalarVariables in the .ssp's Observer."""
    with zipfile.ZipFile(ssp) as z, tempfile.TemporaryDirectory() as tmp:
        fmu = Path(tmp) / "Observer.fmu"
        fmu.write_bytes(z.read("resources/Observer.fmu"))
        with zipfile.ZipFile(fmu) as f:
            md = f.read("modelDescription.xml").decode()
    return md.count("<ScalarVariable")


def observer_fmu(ssp: Path, work: Path) -> Path:
    out = work / f"{ssp.stem}-Observer.fmu"
    if not out.exists():
        with zipfile.ZipFile(ssp) as z:
            out.write_bytes(z.read("resources/Observer.fmu"))
    return out


def run_fmpy(ssp: Path, work: Path) -> None:
    import fmpy

    from flexobs.constants import TS

    fmpy.simulate_fmu(
        str(observer_fmu(ssp, work)),
        stop_time=TICKS * TS,
        output_interval=TS,
        output=["dq2_hat"],
    )


def run_libcosim(ssp: Path, work: Path) -> None:
    from support.importers import load_libcosimpy

    from flexobs.constants import TS

    execution = load_libcosimpy()
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    ex = execution.CosimExecution.from_ssp_file(str(ssp), step_size=round(TS * 1e9))
    if not ex.step(TICKS):
        raise RuntimeError("libcosim: stepping failed")


def run_ecos(ssp: Path, work: Path) -> None:
    from support.importers import load_ecospy

    from flexobs.constants import TS

    ecospy = load_ecospy()
    ecospy.EcosLib.set_log_level("warn")
    sim = ecospy.EcosSimulation(step_size=TS, ssp_path=str(ssp))
    try:
        if not sim.init():
            raise RuntimeError(f"ecos: init failed: {ecospy.EcosLib.get_last_error()}")
        sim.step(TICKS)
        sim.terminate()
    finally:
        sim.free()


IMPORTERS: dict[str, Callable[[Path, Path], None]] = {
    "fmpy": run_fmpy,
    "libcosim": run_libcosim,
    "ecos": run_ecos,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="runs per importer and Observer")
    ap.add_argument("--only", default=",".join(IMPORTERS), help="comma-separated importers")
    args = ap.parse_args()
    only = [s for s in args.only.split(",") if s]
    unknown = [s for s in only if s not in IMPORTERS]
    if unknown or args.reps < 1:
        ap.error(f"unknown importer(s) {unknown}" if unknown else "--reps must be >= 1")
    from support.importers import ImporterUnavailable

    with tempfile.TemporaryDirectory(prefix="flexobs-bench-vars-") as tmp:
        work = Path(tmp)
        ssps = build(work)
        counts = {k: variables(p) for k, p in ssps.items()}
        print(f"# {platform.node()} {platform.machine()}, Python {platform.python_version()}")
        print(
            f"# Observer FMI 2 variables: before {counts['before']}, today {counts['today']}; "
            f"load + {TICKS} ticks, median of {args.reps}"
        )
        print(f"{'importer':<10} {'before [s]':>11} {'today [s]':>10} {'before/today':>13}")
        for name in only:
            times: dict[str, list[float]] = {k: [] for k in ssps}
            try:
                for _ in range(args.reps):
                    for k, ssp in ssps.items():  # interleaved: drifts hit both columns
                        t0 = time.perf_counter()
                        IMPORTERS[name](ssp, work)
                        times[k].append(time.perf_counter() - t0)
            except ImporterUnavailable as e:
                print(f"{name:<10} skipped: {e}")
                continue
            a, b = (statistics.median(times[k]) for k in ("before", "today"))
            print(f"{name:<10} {a:>11.3f} {b:>10.3f} {a / b:>13.2f}")


if __name__ == "__main__":
    main()
