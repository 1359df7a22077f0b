"""``flexobs build``: the FMUs of all flavours and their .ssp archives.

DIR/fmi3/*.fmu, DIR/fmi2/*.fmu, DIR/fmi3-fixed/*.fmu (native C Co-Simulation, with sources;
fmi3-fixed is FMI 3.0 without clocks), DIR/pythonfmu/*.fmu, the Model Exchange Plant
DIR/fmi2-me/Plant.fmu and DIR/fmi3-me/Plant.fmu, and DIR/flexobs-<flavour>.ssp for each
flavour (SystemStructure.ssd, the parameter sets of ssp/ and the FMUs under resources/;
flexobs-me.ssp: the FMI 2 system with the FMI 2.0 ME Plant, for tools that integrate ME FMUs),
and DIR/flexobs-two-axis-<flavour>.ssp for each Co-Simulation flavour: the same FMUs and
parameter sets, its SystemStructure.ssd binding the two-axis scenario (issue 18; the ME Plant
has no axis 3), and DIR/flexobs-fmi3-ssp2.ssp: the FMI 3 system as an SSP 2.0 archive whose SSD
states the clock connections (:mod:`flexobs.ssp.ssp2`). Only what changed is rebuilt.
"""

from __future__ import annotations

import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from flexobs.data import shipped_folder
from flexobs.fmu.build import cs_plans, execute_plans
from flexobs.fmu.model_exchange import ME_FOLDERS, me_plans
from flexobs.fmu.pythonfmu.build import build_pythonfmus
from flexobs.ssp.ssp2 import package_ssp2
from flexobs.ssp.system import package_ssp

__all__ = ["build_all", "build_demo", "COSIM_FLAVOURS", "FLAVOURS", "NATIVE_FLAVOURS", "ssp_folder"]

#: the Co-Simulation flavours compiled from C (flexobs.fmu.build.FLAVOURS' folders)
NATIVE_FLAVOURS = ("fmi3", "fmi2", "fmi3-fixed")
#: the flavours our master runs: every Co-Simulation one
COSIM_FLAVOURS = (*NATIVE_FLAVOURS, "pythonfmu")
#: every .ssp that ``flexobs build`` writes (``me``: with the Model Exchange Plant)
FLAVOURS = (*COSIM_FLAVOURS, "me")


def ssp_folder() -> Path:
    """The installed ssp/ folder (SystemStructure.ssd and the parameter sets)."""
    return shipped_folder("ssp")


def build_all(
    out_dir: str | os.PathLike[str] = "build",
    *,
    pythonfmu: bool = True,
    force: bool = False,
    cross: bool | None = None,
    jobs: int | None = None,
) -> dict[str, Path]:
    """Build every FMU and package the SSPs; returns ``{flavour: .ssp path}`` (the two-axis
    systems as ``two-axis-<flavour>``, the SSP 2.0 one as ``fmi3-ssp2``).

    ``cross``: None = binaries for Linux (glibc 2.17), Windows and macOS when ziglang is
    installed, True = require it, False = the host platform only, with the system compiler.
    ``jobs``: compilations and SSP archives at once (None: one per CPU; 1: one after the
    other); the files written are the same byte for byte whatever it is.
    """
    out = Path(out_dir)
    # one pool for the Co-Simulation and the Model Exchange compilations: no core idles
    # between the two
    me = [plan._replace(key=plan.folder) for plan in me_plans()]  # keys apart from CS's 2, 3
    with ThreadPoolExecutor(max_workers=1) as beside:
        # pythonfmu's builds (a Python process each, no compiler) run beside the compilations,
        # unless jobs = 1 asks for one thing after the other
        py = beside.submit(build_pythonfmus, out, force=force) if pythonfmu and jobs != 1 else None
        built = execute_plans(out, [*cs_plans(), *me], force, cross, jobs)
        if py is not None:
            py.result()
    if pythonfmu and py is None:
        build_pythonfmus(out, force=force)
    _me_system(out, built["Plant"][ME_FOLDERS[2]])
    flavours = [*NATIVE_FLAVOURS, "me", *(["pythonfmu"] if pythonfmu else [])]
    # (file, flavour, ssd, key, SSP 2.0?): the FMI 3 system once more as SSP 2.0, its clock
    # connections stated (ssp.ssp2)
    packs = [(f"flexobs-{f}.ssp", f, "SystemStructure.ssd", f, False) for f in flavours]
    packs += [
        (f"flexobs-two-axis-{f}.ssp", f, "two-axis.ssd", f"two-axis-{f}", False)
        for f in flavours
        if f != "me"
    ]
    packs.append(("flexobs-fmi3-ssp2.ssp", "fmi3", "SystemStructure.ssd", "fmi3-ssp2", True))
    workers = min(len(packs), jobs or os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=workers) as pool:  # zlib runs without the GIL
        futures = [
            pool.submit(_package_if_stale, out, name, flavour, ssd, force, ssp2)
            for name, flavour, ssd, _, ssp2 in packs
        ]
        return {p[3]: f.result() for p, f in zip(packs, futures, strict=True)}


def build_demo(out_dir: str | os.PathLike[str] = "build") -> Path:
    """What ``flexobs demo`` runs, and only that: ``DIR/fmi3/*.fmu`` for this platform with the
    system compiler (an up-to-date portable one from ``flexobs build`` is kept) and
    ``DIR/flexobs-fmi3.ssp``; cached like :func:`build_all`."""
    out = Path(out_dir)
    execute_plans(out, cs_plans(fmi_versions=(3,)), cross=False, keep_portable=True)
    return _package_if_stale(out, "flexobs-fmi3.ssp", "fmi3", "SystemStructure.ssd", False)


def _package_if_stale(
    out: Path, name: str, flavour: str, ssd: str, force: bool, ssp2: bool = False
) -> Path:
    """``out/name``: the SSP (``ssp2``: the SSP 2.0 one) of ``out/flavour``'s FMUs, repackaged
    when one of its inputs is newer than it."""
    target = out / name
    sources = [p for p in (out / flavour).glob("*.fmu")]
    sources += [ssp_folder() / ssd, *ssp_folder().glob("*.ssv")]
    newest = max(p.stat().st_mtime for p in sources)
    if force or not target.is_file() or target.stat().st_mtime < newest:
        if ssp2:
            package_ssp2(target, out / flavour, ssp_folder())
        else:
            package_ssp(target, out / flavour, ssp_folder(), ssd)
    return target


def _me_system(out: Path, me_plant: Path) -> None:
    """DIR/me/: the FMUs of flexobs-me.ssp, the FMI 2 system with the FMI 2.0 ME Plant (the
    other components stay FMI 2.0 Co-Simulation)."""
    folder = out / "me"
    folder.mkdir(parents=True, exist_ok=True)
    for fmu in sorted((out / "fmi2").glob("*.fmu")):
        source = me_plant if fmu.name == me_plant.name else fmu
        target = folder / fmu.name
        if not target.is_file() or target.read_bytes() != source.read_bytes():
            shutil.copyfile(source, target)
