"""Multi-rate co-simulation (issue 24 part 2, ARCHITECTURE Sec. 5): FMUs of 0.4, 2 and 10 ms
(C, compiled here) and a pythonfmu gain with a 2 ms DefaultExperiment, against a plain-Python
loop over fmpy that states the semantics on its own; the native engine bit for bit the Python
one; start time; an FMU that asks to terminate; the base step's checks."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.rate import build_rate_fmu
from cosim_fixtures.support import Comp, FmuSet, patch_fmu, session_fmus, ssd, write_ssp

from flexobs.cosim import Master
from flexobs.cosim.timebase import time_base
from flexobs.errors import SSPError

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")

TS = 0.0004
STEPS = {"F": 0.0004, "M": 0.002, "S": 0.01, "G": 0.002}
# F.y -> G.u (G feeds through: y = k u + c) -> S.u;  S.y -> M.u;  M.y -> F.u
CONNECTIONS = [("F.y", "G.u"), ("G.y", "S.u"), ("S.y", "M.u"), ("M.y", "F.u")]
RECORD = ["F.y", "M.y", "S.y", "G.y", "F.n", "M.n", "S.n"]
PARAMS = {"F": {"a": 0.9}, "M": {"a": 0.7}, "S": {"a": 0.3}, "G": {"k": 2.0, "c": 0.1}}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory, fmus: FmuSet) -> tuple[Path, dict]:
    d = tmp_path_factory.mktemp("multirate")
    files = {
        f"resources/{c}.fmu": build_rate_fmu(d / f"{c}.fmu", STEPS[c]) for c in ("F", "M", "S")
    }
    files["resources/G.fmu"] = patch_fmu(fmus.gain, d / "G.fmu", step_size=STEPS["G"])
    rate = [("u", "input"), ("y", "output"), ("n", "output")]
    comps = [Comp(c, f"resources/{c}.fmu", rate) for c in ("F", "M", "S")]
    comps.append(Comp("G", "resources/G.fmu", [("u", "input"), ("y", "output")]))
    return write_ssp(d / "multirate.ssp", ssd(comps, CONNECTIONS), files), files


def oracle(files: dict, n: int, t0: float = 0.0) -> dict[str, np.ndarray]:
    """The semantics in plain Python over fmpy's FMU2Slave: at tick k a component of m base
    steps is active when k % m == 0; an active one has its outputs read and its inputs set
    (from the held values, in the order the dependencies force), then every active one whose
    step ends by the stop time steps from t0 + k Ts by m Ts; in between outputs hold."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    slaves, vr, m = {}, {}, {}
    for c in ("F", "M", "S", "G"):
        path = files[f"resources/{c}.fmu"]
        md = read_model_description(path)
        s = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(path),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=c,
        )
        s.instantiate()
        vr[c] = {v.name: v.valueReference for v in md.modelVariables}
        for name, value in PARAMS[c].items():
            s.setReal([vr[c][name]], [value])
        s.setupExperiment(startTime=t0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        slaves[c], m[c] = s, round(STEPS[c] / TS)
    held: dict[str, float] = {}
    out = {name: np.zeros(n) for name in RECORD}

    def get(c: str, name: str, integer: bool = False) -> None:
        f = slaves[c].getInteger if integer else slaves[c].getReal
        held[f"{c}.{name}"] = f([vr[c][name]])[0]

    def put(c: str, src: str) -> None:
        slaves[c].setReal([vr[c]["u"]], [held[src]])

    for k in range(n):
        on = {c for c in slaves if k % m[c] == 0}
        for c in ("F", "M", "S"):  # outputs without feed-through first
            if c in on:
                get(c, "y")
                get(c, "n", integer=True)
        if "G" in on:
            put("G", "F.y")
        if "M" in on:
            put("M", "S.y")
        if "F" in on:
            put("F", "M.y")
        if "G" in on:
            get("G", "y")
        if "S" in on:
            put("S", "G.y")
        for name in RECORD:
            out[name][k] = held[name]
        for c in ("F", "M", "S", "G"):
            if c in on and k + m[c] <= n:
                slaves[c].doStep(
                    currentCommunicationPoint=t0 + k * TS, communicationStepSize=m[c] * TS
                )
    for s in slaves.values():
        s.terminate()
        s.freeInstance()
    return out


@pytest.mark.parametrize("stop_time, t0", [(0.05, 0.0), (0.0496, 0.0), (0.15, 0.1)])
def test_multirate_equals_the_plain_loop_and_native_the_python_engine(system, stop_time, t0):
    path, files = system
    n = round((stop_time - t0) / TS)
    want = oracle(files, n, t0)
    with Master(path, record=RECORD, extra_parameters=PARAMS, start_time=t0) as m:
        assert m.tick == TS and dict(m.time_base.steps) == {"M": 5, "S": 25, "G": 5}
        py = m.run(stop_time)
        native = m.run(stop_time, engine="native")
    np.testing.assert_array_equal(py["time"], t0 + np.arange(n) * TS)
    for name in RECORD:
        np.testing.assert_array_equal(py[name], want[name], err_msg=name)
        np.testing.assert_array_equal(native[name], py[name], err_msg=name)
    # the 10 ms FMU stepped once per 25 ticks, and never past the stop time
    assert py["S.n"][-1] == (n - 1) // 25 and py["F.n"][-1] == n - 1
    assert np.all(np.diff(py["S.y"][1:25]) == 0)  # outputs hold between its steps


def test_base_step_given_and_component_steps(system):
    path, files = system
    # a finer base step: every component still steps at its own step, so the same samples
    with Master(path, record=RECORD, extra_parameters=PARAMS, step_size=TS / 2) as m:
        fine = m.run(0.02)
    want = oracle(files, 50)
    for name in RECORD:
        np.testing.assert_array_equal(fine[name][::2], want[name], err_msg=name)
    steps = {"S": 0.004}  # the 10 ms FMU at 4 ms instead (it can handle variable steps)
    with Master(path, record=["S.n"], extra_parameters=PARAMS, component_steps=steps) as m:
        assert m.time_base.step_of("S") == 10
        assert m.run(0.04)["S.n"][-1] == 9
    with pytest.raises(SSPError, match=r"the requested step size = 0.0008 s; F .* 0.0004 s is "):
        Master(path, step_size=0.0008)
    with pytest.raises(SSPError, match="step size for 'X': no such component"):
        Master(path, component_steps={"X": 0.01})


def test_no_common_base_step_is_refused_naming_both(system, fmus: FmuSet):
    from flexobs.cosim.description import read_fmu_description

    _, files = system
    d = read_fmu_description(files["resources/F.fmu"], "F")
    from dataclasses import replace

    odd = {"F": d, "X": replace(d, step_size=0.0004 * (1 + 1e-5))}
    with pytest.raises(SSPError, match=r"no common base step of F .* and X \(FMI 2 stepSize\)"):
        time_base(odd)
    three = {"F": d, "Y": replace(d, step_size=0.0010)}
    assert time_base(three).tick == pytest.approx(0.0002, rel=1e-12)


def test_an_fmu_that_asks_to_terminate_ends_the_run_with_the_results_so_far(system):
    path, _ = system
    stopping = {**PARAMS, "M": {**PARAMS["M"], "fail_at": 0.01, "fail_mode": 3}}
    for engine in ("python", "native"):
        with Master(path, record=RECORD, extra_parameters=PARAMS) as m:
            full = m.run(0.02, engine=engine)
        with Master(path, record=RECORD, extra_parameters=stopping) as m:
            r = m.run(0.02, engine=engine)
            assert m.last_run.terminated == "M ended the simulation (fmi2DoStep at t = 0.01 s)"
        assert len(r["time"]) == 26 and r["time"][-1] == pytest.approx(0.01)
        for name in RECORD:  # up to its last completed step, the same as the full run
            np.testing.assert_array_equal(r[name], full[name][:26], err_msg=name)


def test_clocked_fmi3_beside_a_slower_fmi2_fmu(tmp_path: Path, fmus: FmuSet) -> None:
    """The clocked Counter (FMI 3, tick 0.4 ms) feeds a 2 ms C FMU, which feeds a second
    Counter: the clocks set the base step, the 2 ms FMU steps every 5 ticks, and the Counters'
    own outputs equal those of the same chain without it (A runs as before, bit for bit);
    native = python."""
    if fmus.counter3 is None:
        pytest.skip(f"the C Counter could not be built: {fmus.counter_error}")
    from cosim_fixtures.support import COUNTER_CONNECTORS, counter_input

    rate = build_rate_fmu(tmp_path / "R.fmu", 0.002)
    comps = [
        Comp("A", "resources/C3.fmu", COUNTER_CONNECTORS),
        Comp("R", "resources/R.fmu", [("u", "input"), ("y", "output"), ("n", "output")]),
        Comp("B", "resources/C3.fmu", COUNTER_CONNECTORS),
    ]
    conns = [("A.y", "R.u"), ("R.y", "B.u")]
    files = {"resources/C3.fmu": fmus.counter3, "resources/R.fmu": rate}
    mixed = write_ssp(tmp_path / "mixed.ssp", ssd(comps, conns), files)
    alone = write_ssp(tmp_path / "alone.ssp", ssd(comps[:1]), files)
    n = 100
    u = counter_input(n)
    record = ["A.y", "A.acc", "R.y", "R.n", "B.y"]
    with Master(mixed, record=record, input_override={"A.u": u}) as m:
        assert m.tick == TS and dict(m.time_base.steps) == {"R": 5}
        py = m.run(n * TS)
        native = m.run(n * TS, engine="native")
    with Master(alone, record=["A.y", "A.acc"], input_override={"A.u": u}) as m:
        single = m.run(n * TS)
    for name in record:
        np.testing.assert_array_equal(native[name], py[name], err_msg=name)
    for name in ("A.y", "A.acc"):
        np.testing.assert_array_equal(py[name], single[name], err_msg=name)
    assert py["R.n"][-1] == 19 and np.all(np.diff(py["R.y"][1:5]) == 0)
    # B's input holds R's output between R's steps: constant over each 5-tick block
    assert len(set(np.round(np.diff(py["B.y"][6:10]), 12))) == 1


def test_unclocked_fmi3_at_five_of_its_internal_steps(tmp_path: Path, fmus: FmuSet) -> None:
    """The fixed-step FMI 3 Counter (fixedInternalStepSize 0.4 ms) told to step at 2 ms:
    fmi3DoStep(t_k, 5 Ts) runs five internal ticks with the input held, so at its steps it
    equals the same FMU at 0.4 ms fed the sample-and-held input; native = python."""
    if fmus.counter3 is None:
        pytest.skip(f"the C Counter could not be built: {fmus.counter_error}")
    from cosim_fixtures.support import COUNTER_CONNECTORS, counter_input

    fixed = fmus.counter3.parent.parent / "fmi3-fixed" / "Counter.fmu"
    files = {"resources/C2.fmu": fmus.counter2, "resources/F.fmu": fixed}
    comps = [Comp("A", "resources/C2.fmu", COUNTER_CONNECTORS),
             Comp("F", "resources/F.fmu", COUNTER_CONNECTORS)]  # fmt: skip
    chain = write_ssp(tmp_path / "chain.ssp", ssd(comps, [("A.y", "F.u")]), files)
    alone = write_ssp(tmp_path / "alone.ssp", ssd(comps[1:]), files)
    n = 100
    u = counter_input(n)
    record = ["A.y", "F.y", "F.count", "F.z_out"]
    with Master(chain, record=record, input_override={"A.u": u},
                component_steps={"F": 0.002}) as m:  # fmt: skip
        assert dict(m.time_base.steps) == {"F": 5}
        py = m.run(n * TS)
        native = m.run(n * TS, engine="native")
    for name in record:
        np.testing.assert_array_equal(native[name], py[name], err_msg=name)
    held = np.repeat(py["A.y"][::5], 5)
    with Master(alone, record=record[1:], input_override={"F.u": held}) as m:
        single = m.run(n * TS)
    for name in record[1:]:
        np.testing.assert_array_equal(py[name][::5], single[name][::5], err_msg=name)
    assert list(py["F.count"][:11]) == [0] * 5 + [5] * 5 + [10]
