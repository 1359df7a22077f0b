"""The Plant as a Model Exchange FMU, FMI 2.0 and FMI 3.0 (issue 15, item 3).

Checked three ways: fmpy's own ME simulation (CVODE, rtol 1e-9) against the reference plant
with a fine RK4; the ME FMU driven by an RK4 at the CS plant's h = 50 us, which must give the
CS plant's (= the reference's) bits, so the right-hand side and the event instants are the CS
plant's; and the declared ModelStructure against the dependencies the FMU shows.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, instantiate_fmu, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from flexobs.constants import SUBSTEPS, TS
from flexobs.model.params import NOMINAL
from flexobs.reference import Plant, run_plant
from flexobs.reference.excitation import Excitation

VERSIONS = (2, 3)
COUNT = 2.0 * math.pi / 2**20  # one count of the 20-bit encoder [rad]
H = TS / SUBSTEPS


@pytest.fixture(scope="module")
def me_fmus(tmp_path_factory) -> dict[int, str]:
    from flexobs.fmu.model_exchange import build_me_fmus

    built = build_me_fmus(tmp_path_factory.mktemp("me"))
    return {v: str(p) for v, p in built["Plant"].items()}


def _signal(n_ticks: int) -> np.ndarray:
    """Iref2 of the default Excitation (multisine + noise, seed 0) at t_k, as an fmpy input."""
    k = np.arange(n_ticks + 1)
    rows = list(zip(k * TS, Excitation().current(k), strict=True))
    return np.array(rows, dtype=[("time", np.float64), ("Iref2", np.float64)])


@pytest.mark.parametrize("version", VERSIONS)
def test_validates(me_fmus, version):
    assert validate_fmu(me_fmus[version]) == []
    md = read_model_description(me_fmus[version])
    assert md.modelExchange is not None and md.coSimulation is None
    assert md.numberOfContinuousStates == 6
    assert [d.variable.derivative.name for d in md.derivatives] == [
        "dq2",
        "dq3",
        "dq2m",
        "q2",
        "q3",
        "q2m_c",
    ]


@pytest.fixture(scope="module")
def fine_reference():
    """1 s of the default scenario, the reference plant with RK4 at h = 12.5 us (32 per tick)
    and at the CS plant's h = 50 us."""
    n = 2500
    u = _signal(n)["Iref2"]
    return run_plant(Plant(NOMINAL, substeps=32), u), run_plant(Plant(NOMINAL), u)


@pytest.mark.parametrize("version", VERSIONS)
def test_cvode_matches_a_fine_rk4_at_the_sample_instants(me_fmus, fine_reference, version):
    """CVODE at rtol 1e-9 vs the reference plant at 32 RK4 sub-steps per tick, 1 s simulated:
    dq2 and the unquantised q2m within 1e-6 of their range, the encoder within one count.
    Measured (2026-12-17): 4.5e-7 and 1.0e-7 of the range, 1 count; the CS plant's 50 us RK4
    is 1.77 counts off the fine reference (unquantised) and 2 counts quantised."""
    fine, cs = fine_reference
    n = len(fine.t)
    r = simulate_fmu(
        me_fmus[version],
        fmi_type="ModelExchange",
        input=_signal(n - 1),
        stop_time=(n - 1) * TS,
        output_interval=TS,
        relative_tolerance=1e-9,
        record_events=False,
        output=["q2m", "dq2", "q2m_c"],
    )
    assert len(r) == n and np.array_equal(r["time"], np.arange(n) * TS)
    for name, ref in (("dq2", fine.dq2), ("q2m_c", fine.q2m_true)):
        assert np.max(np.abs(r[name] - ref)) <= 1e-6 * np.ptp(ref), name
    assert np.max(np.abs(r["q2m"] - fine.q2m)) <= COUNT * (1 + 1e-9)
    # the figure the issue quotes for the CS plant (~1.8 counts at 20 bits): measured 1.77
    cs_counts = np.max(np.abs(cs.q2m_true - fine.q2m_true)) / COUNT
    assert 1.0 < cs_counts < 3.0
    print(
        f"CS plant RK4 (h = 50 us) vs fine: {cs_counts:.2f} counts; FMI {version} ME: "
        f"{np.max(np.abs(r['q2m_c'] - fine.q2m_true)) / COUNT:.3f} counts"
    )


class _ME:
    """An ME instance through fmpy's low-level API, the same calls for FMI 2 and FMI 3."""

    def __init__(self, path: str, where, params: dict[str, float]) -> None:
        self.md = read_model_description(path)
        self.v3 = self.md.fmiVersion.startswith("3")
        unzipped = extract(path, unzipdir=str(where))
        self.fmu = instantiate_fmu(unzipped, self.md, fmi_type="ModelExchange")
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.x = np.zeros(6)
        self.dx = np.zeros(6)
        self._px = self.x.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self._pdx = self.dx.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        for name, value in params.items():
            if isinstance(value, int):
                self.set_int(name, value)
            else:
                self.set(name, value)
        self.fmu.exitInitializationMode()

    def set(self, name: str, value: float) -> None:
        setter = self.fmu.setFloat64 if self.v3 else self.fmu.setReal
        setter([self.vr[name]], [value])

    def set_int(self, name: str, value: int) -> None:
        setter = self.fmu.setInt32 if self.v3 else self.fmu.setInteger
        setter([self.vr[name]], [value])

    def get(self, names: list[str]) -> list[float]:
        getter = self.fmu.getFloat64 if self.v3 else self.fmu.getReal
        return getter([self.vr[n] for n in names])

    def update(self) -> float:
        """The event update; returns the next event time."""
        if self.v3:
            *_, defined, t_next = self.fmu.updateDiscreteStates()
        else:
            *_, defined, t_next = self.fmu.newDiscreteStates()
        assert defined
        return t_next

    def states(self) -> np.ndarray:
        self.fmu.getContinuousStates(self._px, 6)
        return self.x.copy()

    def f(self, x: np.ndarray) -> np.ndarray:
        self.x[:] = x
        self.fmu.setContinuousStates(self._px, 6)
        if self.v3:
            self.fmu.getContinuousStateDerivatives(self._pdx, 6)
        else:
            self.fmu.getDerivatives(self._pdx, 6)
        return self.dx.copy()


OPTIONS = {
    "nominal": {},
    "stribeck+link-coulomb+gravity, delay 600 us": {
        "beta_s22": 0.2,
        "v_s22": 3.0,
        "beta_lc22": 1.5,
        "g_sin22": 25.0,
        "g_cos22": 5.0,
        "delay": 0.0006,
    },
    "delay 800 us, encoder noise": {"delay": 0.0008, "noise_std": 2e-5, "seed": 7},
    "torque noise": {"torque_noise_std": 0.05, "seed": 7},
}


@pytest.mark.parametrize("case", OPTIONS)
@pytest.mark.parametrize("version", VERSIONS)
def test_rk4_at_50us_over_the_me_fmu_gives_the_cs_plant_bits(me_fmus, tmp_path, version, case):
    """One right-hand side, one rounding of the delay: the ME FMU's derivatives, integrated
    with the CS plant's RK4 (h = Ts/8, the same order of operations) and its events handled
    where the FMU announces them, reproduce the reference plant (= the CS FMUs) bit for bit,
    with the Stribeck and link-Coulomb options and gravity too."""
    params = OPTIONS[case]
    n = 250
    u = _signal(n)["Iref2"]
    ref_kwargs = {k: v for k, v in params.items() if k in ("beta_s22", "v_s22", "beta_lc22")}
    ref_kwargs |= {
        k: v for k, v in params.items() if k in ("delay", "noise_std", "torque_noise_std", "seed")
    }
    gravity = {k: v for k, v in params.items() if k.startswith("g_")}
    ref = run_plant(Plant(NOMINAL.replace(**gravity), **ref_kwargs), u[:n])
    me = _ME(me_fmus[version], tmp_path, params)
    outputs = ["q2m", "dq2", "dq3", "dq2m", "q2", "q3", "tau_f"]
    got = np.zeros((n, len(outputs)))
    me.set("Iref2", float(u[0]))
    t_event = me.update()  # the tick at t = 0
    got[0] = me.get(outputs)
    me.fmu.enterContinuousTimeMode()
    event_substeps = set()
    for k in range(n):
        for s in range(SUBSTEPS):
            t = k * TS + s * H
            if k > 0 or s > 0:
                assert t <= t_event
            if t == t_event:
                me.fmu.enterEventMode()
                if s == 0:
                    me.set("Iref2", float(u[k]))
                else:
                    event_substeps.add(s)
                t_event = me.update()
                if s == 0:
                    got[k] = me.get(outputs)
                me.fmu.enterContinuousTimeMode()
            x = me.states()
            k1 = me.f(x)
            k2 = me.f(x + 0.5 * H * k1)
            k3 = me.f(x + 0.5 * H * k2)
            k4 = me.f(x + H * k3)
            me.x[:] = x + (H / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            me.fmu.setContinuousStates(me._px, 6)
            me.fmu.setTime((k * TS + (s + 1) * H) if s + 1 < SUBSTEPS else (k + 1) * TS)
    expected = np.column_stack([ref.q2m, ref.dq2, ref.dq3, ref.dq2m, ref.q2, ref.q3, ref.tau_f])
    assert np.array_equal(got, expected)
    # the delayed switch: sub-step 13 mod 8 = 5 (650 us), 12 mod 8 = 4, none for 800 us
    delay_substeps = round(params.get("delay", 0.00065) / H)
    assert event_substeps == ({delay_substeps % SUBSTEPS} - {0})


@pytest.mark.parametrize("version", VERSIONS)
def test_declared_derivative_dependencies_are_the_measured_ones(me_fmus, tmp_path, version):
    """FMI 2.0 Sec. 3.1.3 / FMI 3.0 Sec. 2.4.8: the dependencies of each state derivative on
    the states (and none on the input Iref2, which the FMU only latches at the ticks), found by
    perturbing each state with every option on."""
    params = {"beta_s22": 0.2, "v_s22": 3.0, "beta_lc22": 1.5, "g_sin22": 25.0, "g_cos22": 5.0}
    me = _ME(me_fmus[version], tmp_path, params)
    me.update()
    me.fmu.enterContinuousTimeMode()
    x0 = np.array([0.3, -0.2, 40.0, 0.01, -0.02, 1.3])
    d0 = me.f(x0)
    states = [d.variable.derivative for d in me.md.derivatives]
    measured = []
    for i in range(6):
        x = x0.copy()
        x[i] += 1e-3
        measured.append(me.f(x) != d0)
    me.set("Iref2", 3.0)
    assert np.array_equal(me.f(x0), d0)  # no direct feed-through of the input
    for j, der in enumerate(me.md.derivatives):
        declared = {v.name for v in der.dependencies}
        assert declared == {states[i].name for i in range(6) if measured[i][j]}, der.variable.name


@pytest.mark.parametrize("version", VERSIONS)
def test_next_event_times_are_the_tick_and_the_rounded_delay(me_fmus, tmp_path, version):
    """The delay is rounded to whole 50 us sub-steps as the CS plant rounds it: after the
    tick at t = 0 the next event is the switch at 650 us - Ts = 250 us, then the tick."""
    me = _ME(me_fmus[version], tmp_path, {})
    assert me.update() == 0.00025
    me.fmu.enterContinuousTimeMode()
    me.fmu.setTime(0.00025)
    me.fmu.enterEventMode()
    assert me.update() == 0.0004


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_input_is_an_error_with_a_reason(me_fmus, tmp_path, version):
    with pytest.raises(FMICallException):
        _ME(me_fmus[version], tmp_path / "a", {"delay": 0.00063})  # not a multiple of h
    me = _ME(me_fmus[version], tmp_path / "b", {})
    with pytest.raises(FMICallException):
        me.fmu.enterContinuousTimeMode()  # the tick at t = 0 not handled yet
    me = _ME(me_fmus[version], tmp_path / "c", {})
    me.update()
    me.fmu.enterContinuousTimeMode()
    with pytest.raises(FMICallException):
        me.f(np.array([0.0, 0.0, math.nan, 0.0, 0.0, 0.0]))
    me = _ME(me_fmus[version], tmp_path / "d", {})
    me.update()
    me.fmu.enterContinuousTimeMode()
    me.fmu.setTime(0.0009)  # past the events at 250 and 400 us
    me.fmu.enterEventMode()
    with pytest.raises(FMICallException):
        me.update()


@pytest.mark.parametrize("version", VERSIONS)
def test_co_simulation_is_refused(me_fmus, tmp_path, version):
    md = read_model_description(me_fmus[version])
    unzipped = extract(me_fmus[version], unzipdir=str(tmp_path))
    with pytest.raises(Exception, match="(?i)model exchange|co-?simulation"):
        instantiate_fmu(unzipped, md, fmi_type="CoSimulation")


def test_me_ssp_is_the_fmi2_system_with_the_me_plant_and_the_master_refuses_it(
    built_fmus, me_fmus, tmp_path, capsys
):
    """flexobs-me.ssp ships the FMI 2.0 ME Plant for tools that integrate ME FMUs; our master
    steps Co-Simulation FMUs only and says so in one line (CLI: exit status 2)."""
    import shutil
    import zipfile

    from flexobs.cli import main
    from flexobs.cosim import Master
    from flexobs.errors import FMUError
    from flexobs.ssp.product import _me_system, ssp_folder
    from flexobs.ssp.system import package_ssp

    out = tmp_path / "build"
    shutil.copytree(built_fmus["_dir"] / "fmi2", out / "fmi2")
    _me_system(out, Path(me_fmus[2]))
    ssp = package_ssp(out / "flexobs-me.ssp", out / "me", ssp_folder())
    with zipfile.ZipFile(ssp) as z:
        assert z.read("resources/Plant.fmu") == open(me_fmus[2], "rb").read()
        names = ("Excitation", "Observer", "DisturbanceObserver")
        for name in names:
            assert z.read(f"resources/{name}.fmu") == (out / "fmi2" / f"{name}.fmu").read_bytes()
    with pytest.raises(FMUError, match="Plant.fmu is a Model Exchange FMU"):
        Master(ssp)
    assert main(["simulate", str(ssp), "--stop-time", "0.01"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Model Exchange" in err


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_round_trip_between_events(me_fmus, tmp_path, version):
    """canGetAndSetFMUState / canSerializeFMUState: a state taken in Continuous-Time Mode
    between the tick and the delayed switch, serialized and restored after the FMU moved on,
    gives back its time, states, held encoder sample and next event."""
    me = _ME(me_fmus[version], tmp_path, {})
    me.set("Iref2", 2.0)
    me.update()
    me.fmu.enterContinuousTimeMode()
    x = np.array([0.1, 0.2, 3.0, 0.01, 0.02, 0.5])
    me.f(x)
    me.fmu.setTime(0.0001)
    before = (me.states(), me.f(x), me.get(["q2m", "dq2", "q2m_c"]))
    if me.v3:
        get, ser, deser, put = (
            me.fmu.getFMUState,
            me.fmu.serializeFMUState,
            me.fmu.deserializeFMUState,
            me.fmu.setFMUState,
        )
    else:
        get, ser, deser, put = (
            me.fmu.getFMUstate,
            me.fmu.serializeFMUstate,
            me.fmu.deSerializeFMUstate,
            me.fmu.setFMUstate,
        )
    blob = ser(get())
    me.fmu.setTime(0.00025)
    me.fmu.enterEventMode()
    me.update()  # the switch to u(k - 1)
    me.fmu.enterContinuousTimeMode()
    me.f(np.zeros(6))
    put(deser(blob))
    after = (me.states(), me.f(x), me.get(["q2m", "dq2", "q2m_c"]))
    for b, a in zip(before, after, strict=True):
        assert np.array_equal(b, a)
    me.fmu.setTime(0.00025)
    me.fmu.enterEventMode()
    assert me.update() == 0.0004


@pytest.mark.parametrize("version", VERSIONS)
def test_axis3_moving_is_refused_with_a_reason(me_fmus, tmp_path, version):
    """The ME Plant has the 6 states of the braked axis 3 only: axis3_moving = true (the
    two-axis Co-Simulation plant of issue 18) is an Error at initialisation, logged."""
    from fmu_driver import Log

    md = read_model_description(me_fmus[version])
    assert "axis3_moving = true is refused" in md.description  # model_exchange.toml says so
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = Log()
    fmu = instantiate_fmu(
        extract(me_fmus[version], unzipdir=str(tmp_path)),
        md,
        fmi_type="ModelExchange",
        logger=log.fmi3 if version == 3 else log.fmi2,
    )
    if version == 3:
        fmu.enterInitializationMode(startTime=0.0)
    else:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    fmu.setBoolean([vr["axis3_moving"]], [True])
    with pytest.raises(FMICallException):
        fmu.exitInitializationMode()
    assert "the Model Exchange Plant has the 6 states" in log.text
