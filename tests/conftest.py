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
def two_axis_run():
    """(excitation, run): 2 s of the two-axis scenario (multisine on axis 2, the axis-3 sweep,
    seed 0), shared by the two-axis plant and LPV tests."""
    from flexobs.reference import Excitation, ExcitationConfig
    from flexobs.reference.axis3_sweep import Axis3SweepConfig
    from flexobs.reference.two_axis_plant import TwoAxisPlant
    from flexobs.reference.two_axis_runs import run_two_axis_plant

    ex = Excitation(ExcitationConfig(seed=0), axis3=Axis3SweepConfig(seed=0))
    plant = TwoAxisPlant(NOMINAL, axis3_moving=True)
    return ex, run_two_axis_plant(plant, stop_time=2.0, excitation=ex)


@pytest.fixture(scope="session")
def friction_log_csv(tmp_path_factory):
    """The CSV log of the default 5-speed friction experiment (nominal plant, 20-bit encoder,
    Sec. 5.3), run once per session for the identification tests and the identify CLI's."""
    from flexobs.identify.experiment import run_friction_experiment, write_csv

    path = tmp_path_factory.mktemp("friction") / "friction_experiment_nominal.csv"
    write_csv(path, run_friction_experiment(NOMINAL).columns())
    return path


@pytest.fixture(scope="session")
def lpv_designs():
    """The LPV designs (default grid, nominal parameters) of 4L, 6L and 6K with Coulomb
    compensation, designed once per session."""
    from flexobs.design.lpv import design_lpv

    return {v: design_lpv(v, NOMINAL) for v in ("4L+coulomb", "6L+coulomb", "6K+coulomb")}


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
    """The .ssp archives of the Co-Simulation flavours, packaged once from the session's FMUs
    (``two-axis-<flavour>``: the two-axis systems)."""
    from flexobs.ssp.product import COSIM_FLAVOURS, ssp_folder
    from flexobs.ssp.system import package_ssp

    out = built_fmus["_dir"]
    ssps = {
        flavour: package_ssp(out / f"flexobs-{flavour}.ssp", out / flavour, ssp_folder())
        for flavour in COSIM_FLAVOURS
    }
    for flavour in COSIM_FLAVOURS:  # the two-axis systems: the same FMUs, two-axis.ssd
        ssps[f"two-axis-{flavour}"] = package_ssp(
            out / f"flexobs-two-axis-{flavour}.ssp", out / flavour, ssp_folder(), "two-axis.ssd"
        )
    return ssps
