"""flexobs.cosim.ssp2: SSP 2.0 documents (structure checked in code), clock connectors and
clocked connections, what of 2.0 is refused; our FMI 3 system as an SSP 2.0 archive."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import (
    COUNTER_CONNECTORS,
    Comp,
    FmuSet,
    counter_input,
    session_fmus,
    ssd,
    ssv,
    write_ssp,
)

from flexobs.cosim import Master, load_ssp
from flexobs.errors import SSPError


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


def v2(text: str) -> str:
    """An SSP 1.0 document of the fixtures as SSP 2.0 (the namespaces stay SSP1's)."""
    return text.replace('version="1.0" name=', 'version="2.0" name=', 1)


def chain2(**kw: object) -> str:
    comps = [
        Comp("S", "resources/Source.fmu", [("y", "output", "Float64"), ("n", "output", "Int32")]),
        Comp("A", "resources/Gain.fmu", [("u", "input", "Float64"), ("y", "output")]),
    ]
    return v2(ssd(comps, [("S.y", "A.u")], **kw))  # type: ignore[arg-type]


def package(tmp_path: Path, fmus: FmuSet, text: str, files: dict | None = None) -> Path:
    res = {"resources/Source.fmu": fmus.source, "resources/Gain.fmu": fmus.gain}
    res.update(files or {})
    return write_ssp(tmp_path / "t.ssp", text, res)


def test_a_2_0_ssd_with_fmi3_types_loads_and_runs_like_its_1_0_twin(
    tmp_path: Path, fmus: FmuSet
) -> None:
    p2 = package(tmp_path / "2", fmus, chain2())
    one = chain2().replace('version="2.0"', 'version="1.0"', 1)
    one = one.replace("ssc:Float64", "ssc:Real").replace("ssc:Int32", "ssc:Integer")
    p1 = package(tmp_path / "1", fmus, one)
    with load_ssp(p2) as s:
        assert s.version == "2.0"
        assert [(str(c.source), str(c.target)) for c in s.connections] == [("S.y", "A.u")]
    runs = []
    for p in (p1, p2):
        with Master(p, record=["A.y"]) as m:
            runs.append(m.run(0.05)["A.y"])
    assert np.array_equal(runs[0], runs[1]) and np.any(runs[0] != 0)


def test_ssp_2_0_ssv_reads_fmi3_value_types(tmp_path: Path, fmus: FmuSet) -> None:
    values = v2(ssv({"k": 2.5, "c": 1.0})).replace("ssv:Real", "ssv:Float64")
    comps = [
        Comp("S", "resources/Source.fmu", [("y", "output", "Float64")]),
        Comp(
            "A",
            "resources/Gain.fmu",
            [("u", "input", "Float64")],
            '<ssd:ParameterBinding source="resources/a.ssv"/>',
        ),
    ]
    text = v2(ssd(comps, [("S.y", "A.u")]))
    with load_ssp(package(tmp_path, fmus, text, {"resources/a.ssv": values})) as s:
        assert (s.parameters["A"]["k"].value, s.parameters["A"]["c"].value) == (2.5, 1.0)
    array = values.replace(
        '<ssv:Float64 value="2.5"/>',
        '<ssv:Float64 value="2.5"><ssc:Dimension size="2"/></ssv:Float64>',
    )
    with pytest.raises(
        SSPError, match=r"line \d+: parameter 'k': array parameter values \(SSP 2.0\)"
    ):
        load_ssp(package(tmp_path, fmus, text, {"resources/a.ssv": array}))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda t: t.replace("<ssd:Elements>", "<ssd:Bogus/><ssd:Elements>", 1),
            r"not a valid SSP 2.0 document: line \d+: ssd:Bogus is not allowed inside "
            r"ssd:System",
        ),
        (
            lambda t: t.replace(' kind="input"', "", 1),
            r"line \d+: ssd:Connector lacks the required attribute 'kind'",
        ),
        (
            lambda t: t.replace('kind="input"', 'kind="sideways"', 1),
            r"ssd:Connector kind='sideways' is not one of input, output",
        ),
        (
            lambda t: t.replace("<ssd:Connection ", '<ssd:Connection suppressUnitConversion="no" '),
            r"suppressUnitConversion='no' is not one of true, false",
        ),
        (
            lambda t: t.replace("<ssd:Connection ", '<ssd:Connection colour="red" '),
            r"ssd:Connection has no attribute 'colour' in SSP 2.0",
        ),
    ],
)
def test_2_0_documents_are_checked_by_their_structure(
    tmp_path: Path, fmus: FmuSet, edit: object, message: str
) -> None:
    with pytest.raises(SSPError, match=message):
        load_ssp(package(tmp_path, fmus, edit(chain2())))  # type: ignore[operator]


def test_the_1_0_xsd_still_judges_1_0_documents(tmp_path: Path, fmus: FmuSet) -> None:
    one = chain2().replace('version="2.0"', 'version="1.0"', 1)  # Float64 is no SSP 1.0 type
    with pytest.raises(SSPError, match="does not validate against SystemStructureDescription"):
        load_ssp(package(tmp_path, fmus, one))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda t: t.replace(
                '<ssd:Connector name="u" kind="input"><ssc:Float64/>',
                '<ssd:Connector name="u" kind="input"><ssc:Float64/><ssc:Dimension size="3"/>',
            ),
            r"line \d+: A.u: connections of array connectors \(SSP 2.0\) are not supported",
        ),
        (
            lambda t: t.replace("<ssd:Connection ", '<ssd:Connection startIndices="1" '),
            r"startIndices \(connections of array elements, SSP 2.0\) are not supported",
        ),
        (
            lambda t: t.replace('name="u" kind="input"', 'name="u" kind="inout"'),
            r"A.u: connector kind 'inout' \(SSP 2.0\) is not supported on FMUs",
        ),
        (
            lambda t: t.replace(
                '<ssd:Component name="A"',
                '<ssd:Component implementation="ScheduledExecution" name="A"',
            ),
            r"implementation 'ScheduledExecution' \(FMI 3\) is not supported",
        ),
    ],
)
def test_2_0_features_not_run_are_refused_in_one_line(
    tmp_path: Path, fmus: FmuSet, edit: object, message: str
) -> None:
    with pytest.raises(SSPError, match=message) as info:
        load_ssp(package(tmp_path, fmus, edit(chain2())))  # type: ignore[operator]
    assert "\n" not in str(info.value)


# ----------------------------------------------------------------------------------- clocks


def clocked(interval: str = "0.0004", variability: str = "constant") -> str:
    """Counters A -> B (FMI 3, input clock ``tick``) driven by the root system's clock."""
    comps = [
        Comp(n, "resources/C3.fmu", [*COUNTER_CONNECTORS, ("tick", "input", "Clock")]) for n in "AB"
    ]
    text = v2(ssd(comps, [("A.y", "B.u"), ("A.z_out", "B.offset")]))
    clock = f'<ssc:Clock intervalVariability="{variability}" intervalDecimal="{interval}"/>'
    text = text.replace(
        '<ssd:System name="Test">',
        f'<ssd:System name="Test"><ssd:Connectors><ssd:Connector name="tick" kind="input">'
        f"{clock}</ssd:Connector></ssd:Connectors>",
    )
    links = "".join(
        f'<ssd:Connection startConnector="tick" endElement="{n}" endConnector="tick"/>'
        for n in "AB"
    )
    return text.replace("</ssd:Connections>", f"{links}</ssd:Connections>")


def test_clocked_connections_drive_the_input_clocks_bit_for_bit(
    tmp_path: Path, fmus: FmuSet
) -> None:
    if fmus.counter3 is None:
        pytest.skip(fmus.counter_error)
    files = {"resources/C3.fmu": fmus.counter3}
    two = write_ssp(tmp_path / "two.ssp", clocked(), files)  # type: ignore[arg-type]
    flat = [Comp(n, "resources/C3.fmu", COUNTER_CONNECTORS) for n in "AB"]
    one = write_ssp(
        tmp_path / "one.ssp",
        ssd(flat, [("A.y", "B.u"), ("A.z_out", "B.offset")]),
        files,  # type: ignore[arg-type]
    )
    with load_ssp(two) as s:
        assert [(c.system_clock, c.component, c.clock) for c in s.clock_links] == [
            ("tick", "A", "tick"),
            ("tick", "B", "tick"),
        ]
        assert all("tick" not in (c.source.variable, c.target.variable) for c in s.connections)
    u = counter_input(500)
    out = []
    for p in (one, two):
        with Master(p, record=["B.y", "B.count"], input_override={"A.u": u}) as m:
            out.append(m.run(0.2))
            out.append(m.run(0.2, engine="native"))
    for run in out[1:]:
        for key in ("B.y", "B.count"):
            assert np.array_equal(out[0][key], run[key])


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (
            {"interval": "0.001"},
            r"system clock 'tick' ticks every 0.001 s but A.tick declares 0.0004 s; the "
            r"master activates each input clock at its FMU's interval \(SSP 2.0 clocks\)",
        ),
        (
            {"variability": "triggered"},
            r"intervalVariability='triggered': only periodic clocks .* \(SSP 2.0 clocks\)",
        ),
    ],
)
def test_clocks_the_master_cannot_drive_are_refused(
    tmp_path: Path, fmus: FmuSet, kw: dict[str, str], message: str
) -> None:
    if fmus.counter3 is None:
        pytest.skip(fmus.counter_error)
    p = write_ssp(tmp_path / "c.ssp", clocked(**kw), {"resources/C3.fmu": fmus.counter3})
    with pytest.raises(SSPError, match=message):
        load_ssp(p)


# ------------------------------------------------------------------------ our SSP 2.0 system


def test_our_fmi3_system_as_ssp_2_0_equals_flexobs_fmi3_bit_for_bit(
    built_fmus: dict, ssps: dict, tmp_path: Path
) -> None:
    from flexobs.ssp.product import ssp_folder
    from flexobs.ssp.simulation import simulate_ssp
    from flexobs.ssp.ssp2 import package_ssp2

    p2 = package_ssp2(tmp_path / "flexobs-fmi3-ssp2.ssp", built_fmus["_dir"] / "fmi3", ssp_folder())
    with zipfile.ZipFile(p2) as zf:
        text = zf.read("SystemStructure.ssd").decode()
    assert 'version="2.0"' in text and "<ssc:Clock" in text
    with load_ssp(p2) as s:  # the SSD states every FMU's tick, and the Observer's schedule
        links = {(c.component, c.clock) for c in s.clock_links}
        assert {(c, "tick") for c in s.components} | {("Observer", "schedule")} == links
        with load_ssp(ssps["fmi3"]) as s1:
            assert s.connections == s1.connections and s.parameters.keys() == s1.parameters.keys()
    for variant in ("6L+coulomb+do", "6L+coulomb+lpv"):
        a = simulate_ssp(ssps["fmi3"], variant=variant, stop_time=0.2)
        b = simulate_ssp(p2, variant=variant, stop_time=0.2)
        assert a.signals.keys() == b.signals.keys()
        for key in a.signals:
            assert np.array_equal(a.signals[key], b.signals[key]), (variant, key)


def test_2_0_parameter_sets_and_mappings_are_checked_by_their_structure(
    tmp_path: Path, fmus: FmuSet
) -> None:
    comps = [
        Comp("S", "resources/Source.fmu", [("y", "output")]),
        Comp(
            "A",
            "resources/Gain.fmu",
            [("u", "input")],
            '<ssd:ParameterBinding source="resources/a.ssv"/>',
        ),
    ]
    text = v2(ssd(comps, [("S.y", "A.u")]))
    bad = v2(ssv({"k": 2.0})).replace("<ssv:Parameters>", "<ssv:Parameters><ssv:Junk/>")
    with pytest.raises(
        SSPError,
        match=r"resources/a.ssv is not a valid SSP 2.0 document: line \d+: ssv:Junk is not "
        r"allowed inside ssv:Parameters",
    ):
        load_ssp(package(tmp_path, fmus, text, {"resources/a.ssv": bad}))


def test_structural_parameter_and_local_connectors_of_ssp_2_0(tmp_path: Path, fmus: FmuSet) -> None:
    """SSP 2.0 connector kinds: a local drives a connection like an output; a
    structuralParameter connector must stand for a structural parameter."""
    if fmus.counter3 is None:
        pytest.skip(fmus.counter_error)
    comps = [
        Comp("A", "resources/C3.fmu", [("acc", "local"), ("u", "input")]),
        Comp("B", "resources/C3.fmu", [("u", "input"), ("gain", "structuralParameter")]),
    ]
    files = {"resources/C3.fmu": fmus.counter3}
    text = v2(ssd(comps, [("A.acc", "B.u")]))
    with pytest.raises(
        SSPError, match=r"connector 'gain' has kind 'structuralParameter' but the FMU"
    ):
        load_ssp(write_ssp(tmp_path / "s.ssp", text, files))  # type: ignore[arg-type]
    text = text.replace(
        '<ssd:Connector name="gain" kind="structuralParameter"></ssd:Connector>', ""
    )
    with load_ssp(write_ssp(tmp_path / "l.ssp", text, files)) as s:  # type: ignore[arg-type]
        (c,) = s.connections
        assert (str(c.source), str(c.target)) == ("A.acc", "B.u")
        with Master(s, record=["A.acc", "B.y"], input_override={"A.u": np.ones(5)}) as m:
            r = m.run(0.002)
    # A.acc counts the ticks' u = 1; B accumulates A.acc: y = acc + u
    assert r["A.acc"].tolist() == [0, 1, 2, 3, 4] and r["B.y"].tolist() == [0, 1, 3, 6, 10]
