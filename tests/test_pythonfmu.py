"""The pythonfmu flavour (FMI 2.0) against the numpy reference, each case in a fresh process.

pythonfmu 0.6/0.7 crash the process on a second instantiation of an FMU with three or more
variables (see flexobs.fmu.pythonfmu.slaves), so every case below runs in its own interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmu_validation import validate
from pythonfmu_case import K_TWO_AXIS, SWEEP, TWO_AXIS_EXCITATION, TWO_AXIS_OUT

from flexobs.constants import TS
from flexobs.design import design_observer
from flexobs.design.fmu_parameters import lpv_observer_parameters
from flexobs.model.params import NOMINAL
from flexobs.reference import Excitation, ExcitationConfig, Plant, run_observer, run_plant
from flexobs.reference.lpv_observer import LPVObserver
from flexobs.reference.two_axis_plant import TwoAxisPlant
from flexobs.reference.two_axis_runs import run_lpv_observer, run_two_axis_plant
from flexobs.ssp.system import variant_names

HERE = Path(__file__).parent
K = 2500
NAMES = ("Excitation", "Plant", "Observer", "DisturbanceObserver")


def case(built_fmus, name: str, arg: str):
    r = subprocess.run(
        [
            sys.executable,
            str(HERE / "pythonfmu_case.py"),
            str(built_fmus["_dir"] / "pythonfmu"),
            name,
            arg,
        ],
        capture_output=True,
        text=True,
        cwd=HERE,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", NAMES)
def test_validates_with_the_c_flavours_structure(built_fmus, name):
    """flexobs build corrected pythonfmu's modelDescription: it validates, with the same
    variables and the same output dependencies as the C flavour."""
    from fmpy import read_model_description

    assert validate(str(built_fmus[name]["py"])) == []
    py = read_model_description(str(built_fmus[name]["py"]))
    c = read_model_description(str(built_fmus[name][2]))
    assert {v.name for v in py.modelVariables} == {v.name for v in c.modelVariables}

    def deps(md):
        return {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}

    assert deps(py) == deps(c)
    assert py.coSimulation.canHandleVariableCommunicationStepSize is False
    assert py.defaultExperiment.stepSize == "0.0004"


@pytest.mark.parametrize("kind", ["multisine", "slow"])
def test_excitation_equals_reference(built_fmus, kind):
    got = np.array(case(built_fmus, "excitation", kind))[:, 0]
    assert np.array_equal(
        got, Excitation(ExcitationConfig(kind=kind, seed=3)).current(np.arange(K))
    )


@pytest.mark.parametrize(
    "options",
    [
        {"encoder_bits": 0},
        {"encoder_bits": 0, "noise_std": 2e-5, "seed": 11},
        {"encoder_bits": 0, "torque_noise_std": 0.05, "seed": 11},
    ],
)
def test_plant_equals_reference(built_fmus, options):
    got = np.array(case(built_fmus, "plant", json.dumps(options)))
    plant = Plant(
        NOMINAL,
        encoder_bits=0,
        noise_std=options.get("noise_std", 0.0),
        torque_noise_std=options.get("torque_noise_std", 0.0),
        seed=options.get("seed", 0),
    )
    ref = run_plant(plant, Excitation().current(np.arange(K)))
    for i, name in enumerate(["q2m", "dq2", "dq3", "dq2m", "q2", "q3", "tau_f"]):
        assert np.array_equal(got[:, i], getattr(ref, name)), name


@pytest.mark.parametrize(
    "options",
    [{}, {"encoder_bits": 0, "beta_s22": 0.2, "beta_lc22": 0.5}],
    ids=["20-bit encoders", "Stribeck, link Coulomb"],
)
def test_two_axis_plant_equals_reference(built_fmus, options):
    """axis3_moving (issue 18): the pythonfmu Plant runs TwoAxisPlant, the same bits."""
    got = np.array(case(built_fmus, "plant2", json.dumps(options)))
    plant = TwoAxisPlant(NOMINAL, axis3_moving=True, **options)
    ex = Excitation(TWO_AXIS_EXCITATION, axis3=SWEEP)
    ref = run_two_axis_plant(plant, stop_time=K_TWO_AXIS * TS, excitation=ex)
    for i, name in enumerate(TWO_AXIS_OUT):
        assert np.array_equal(got[:, i], getattr(ref, name)), name


def test_excitation_iref3_equals_reference(built_fmus):
    got = np.array(case(built_fmus, "excitation3", ""))
    ks = np.arange(K_TWO_AXIS)
    assert np.array_equal(got[:, 0], Excitation(TWO_AXIS_EXCITATION).current(ks))
    assert np.array_equal(got[:, 1], Excitation(axis3=SWEEP).current3(ks))
    assert np.abs(got[:, 1]).max() > 0.1


@pytest.mark.parametrize("variant", [*variant_names(), "7K+coulomb-enc", "6L+coulomb-enc+do"])
def test_observer_and_do_equal_reference(built_fmus, variant):
    got = np.array(case(built_fmus, "observer", variant))
    pr = run_plant(Plant(NOMINAL, encoder_bits=0), Excitation().current(np.arange(K)))
    ref = run_observer(design_observer(variant, NOMINAL), pr.Iref2, pr.q2m)
    assert np.array_equal(got[:, 0], ref.dq2_hat)
    assert np.array_equal(got[:, 1], ref.q2m_hat)
    assert np.array_equal(got[:, 2], ref.e)
    assert np.array_equal(got[:, 3], ref.d_hat)


@pytest.mark.parametrize(
    "variant,method",
    [("4L+coulomb", "nearest"), ("6L+coulomb", "linear"), ("6K+coulomb", "linear")],
)
def test_lpv_observer_equals_reference(
    built_fmus, variant, method, lpv_designs, two_axis_run, tmp_path
):
    """lpv = true: the schedule inside every 25th tick, before its update (1 s of the two-axis
    run, 100 schedules), to the bit of reference.lpv_observer."""
    _, run = two_axis_run
    lpv = lpv_designs[variant]
    data = {
        "parameters": lpv_observer_parameters(lpv, method),
        **{name: getattr(run, name)[:K].tolist() for name in ("Iref2", "q2m", "q3m")},
    }
    path = tmp_path / "lpv.json"
    path.write_text(json.dumps(data))
    got = np.array(case(built_fmus, "lpv", str(path)))
    ref = run_lpv_observer(LPVObserver(lpv, method), run.Iref2[:K], run.q2m[:K], run.q3m[:K])
    assert np.array_equal(got[:, 0], ref.dq2_hat)
    assert np.array_equal(got[:, 1], ref.q2m_hat)
    assert np.array_equal(got[:, 2], ref.e)


@pytest.mark.parametrize("bad", ["Iref2:nan", "Iref2:inf", "Iref3:nan"])
def test_non_finite_input_refused(built_fmus, bad):
    (row,) = case(built_fmus, "nan", bad)
    assert row[0] == "refused"


@pytest.mark.parametrize(
    "arg",
    [
        'Plant:{"K22": -1.0}',
        'Observer:{"n": 3}',
        'Observer:{"lpv": true, "lpv_q3_step": 0.0}',
        'Observer:{"lpv": true, "lpv_points": 34}',
        'Observer:{"lpv_tables": "fxp1:00000000:AAAAAAAAAAA="}',
        'Observer:{"lpv_tables": "3,234 scalars"}',
        'DisturbanceObserver:{"n_do": 12}',
        'Excitation:{"f_max": 2000.0}',
        'Plant:{"Jm3": 0.0}',
        'Plant:{"axis3_moving": true, "M22": 4.2}',
        'Excitation:{"amplitude3": 1.6}',
    ],
)
def test_invalid_parameters_refused(built_fmus, arg):
    (row,) = case(built_fmus, "invalid", arg)
    assert row[0] == "refused"


def test_build_after_a_pythonfmu_fmu_ran_in_the_process(built_fmus, tmp_path):
    """Regression: once a pythonfmu FMU has run in a process, `import pythonfmu` may resolve to
    the copy embedded in that FMU's resources (no binaries/): building in-process then made
    FMUs without their shared library. build_pythonfmus builds in a fresh interpreter."""
    code = f"""
import sys, tempfile, zipfile
sys.path.insert(0, {str(HERE)!r})
from pathlib import Path
from fmu_driver import Driver, Unzipped, skip_shutdown
d = Driver(Unzipped(Path({str(built_fmus["Excitation"]["py"])!r}), Path(tempfile.mkdtemp())))
d.initialize()
d.tick()
from flexobs.fmu.pythonfmu.build import build_pythonfmus
fmu = build_pythonfmus({str(tmp_path)!r}, ["excitation"], force=True)["Excitation"]
print(sorted(n for n in zipfile.ZipFile(fmu).namelist() if n.startswith("binaries/")))
skip_shutdown()  # the Excitation instance stays alive (see fmu_driver.skip_shutdown)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "binaries/linux64/Excitation.so" in r.stdout
