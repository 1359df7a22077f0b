"""flexobs.cosim.Master on clocked FMI 3.0 FMUs (the C framework's Counter fixture), alone and
mixed with the FMI 2.0 flavour of the same model: the tick sequence, same-tick propagation,
clock agreement, FMU errors with the FMU's log, and the cost per tick."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import (
    COUNTER_CONNECTORS,
    COUNTER_RECORD,
    Comp,
    FmuSet,
    counter_input,
    counters,
    session_fmus,
    ssd,
    write_ssp,
)

from flexobs.cosim import Master, load_ssp
from flexobs.errors import FMUError, SSPError

TS = 0.0004


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    f = session_fmus(tmp_path_factory.mktemp("cosim"))
    if f.counter3 is None:
        pytest.skip(f"the C Counter fixture could not be built: {f.counter_error}")
    return f


def expected_chain(u: np.ndarray, depth: int, gain: float = 1.0) -> np.ndarray:
    """y = acc + gain*u, acc += gain*u per tick: y is the running sum, applied depth times."""
    y = u.copy()
    for i in range(depth):
        y = np.cumsum((gain if i == 0 else 1.0) * y)
    return y


def test_description_and_time_base(tmp_path: Path, fmus: FmuSet) -> None:
    with load_ssp(counters(tmp_path, fmus, dict.fromkeys("AB", "resources/C3.fmu"))) as s:
        d = s.components["A"].fmu
        assert d.fmi_version == 3 and d.has_event_mode
        (clock,) = d.input_clocks
        assert (clock.name, clock.interval_variability, clock.interval_decimal) == (
            "tick",
            "constant",
            0.0004,
        )
        assert d.depends_on("y") == ("u", "hold") and d.depends_on("count") == ()


def test_clocked_chain_propagates_within_the_tick(tmp_path: Path, fmus: FmuSet) -> None:
    n = 25
    u = counter_input(n)
    p = counters(tmp_path, fmus, dict.fromkeys("ABCD", "resources/C3.fmu"))
    with Master(
        p, record=COUNTER_RECORD, input_override={"A.u": u}, extra_parameters={"A": {"gain": 2.0}}
    ) as m:
        r = m.run(n * TS)
    for depth, name in enumerate(["A.y", "B.y", "C.y", "D.y"], 1):
        np.testing.assert_allclose(r[name], expected_chain(u, depth, 2.0), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(r["D.count"], np.arange(n))  # one discrete update per tick
    np.testing.assert_allclose(r["A.acc"], r["A.y"] - 2.0 * u, atol=1e-12)  # local, clock active
    np.testing.assert_array_equal(r["B.offset"], r["A.z_out"])  # unclocked pair, same tick
    assert np.all(np.diff(r["A.z_out"][3:]) != 0)  # the lag is integrated between ticks


def test_fmi3_and_fmi2_flavours_mix_and_agree(tmp_path: Path, fmus: FmuSet) -> None:
    n = 25
    u = counter_input(n)
    p3 = counters(tmp_path / "3", fmus, dict.fromkeys("ABCD", "resources/C3.fmu"))
    p_mixed = counters(
        tmp_path / "m",
        fmus,
        {
            "A": "resources/C3.fmu",
            "B": "resources/C2.fmu",
            "C": "resources/C3.fmu",
            "D": "resources/C2.fmu",
        },
    )
    with Master(p3, record=COUNTER_RECORD, input_override={"A.u": u}) as m:
        r3 = m.run(n * TS)
    with Master(p_mixed, record=COUNTER_RECORD, input_override={"A.u": u}) as m:
        assert m.time_base.clocks == {"A": (1,), "C": (1,)}
        rm = m.run(n * TS)
    for name in COUNTER_RECORD:
        np.testing.assert_array_equal(rm[name], r3[name], err_msg=name)


@pytest.mark.parametrize(
    "sources, message",
    [
        (
            {"A": "resources/C3.fmu", "B": "resources/C3slow.fmu"},
            r"FMUs whose clocks disagree: A.tick interval = 0.0004 s; B.tick interval = 0.001 s",
        ),
        (
            {"A": "resources/C3slow.fmu", "B": "resources/C2.fmu"},
            r"A.tick interval = 0.001 s; B \(FMI 2 stepSize\) = 0.0004 s",
        ),
    ],
)
def test_disagreeing_clocks_refused(
    tmp_path: Path, fmus: FmuSet, sources: dict[str, str], message: str
) -> None:
    with pytest.raises(SSPError, match=message):
        Master(counters(tmp_path, fmus, sources))


def test_stop_time_off_the_tick_refused(tmp_path: Path, fmus: FmuSet) -> None:
    p = counters(tmp_path, fmus, dict.fromkeys("AB", "resources/C3slow.fmu"))
    with pytest.raises(SSPError, match="not a positive multiple of the tick Ts = 0.001 s"):
        Master(p).run(0.0014)


def test_fmu_refusal_is_reported_with_its_log(tmp_path: Path, fmus: FmuSet) -> None:
    p = counters(tmp_path, fmus, dict.fromkeys("AB", "resources/C3.fmu"))
    with Master(p, extra_parameters={"B": {"gain": -1.0}}) as m:
        with pytest.raises(FMUError) as err:
            m.run(0.004)
    msg = str(err.value)
    assert msg.startswith("FMU B (resources/C3.fmu): fmi3ExitInitializationMode returned Error")
    assert "gain = -1 must be > 0" in msg
    p = counters(tmp_path, fmus, {"A": "resources/C3.fmu", "B": "resources/C2.fmu"})
    with Master(p, extra_parameters={"B": {"tau": 0.0}}) as m:
        with pytest.raises(
            FMUError,
            match=r"(?s)fmi2ExitInitializationMode returned Error.*"
            r"tau = 0 must be > 0",
        ):
            m.run(0.004)


def test_refused_inputs_stop_the_run_at_the_tick(tmp_path: Path, fmus: FmuSet) -> None:
    """The framework refuses NaN inputs; the master names the call and the tick."""
    u = np.ones(10)
    p = counters(tmp_path, fmus, dict.fromkeys("AB", "resources/C3.fmu"))
    with Master(p, input_override={"A.u": u}) as m:
        m.input_override[next(iter(m.input_override))][6] = np.nan  # bypass the up-front check
        with pytest.raises(FMUError, match=r"FMU A .*fmi3SetFloat64 returned Error at tick 6"):
            m.run(10 * TS)


def test_cost_per_tick_of_four_clocked_fmus(tmp_path: Path, fmus: FmuSet) -> None:
    p = counters(tmp_path, fmus, dict.fromkeys("ABCD", "resources/C3.fmu"))
    with Master(p, record=["D.y"], input_override={"A.u": np.ones(2500)}) as m:
        m.run(1.0)
        assert m.last_run is not None
        us = m.last_run.us_per_tick
    print(f"\n4 clocked FMI 3 FMUs (C): {us:.1f} us per tick")
    assert us < 500


def test_clocked_loop_refused_and_units_checked(tmp_path: Path, fmus: FmuSet) -> None:
    comps = [Comp(n, "resources/C3.fmu", COUNTER_CONNECTORS) for n in "AB"]
    files = {"resources/C3.fmu": fmus.counter3}
    loop = write_ssp(tmp_path / "loop.ssp", ssd(comps, [("A.y", "B.u"), ("B.y", "A.u")]), files)
    with pytest.raises(SSPError, match=r"algebraic loop: A.y -> B.u -> B.y -> A.u -> A.y"):
        Master(loop)  # type: ignore[arg-type]
    # the FMU declares y in A; a connector in mA would need a unit conversion
    text = ssd(comps, [("A.y", "B.u")]).replace(
        '<ssd:Connector name="u" kind="input"></ssd:Connector>',
        '<ssd:Connector name="u" kind="input"><ssc:Real unit="mA"/></ssd:Connector>',
    )
    p = write_ssp(tmp_path / "units.ssp", text, files)  # type: ignore[arg-type]
    with pytest.raises(SSPError, match=r"units differ \('A' -> 'mA'\) and 'mA' is not defined"):
        load_ssp(p)
    # defined in the SSD's Units, A -> mA is a factor of 1000 on the connection
    units = (
        '<ssd:Units><ssc:Unit name="mA"><ssc:BaseUnit A="1" factor="0.001"/></ssc:Unit>'
        "</ssd:Units></ssd:SystemStructureDescription>"
    )
    defined = text.replace("</ssd:SystemStructureDescription>", units)
    with load_ssp(write_ssp(tmp_path / "mA.ssp", defined, files)) as s:  # type: ignore[arg-type]
        (c,) = s.connections
        assert (c.factor, c.offset) == (1000.0, 0.0)
    text = text.replace("<ssd:Connection ", '<ssd:Connection suppressUnitConversion="true" ')
    p = write_ssp(tmp_path / "units.ssp", text, files)  # type: ignore[arg-type]
    load_ssp(p).close()
    with pytest.raises(SSPError, match=r"A.tau has unit 's' but the parameter is given in 'ms'"):
        ssv_ms = (
            '<?xml version="1.0"?><ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
            'SystemStructureParameterValues" version="1.0" name="p"><ssv:Parameters>'
            '<ssv:Parameter name="tau"><ssv:Real value="2" unit="ms"/></ssv:Parameter>'
            "</ssv:Parameters></ssv:ParameterSet>"
        )
        (tmp_path / "ms.ssv").write_text(ssv_ms)
        Master(p, extra_parameters={"A": tmp_path / "ms.ssv"})
