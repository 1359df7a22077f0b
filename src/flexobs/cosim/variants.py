"""Which system structure of an SSP package runs: SSP allows several .ssd files (variant SSDs).

``SystemStructure.ssd`` is the default; :func:`choose_ssd` finds another by its file name (with
or without ``.ssd``) or by the ``name`` of its SystemStructureDescription, and a package that
has .ssd files but no SystemStructure.ssd needs that choice (:func:`default_ssd` lists them).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from flexobs.cosim.archive import MAX_DESCRIPTION_BYTES, check_member
from flexobs.cosim.xsd import parse_xml
from flexobs.errors import SSPError

__all__ = ["choose_ssd", "default_ssd", "ssd_names"]


def ssd_names(path: Path) -> list[str]:
    """The .ssd files at the top of a package (archive or directory)."""
    if path.is_dir():
        return sorted(p.name for p in path.glob("*.ssd"))
    try:
        with zipfile.ZipFile(path) as zf:
            return sorted(n for n in zf.namelist() if n.endswith(".ssd") and "/" not in n)
    except (zipfile.BadZipFile, OSError):
        return []  # the unpacker says what is wrong with the archive


def default_ssd(path: Path) -> str:
    """SystemStructure.ssd; an archive without one but with other .ssd files needs a choice."""
    names = ssd_names(path)
    if names and "SystemStructure.ssd" not in names:
        raise SSPError(
            f"{path} has no SystemStructure.ssd; choose one of its systems with system= "
            f"(--system): {', '.join(names)}"
        )
    return "SystemStructure.ssd"


def choose_ssd(path: Path, system: str) -> str:
    """The .ssd that ``system`` names: a file name (with or without .ssd) or the name
    attribute of a SystemStructureDescription."""
    names = ssd_names(path)
    for candidate in (system, f"{system}.ssd"):
        if candidate in names:
            return candidate
    by_name = []
    for n in names:
        data = (path / n).read_bytes() if path.is_dir() else _read_member(path, n)
        try:
            root = parse_xml(data, n)
        except SSPError:
            continue
        if root.get("name") == system:
            by_name.append(n)
    if len(by_name) == 1:
        return by_name[0]
    if len(by_name) > 1:
        raise SSPError(
            f"{path}: system {system!r} is the name of {', '.join(by_name)}: give the file"
        )
    raise SSPError(f"{path}: no system {system!r}; its .ssd files: {', '.join(names) or 'none'}")


def _read_member(archive: Path, name: str) -> bytes:
    check_member(archive, name, f"SSP {archive.name}", MAX_DESCRIPTION_BYTES)
    with zipfile.ZipFile(archive) as zf:
        return zf.read(name)
