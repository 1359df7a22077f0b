"""flexobs.cosim.Master on FMI 2.0 (pythonfmu) FMUs: Gauss-Seidel ordering, loops, transforms,
pass-through of Integer/Boolean, time base, recording, overrides, FMU errors, and the difference
to fmpy's Jacobi ``simulate_ssp``."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import Comp, FmuSet, linear, session_fmus, ssd, write_ssp
from fmpy.ssp.simulation import simulate_ssp

from flexobs.cosim import Master, read_csv_columns, simulate
from flexobs.cosim.progress import Progress
from flexobs.errors import FMUError, InputError, SSPError

TS = 0.0004


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


def files(fmus: FmuSet) -> dict[str, Path]:
    return {
        "resources/Source.fmu": fmus.source,
        "resources/Gain.fmu": fmus.gain,
        "resources/GainAll.fmu": fmus.gain_all,
        "resources/GainSlow.fmu": fmus.gain_slow,
        "resources/Delay.fmu": fmus.delay,
        "resources/Faulty.fmu": fmus.faulty,
    }


SRC = Comp("S", "resources/Source.fmu", [("y", "output"), ("n", "output"), ("even", "output")])


def gain(name: str, source: str = "resources/Gain.fmu") -> Comp:
    return Comp(
        name,
        source,
        [
            ("u", "input"),
            ("y", "output"),
            ("ni", "input"),
            ("no", "output"),
            ("bi", "input"),
            ("bo", "output"),
        ],
    )


def chain_ssp(tmp_path: Path, fmus: FmuSet, transform: str = "") -> Path:
    """S -> A -> B -> C, all direct feed-through."""
    text = ssd(
        [SRC, gain("A"), gain("B"), gain("C")],
        [("S.y", "A.u"), ("A.y", "B.u", transform), ("B.y", "C.u")],
    )
    return write_ssp(tmp_path / "chain.ssp", text, files(fmus))


def test_chain_propagates_within_the_tick(tmp_path: Path, fmus: FmuSet) -> None:
    """Gauss-Seidel: C.y(k) == S.y(k), not S.y(k - 3) as a Jacobi master would give."""
    with Master(chain_ssp(tmp_path, fmus), record=["S.y", "A.y", "B.y", "C.y"]) as m:
        assert [str(s) for s in m.schedule.steps] == [
            "get S.y",
            "set A.u",
            "get A.y",
            "set B.u",
            "get B.y",
            "set C.u",
        ]
        r = m.run(0.004)
    np.testing.assert_array_equal(r["time"], np.arange(10) * TS)
    np.testing.assert_allclose(r["S.y"], np.arange(10) * TS, rtol=1e-15)
    for name in ("A.y", "B.y", "C.y"):
        np.testing.assert_array_equal(r[name], r["S.y"])


def test_differs_from_fmpy_simulate_ssp_which_is_jacobi(tmp_path: Path, fmus: FmuSet) -> None:
    """fmpy's simulate_ssp sets every input from the previous step's outputs: one step of delay
    per connection.  Its row i holds the outputs after the step to t_(i+1)."""
    p = chain_ssp(tmp_path, fmus)
    jac = simulate_ssp(str(p), stop_time=0.004, step_size=TS)
    with Master(p, record=["S.y", "C.y"]) as m:
        gs = m.run(0.004)
    ramp = np.arange(11) * TS  # S.y at t_0 .. t_10
    np.testing.assert_allclose(jac["S.y"], ramp[1:], rtol=1e-12)  # row i: t_(i+1)
    np.testing.assert_allclose(jac["A.y"][1:], ramp[1:-1], rtol=1e-12)  # 1 connection: 1 step
    np.testing.assert_allclose(jac["C.y"][3:], ramp[1:-3], rtol=1e-12)  # 3 connections: 3 steps
    np.testing.assert_allclose(gs["C.y"], ramp[:-1], rtol=1e-15)  # ours: no delay at all
    # at the same simulated instant t_(i+1), Jacobi's C.y lags the true C.y by 3 ticks
    np.testing.assert_allclose(gs["C.y"][4:] - jac["C.y"][3:9], 3 * TS, rtol=1e-9)


def test_linear_transformation_on_a_connection(tmp_path: Path, fmus: FmuSet) -> None:
    p = chain_ssp(tmp_path, fmus, linear(-2.0, 0.5))
    r = simulate(p, 0.002, record=["S.y", "B.u", "C.y"])
    np.testing.assert_allclose(r["B.u"], -2.0 * r["S.y"] + 0.5, rtol=1e-15)
    np.testing.assert_array_equal(r["C.y"], r["B.u"])


def test_integer_and_boolean_pass_through(tmp_path: Path, fmus: FmuSet) -> None:
    text = ssd([SRC, gain("A")], [("S.n", "A.ni"), ("S.even", "A.bi")])
    p = write_ssp(tmp_path / "ib.ssp", text, files(fmus))
    r = simulate(p, 0.0024, record=["S.n", "A.no", "A.bi", "A.bo"])
    np.testing.assert_array_equal(r["S.n"], np.arange(6))
    np.testing.assert_array_equal(r["A.no"], np.arange(6) + 1)
    assert r["A.no"].dtype == np.int64 and r["A.bo"].dtype == np.bool_
    np.testing.assert_array_equal(r["A.bi"], np.arange(6) % 2 == 0)
    np.testing.assert_array_equal(r["A.bo"], np.arange(6) % 2 == 1)


def test_declared_algebraic_loop_is_refused_with_the_loop_named(
    tmp_path: Path, fmus: FmuSet
) -> None:
    text = ssd([gain("A"), gain("B")], [("A.y", "B.u"), ("B.y", "A.u")])
    p = write_ssp(tmp_path / "loop.ssp", text, files(fmus))
    with pytest.raises(SSPError, match=r"algebraic loop: A.y -> B.u -> B.y -> A.u -> A.y"):
        Master(p)


def test_missing_dependencies_mean_all_inputs(tmp_path: Path, fmus: FmuSet) -> None:
    """Without declared dependencies every output depends on every input (FMI 2.0 Sec. 2.2.8):
    A.no -> B.ni and B.bo -> A.bi then close a (false) loop; the true ones do not."""
    conns = [("A.no", "B.ni"), ("B.bo", "A.bi")]
    text = ssd([gain("A", "resources/GainAll.fmu"), gain("B", "resources/GainAll.fmu")], conns)
    p = write_ssp(tmp_path / "false-loop.ssp", text, files(fmus))
    with pytest.raises(SSPError, match=r"algebraic loop: A.no -> B.ni -> B.bo -> A.bi -> A.no"):
        Master(p)
    text = ssd([gain("A"), gain("B")], conns)
    p = write_ssp(tmp_path / "no-loop.ssp", text, files(fmus))
    r = simulate(p, 0.0008, record=["B.no", "A.bi"])
    np.testing.assert_array_equal(r["B.no"], [2, 2])  # A.ni = 0 -> A.no = 1 -> B.no = 2
    np.testing.assert_array_equal(r["A.bi"], [True, True])  # B.bi = false -> B.bo = true


def test_loop_through_a_delay_runs(tmp_path: Path, fmus: FmuSet) -> None:
    """A -> D -> A is no algebraic loop when D declares no feed-through: y(k) = u(k-1)."""
    d = Comp("D", "resources/Delay.fmu", [("u", "input"), ("y", "output")])
    text = ssd([gain("A"), d], [("A.y", "D.u"), ("D.y", "A.u")])
    p = write_ssp(tmp_path / "delay.ssp", text, files(fmus))
    with Master(p, record=["A.y", "D.y"], extra_parameters={"A": {"c": 1.0}}) as m:
        assert str(m.schedule) == "1. get D.y\n2. set A.u\n3. get A.y\n4. set D.u"
        r = m.run(0.002)
    np.testing.assert_array_equal(r["A.y"], [1, 2, 3, 4, 5])  # y = u + 1, u = previous y
    np.testing.assert_array_equal(r["D.y"], [0, 1, 2, 3, 4])


def test_stop_time_and_step_checks(tmp_path: Path, fmus: FmuSet) -> None:
    m = Master(chain_ssp(tmp_path, fmus))
    with pytest.raises(
        SSPError,
        match=r"stop time 0.0101 s is not a positive multiple of the "
        r"tick Ts = 0.0004 s \(25.25 ticks\)",
    ):
        m.run(0.0101)
    with pytest.raises(SSPError, match="not a positive multiple"):
        m.run(-0.0004)
    with pytest.raises(SSPError, match="no stop time given"):
        m.run()
    assert len(m.run(1.2)["time"]) == 3000  # 1.2 / 0.0004 is 2999.9999999999995 in floats
    m.close()
    text = ssd([gain("A"), gain("B", "resources/GainSlow.fmu")], [("A.y", "B.u")])
    p = write_ssp(tmp_path / "slow.ssp", text, files(fmus))
    # multi-rate (issue 24): steps of 0.4 and 1 ms run on their common base step of 0.2 ms
    with Master(p) as m:
        assert m.tick == pytest.approx(0.0002, rel=1e-12)
        assert dict(m.time_base.steps) == {"A": 2, "B": 5}
    with pytest.raises(SSPError, match="the requested step size = 0.001 s"):
        Master(chain_ssp(tmp_path, fmus), step_size=0.001)


def test_recording_kinds_and_default_stop_time(tmp_path: Path, fmus: FmuSet) -> None:
    """Outputs through the exchange, unconnected outputs, inputs, parameters."""
    text = ssd([SRC, gain("A")], [("S.y", "A.u")], stop_time=0.0016)
    p = write_ssp(tmp_path / "rec.ssp", text, files(fmus))
    with Master(
        p, record=["A.y", "S.n", "A.u", "A.k", "A.bo"], extra_parameters={"A": {"k": 2.0}}
    ) as m:
        r = m.run()
        assert m.last_run is not None and m.last_run.ticks == 4 and m.last_run.us_per_tick > 0
    assert list(r) == ["time", "A.y", "S.n", "A.u", "A.k", "A.bo"]
    np.testing.assert_allclose(r["A.y"], 2 * r["A.u"], rtol=1e-15)
    np.testing.assert_array_equal(r["S.n"], [0, 1, 2, 3])
    np.testing.assert_array_equal(r["A.k"], [2.0] * 4)
    np.testing.assert_array_equal(r["A.bo"], [True] * 4)
    for bad, message in [
        ("A.nope", "has no such variable"),
        ("Z.y", "not of the form"),
        ("A", "not of the form"),
    ]:
        with pytest.raises(SSPError, match=message):
            Master(p, record=[bad])


def test_csv_log_replaces_an_output(tmp_path: Path, fmus: FmuSet) -> None:
    n = 8
    t = np.arange(n) * TS
    log = np.sin(1000.0 * t)
    csv = tmp_path / "log.csv"
    csv.write_text(
        "time,Iref\n"
        + "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), log.tolist(), strict=True))
    )
    cols = read_csv_columns(csv, ["Iref"], tick=TS)
    p = chain_ssp(tmp_path, fmus, linear(2.0))
    with Master(p, record=["S.y", "A.y", "C.y"], input_override={"S.y": cols["Iref"]}) as m:
        assert str(m.schedule.steps[0]) == "set A.u"  # S.y is no longer read from the FMU
        r = m.run(n * TS)
        np.testing.assert_array_equal(r["S.y"], log)  # the recorded output is the override
        np.testing.assert_array_equal(r["A.y"], log)
        np.testing.assert_allclose(r["C.y"], 2.0 * log, rtol=1e-15)
        with pytest.raises(InputError, match=r"S.y: 8 samples, the run needs 10"):
            m.run(10 * TS)
    with pytest.raises(InputError, match="sample 2 is nan"):
        Master(p, input_override={"S.y": [0.0, 1.0, np.nan]})


def test_override_of_an_input_cuts_its_connection(tmp_path: Path, fmus: FmuSet) -> None:
    p = chain_ssp(tmp_path, fmus)
    r = simulate(p, 0.0016, record=["A.y", "B.u", "C.y"], input_override={"B.u": [5, 6, 7, 8]})
    np.testing.assert_array_equal(r["B.u"], [5, 6, 7, 8])
    np.testing.assert_array_equal(r["C.y"], [5, 6, 7, 8])
    np.testing.assert_allclose(r["A.y"], np.arange(4) * TS, rtol=1e-15)


def test_fmu_error_names_fmu_call_tick_and_log_and_frees(tmp_path: Path, fmus: FmuSet) -> None:
    f = Comp("Faulty7", "resources/Faulty.fmu", [("u", "input")])
    text = ssd([SRC, f], [("S.y", "Faulty7.u")])
    p = write_ssp(tmp_path / "faulty.ssp", text, files(fmus))
    tmp = Path(tempfile.gettempdir())
    with Master(p, extra_parameters={"Faulty7": {"fail_at": 5}}) as m:
        with pytest.raises(FMUError) as err:
            m.run(0.004)
    msg = str(err.value)
    assert msg.startswith(
        "FMU Faulty7 (resources/Faulty.fmu): fmi2DoStep returned Discard at tick 5 (t = 0.002 s)"
    )
    assert "[Error] logStatusError: u = 0.002 refused at tick 5" in msg
    assert not list(tmp.glob("flexobs-Faulty7-*"))  # the unpacked FMU was removed


def test_progress_bar_only_after_its_delay() -> None:
    out = io.StringIO()
    bar = Progress(100, True, stream=out, delay=0.0)
    bar.update(50)
    bar.close()
    assert "50.0%" in out.getvalue() and out.getvalue().endswith("s" + " " * 16 + "\n")
    quiet = io.StringIO()
    bar = Progress(100, True, stream=quiet, delay=60.0)
    bar.update(50)
    bar.close()
    assert quiet.getvalue() == ""
    assert not Progress(100, None, stream=io.StringIO()).enabled  # not a terminal: off


def test_master_cost_per_tick(tmp_path: Path, fmus: FmuSet) -> None:
    """Not a benchmark (see benchmarks/), but the cost must stay in the tens of microseconds."""
    with Master(chain_ssp(tmp_path, fmus), record=["C.y"]) as m:
        m.run(0.4)
        assert m.last_run is not None
        print(f"\nFMI 2 pythonfmu chain of 4: {m.last_run.us_per_tick:.1f} us per tick")
        assert m.last_run.us_per_tick < 500


def test_cosim_imports_only_fmpy_numpy_lxml_and_the_standard_library() -> None:
    """ARCHITECTURE Sec. 7: flexobs.cosim is generic; it never imports the model side.  Of
    flexobs it may use the typed errors, the C toolchain, the memory check and the atomic
    output files, which know no models either."""
    import ast
    import sys

    import flexobs.cosim
    import flexobs.memory
    import flexobs.outputs
    import flexobs.toolchain

    shared = (
        "flexobs.cosim",
        "flexobs.errors",
        "flexobs.toolchain",
        "flexobs.memory",
        "flexobs.outputs",
    )
    rules = [
        (path, {"fmpy", "numpy", "lxml"}, shared)
        for path in Path(flexobs.cosim.__file__).parent.glob("*.py")
    ]
    rules.append((Path(flexobs.toolchain.__file__), set(), ("flexobs.errors", "flexobs.outputs")))
    rules.append((Path(flexobs.memory.__file__), set(), ("flexobs.errors",)))
    # matplotlib: imported only to check a --plot suffix, never on the master's path
    rules.append((Path(flexobs.outputs.__file__), {"matplotlib"}, ("flexobs.errors",)))
    for path, third_party, flexobs_modules in rules:
        allowed = third_party | set(sys.stdlib_module_names)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module == "flexobs":
                names = [f"flexobs.{a.name}" for a in node.names]  # from flexobs import x
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 1 or node.module == "errors", (path.name, node.module)
                continue
            else:
                continue
            for name in names:
                if name.startswith("flexobs."):
                    assert name.startswith(flexobs_modules), (path.name, name)
                    continue
                assert name.split(".")[0] in allowed, (path.name, name)
