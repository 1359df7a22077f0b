"""The FMI 2.0 SSP in two independent SSP importers, libcosim (libcosimpy) and ecos (ecospy).

Both run ``flexobs-fmi2.ssp`` as built (ecos: see the parameter-set test) and are compared with
our Gauss-Seidel master over 1 s (2500 ticks). Both are Jacobi: each FMU steps with the inputs
of the last exchange, and an output is read right after its FMU's ``doStep``. What that must
cause here (see :mod:`support.importers`), and what is asserted:

* outputs without direct feed-through are exact at the end of the step, so the Excitation and
  the whole Plant are **bit-identical** to our master: the plant gets Iref2(k) at tick k, *not*
  one tick late (a plant fed Iref2 one tick late differs from theirs by 0.52 % of the q2m
  range);
* the only feed-through output, Observer.e = q2m - C x_hat, is read with the previous tick's
  q2m, so the DisturbanceObserver is fed ``e_in(k) = q2m(k-1) - C x_hat(k)``: a spurious error
  of q2m(k-1) - q2m(k), about -Ts*dq2m (up to 0.144 rad, against |e| <= 9e-4 rad in ours). The
  observer and its DO then equal, to the bit, :func:`support.importers.jacobi_observer` (the
  numpy reference with exactly that input, on the parameter values stored in the .ssp that
  ran, never a fresh design: that may differ in its last digits on another CPU or BLAS) and
  are useless for the +do variants: with
  6L+coulomb+do, d_hat is off by 241 A (ours spans 0.26 A), dq2_hat by 27.5 rad/s (5.8 times
  the range of ours), and the fit after 0.2 s is -761 % instead of 98.7 % (4L+do with the
  identified plant: dq2_hat off by 12 ranges);
* without a DO (6L+coulomb) nothing feeds back e, and the observer is bit-identical to ours.

Recording differs too: libcosim's sample of an *input* is the value its FMU stepped with (that
of the previous tick); ecos re-reads outputs after setting the new inputs, so its Observer.e is
the observer's own e(k). ecos accumulates time (t += Ts: 4.5e-14 s off k*Ts after 1 s); libcosim
counts integer nanoseconds.

Each importer runs in a fresh process (tests/importer_cases/run_importer.py): a native crash
fails one test rather than the session. A test is skipped only when the importer cannot be
loaded on this machine (package or native library missing); the reason is printed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from support.importers import jacobi_observer, rebind_ssp, stored_parameters

from flexobs.constants import FIT_START, TS
from flexobs.cosim import Master
from flexobs.model.metrics import fit_percent
from flexobs.model.params import IDENTIFIED, NOMINAL
from flexobs.reference import Plant, run_plant

HERE = Path(__file__).parent
RUNNER = HERE / "importer_cases" / "run_importer.py"

N = 2500  # 1 s
K0 = int(round(FIT_START / TS))  # the fit starts after 0.2 s, as in the paper's tables

PLANT = ["Plant.q2m", "Plant.dq2", "Plant.dq2m", "Plant.tau_f", "Plant.K22"]
OBSERVER = ["Observer.dq2_hat", "Observer.q2m_hat", "DisturbanceObserver.d_hat"]
RECORD = [
    "Excitation.Iref2",
    *PLANT,
    *OBSERVER,
    "Observer.e",
    "Observer.q2m",
    "DisturbanceObserver.e",
]

ALT = {  # every component bound to a set other than its FMU's start values
    "Excitation": "resources/slow.Excitation.ssv",
    "Plant": "resources/identified.ssv",
    "Observer": "resources/4L+do.Observer.ssv",
    "DisturbanceObserver": "resources/4L+do.DisturbanceObserver.ssv",
}
DEFAULT_SETS = (  # what the SSP as built binds to its observer and DO
    "resources/6L+coulomb+do.Observer.ssv",
    "resources/6L+coulomb+do.DisturbanceObserver.ssv",
)
FMU_STARTS = ("resources/Observer.fmu", "resources/DisturbanceObserver.fmu")  # no set applied
NO_DO = {
    "Observer": "resources/6L+coulomb.Observer.ssv",
    "DisturbanceObserver": "resources/6L+coulomb.DisturbanceObserver.ssv",
}


@pytest.fixture(scope="module")
def systems(ssps, tmp_path_factory):
    """The built FMI 2 SSP and copies of it with other parameter sets bound."""
    d = tmp_path_factory.mktemp("importer_ssps")
    fmi2 = ssps["fmi2"]
    return {
        "default": fmi2,
        "no_do": rebind_ssp(fmi2, d / "no_do.ssp", NO_DO),
        "alt": rebind_ssp(fmi2, d / "alt.ssp", ALT),
        # the same, each .ssv's ParameterSet renamed "flexobs" (for ecos, which applies one name)
        "alt_named": rebind_ssp(fmi2, d / "alt_named.ssp", ALT, set_name="flexobs"),
        # the default system with libcosim's step-size annotation in DefaultExperiment
        "osp": rebind_ssp(fmi2, d / "osp.ssp", osp_step_size=TS),
    }


@pytest.fixture(scope="module")
def ours(systems):
    """Our master on each system (and the default one with the identified plant only)."""
    cache = {}

    def get(name):
        if name not in cache:
            if name == "identified_plant":
                ssp, extra = systems["default"], {"Plant": "resources/identified.ssv"}
            else:
                ssp, extra = systems[name], None
            with Master(ssp, extra_parameters=extra, record=RECORD, progress=False) as m:
                cache[name] = m.run(N * TS)
        return cache[name]

    return get


@pytest.fixture(scope="module")
def importer(tmp_path_factory):
    """importer(name, ssp, parameter_set=None, step_from_ssd=False, record=RECORD) -> recorded
    signals, each run once, in a fresh process."""
    tmp = tmp_path_factory.mktemp("importer_runs")
    cache = {}

    def run(name, ssp, parameter_set=None, step_from_ssd=False, record=None):
        key = (name, str(ssp), parameter_set, step_from_ssd, tuple(record or RECORD))
        if key not in cache:
            cache[key] = _run(name, ssp, parameter_set, step_from_ssd, record or RECORD)
        return cache[key]

    def _run(name, ssp, parameter_set, step_from_ssd, record):
        out = tmp / f"{name}_{len(cache)}.npz"
        args = [sys.executable, str(RUNNER), name, str(ssp), str(N), str(out)]
        if parameter_set is not None:
            args += ["--parameter-set", parameter_set]
        if step_from_ssd:
            args.append("--step-from-ssd")
        # both importers unpack the .ssp under the temp directory: keep that in the test's
        env = dict(os.environ, TMPDIR=str(tmp))
        r = subprocess.run(args + record, capture_output=True, text=True, timeout=120, env=env)
        if r.returncode == 3 and r.stdout.startswith("UNAVAILABLE:"):
            print(r.stdout.strip())
            pytest.skip(f"{name}: {r.stdout.strip()}")
        assert r.returncode == 0, f"{name} exited {r.returncode}:\n{r.stdout}\n{r.stderr[-3000:]}"
        with np.load(out) as z:
            return {k: z[k] for k in z.files}

    return run


def rel(a, b):
    """max |a - b| relative to the range of b."""
    return float(np.abs(a - b).max() / np.ptp(b))


def assert_bits(got, ref, names):
    for n in names:
        assert np.array_equal(got[n], ref[n]), (n, float(np.abs(got[n] - ref[n]).max()))


def predict(got, ssp, sources):
    """The Jacobi prediction on the numbers that ran: ``sources`` = the observer's and the DO's
    parameter values in ``ssp`` (two .ssv members, or FMU_STARTS)."""
    obs, do = (stored_parameters(ssp, m) for m in sources)
    return jacobi_observer(obs, do, got["Excitation.Iref2"], got["Plant.q2m"])


def assert_predicted(got, pred):
    assert np.array_equal(got["Observer.dq2_hat"], pred["dq2_hat"])
    assert np.array_equal(got["Observer.q2m_hat"], pred["q2m_hat"])
    assert np.array_equal(got["DisturbanceObserver.d_hat"], pred["d_hat"])


def check_jacobi_with_do(name, got, mine, ssp, sources):
    """The shared Jacobi consequences on the default system (6L+coulomb+do, nominal plant);
    ``ssp``, ``sources``: where the observer's and the DO's numbers come from (see predict)."""
    assert_bits(got, mine, ["Excitation.Iref2", *PLANT])
    # Iref2 is NOT one tick late: a plant fed Iref2(k-1) differs from theirs
    iref2 = got["Excitation.Iref2"]
    late = run_plant(Plant(NOMINAL, encoder_bits=20), np.r_[0.0, iref2[:-1]])
    r_late = rel(late.q2m, got["Plant.q2m"])
    assert r_late > 1e-3

    pred = predict(got, ssp, sources)
    assert_predicted(got, pred)  # to the bit
    # what e_in costs, against our master
    spurious = np.abs(pred["e_in"] - pred["e"]).max()
    dq = np.abs(got["Plant.q2m"][1:] - got["Plant.q2m"][:-1]).max()
    assert spurious == pytest.approx(dq, rel=1e-9)  # e_in - e = q2m(k-1) - q2m(k)
    dd = np.abs(got["DisturbanceObserver.d_hat"] - mine["DisturbanceObserver.d_hat"]).max()
    r_v = rel(got["Observer.dq2_hat"], mine["Observer.dq2_hat"])
    fit_ours = fit_percent(mine["Plant.dq2"][K0:], mine["Observer.dq2_hat"][K0:])
    fit_theirs = fit_percent(got["Plant.dq2"][K0:], got["Observer.dq2_hat"][K0:])
    print(
        f"{name} vs our master, 6L+coulomb+do, 1 s: Excitation and Plant bit-identical; "
        f"plant with Iref2 one tick late differs by {r_late:.3g} of the q2m range; "
        f"DO input off by up to {spurious:.3g} rad (|e| of ours <= "
        f"{np.abs(mine['Observer.e']).max():.3g}); d_hat off by {dd:.3g} A (range of ours "
        f"{np.ptp(mine['DisturbanceObserver.d_hat']):.3g}); dq2_hat off by {r_v:.3g} of its "
        f"range; fit {fit_theirs:.1f} % (ours {fit_ours:.2f} %)"
    )
    assert r_v > 1.0 and fit_theirs < 0.0 < 98.0 < fit_ours
    assert 1e-3 < r_late < 2e-2
    return pred


# ------------------------------------------------------------------------------ libcosim


def test_libcosim_default_ssp(systems, ours, importer):
    """libcosim on the SSP as built: Excitation and Plant bit-identical to our master, the
    observer + DO bit-identical to the Jacobi prediction (DO fed q2m(k-1) - C x_hat(k)):
    d_hat off by 241 A, dq2_hat by 5.8 ranges, fit -761 % instead of 98.7 %."""
    got, mine = importer("libcosim", systems["default"]), ours("default")
    assert np.allclose(got["time"], np.arange(N) * TS, rtol=0, atol=1e-15)
    pred = check_jacobi_with_do("libcosim", got, mine, systems["default"], DEFAULT_SETS)
    # a sample of an input is the value stepped with, i.e. the previous tick's
    assert np.array_equal(got["Observer.e"], pred["e_in"])
    assert np.array_equal(got["Observer.q2m"][1:], mine["Plant.q2m"][:-1])
    assert np.array_equal(got["DisturbanceObserver.e"][1:], pred["e_in"][:-1])


def test_libcosim_without_do_equals_master(systems, ours, importer):
    """6L+coulomb (no DO, so nothing feeds Observer.e back): libcosim's Excitation, Plant and
    Observer outputs are bit-identical to our master; only its recorded Observer.e is the
    stale e_in(k) = q2m(k-1) - C x_hat(k)."""
    got, mine = importer("libcosim", systems["no_do"]), ours("no_do")
    assert_bits(got, mine, ["Excitation.Iref2", *PLANT, *OBSERVER])
    assert not np.any(mine["DisturbanceObserver.d_hat"])
    q2m = mine["Plant.q2m"]
    stale = np.r_[q2m[0], q2m[:-1]] - mine["Observer.q2m_hat"]  # e = q2m - C x_hat, as the FMU
    assert np.array_equal(got["Observer.e"], stale)


def test_libcosim_applies_the_ssd_bindings(systems, ours, importer):
    """Every component bound to another .ssv in resources/ (slow excitation, identified plant,
    4L+do observer): libcosim applies all four bindings. Excitation and Plant are
    bit-identical to our master on the same SSP (K22 = 74500, the identified value), the
    observer to the Jacobi prediction with the 4L+do design."""
    got, mine = importer("libcosim", systems["alt"]), ours("alt")
    assert np.all(got["Plant.K22"] == IDENTIFIED.K22) and IDENTIFIED.K22 != NOMINAL.K22
    assert_bits(got, mine, ["Excitation.Iref2", *PLANT])
    assert not np.array_equal(got["Excitation.Iref2"], ours("default")["Excitation.Iref2"])
    sources = (ALT["Observer"], ALT["DisturbanceObserver"])
    assert_predicted(got, predict(got, systems["alt"], sources))
    r_v = rel(got["Observer.dq2_hat"], mine["Observer.dq2_hat"])
    print(f"libcosim, alt bindings (4L+do): dq2_hat off by {r_v:.3g} of the range of ours")


def test_libcosim_takes_the_step_from_an_osp_annotation(systems, ours, importer):
    """libcosim takes its step size only from an OSP annotation in DefaultExperiment; our SSD
    has none, so every run above passes 400 us explicitly (without it, from_ssp_file crashes
    the process). With the annotation added (:func:`support.importers.rebind_ssp`), the SSD
    still validates against the SSP 1.0 schema, our master runs it unchanged, and libcosim
    needs no step size: its run is bit-identical to the one with the explicit step."""
    from lxml import etree

    from flexobs.cosim.xsd import validate

    with zipfile.ZipFile(systems["osp"]) as z:
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    validate(root, "ssd", "osp.ssp")
    mine = ours("osp")
    assert_bits(mine, ours("default"), RECORD)
    got = importer("libcosim", systems["osp"], step_from_ssd=True)
    assert_bits(got, importer("libcosim", systems["default"]), ["time", *RECORD])


# ---------------------------------------------------------------------------------- ecos


def test_ecos_default_ssp(systems, ours, importer):
    """ecos on the SSP as built, without a parameter set (it applies none, but the FMUs' start
    values are the default design too, so the observer is predicted from them): the same
    Jacobi consequences as libcosim, bit for bit; its Observer.e is the observer's own e(k)
    (re-read after the new inputs are set)."""
    got, mine = importer("ecos", systems["default"]), ours("default")
    drift = float(np.abs(got["time"] - np.arange(N) * TS).max())
    print(f"ecos: accumulated time is off k*Ts by up to {drift:.3g} s after 1 s")
    assert drift < 1e-12
    pred = check_jacobi_with_do("ecos", got, mine, systems["default"], FMU_STARTS)
    assert np.array_equal(got["Observer.e"], pred["e"])
    assert np.array_equal(got["Observer.q2m"], mine["Plant.q2m"])
    assert np.array_equal(got["DisturbanceObserver.e"], pred["e_in"])


def test_ecos_applies_one_named_parameter_set(systems, ours, importer):
    """ecos groups the bound sets by ParameterSet name and applies only the one named in
    init(parameter_set=...). On the alt SSP, whose four sets have four names: none applied
    without a name (all equal to the default run); with "identified" only the Plant's (Iref2
    stays multisine, the observer stays 6L+coulomb+do). With every set renamed "flexobs", all
    four apply, and the result matches our master / the Jacobi prediction as in libcosim."""
    default = ours("default")
    none = importer("ecos", systems["alt"])
    assert np.all(none["Plant.K22"] == NOMINAL.K22)
    assert_bits(none, default, ["Excitation.Iref2", *PLANT])

    plant_only = importer("ecos", systems["alt"], parameter_set="identified")
    assert np.all(plant_only["Plant.K22"] == IDENTIFIED.K22)
    assert_bits(plant_only, ours("identified_plant"), ["Excitation.Iref2", *PLANT])
    assert_predicted(plant_only, predict(plant_only, systems["alt"], FMU_STARTS))

    named, mine = importer("ecos", systems["alt_named"], parameter_set="flexobs"), ours("alt")
    assert np.all(named["Plant.K22"] == IDENTIFIED.K22)
    assert_bits(named, mine, ["Excitation.Iref2", *PLANT])
    sources = (ALT["Observer"], ALT["DisturbanceObserver"])
    assert_predicted(named, predict(named, systems["alt_named"], sources))


def test_ecos_runs_the_fixed_fmi3_ssp_as_the_fmi2_one(ssps, systems, importer):
    """ecos 0.7 imports FMI 3.0 too, but drives no clocks: flexobs-fmi3-fixed.ssp (FMI 3
    without clocks) runs in it and records exactly what the FMI 2 SSP does, every signal, bit
    for bit. (The clocked flexobs-fmi3.ssp does not run there -- its first fmi3DoStep is refused
    -- and libcosim 0.0.6 imports no FMI 3 at all: README, flavour table.)"""
    got = importer("ecos", ssps["fmi3-fixed"])
    assert_bits(got, importer("ecos", systems["default"]), ["time", *RECORD])


def test_both_importers_agree(systems, importer):
    """libcosim and ecos run the same Jacobi scheme: every output they record is identical.
    Both on the alt sets, which both apply: on the default SSP ecos would run the FMUs' start
    values and libcosim the bound .ssv, two stored copies of the design, not one."""
    a = importer("libcosim", systems["alt"])
    b = importer("ecos", systems["alt_named"], parameter_set="flexobs")
    assert_bits(a, b, ["Excitation.Iref2", *PLANT, *OBSERVER])


# ------------------------------------------------------------------------------ two axes

#: the two-axis system's signals: both drives, both encoders, the link angle, the LPV estimate
RECORD_TWO_AXIS = [
    "Excitation.Iref2",
    "Excitation.Iref3",
    "Plant.q2m",
    "Plant.q3m",
    "Plant.dq2",
    "Plant.q3",
    "Observer.dq2_hat",
    "Observer.q2m_hat",
]


@pytest.fixture(scope="module")
def two_axis(ssps, tmp_path_factory):
    """flexobs-two-axis-fmi2.ssp as built (6K+coulomb+lpv, no DO), its copy with the four bound
    sets named "flexobs" (for ecos), and our master's run of it (its FMI 2 Observer runs the
    schedule inside every 25th tick)."""
    ssp = ssps["two-axis-fmi2"]
    sets = {
        "Excitation": "resources/two-axis.Excitation.ssv",
        "Plant": "resources/two-axis.ssv",
        "Observer": "resources/6K+coulomb+lpv.Observer.ssv",
        "DisturbanceObserver": "resources/6K+coulomb+lpv.DisturbanceObserver.ssv",
    }
    named = rebind_ssp(
        ssp, tmp_path_factory.mktemp("two_axis") / "named.ssp", sets, set_name="flexobs"
    )
    with Master(ssp, record=RECORD_TWO_AXIS, progress=False) as m:
        mine = m.run(N * TS)
    assert np.ptp(mine["Plant.q3"]) > np.radians(20.0)  # axis 3 moves in this second
    return ssp, named, mine


def test_libcosim_runs_the_two_axis_ssp_as_our_master(two_axis, importer):
    """The two-axis FMI 2 system in libcosim: without a DO nothing feeds back, so both drives,
    both encoders, the link angle and the LPV observer's estimate (40 schedules) are
    bit-identical to our master's."""
    ssp, _, mine = two_axis
    got = importer("libcosim", ssp, record=RECORD_TWO_AXIS)
    assert_bits(got, mine, RECORD_TWO_AXIS)


def test_ecos_runs_the_two_axis_ssp_as_our_master(two_axis, importer):
    """The same in ecos, its four bound sets named "flexobs" (it applies one name): every
    recorded signal bit-identical to our master's."""
    _, named, mine = two_axis
    got = importer("ecos", named, parameter_set="flexobs", record=RECORD_TWO_AXIS)
    assert_bits(got, mine, RECORD_TWO_AXIS)
