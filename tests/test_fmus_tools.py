"""The native FMUs in other people's tools: plain `fmpy simulate` and `fmpy compile`."""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu

from flexobs.design import design_observer
from flexobs.design.fmu_parameters import observer_parameters
from flexobs.model.params import NOMINAL
from flexobs.reference import Excitation, Plant, run_observer, run_plant

K = 2500
TS = 4e-4


def test_fmpy_simulate_excitation_and_plant(built_fmus):
    """fmpy simulate (FMI 2, fixed step Ts) gives the reference's numbers.

    fmpy records the outputs after each step at the new time, with the inputs of the previous
    communication point still applied; the Excitation and the Plant outputs depend on no input
    at the same tick, so the record equals the reference tick by tick."""
    exc = simulate_fmu(
        str(built_fmus["Excitation"][2]), stop_time=K * TS, output_interval=TS, output=["Iref2"]
    )
    ref = Excitation().current(np.arange(len(exc)))
    assert np.array_equal(exc["Iref2"], ref)
    u = np.zeros(K + 1, dtype=[("time", float), ("Iref2", float)])
    u["time"] = np.arange(K + 1) * TS
    u["Iref2"] = Excitation().current(np.arange(K + 1))
    res = simulate_fmu(
        str(built_fmus["Plant"][2]),
        stop_time=K * TS,
        output_interval=TS,
        input=u,
        start_values={"encoder_bits": 0},
        output=["q2m", "dq2", "tau_f"],
    )
    pr = run_plant(Plant(NOMINAL, encoder_bits=0), u["Iref2"][: len(res)])
    for name in ("q2m", "dq2", "tau_f"):
        assert np.array_equal(res[name], getattr(pr, name)), name


def test_fmpy_simulate_observer_with_an_input_file(built_fmus, tmp_path):
    """The Observer driven by a recorded log (Iref2, q2m) as fmpy's input file."""
    pr = run_plant(Plant(NOMINAL, encoder_bits=0), Excitation().current(np.arange(K + 1)))
    log = tmp_path / "log.csv"
    np.savetxt(
        log,
        np.column_stack([pr.t, pr.Iref2, pr.q2m]),
        delimiter=",",
        header="time,Iref2,q2m",
        comments="",
        fmt="%.17g",
    )
    from fmpy.util import read_csv

    d = design_observer("6L+coulomb", NOMINAL)
    start = {k: v for k, v in observer_parameters(d).items()}
    res = simulate_fmu(
        str(built_fmus["Observer"][2]),
        stop_time=K * TS,
        output_interval=TS,
        input=read_csv(str(log)),
        start_values=start,
        output=["dq2_hat"],
    )
    ref = run_observer(d, pr.Iref2, pr.q2m)
    assert np.array_equal(res["dq2_hat"], ref.dq2_hat[: len(res)])


@pytest.mark.parametrize("version", [3, 2])
def test_source_fmu_rebuilds_with_fmpy_compile(built_fmus, tmp_path, version):
    """The Plant's sources/ (framework, model, fx_math.h, generated files) rebuild with fmpy's
    own build (what `fmpy compile` calls) into a binary that gives the same bits."""
    from fmpy import extract
    from fmpy.build import build_platform_binary

    with zipfile.ZipFile(built_fmus["Plant"][version]) as z:
        names = z.namelist()
    assert "sources/fx_math.h" in names and "sources/model.c" in names
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    directory = extract(str(built_fmus["Plant"][version]), unzipdir=str(tmp_path / "fmu"))
    shutil.rmtree(f"{directory}/binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(directory, build_dir=str(tmp_path / "build"))
    from fmpy import read_model_description
    from fmu_driver import Driver, Unzipped

    rebuilt = Unzipped.__new__(Unzipped)
    rebuilt.dir, rebuilt.md = directory, read_model_description(directory)
    rebuilt.version = version
    rebuilt.vars = {v.name: v for v in rebuilt.md.modelVariables}
    iref2 = Excitation().current(np.arange(300))
    rows = []
    for u in (rebuilt, Unzipped(built_fmus["Plant"][version], tmp_path / "orig")):
        d = Driver(u, outputs=["q2m", "dq2", "tau_f"])
        d.initialize({"encoder_bits": 0})
        rows.append([d.tick({"Iref2": float(i)}) for i in iref2])
        d.free()
    assert rows[0] == rows[1]
