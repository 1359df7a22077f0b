"""The Observer FMU as the LPV observer (issue 18): the input q3m, the tables and the second input
clock `schedule` against flexobs.reference.lpv_observer, in every native flavour.

FMI 3 with clocks: the driver (tests/fmu_driver.py) activates `schedule` before `tick` at every
25th tick, as our master does; FMI 2 and FMI 3 without clocks run the schedule inside the tick.
Bit for bit, like tests/test_fmus.py.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmu_driver import SCHEDULE_TICKS, VR_TICK, Driver
from test_fmus import VERSIONS, close

from flexobs.design import design_observer
from flexobs.design.fmu_parameters import (
    LPV_POINTS_MAX,
    lpv_observer_parameters,
    observer_parameters,
)
from flexobs.model.params import NOMINAL
from flexobs.reference import run_observer
from flexobs.reference.lpv_observer import SCHEDULE_TICKS as REFERENCE_SCHEDULE_TICKS
from flexobs.reference.lpv_observer import LPVObserver
from flexobs.reference.two_axis_runs import run_lpv_observer

K = 2500  # 1 s of the two-axis run: 100 schedules while q3 swings
OUT = ["dq2_hat", "q2m_hat", "e"]


def _run(fmu, version, params, run, k=K):
    d = Driver(fmu("Observer", version), outputs=OUT)
    d.initialize(params)
    got = np.array(
        [
            d.tick({"Iref2": float(run.Iref2[i]), "q2m": float(run.q2m[i]), "q3m": run.q3m[i]})
            for i in range(k)
        ]
    )
    d.free()
    return got


def test_the_driver_and_the_reference_share_the_period():
    assert SCHEDULE_TICKS == REFERENCE_SCHEDULE_TICKS


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("method", ["linear", "nearest"])
@pytest.mark.parametrize("variant", ["4L+coulomb", "6L+coulomb", "6K+coulomb"])
def test_lpv_observer_fmu_equals_reference(
    fmu, version, method, variant, lpv_designs, two_axis_run
):
    _, run = two_axis_run
    lpv = lpv_designs[variant]
    ref = run_lpv_observer(LPVObserver(lpv, method), run.Iref2[:K], run.q2m[:K], run.q3m[:K])
    got = _run(fmu, version, lpv_observer_parameters(lpv, method), run)
    assert close(got[:, 0], ref.dq2_hat)
    assert close(got[:, 1], ref.q2m_hat)
    assert close(got[:, 2], ref.e)
    # the schedule mattered: the fixed design's estimate differs
    fixed = run_observer(design_observer(variant, NOMINAL), run.Iref2[:K], run.q2m[:K])
    assert not np.array_equal(fixed.dq2_hat, ref.dq2_hat)


@pytest.mark.parametrize("version", VERSIONS)
def test_lpv_off_ignores_q3m_and_the_tables(fmu, version, lpv_designs, two_axis_run):
    """lpv = false: today's observer to the bit, whatever q3m and the tables hold."""
    _, run = two_axis_run
    lpv = lpv_designs["6L+coulomb"]
    params = {**lpv_observer_parameters(lpv), "lpv": False}
    d = lpv.designs[lpv.grid.count // 2]
    ref = run_observer(d, run.Iref2[:500], run.q2m[:500])
    got = _run(fmu, version, {**params, **observer_parameters(d)}, run, k=500)
    assert close(got[:, 0], ref.dq2_hat)
    assert close(got[:, 2], ref.e)


def test_schedule_clock_declared_with_its_order(fmu):
    u = fmu("Observer", 3)
    clock = u.vars["schedule"]
    assert clock.type == "Clock" and clock.causality == "input"
    assert "handled first" in clock.description
    assert [c.name for c in u.vars["q3m"].clocks] == ["tick", "schedule"]
    # the outputs are the tick's only
    assert [c.name for c in u.vars["dq2_hat"].clocks] == ["tick"]
    d = Driver(u, outputs=OUT)
    d.initialize()
    vrs = (ctypes.c_uint32 * 2)(clock.valueReference, VR_TICK)
    intervals, qualifiers = (ctypes.c_double * 2)(), (ctypes.c_int * 2)()
    d.fmu.getIntervalDecimal(vrs, intervals, qualifiers)
    assert list(intervals) == [0.01, 0.0004]
    d.free()
    assert fmu("Observer", 2).schedule_vr is None
    assert fmu("Observer", "fmi3-fixed").schedule_vr is None


def test_schedule_after_the_ticks_update_or_off_period_is_refused(fmu):
    u = fmu("Observer", 3)
    vr = u.schedule_vr
    d = Driver(u, outputs=OUT)
    d.initialize()
    d.fmu.setClock([VR_TICK], [True])
    d.fmu.updateDiscreteStates()  # tick 0 handled: the schedule can no longer come first
    with pytest.raises(FMICallException):
        d.fmu.setClock([vr], [True])
    assert any("before or with 'tick'" in m for m in d.messages), d.messages
    d.free()
    d = Driver(u, outputs=OUT)
    d.initialize()
    d.tick()  # tick 0 (with the schedule), now at tick 1
    d.fmu.enterEventMode()
    with pytest.raises(FMICallException):
        d.fmu.setClock([vr], [True])
    assert any("multiples of 25 Ts" in m for m in d.messages), d.messages
    d.free()


def _refused(fmu, version, params, needle):
    d = Driver(fmu("Observer", version), outputs=OUT)
    with pytest.raises(FMICallException):
        d.initialize(params)
    assert any(needle in m for m in d.messages), d.messages
    d.free()


def _with_entry(params: dict, entry: str, value: float) -> dict:
    """``params`` with one entry of the packed tables (``lpv_tables``) changed, packed by hand
    (flexobs.packed refuses a value that is not finite, and a test must send one)."""
    import base64
    import zlib

    from flexobs.reference.lpv_observer import lpv_table_entries

    entries = lpv_table_entries(params["lpv_tables"])
    entries[entry] = value
    raw = np.array(list(entries.values()), dtype="<f8").tobytes()
    text = f"fxp1:{zlib.crc32(raw):08x}:{base64.b64encode(raw).decode()}"
    return {**params, "lpv_tables": text}


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_tables_are_refused_with_the_reason(fmu, version, lpv_designs):
    good = lpv_observer_parameters(lpv_designs["4L+coulomb"])
    _refused(fmu, version, {**good, "lpv_q3_step": 0.0}, "must increase")
    _refused(fmu, version, {**good, "lpv_q3_step": -0.1}, "must increase")
    _refused(fmu, version, {**good, "lpv_points": LPV_POINTS_MAX + 1}, "lpv_points")
    _refused(fmu, version, {**good, "lpv_points": 1}, "lpv_points")
    _refused(fmu, version, _with_entry(good, "Phi_lpv[3,2,6]", 0.5), "beyond n")
    _refused(fmu, version, _with_entry(good, "L_lpv[29,7]", 1e-3), "beyond n")
    _refused(fmu, version, _with_entry(good, "Gamma1_lpv[2,1]", math.nan), "not finite")
    _refused(fmu, version, {**good, "Ntr3": 0.0}, "Ntr3")


@pytest.mark.parametrize("version", VERSIONS)
def test_nan_q3m_at_run_time_is_refused_and_logged(fmu, version, lpv_designs):
    d = Driver(fmu("Observer", version), outputs=OUT)
    d.initialize(lpv_observer_parameters(lpv_designs["4L+coulomb"]))
    d.tick({"q3m": 0.1})
    d.begin_tick()
    with pytest.raises(FMICallException):
        d.set({"q3m": math.nan})
    assert any("q3m" in m and "not finite" in m for m in d.messages), d.messages
    d.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_replays_the_schedule_bit_identically(fmu, version, lpv_designs, two_axis_run):
    """A state saved between two schedules carries the scheduled matrices and theta(k-1)."""
    _, run = two_axis_run
    d = Driver(fmu("Observer", version), outputs=OUT)
    d.initialize(lpv_observer_parameters(lpv_designs["6K+coulomb"]))

    def ticks(a, b):
        return [
            d.tick({"Iref2": float(run.Iref2[i]), "q2m": float(run.q2m[i]), "q3m": run.q3m[i]})
            for i in range(a, b)
        ]

    ticks(0, 37)
    state = d.fmu.getFMUState()
    first = ticks(37, 90)
    d.fmu.setFMUState(state)
    d.k = 37
    assert ticks(37, 90) == first
    d.fmu.freeFMUState(state)
    d.free()


def test_memoised_validation_still_reports_a_bad_name(built_fmus, tmp_path):
    """tests/fmu_validation.py caches only names that parsed: a bad one fails every time."""
    import zipfile

    from fmu_validation import validate

    src = built_fmus["DisturbanceObserver"][2]
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'name="n_do"', b'name="n do"')
            zout.writestr(item, data)
    assert validate(str(src)) == []
    for _ in range(2):
        assert any('"n do"' in p for p in validate(str(bad)))
