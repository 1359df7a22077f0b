"""The native engine (``Master.run(engine="native")``, flexobs.cosim.native) equals the Python
loop bit for bit -- on the product's FMI 3, FMI 2 and FMI 3 fixed-step SSPs and on the master's
generic fixtures (clocked FMI 3 chains, FMI 2/3 mixes, affine connections, Integer/Boolean,
overrides) -- and an FMU error inside the C loop raises the Python loop's FMUError, after which
the process goes on. Timings belong to benchmarks/cosim.py, not here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import (
    COUNTER_RECORD,
    Comp,
    FmuSet,
    counter_input,
    counters,
    linear,
    session_fmus,
    ssd,
    write_ssp,
)

from flexobs.cosim import Master
from flexobs.errors import FMUError, InputError
from flexobs.reference import Excitation, Plant, run_observer, run_plant
from flexobs.ssp.simulation import SIGNALS, variant_parameters

TS = 0.0004
STOP = 0.8
K = int(round(STOP / TS))


def both_engines(ssp, stop: float, **kwargs) -> tuple[dict, dict]:
    """The same Master run by the Python loop and by the native loop."""
    with Master(ssp, progress=False, **kwargs) as m:
        py = m.run(stop)
        assert m.last_run is not None and m.last_run.engine == "python"
        nat = m.run(stop, engine="native")
        assert m.last_run is not None and m.last_run.engine == "native"
    return py, nat


def assert_identical(py: dict, nat: dict) -> None:
    assert list(py) == list(nat)
    for key in py:
        assert nat[key].dtype == py[key].dtype, key
        # bit for bit: array_equal would also accept -0.0 == 0.0
        assert nat[key].tobytes() == py[key].tobytes(), (key, np.abs(nat[key] - py[key]).max())


def product_kwargs(variant: str, encoder_bits: int = 0, **kw) -> dict:
    extra = {"Plant": ["resources/nominal.ssv", {"encoder_bits": encoder_bits}]}
    extra.update(variant_parameters(variant, set(), "nominal"))
    return dict(extra_parameters=extra, record=list(SIGNALS.values()), **kw)


# ------------------------------------------------------------------------------ the product


@pytest.mark.parametrize("flavour", ["fmi3", "fmi2"])
@pytest.mark.parametrize("variant", ["6L+coulomb+do", "4L", "7K"])
def test_native_equals_python_on_the_product(ssps, flavour, variant):
    py, nat = both_engines(ssps[flavour], STOP, **product_kwargs(variant))
    assert_identical(py, nat)
    # and both are the reference (test_ssp_system checks every variant for the Python loop)
    from flexobs.design import design_observer
    from flexobs.ssp.parameters import get_params

    pr = run_plant(Plant(get_params("nominal"), encoder_bits=0), Excitation().current(range(K)))
    r = run_observer(design_observer(variant, get_params("nominal")), pr.Iref2, pr.q2m)
    assert np.array_equal(nat["Observer.dq2_hat"], r.dq2_hat)
    assert np.array_equal(nat["DisturbanceObserver.d_hat"], r.d_hat)


@pytest.mark.parametrize("variant,bits", [("6L+coulomb+do", 20), ("7K", 0)])
def test_fixed_ssp_equals_the_fmi2_ssp_in_both_engines(ssps, variant, bits):
    """flexobs-fmi3-fixed.ssp (FMI 3 without clocks: set, get, fmi3DoStep of Ts, as FMI 2)
    through our master, Python and native loop, gives the FMI 2 SSP's results to the bit;
    and so does `flexobs simulate`'s library call with either engine."""
    kw = product_kwargs(variant, encoder_bits=bits)
    fixed = both_engines(ssps["fmi3-fixed"], STOP, **kw)
    fmi2 = both_engines(ssps["fmi2"], STOP, **kw)
    for run in (*fixed, fmi2[1]):
        assert_identical(fmi2[0], run)
    from flexobs.ssp.simulation import simulate_ssp

    runs = [
        simulate_ssp(ssps[f], variant=variant, stop_time=STOP, engine=e, progress=False)
        for f, e in (("fmi2", "python"), ("fmi3-fixed", "python"), ("fmi3-fixed", "native"))
    ]
    for r in runs[1:]:
        assert r.fit == runs[0].fit
        assert_identical(runs[0].signals, r.signals)


def test_native_with_quantised_encoder_and_input_override(ssps):
    """A recorded log replacing the Excitation output (samples read from a numpy array)."""
    u = np.sin(np.arange(K) * 0.01) * 3.0
    py, nat = both_engines(
        ssps["fmi3"],
        STOP,
        **product_kwargs("5K+coulomb", encoder_bits=20, input_override={"Excitation.Iref2": u}),
    )
    assert_identical(py, nat)
    assert np.array_equal(nat["Excitation.Iref2"], u)


@pytest.mark.parametrize("flavour,call", [("fmi3", "fmi3SetFloat64"), ("fmi2", "fmi2SetReal")])
def test_nan_input_inside_the_loop_raises_and_the_process_goes_on(ssps, flavour, call):
    u = np.full(K, 0.5)
    messages = {}
    for engine in ("python", "native"):
        kw = product_kwargs("6L+coulomb+do", input_override={"Excitation.Iref2": u.copy()})
        with Master(ssps[flavour], progress=False, **kw) as m:
            m.input_override[next(iter(m.input_override))][123] = np.nan  # past the up-front check
            with pytest.raises(FMUError) as err:
                m.run(STOP, engine=engine)
        messages[engine] = str(err.value)
    assert messages["native"] == messages["python"]
    first = messages["native"].splitlines()[0]
    assert first.startswith(f"FMU Plant (resources/Plant.fmu): {call} returned Error at tick 123")
    assert "is not finite" in messages["native"]  # the FMU's own log line
    # the instances were freed and the next runs work, natively too
    py, nat = both_engines(ssps[flavour], 0.04, **product_kwargs("4L"))
    assert_identical(py, nat)


def test_diverging_plant_error_matches_the_python_loop(ssps):
    """A finite but absurd current: the plant's fmi3DoStep fails one tick later."""
    u = np.zeros(K)
    u[100] = 1e308
    messages = {}
    for engine in ("python", "native"):
        kw = product_kwargs("4L", input_override={"Excitation.Iref2": u})
        with Master(ssps["fmi3"], progress=False, **kw) as m:
            with pytest.raises(FMUError) as err:
                m.run(STOP, engine=engine)
        messages[engine] = str(err.value)
    assert messages["native"] == messages["python"]
    assert (
        "Plant" in messages["native"]
        and "fmi3DoStep returned Error at tick 101" in (messages["native"])
    )


def test_profile_and_engine_checks(ssps):
    with Master(ssps["fmi3"], progress=False, **product_kwargs("6L+do")) as m:
        m.run(0.2, engine="native", profile=True)
        prof = m.last_run.profile
        assert prof is not None
        comps = {"Excitation", "Plant", "Observer", "DisturbanceObserver"}
        assert set(prof) == comps | {"(master)", "(timer per call)"}
        assert all(prof[c] > 0 for c in comps) and prof["(timer per call)"] > 0
        with pytest.raises(InputError, match="engine 'c'"):
            m.run(0.2, engine="c")
        with pytest.raises(InputError, match="needs engine='native'"):
            m.run(0.2, profile=True)


def test_simulate_ssp_and_cli_engine(ssps):
    from flexobs.ssp.simulation import simulate_ssp

    a = simulate_ssp(ssps["fmi2"], variant="4L+do", stop_time=0.4, progress=False)
    b = simulate_ssp(ssps["fmi2"], variant="4L+do", stop_time=0.4, engine="native")
    assert a.fit == b.fit and all(np.array_equal(a.signals[c], b.signals[c]) for c in a.signals)
    r = subprocess.run(
        [sys.executable, "-m", "flexobs.cli", "simulate", str(ssps["fmi3"]), "--engine",
         "native", "--stop-time", "0.4"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "native engine" in r.stdout


def test_pythonfmu_ssp_runs_natively_in_a_fresh_process(ssps):
    """pythonfmu FMUs are ordinary FMI 2 libraries: supported, bit-identical (not faster)."""
    script = (
        "import sys, numpy as np\n"
        "from flexobs.cosim import Master\n"
        "from flexobs.ssp.simulation import SIGNALS, variant_parameters\n"
        "extra = {'Plant': ['resources/nominal.ssv', {'encoder_bits': 0}]}\n"
        "extra.update(variant_parameters('6L+coulomb+do', set(), 'nominal'))\n"
        "with Master(sys.argv[1], extra_parameters=extra, record=list(SIGNALS.values()),\n"
        "            progress=False) as m:\n"
        "    r = m.run(0.2, engine='native')\n"
        "np.savez(sys.argv[2], **{k.replace('.', '_'): v for k, v in r.items()})\n"
    )
    out = Path(ssps["pythonfmu"]).with_name("native-pythonfmu.npz")
    r = subprocess.run(
        [sys.executable, "-c", script, str(ssps["pythonfmu"]), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    got = np.load(out)
    with Master(ssps["fmi2"], progress=False, **product_kwargs("6L+coulomb+do")) as m:
        c = m.run(0.2, engine="native")
    for key, v in c.items():
        assert got[key.replace(".", "_")].tobytes() == v.tobytes(), key


# --------------------------------------------------------------------- the generic fixtures


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("native-cosim"))


def test_clocked_and_mixed_counters(tmp_path: Path, fmus: FmuSet) -> None:
    """FMI 3 clocked chain with an unclocked pair, and FMI 3/FMI 2 mixed, records of locals."""
    if fmus.counter3 is None:
        pytest.skip(f"the C Counter fixture could not be built: {fmus.counter_error}")
    n = 40
    u = counter_input(n)
    for i, sources in enumerate(["3333", "3232"]):
        flavours = {c: f"resources/C{v}.fmu" for c, v in zip("ABCD", sources, strict=True)}
        p = counters(tmp_path / f"c{i}", fmus, flavours)
        py, nat = both_engines(
            p,
            n * TS,
            record=COUNTER_RECORD,
            input_override={"A.u": u},
            extra_parameters={"A": {"gain": 2.0}},
        )
        assert_identical(py, nat)
        assert np.array_equal(nat["D.count"], np.arange(n))


def _files(fmus: FmuSet) -> dict[str, Path]:
    return {
        "resources/Source.fmu": fmus.source,
        "resources/Gain.fmu": fmus.gain,
        "resources/Faulty.fmu": fmus.faulty,
    }


SRC = Comp("S", "resources/Source.fmu", [("y", "output"), ("n", "output"), ("even", "output")])


def _gain(name: str) -> Comp:
    conns = [("u", "input"), ("y", "output"), ("ni", "input"), ("no", "output")]
    return Comp(name, "resources/Gain.fmu", [*conns, ("bi", "input"), ("bo", "output")])


def test_affine_integer_boolean_and_overrides(tmp_path: Path, fmus: FmuSet) -> None:
    text = ssd(
        [SRC, _gain("A"), _gain("B")],
        [
            ("S.y", "A.u", linear(-2.0, 0.5)),
            ("A.y", "B.u"),
            ("S.n", "A.ni"),
            ("S.even", "A.bi"),
            ("A.no", "B.ni"),
            ("A.bo", "B.bi"),
        ],
    )
    p = write_ssp(tmp_path / "g.ssp", text, _files(fmus))
    record = ["S.y", "A.u", "B.u", "B.y", "A.no", "B.ni", "B.no", "A.bi", "B.bo", "A.k"]
    py, nat = both_engines(p, 0.004, record=record)
    assert_identical(py, nat)
    assert nat["B.no"].dtype == np.int64 and nat["B.bo"].dtype == np.bool_
    # an overridden Integer output (int64 samples into an fmi2Integer) and an overridden input
    over = {"S.n": np.arange(10) * 2, "B.u": np.linspace(0.0, 1.0, 10)}
    py, nat = both_engines(p, 0.004, record=record, input_override=over)
    assert_identical(py, nat)
    assert np.array_equal(nat["B.u"], over["B.u"])


def test_fmu_discard_in_the_native_loop(tmp_path: Path, fmus: FmuSet) -> None:
    f = Comp("Faulty7", "resources/Faulty.fmu", [("u", "input")])
    p = write_ssp(tmp_path / "f.ssp", ssd([SRC, f], [("S.y", "Faulty7.u")]), _files(fmus))
    with Master(p, extra_parameters={"Faulty7": {"fail_at": 5}}) as m:
        with pytest.raises(FMUError) as err:
            m.run(0.004, engine="native")
    msg = str(err.value)
    assert msg.startswith(
        "FMU Faulty7 (resources/Faulty.fmu): fmi2DoStep returned Discard at tick 5 (t = 0.002 s)"
    )
    assert "[Error] logStatusError: u = 0.002 refused at tick 5" in msg
