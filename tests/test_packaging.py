"""The wheel's package list (pyproject.toml) covers the tree: a folder missing there is dropped
from the wheel, and the installed product then cannot build or run (issue 12)."""

from __future__ import annotations

import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]


def _config() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_folder_is_listed():
    cfg = _config()
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(REPO / "src").parts)
        for p in (REPO / "src" / "flexobs").rglob("__init__.py")
    }
    for mapped, folder in cfg["package-dir"].items():
        if not mapped:
            continue
        for d in [REPO / folder, *(p for p in (REPO / folder).rglob("*") if p.is_dir())]:
            if d.name == "__pycache__":
                continue
            found.add(".".join([mapped, *d.relative_to(REPO / folder).parts]))
    assert found - listed == set(), "add these to [tool.setuptools] packages"
    assert listed - found == set(), "these listed packages do not exist"


def test_the_shipped_folders_are_mapped_into_flexobs_data():
    assert {k: v for k, v in _config()["package-dir"].items() if k} == {
        "flexobs.data.fmus": "fmus",
        "flexobs.data.ssp": "ssp",
        "flexobs.data.experiments": "experiments",
    }


def test_shipped_folder_is_the_installed_data():
    from flexobs.data import shipped_folder

    assert (shipped_folder("fmus") / "common" / "fmu_core.c").is_file()
    assert (shipped_folder("ssp") / "SystemStructure.ssd").is_file()
    assert (shipped_folder("experiments") / "simulation.toml").is_file()
