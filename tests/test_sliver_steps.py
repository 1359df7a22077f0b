"""Sliver steps (issue 27 part 3): an importer that keeps its time as ``t += h`` in floating point
lands a rounding remainder short of its stop time (100 s of Ts = 400 us: 1.797e-10 s short) and
steps that remainder. The FMI 2 and fixed-step FMI 3 FMUs accept such a doStep as a no-op (no
tick, outputs unchanged, a debug line); a step that is more than a rounding remainder and no
whole number of Ts is refused as before (fmus/common/fmu_step.c, ``run_ticks``)."""

from __future__ import annotations

import pytest
from fmpy.fmi1 import FMICallException
from fmu_driver import Driver

from flexobs.fmu.build import FMI3_FIXED

TS = 4e-4
STOP = 100.0
MODELS = ("Plant", "Observer", "DisturbanceObserver", "Excitation")
FLAVOURS = (2, FMI3_FIXED)
INPUTS = {"Plant": {"Iref2": 0.1}, "Observer": {"Iref2": 0.1, "q2m": 0.01}}


def _started(fmu, name: str, flavour, stop: float = STOP) -> Driver:
    d = Driver(fmu(name, flavour))
    d.set(INPUTS.get(name, {}))
    if d.version == 3:
        d.fmu.enterInitializationMode(startTime=0.0, stopTime=stop)
    else:
        d.fmu.setupExperiment(startTime=0.0, stopTime=stop)
        d.fmu.enterInitializationMode()
    d.fmu.exitInitializationMode()
    return d


@pytest.mark.parametrize("flavour", FLAVOURS)
@pytest.mark.parametrize("name", MODELS)
def test_a_100_s_loop_of_t_plus_h_ends_with_a_sliver_step_accepted(fmu, name, flavour):
    """The importer's loop: h = min(Ts, stop - t); doStep(t, h); t += h, until t = stop. Its
    last step is the remainder 1.797e-10 s; the FMU takes it without a tick and its outputs
    stay those after the last whole tick."""
    d = _started(fmu, name, flavour)
    step = d.fmu.doStep
    t, steps, last = 0.0, 0, 0.0
    while t < STOP:
        h = min(TS, STOP - t)
        step(t, h)  # fmpy raises FMICallException on anything but OK
        t += h
        steps += 1
        if steps == 250_000:
            before = d.get(d.outputs)
        last = h
    assert steps == 250_001 and t == STOP
    assert 0.0 < last < 1e-9  # the sliver this loop exists to send (1.797e-10 s)
    assert d.get(d.outputs) == before
    d.free()


K = 1000  # ticks before the sliver: at t = 0.4 s the time tolerance is 4e-10 s
SLIVER = 1.7969625787372934e-10  # the remainder of the 100-s loop above


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_a_sliver_is_a_logged_no_op_and_the_next_tick_is_the_same(fmu, flavour):
    """A sliver between two ticks changes nothing: the run with it gives the bits of the run
    without it, and the debug log says why no tick ran."""
    runs = []
    for sliver in (False, True):
        d = _started(fmu, "Plant", flavour)
        d.fmu.setDebugLogging(True, [])
        t = 0.0
        for k in range(K + 3):
            if sliver and k == K:
                out = d.get(d.outputs)
                d.fmu.doStep(t, SLIVER)
                assert d.get(d.outputs) == out
            d.fmu.doStep(t, TS)
            t = (k + 1) * TS
        runs.append(d.get(d.outputs))
        if sliver:
            assert any("a rounding remainder, no tick" in m for m in d.messages)
        d.free()
    assert runs[0] == runs[1]


@pytest.mark.parametrize("h", [2e-9, 1e-6, 1e-4])
@pytest.mark.parametrize("flavour", FLAVOURS)
def test_more_than_a_rounding_remainder_is_refused_as_before(fmu, flavour, h):
    d = _started(fmu, "Plant", flavour)
    for k in range(K):
        d.fmu.doStep(k * TS, TS)
    with pytest.raises(FMICallException):
        d.fmu.doStep(K * TS, h)
    reason = "differs from the fixed" if flavour == 2 else "is not a whole multiple"
    assert any(reason in m for m in d.messages), d.messages
    d.free()


PYTHONFMU_CASE = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, K, TS, SLIVER = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
d = extract(fmu)
md = read_model_description(d)
vr = {v.name: v.valueReference for v in md.modelVariables}
out = [vr[v.name] for v in md.modelVariables if v.causality == "output"]
s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier)
s.instantiate()
s.setReal([vr["Iref2"]], [0.1])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
for k in range(K):
    s.doStep(k * TS, TS)
before = s.getReal(out)
s.doStep(K * TS, SLIVER)
after = s.getReal(out)
s.doStep(K * TS, TS)
try:
    s.doStep((K + 1) * TS, 1e-6)
    refused = False
except Exception:
    refused = True
print(json.dumps([before == after, refused]))
"""


def test_the_pythonfmu_plant_takes_a_sliver_as_the_c_flavours_do(built_fmus):
    """The pythonfmu flavour (FMI 2) too, in a fresh process (see test_pythonfmu.py)."""
    import json
    import subprocess
    import sys

    fmu = str(built_fmus["Plant"]["py"])
    args = [sys.executable, "-c", PYTHONFMU_CASE, fmu, str(K), repr(TS), repr(SLIVER)]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [True, True]
