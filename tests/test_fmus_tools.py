"""The native FMUs in other people's tools: plain `fmpy simulate` and `fmpy compile`."""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from pythonfmu_case import K_TWO_AXIS, SWEEP, TWO_AXIS_EXCITATION, TWO_AXIS_OUT

from flexobs.design import design_observer
from flexobs.design.fmu_parameters import observer_parameters
from flexobs.fmu.build import FMI3_FIXED
from flexobs.model.params import NOMINAL
from flexobs.reference import Excitation, Plant, run_observer, run_plant
from flexobs.reference.two_axis_plant import TwoAxisPlant
from flexobs.reference.two_axis_runs import run_two_axis_plant
from flexobs.ssp.system import excitation_parameters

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


@pytest.mark.parametrize("variant", ["6L+coulomb", "7K+coulomb-enc"])
def test_fmpy_simulate_observer_with_an_input_file(built_fmus, tmp_path, variant):
    """The Observer driven by a recorded log (Iref2, q2m) as fmpy's input file; with Eq. (27)
    at the estimate, and at the encoder's velocity (issue 17: q2m(k-1) kept across fmpy's
    steps)."""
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

    d = design_observer(variant, NOMINAL)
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


def test_fmpy_simulate_two_axis_excitation_and_plant(built_fmus, tmp_path):
    """Both axes moving (issue 18) in plain fmpy simulate, FMI 2: the Excitation with its
    axis-3 sweep, its Iref2 and Iref3 written to a CSV file, the file as the Plant's input
    (axis3_moving): every output equals the reference's two-axis run to the bit."""
    from fmpy.util import read_csv

    exc = simulate_fmu(
        str(built_fmus["Excitation"][2]),
        stop_time=K_TWO_AXIS * TS,
        output_interval=TS,
        start_values=excitation_parameters(TWO_AXIS_EXCITATION, SWEEP),
        output=["Iref2", "Iref3"],
    )
    ex = Excitation(TWO_AXIS_EXCITATION, axis3=SWEEP)
    assert np.array_equal(exc["Iref3"], ex.current3(np.arange(len(exc))))
    log = tmp_path / "currents.csv"
    _write_csv(log, {"time": exc["time"], "Iref2": exc["Iref2"], "Iref3": exc["Iref3"]})
    res = simulate_fmu(
        str(built_fmus["Plant"][2]),
        stop_time=K_TWO_AXIS * TS,
        output_interval=TS,
        input=read_csv(str(log)),
        start_values={"axis3_moving": True},
        output=TWO_AXIS_OUT,
    )
    plant = TwoAxisPlant(NOMINAL, axis3_moving=True)
    ref = run_two_axis_plant(plant, stop_time=len(res) * TS, excitation=ex)
    assert np.degrees(np.ptp(ref.q3)) > 60.0
    for name in TWO_AXIS_OUT:
        assert np.array_equal(res[name], getattr(ref, name)), name


def _write_csv(path, columns: dict) -> None:
    np.savetxt(
        path,
        np.column_stack(list(columns.values())),
        delimiter=",",
        header=",".join(columns),
        comments="",
        fmt="%.17g",
    )


def _at_fmi2_points(fixed, fmi2, names, skip_after_event=()):
    """Every row fmpy recorded from the FMI 3 flavour equals the FMI 2 row of its time.

    With use_event_mode, fmpy records each communication point twice: after fmi3DoStep (the
    inputs of the step still set, as in FMI 2) and after the Event Mode where it set the new
    inputs; outputs that depend on an input at the same tick (``skip_after_event``) differ in
    the second record, by design, and are compared in the first only."""
    index = {t: i for i, t in enumerate(fmi2["time"])}
    assert len(index) == len(fmi2)
    rows = [index[t] for t in fixed["time"]]  # KeyError: a time FMI 2 has no row for
    assert sorted(set(rows)) == list(range(len(fmi2)))
    first = np.r_[True, fixed["time"][1:] != fixed["time"][:-1]]
    for name in names:
        keep = first if name in skip_after_event else np.ones(len(fixed), bool)
        assert np.array_equal(fixed[name][keep], fmi2[name][np.array(rows)[keep]]), name


@pytest.mark.parametrize("use_event_mode", [False, True])
def test_fmpy_simulate_fmi3_fixed_plant_equals_fmi2(built_fmus, tmp_path, use_event_mode):
    """The FMI 3 flavour without clocks under plain fmpy.simulate_fmu (its FMI 3 path, with and
    without Event Mode), driven by the Excitation's signal from an input file, gives the FMI 2
    flavour's outputs to the bit at every communication point (encoder quantised: 20 bits)."""
    from fmpy.util import read_csv

    log = tmp_path / "iref2.csv"
    _write_csv(log, {"time": np.arange(K + 1) * TS, "Iref2": Excitation().current(range(K + 1))})
    out = ["q2m", "dq2", "dq3", "dq2m", "tau_f"]
    kw = dict(stop_time=K * TS, output_interval=TS, input=read_csv(str(log)), output=out)
    fmi2 = simulate_fmu(str(built_fmus["Plant"][2]), **kw)
    fixed = simulate_fmu(str(built_fmus["Plant"][FMI3_FIXED]), use_event_mode=use_event_mode, **kw)
    assert len(fixed) == (2 if use_event_mode else 1) * K + 1
    _at_fmi2_points(fixed, fmi2, out)
    assert np.ptp(fmi2["q2m"]) > 0


@pytest.mark.parametrize("use_event_mode", [False, True])
def test_fmpy_simulate_fmi3_fixed_observer_equals_fmi2(built_fmus, tmp_path, use_event_mode):
    """The Observer without clocks fed Iref2 and q2m from a file, under fmpy.simulate_fmu, equals
    the FMI 2 flavour at every communication point; after the Event Mode in which fmpy sets the
    inputs of t_k, e is the reference's e(k) = q2m(k) - q2m_hat(k)."""
    from fmpy.util import read_csv

    pr = run_plant(Plant(NOMINAL, encoder_bits=20), Excitation().current(np.arange(K + 1)))
    log = tmp_path / "log.csv"
    _write_csv(log, {"time": pr.t, "Iref2": pr.Iref2, "q2m": pr.q2m})
    d = design_observer("6L+coulomb", NOMINAL)
    out = ["dq2_hat", "q2m_hat", "e"]
    kw = dict(
        stop_time=K * TS,
        output_interval=TS,
        input=read_csv(str(log)),
        start_values=observer_parameters(d),
        output=out,
    )
    fmi2 = simulate_fmu(str(built_fmus["Observer"][2]), **kw)
    fixed = simulate_fmu(
        str(built_fmus["Observer"][FMI3_FIXED]), use_event_mode=use_event_mode, **kw
    )
    _at_fmi2_points(fixed, fmi2, out, skip_after_event={"e"})
    ref = run_observer(d, pr.Iref2, pr.q2m)
    assert np.array_equal(fmi2["dq2_hat"], ref.dq2_hat[: len(fmi2)])
    if use_event_mode:
        after = np.r_[fixed["time"][1:] != fixed["time"][:-1], True]
        assert np.array_equal(fixed["e"][after], ref.e[: len(fmi2)])


def test_fmpy_default_interval_steps_whole_ticks_with_the_inputs_held(built_fmus, tmp_path):
    """Without output_interval fmpy picks fixedInternalStepSize = Ts, doubled until at most 1000
    steps: here 4 Ts, so every fmi3DoStep runs 4 ticks with the input of its start held.  That
    is the FMI 2 flavour stepped tick by tick with the input sampled every 4 Ts and held."""
    from fmpy.util import read_csv

    t = np.arange(K + 1) * TS
    u = Excitation().current(range(K + 1))
    _write_csv(tmp_path / "u.csv", {"time": t, "Iref2": u})
    _write_csv(tmp_path / "held.csv", {"time": t[::4], "Iref2": u[::4]})
    out = ["q2m", "dq2", "tau_f"]
    fixed = simulate_fmu(
        str(built_fmus["Plant"][FMI3_FIXED]),
        stop_time=K * TS,
        input=read_csv(str(tmp_path / "u.csv")),
        output=out,
    )
    assert np.allclose(np.diff(fixed["time"]), 4 * TS, rtol=1e-9, atol=0)
    fmi2 = simulate_fmu(
        str(built_fmus["Plant"][2]),
        stop_time=K * TS,
        output_interval=TS,
        input=read_csv(str(tmp_path / "held.csv")),
        output=out,
    )
    for name in out:
        assert np.array_equal(fixed[name], fmi2[name][::4]), name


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
