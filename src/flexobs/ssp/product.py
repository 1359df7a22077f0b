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
from pathlib import Path

from flexobs.data import shipped_folder
from flexobs.fmu.build import build_fmus
from flexobs.fmu.model_exchange import build_me_fmus
from flexobs.fmu.pythonfmu.build import build_pythonfmus
from flexobs.ssp.ssp2 import package_ssp2
from flexobs.ssp.system import package_ssp

__all__ = ["build_all", "COSIM_FLAVOURS", "FLAVOURS", "NATIVE_FLAVOURS", "ssp_folder"]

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
) -> dict[str, Path]:
    """Build every FMU and package the SSPs; returns ``{flavour: .ssp path}`` (the two-axis
    systems as ``two-axis-<flavour>``, the SSP 2.0 one as ``fmi3-ssp2``).

    ``cross``: None = binaries for Linux (glibc 2.17), Windows and macOS when ziglang is
    installed, True = require it, False = the host platform only, with the system compiler.
    """
    out = Path(out_dir)
    build_fmus(out, force=force, cross=cross)
    _me_system(out, build_me_fmus(out, force=force, cross=cross)["Plant"][2])
    flavours = [*NATIVE_FLAVOURS, "me"]
    if pythonfmu:
        build_pythonfmus(out, force=force)
        flavours.append("pythonfmu")
    result = {}
    jobs = [(f"flexobs-{f}.ssp", f, "SystemStructure.ssd", f) for f in flavours]
    jobs += [
        (f"flexobs-two-axis-{f}.ssp", f, "two-axis.ssd", f"two-axis-{f}")
        for f in flavours
        if f != "me"
    ]

    def newest_of(flavour: str, ssd: str = "SystemStructure.ssd") -> float:
        sources = [p for p in (out / flavour).glob("*.fmu")]
        sources += [ssp_folder() / ssd, *ssp_folder().glob("*.ssv")]
        return max(p.stat().st_mtime for p in sources)

    for name, flavour, ssd, key in jobs:
        target = out / name
        if force or not target.is_file() or target.stat().st_mtime < newest_of(flavour, ssd):
            package_ssp(target, out / flavour, ssp_folder(), ssd)
        result[key] = target
    target = out / "flexobs-fmi3-ssp2.ssp"
    if force or not target.is_file() or target.stat().st_mtime < newest_of("fmi3"):
        package_ssp2(target, out / "fmi3", ssp_folder())
    result["fmi3-ssp2"] = target
    return result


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
