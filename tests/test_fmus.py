"""The four native FMUs against the numpy reference (issue: FMUs equal to the reference).

Each FMU is driven tick by tick through fmpy's FMI 3 and FMI 2 APIs (tests/fmu_driver.py), in
every native flavour (FMI 3 with the input clock, FMI 2, FMI 3 without clocks), and must
reproduce flexobs.reference to 1e-12 relative to the signal's range.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from artefacts import assert_current
from fmpy.fmi1 import FMICallException
from fmu_driver import Driver
from fmu_validation import validate
from pythonfmu_case import K_TWO_AXIS, SWEEP, TWO_AXIS_EXCITATION, TWO_AXIS_OUT

from flexobs.constants import TS
from flexobs.design import design_observer
from flexobs.design.fmu_parameters import (
    disturbance_parameters,
    lpv_off_parameters,
    observer_parameters,
)
from flexobs.fmu.build import FMI3_FIXED
from flexobs.fmu.spec import load_model
from flexobs.model.params import NOMINAL
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3, TwoLinkArm
from flexobs.reference import Excitation, ExcitationConfig, Plant, run_observer, run_plant
from flexobs.reference.axis3_sweep import Axis3SweepConfig
from flexobs.reference.plant import PLANT_OPTIONS
from flexobs.reference.two_axis_plant import TwoAxisPlant
from flexobs.reference.two_axis_runs import TwoAxisRun, run_two_axis_plant
from flexobs.ssp.system import (
    DEFAULT_VARIANT,
    excitation_parameters,
    plant_parameters,
    variant_names,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

FMUS = Path(__file__).resolve().parents[1] / "fmus"
NAMES = ("Excitation", "Plant", "Observer", "DisturbanceObserver")
#: FMI 3.0 clocked, FMI 2.0, FMI 3.0 without clocks; the pythonfmu flavour: tests/test_pythonfmu.py
VERSIONS = (3, 2, FMI3_FIXED)
K_TICKS = 2500  # 1 s
PLANT_OUT = ["q2m", "dq2", "dq3", "dq2m", "q2", "q3", "tau_f"]


def close(a, b):
    """Equal to the bit. The acceptance is 1e-12 relative, but C and reference share their
    order of operations and their transcendental functions (fmus/common/fx_math.h and
    flexobs.reference.fxmath), so any difference at all is a bug."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if np.array_equal(a, b):
        return True
    scale = max(np.ptp(b), np.abs(b).max(), 1e-300)
    print(f"max relative difference {np.abs(a - b).max() / scale:.3g}")
    return False


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("version", VERSIONS)
def test_fmpy_validates(built_fmus, name, version):
    assert validate(str(built_fmus[name][version])) == []


@pytest.mark.parametrize("name", NAMES)
def test_clocked_outputs_list_their_clock(built_fmus, name):
    """FMI 3.0.2 Sec. 2.4.8 (ModelStructure): "all dependencies must be listed, also the
    dependencies of clocked variables on their clocks": every clocked output of the FMI 3 FMU
    depends on the input Clock `tick` (and on the inputs its description names), and the
    master, which orders the tick by data inputs, sees the same dependencies as before."""
    from fmpy import read_model_description

    from flexobs.cosim.description import read_fmu_description

    md = read_model_description(str(built_fmus[name][3]))
    described = read_fmu_description(built_fmus[name][3], name)
    clocked = 0
    for unknown in md.outputs:
        v = unknown.variable
        if not v.clocks:
            continue
        clocked += 1
        assert [c.name for c in v.clocks] == ["tick"] and v.clocks[0].type == "Clock"
        names = [d.name for d in unknown.dependencies]
        assert "tick" in names, v.name
        assert described.output_dependencies[v.name] == tuple(n for n in names if n != "tick")
    assert clocked > 0


CLOCKED_OUTPUT = {
    "Excitation": "Iref2",
    "Plant": "q2m",
    "Observer": "dq2_hat",
    "DisturbanceObserver": "d_hat",
}


@pytest.mark.parametrize("name", NAMES)
def test_clocked_outputs_readable_in_initialization_mode(fmu, name):
    """FMI 3.0.2 Sec. 2.2: "clocked variables ... can be read in Initialization Mode
    irrespective of Clock activation status": fmi3OK with the value of the initial state,
    which is what the first tick at t = 0 then reports too (no input changed in between)."""
    out = CLOCKED_OUTPUT[name]
    d = Driver(fmu(name, 3), outputs=[out])
    d.fmu.enterInitializationMode(startTime=0.0)
    (at_init,) = d.get([out])  # fmpy raises on any status but OK
    d.fmu.exitInitializationMode()
    assert d.tick() == [at_init]
    d.free()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("kind", ["multisine", "slow"])
def test_excitation_equals_reference(fmu, version, kind):
    cfg = ExcitationConfig(kind=kind, seed=3)
    d = Driver(fmu("Excitation", version), outputs=["Iref2"])
    d.initialize(excitation_parameters(cfg))
    got = [d.tick()[0] for _ in range(K_TICKS)]
    d.free()
    assert close(got, Excitation(cfg).current(np.arange(K_TICKS)))


def _plant_run(fmu, version, params: dict, iref2):
    d = Driver(fmu("Plant", version), outputs=PLANT_OUT)
    d.initialize(params)
    out = np.array([d.tick({"Iref2": float(u)}) for u in iref2])
    d.free()
    return out


@pytest.fixture(scope="module")
def iref2():
    return Excitation().current(np.arange(K_TICKS))


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(
    "options",
    [
        {"encoder_bits": 0},
        {"encoder_bits": 0, "noise_std": 2e-5, "seed": 11},
        {"encoder_bits": 0, "torque_noise_std": 0.05, "seed": 11},
        {"encoder_bits": 0, "g_sin22": 20.0, "g_cos22": 3.0, "beta_s22": 0.2, "beta_lc22": 0.5},
    ],
)
def test_plant_equals_reference(fmu, version, options, iref2):
    phys = {k: v for k, v in options.items() if k in ("g_sin22", "g_cos22")}
    extra = {k: v for k, v in options.items() if k in ("beta_s22", "beta_lc22", "torque_noise_std")}
    plant = Plant(
        NOMINAL.replace(**phys),
        encoder_bits=options["encoder_bits"],
        noise_std=options.get("noise_std", 0.0),
        seed=options.get("seed", 0),
        **extra,
    )
    ref = run_plant(plant, iref2)
    got = _plant_run(fmu, version, options, iref2)
    for i, name in enumerate(PLANT_OUT):
        r = getattr(ref, name)
        assert close(got[:, i], r), name


@pytest.mark.parametrize("version", VERSIONS)
def test_plant_encoder_counts_agree_with_quantisation(fmu, version, iref2):
    ref = run_plant(Plant(NOMINAL, encoder_bits=20), iref2)
    got = _plant_run(fmu, version, {"encoder_bits": 20}, iref2)
    q = 2 * np.pi / 2**20
    counts_ref = np.round(ref.q2m / q)
    counts = np.round(got[:, 0] / q)
    flips = int(np.count_nonzero(counts != counts_ref))
    assert flips <= 2, flips  # a rounding boundary may flip an isolated count
    assert np.abs(counts - counts_ref).max() <= 1


@pytest.fixture(scope="module")
def plant_signals(iref2):
    return run_plant(Plant(NOMINAL, encoder_bits=0), iref2)


def _observer_run(fmu, version, design, Iref2, q2m):
    obs = Driver(fmu("Observer", version), outputs=["dq2_hat", "q2m_hat", "e"])
    do = Driver(fmu("DisturbanceObserver", version), outputs=["d_hat"])
    obs.initialize(observer_parameters(design))
    do.initialize(disturbance_parameters(design))
    rows = []
    for k in range(len(Iref2)):
        obs.begin_tick()
        do.begin_tick()
        (d_hat,) = do.get(["d_hat"])  # strictly proper: no input needed
        obs.set({"Iref2": Iref2[k], "q2m": q2m[k], "d_hat": d_hat})
        dq2_hat, q2m_hat, e = obs.get(["dq2_hat", "q2m_hat", "e"])
        do.set({"e": e})
        obs.end_tick()
        do.end_tick()
        rows.append((dq2_hat, q2m_hat, e, d_hat))
    obs.free()
    do.free()
    return np.array(rows)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("variant", variant_names())
def test_observer_and_do_equal_reference(fmu, version, variant, plant_signals):
    d = design_observer(variant, NOMINAL)
    pr = plant_signals
    ref = run_observer(d, pr.Iref2, pr.q2m)
    got = _observer_run(fmu, version, d, pr.Iref2, pr.q2m)
    assert close(got[:, 0], ref.dq2_hat)
    assert close(got[:, 1], ref.q2m_hat)
    assert close(got[:, 2], ref.e)
    if d.disturbance is not None:
        assert close(got[:, 3], ref.d_hat)
    else:
        assert np.all(got[:, 3] == 0.0)


#: Eq. (27) at the encoder's velocity (issue 17): the estimate-free compensation, with and
#: without a DO
ENCODER_VARIANTS = ("4L+coulomb-enc", "6L+coulomb-enc+do", "7K+coulomb-enc")


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("variant", ENCODER_VARIANTS)
def test_coulomb_at_the_encoder_equals_reference(fmu, version, variant, plant_signals):
    d = design_observer(variant, NOMINAL)
    assert observer_parameters(d)["coulomb_velocity"] == 1
    pr = plant_signals
    ref = run_observer(d, pr.Iref2, pr.q2m)
    got = _observer_run(fmu, version, d, pr.Iref2, pr.q2m)
    assert close(got[:, 0], ref.dq2_hat)
    assert close(got[:, 2], ref.e)
    if d.disturbance is not None:
        assert close(got[:, 3], ref.d_hat)


@pytest.mark.parametrize("version", VERSIONS)
def test_observer_state_holds_the_encoder_angle(fmu, version, plant_signals):
    """q2m(k-1) is the Observer's state too: a restored (or deserialised) state replays
    ``+coulomb-enc`` bit for bit, and a state taken before the first tick gives that tick's
    velocity 0 again (not (q2m - q2m(k-1))/Ts of the later run)."""
    d = design_observer("7K+coulomb-enc", NOMINAL)
    pr = plant_signals
    obs = Driver(fmu("Observer", version), outputs=["dq2_hat"])
    obs.initialize(observer_parameters(d))
    f = obs.fmu
    get = f.getFMUState if obs.version == 3 else f.getFMUstate
    set_ = f.setFMUState if obs.version == 3 else f.setFMUstate
    ser = f.serializeFMUState if obs.version == 3 else f.serializeFMUstate
    deser = f.deserializeFMUState if obs.version == 3 else f.deSerializeFMUstate

    def run(k0: int, k1: int) -> list[float]:
        obs.k = k0
        return [obs.tick({"Iref2": pr.Iref2[k], "q2m": pr.q2m[k]})[0] for k in range(k0, k1)]

    fresh = get()
    first = run(0, 300)
    mid = get()
    blob = ser(mid)
    second = run(300, 600)
    set_(mid)
    assert run(300, 600) == second
    set_(deser(blob))
    assert run(300, 600) == second
    set_(fresh)
    assert run(0, 300) == first
    ref = run_observer(d, pr.Iref2[:600], pr.q2m[:600]).dq2_hat
    assert close(np.array(first + second), ref)
    obs.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_nine_state_do_equals_reference(fmu, version, plant_signals):
    """The m = 3 DO of 6L on the identified set with Table 8's poles (issue 17): n_do = 9, the
    DisturbanceObserver FMU's largest, runs as the reference does."""
    from flexobs.model.params import IDENTIFIED

    d = design_observer("6L+do", IDENTIFIED, preset="identified")
    assert (d.disturbance.m, d.disturbance.n_do) == (3, 9)
    pr = plant_signals
    ref = run_observer(d, pr.Iref2, pr.q2m)
    got = _observer_run(fmu, version, d, pr.Iref2, pr.q2m)
    assert close(got[:, 0], ref.dq2_hat)
    assert close(got[:, 3], ref.d_hat)


def test_description_defaults_follow_the_design_code():
    """The FMUs' start values are the nominal plant, the default scenario and design."""

    def starts(name):
        doc = tomllib.loads((FMUS / name / "description.toml").read_text())
        return {v["name"]: v.get("start") for v in doc["variable"]}

    plant = starts("plant")
    for k, v in NOMINAL.to_dict().items():
        assert plant[k] == v, k
    # the options (encoder, noise, torque noise, ...) start where reference.Plant's defaults are
    defaults = inspect.signature(Plant.__init__).parameters
    for k in PLANT_OPTIONS:
        assert plant[k] == defaults[k].default, k
    # the arm and the axis-3 drive of issue 18, braked by default
    for k, v in {**NOMINAL_ARM.__dict__, **NOMINAL_MOTOR3.__dict__}.items():
        assert plant[k] == v, k
    assert plant["axis3_moving"] is False
    exc = starts("excitation")
    for k, v in excitation_parameters(ExcitationConfig()).items():
        if "[" in k:
            i = int(k[k.index("[") + 1 : -1]) - 1
            assert exc[k.split("[")[0] + "[i]"][i] == v, k
        else:
            assert exc[k] == v, k
    one_axis = excitation_parameters(ExcitationConfig())
    sweep = excitation_parameters(ExcitationConfig(), Axis3SweepConfig()).items() - one_axis.items()
    assert ("axis3_sweep", True) in sweep and exc["axis3_sweep"] is False
    for k, v in sweep - {("axis3_sweep", True)}:
        assert exc[k] == v, k
    # the design's matrices to their norm (tests/artefacts.py: their last digits depend on
    # the CPU and BLAS that made them); TOML holds a family "Phi[i,j]" as one nested array
    d = design_observer(DEFAULT_VARIANT, NOMINAL)
    for comp, params in (
        ("observer", {**observer_parameters(d), **lpv_off_parameters()}),  # no LPV schedule
        ("disturbance_observer", disturbance_parameters(d)),
    ):
        spec = load_model(FMUS / comp)
        flat = {}
        for name, value in starts(comp).items():
            if not isinstance(value, list):
                if "[" in name:  # a family's scalar start: every element's
                    base = name.split("[")[0]
                    flat.update({v.name: v.start for v in spec.variables if v.base == base})
                else:
                    flat[name] = value
                continue
            base = name.split("[")[0]
            for idx, x in np.ndenumerate(np.array(value)):
                flat[f"{base}[{','.join(str(i + 1) for i in idx)}]"] = float(x)
        assert_current(flat, params, comp, scalar_rtol=0.0)


# ------------------------------------------------------------------------------ robustness


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("port", ["Iref2", "Iref3"])
def test_non_finite_input_refused_and_logged(fmu, version, bad, port):
    d = Driver(fmu("Plant", version))
    d.initialize({"axis3_moving": port == "Iref3"})
    d.tick({"Iref2": 0.5, "Iref3": 0.5})
    d.begin_tick()
    with pytest.raises(FMICallException):
        d.set({port: bad})
    assert any(port in m for m in d.messages)
    d.free()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize(
    "name,params,needle",
    [
        ("Plant", {"K22": -1.0}, "K22"),
        ("Plant", {"M23": 3.0}, "positive definite"),
        ("Plant", {"delay": 0.00066}, "multiple of h"),
        ("Observer", {"n": 4}, "beyond n"),  # the default 6-state matrices stay set
        ("Observer", {"comp_index": 7}, "comp_index"),
        ("Observer", {"coulomb_velocity": 2}, "coulomb_velocity"),
        ("DisturbanceObserver", {"n_do": 3}, "beyond n_do"),
        ("Excitation", {"f_max": 2000.0}, "band"),
        # the arm and the axis-3 drive (issue 18), whether or not axis 3 moves
        ("Plant", {"m2": -1.0}, "m2"),
        ("Plant", {"Jm3": 0.0}, "Jm3"),
        ("Plant", {"beta_c33": -0.1}, "beta_c33"),
        ("Plant", {"I2": 0.0, "lc2": 0.0, "I3": 0.0}, "singular"),
        ("Plant", {"axis3_moving": True, "M22": 4.2}, "differs from the parameter set"),
        ("Plant", {"axis3_moving": True, "g_sin22": 1.0}, "g_sin22"),
        ("Plant", {"axis3_moving": True, "torque_noise_std": 0.1}, "torque_noise_std"),
        ("Excitation", {"amplitude3": 1.6}, "amplitude3"),
        ("Excitation", {"segment3": 1e-4}, "segment3"),
        ("Excitation", {"Kt_ff3": 0.0}, "Kt_ff3"),
    ],
)
def test_invalid_parameters_refused_at_initialisation(fmu, version, name, params, needle):
    d = Driver(fmu(name, version))
    with pytest.raises(FMICallException):
        d.initialize(params)
    assert any(needle in m for m in d.messages), d.messages
    d.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_calls_out_of_order_refused(fmu, version):
    d = Driver(fmu("Observer", version))
    with pytest.raises(FMICallException):
        d.fmu.doStep(0.0, 4e-4)  # before initialisation
    d.free()


# ----------------------------------------------------------------------- FMI 3 without clocks


@pytest.mark.parametrize("name", NAMES)
def test_fixed_flavour_declares_no_clocks(built_fmus, name):
    """fmi3-fixed: the FMI 3 description without the Clock `tick` (FMI 3.0 Sec. 2.4.7) and
    without `clocks=`; every output an InitialUnknown (none is clocked now); Event Mode
    supported but not required; fixedInternalStepSize = Ts (a step is whole ticks); the same
    variables and output dependencies as the clocked flavour, so the master orders alike."""
    from fmpy import read_model_description

    from flexobs.cosim.description import read_fmu_description

    fixed = read_model_description(str(built_fmus[name][FMI3_FIXED]))
    clocked = read_model_description(str(built_fmus[name][3]))
    assert fixed.fmiVersion == "3.0" and fixed.guid != clocked.guid
    assert not [v for v in fixed.modelVariables if v.type == "Clock" or v.clocks]
    cs = fixed.coSimulation
    assert cs.hasEventMode and not cs.canHandleVariableCommunicationStepSize
    assert float(cs.fixedInternalStepSize) == 4e-4 == float(fixed.defaultExperiment.stepSize)
    same = [(v.name, v.valueReference, v.causality, v.variability) for v in fixed.modelVariables]
    assert same == [
        (v.name, v.valueReference, v.causality, v.variability)
        for v in clocked.modelVariables
        if v.type != "Clock"
    ]
    assert [u.variable.name for u in fixed.initialUnknowns] == [
        u.variable.name for u in fixed.outputs
    ]
    f = read_fmu_description(built_fmus[name][FMI3_FIXED], name)
    c = read_fmu_description(built_fmus[name][3], name)
    assert f.clocks == () and f.output_dependencies == c.output_dependencies


def test_fixed_flavour_steps_whole_ticks_only(fmu, iref2):
    """fmi3DoStep of n*Ts runs n ticks, the inputs set at its start held (the same bits as n
    one-tick steps with that input); a step that is not a whole multiple of Ts -- half a tick,
    one RK4 sub-step, 1.5 ticks -- is fmi3Error with the reason logged."""
    ticks = Driver(fmu("Plant", FMI3_FIXED), outputs=PLANT_OUT)
    ticks.initialize({"encoder_bits": 0})
    for _ in range(3):
        ticks.tick({"Iref2": float(iref2[0])})
    once = Driver(fmu("Plant", FMI3_FIXED), outputs=PLANT_OUT)
    once.initialize({"encoder_bits": 0})
    once.set({"Iref2": float(iref2[0])})
    once.fmu.doStep(0.0, 3 * 4e-4)
    assert once.get(PLANT_OUT) == ticks.get(PLANT_OUT)
    for h in (2e-4, 5e-5, 6e-4):
        d = Driver(fmu("Plant", FMI3_FIXED))
        d.initialize()
        with pytest.raises(FMICallException):
            d.fmu.doStep(0.0, h)
        assert any("not a whole multiple of the sample time" in m for m in d.messages), h
        d.free()
    ticks.free()
    once.free()


def test_fixed_flavour_refuses_clock_calls_and_event_mode_not_asked_for(fmu):
    """No clock to set (fmi3SetClock on vr 1: fmi3Error, logged); fmi3EnterEventMode of an
    instance made with eventModeUsed = false is refused (FMI 3.0 Sec. 4.2.2: "must not be
    called"); with eventModeUsed = true the FMU starts in Event Mode and ticks alike."""
    d = Driver(fmu("Observer", FMI3_FIXED), event_mode=True)
    d.initialize()
    with pytest.raises(FMICallException):
        d.fmu.setClock([1], [True])
    assert any("has no clocks" in m for m in d.messages)
    d.free()
    d = Driver(fmu("Observer", FMI3_FIXED))
    d.initialize()
    d.tick({"q2m": 1e-3})
    with pytest.raises(FMICallException):
        d.fmu.enterEventMode()
    assert any("eventModeUsed = false" in m for m in d.messages)
    d.free()
    rows = []
    for event_mode in (False, True):
        d = Driver(fmu("Observer", FMI3_FIXED), outputs=["dq2_hat", "e"], event_mode=event_mode)
        d.initialize()
        rows.append([d.tick({"q2m": 1e-4 * k, "Iref2": 0.1}) for k in range(30)])
        d.free()
    assert rows[0] == rows[1] and rows[0][-1][0] != 0.0


def test_fixed_flavour_refuses_a_clocked_flavour_state(fmu):
    """The two FMI 3 flavours have different instantiation tokens, so a serialized state of one
    is refused by the other (its tick bookkeeping means something else)."""
    clocked = Driver(fmu("Plant", 3))
    clocked.initialize()
    clocked.tick({"Iref2": 0.2})
    blob = clocked.fmu.serializeFMUState(clocked.fmu.getFMUState())
    fixed = Driver(fmu("Plant", FMI3_FIXED))
    fixed.initialize()
    with pytest.raises(FMICallException):
        fixed.fmu.deserializeFMUState(blob)
    assert any("not a serialized state of this FMU" in m for m in fixed.messages)
    clocked.free()
    fixed.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_fifty_plant_instances_are_independent(fmu, version):
    drivers = [
        Driver(fmu("Plant", version), name=f"p{i}", outputs=["q2m", "dq2"]) for i in range(50)
    ]
    for i, d in enumerate(drivers):
        d.initialize({"encoder_bits": 0, "noise_std": 1e-4, "seed": i % 5})
    rows = [[d.tick({"Iref2": 0.3 * (i % 5)}) for _ in range(20)] for i, d in enumerate(drivers)]
    for d in drivers:
        d.free()
    for i in range(50):
        assert rows[i] == rows[i % 5]
    assert rows[1] != rows[2]


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_state_and_serialisation_replay_bit_identically(fmu, version, iref2):
    d = Driver(fmu("Plant", version), outputs=PLANT_OUT)
    d.initialize({"noise_std": 1e-5, "seed": 3})
    for u in iref2[:50]:
        d.tick({"Iref2": float(u)})
    get = d.fmu.getFMUState if d.version == 3 else d.fmu.getFMUstate
    set_ = d.fmu.setFMUState if d.version == 3 else d.fmu.setFMUstate
    ser = d.fmu.serializeFMUState if d.version == 3 else d.fmu.serializeFMUstate
    deser = d.fmu.deserializeFMUState if d.version == 3 else d.fmu.deSerializeFMUstate
    state = get()
    blob = ser(state)
    k0 = d.k
    first = [d.tick({"Iref2": float(u)}) for u in iref2[50:100]]
    set_(state)
    d.k = k0
    again = [d.tick({"Iref2": float(u)}) for u in iref2[50:100]]
    set_(deser(blob))
    d.k = k0
    third = [d.tick({"Iref2": float(u)}) for u in iref2[50:100]]
    d.free()
    assert first == again == third


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("version", VERSIONS)
def test_binaries_do_not_reference_libpython(fmu, name, version):
    u = fmu(name, version)
    libs = list(Path(u.dir, "binaries").rglob("*.so"))
    assert libs
    for lib in libs:
        dyn = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True).stdout
        syms = subprocess.run(["nm", "-D", str(lib)], capture_output=True, text=True).stdout
        assert "python" not in dyn.lower() and "Py_" not in syms


# ------------------------------------------------------------- two axes moving (issue 18)

# the two-axis scenario of the tests (K_TWO_AXIS, SWEEP, ...): tests/pythonfmu_case.py
TWO_AXIS_CASES = {
    "20-bit encoders, q2m noise": {"noise_std": 2e-5, "seed": 11},
    "ideal encoders, gravity": {"encoder_bits": 0, "g": 9.80665},
    "Stribeck, link Coulomb": {"encoder_bits": 0, "beta_s22": 0.2, "beta_lc22": 0.5},
}


def _two_axis_setup(case: str) -> tuple[TwoLinkArm, dict]:
    """(arm, the Plant's options) of a case."""
    options = dict(TWO_AXIS_CASES[case])
    return dataclasses.replace(NOMINAL_ARM, g=options.pop("g", 0.0)), options


@functools.cache
def _two_axis_reference(case: str) -> TwoAxisRun:
    arm, options = _two_axis_setup(case)
    plant = TwoAxisPlant(NOMINAL, arm=arm, axis3_moving=True, **options)
    ex = Excitation(TWO_AXIS_EXCITATION, axis3=SWEEP)
    return run_two_axis_plant(plant, stop_time=K_TWO_AXIS * TS, excitation=ex)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", TWO_AXIS_CASES)
def test_two_axis_plant_equals_reference(fmu, version, case):
    """axis3_moving: the C Plant's 8-state RK4 with M(q3), Coriolis, arm gravity and the
    axis-3 drive gives TwoAxisPlant's bits in every flavour, both encoders included."""
    ref = _two_axis_reference(case)
    assert np.degrees(np.ptp(ref.q3)) > 60.0  # axis 3 really swings
    d = Driver(fmu("Plant", version), outputs=TWO_AXIS_OUT)
    arm, options = _two_axis_setup(case)
    d.initialize({**plant_parameters(NOMINAL, arm), **options})  # axis3_moving and the arm
    got = np.array(
        [
            d.tick({"Iref2": float(a), "Iref3": float(b)})
            for a, b in zip(ref.Iref2, ref.Iref3, strict=True)
        ]
    )
    d.free()
    for i, name in enumerate(TWO_AXIS_OUT):
        assert close(got[:, i], getattr(ref, name)), name


@pytest.mark.parametrize("version", VERSIONS)
def test_braked_plant_ignores_iref3_and_reports_q3m_zero(fmu, version, iref2):
    """axis3_moving = false (the default): today's bits whatever Iref3 says; q3m = dq3m = 0."""
    ref = run_plant(Plant(NOMINAL, encoder_bits=0), iref2[:500])
    d = Driver(fmu("Plant", version), outputs=TWO_AXIS_OUT)
    d.initialize({"encoder_bits": 0})
    got = np.array([d.tick({"Iref2": float(u), "Iref3": 5.0}) for u in iref2[:500]])
    d.free()
    for i, name in enumerate(PLANT_OUT):
        assert close(got[:, i], getattr(ref, name)), name
    assert np.all(got[:, len(PLANT_OUT) :] == 0.0)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("sweep", [None, SWEEP], ids=["off", "sweep"])
def test_excitation_iref3_equals_reference(fmu, version, sweep):
    """The axis-3 sweep's feed-forward Iref3 equals Excitation.current3 to the bit; off, Iref3
    is 0 and Iref2 today's; on, Iref2 is unchanged."""
    cfg = ExcitationConfig(seed=3)
    d = Driver(fmu("Excitation", version), outputs=["Iref2", "Iref3"])
    d.initialize(excitation_parameters(cfg, sweep))
    got = np.array([d.tick() for _ in range(K_TWO_AXIS)])
    d.free()
    ex = Excitation(cfg, axis3=sweep)
    ks = np.arange(K_TWO_AXIS)
    assert close(got[:, 0], Excitation(cfg).current(ks))
    assert close(got[:, 1], ex.current3(ks))
    assert (np.abs(got[:, 1]).max() > 0.1) == (sweep is not None)


@pytest.mark.parametrize("version", VERSIONS)
def test_two_axis_plant_state_replays_bit_identically(fmu, version):
    """The 8 states and the Iref3 history are part of the FMU state."""
    ref = _two_axis_reference("20-bit encoders, q2m noise")
    u = list(zip(ref.Iref2.tolist(), ref.Iref3.tolist(), strict=True))
    d = Driver(fmu("Plant", version), outputs=TWO_AXIS_OUT)
    d.initialize({"axis3_moving": True})
    for a, b in u[:300]:
        d.tick({"Iref2": a, "Iref3": b})
    get = d.fmu.getFMUState if d.version == 3 else d.fmu.getFMUstate
    set_ = d.fmu.setFMUState if d.version == 3 else d.fmu.setFMUstate
    state, k0 = get(), d.k
    first = [d.tick({"Iref2": a, "Iref3": b}) for a, b in u[300:350]]
    set_(state)
    d.k = k0
    assert [d.tick({"Iref2": a, "Iref3": b}) for a, b in u[300:350]] == first
    d.free()
