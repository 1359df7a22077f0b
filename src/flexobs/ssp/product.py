"""``flexobs build``: the FMUs of all four flavours and the four .ssp archives.

DIR/fmi3/*.fmu, DIR/fmi2/*.fmu, DIR/fmi3-fixed/*.fmu (native C, with sources; fmi3-fixed is FMI
3.0 without clocks), DIR/pythonfmu/*.fmu, and DIR/flexobs-<flavour>.ssp for each
(SystemStructure.ssd, the parameter sets of ssp/ and the FMUs under resources/). Only what
changed is rebuilt.
"""

from __future__ import annotations

import os
from pathlib import Path

from flexobs.data import shipped_folder
from flexobs.fmu.build import build_fmus
from flexobs.fmu.pythonfmu.build import build_pythonfmus
from flexobs.ssp.system import package_ssp

__all__ = ["build_all", "FLAVOURS", "NATIVE_FLAVOURS", "ssp_folder"]

FLAVOURS = ("fmi3", "fmi2", "fmi3-fixed", "pythonfmu")
#: the flavours compiled from C (flexobs.fmu.build.FLAVOURS' folders)
NATIVE_FLAVOURS = FLAVOURS[:-1]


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
    """Build every FMU and package the SSPs; returns ``{flavour: .ssp path}``.

    ``cross``: None = binaries for Linux (glibc 2.17), Windows and macOS when ziglang is
    installed, True = require it, False = the host platform only, with the system compiler.
    """
    out = Path(out_dir)
    build_fmus(out, force=force, cross=cross)
    flavours = list(NATIVE_FLAVOURS)
    if pythonfmu:
        build_pythonfmus(out, force=force)
        flavours.append("pythonfmu")
    result = {}
    for flavour in flavours:
        target = out / f"flexobs-{flavour}.ssp"
        sources = [p for p in (out / flavour).glob("*.fmu")]
        sources += [ssp_folder() / "SystemStructure.ssd", *ssp_folder().glob("*.ssv")]
        newest = max(p.stat().st_mtime for p in sources)
        if force or not target.is_file() or target.stat().st_mtime < newest:
            package_ssp(target, out / flavour, ssp_folder())
        result[flavour] = target
    return result
