"""Shared fixtures: one plant run per session serves every observer test."""

from __future__ import annotations

import pytest

from flexobs.model.params import NOMINAL
from flexobs.reference import Plant, run_plant


@pytest.fixture(scope="session")
def multisine_run():
    """2 s of the paper's multisine scenario (20-bit encoder, seed 0)."""
    return run_plant(Plant(NOMINAL), stop_time=2.0)


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """The four product FMUs in every flavour (FMI 3, FMI 2, FMI 3 without clocks, pythonfmu),
    built once per test session."""
    from flexobs.fmu.build import build_fmus
    from flexobs.fmu.pythonfmu.build import build_pythonfmus

    out = tmp_path_factory.mktemp("fmus")
    built = build_fmus(out)
    for name, path in build_pythonfmus(out).items():
        built[name]["py"] = path
    built["_dir"] = out
    return built


@pytest.fixture(scope="session")
def fmu(built_fmus, tmp_path_factory):
    """fmu(name, flavour) -> an extracted FMU (extracted once); flavour 3, 2, "fmi3-fixed" or
    "py"."""
    from fmu_driver import Unzipped

    cache = {}

    def get(name: str, version: int | str):
        if (name, version) not in cache:
            where = tmp_path_factory.mktemp(f"{name}_{version}")
            cache[name, version] = Unzipped(built_fmus[name][version], where)
        return cache[name, version]

    return get


@pytest.fixture(scope="session")
def ssps(built_fmus):
    """The four .ssp archives, packaged once from the session's FMUs."""
    from flexobs.ssp.product import FLAVOURS, ssp_folder
    from flexobs.ssp.system import package_ssp

    out = built_fmus["_dir"]
    return {
        flavour: package_ssp(out / f"flexobs-{flavour}.ssp", out / flavour, ssp_folder())
        for flavour in FLAVOURS
    }
