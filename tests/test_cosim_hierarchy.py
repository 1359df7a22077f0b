"""flexobs.cosim.hierarchy: nested SSP 1.0 systems flattened at load (system connectors, the
bindings of every level and their precedence, unit conversion along the way), and more than one
.ssd in an archive."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import SSD_NS, Comp, FmuSet, linear, session_fmus, ssd, ssv, write_ssp

from flexobs.cosim import Master, load_ssp
from flexobs.errors import SSPError


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


def inline(values: dict[str, float]) -> str:
    body = ssv(values).split("?>", 1)[1]
    values_xml = f"<ssd:ParameterValues>{body}</ssd:ParameterValues>"
    return f"<ssd:ParameterBinding>{values_xml}</ssd:ParameterBinding>"


UNITS = (
    "<ssd:Units>"
    '<ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>'
    '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit>'
    '<ssc:Unit name="degC"><ssc:BaseUnit K="1" offset="273.15"/></ssc:Unit>'
    '<ssc:Unit name="K"><ssc:BaseUnit K="1"/></ssc:Unit>'
    '<ssc:Unit name="s"><ssc:BaseUnit s="1"/></ssc:Unit>'
    "</ssd:Units>"
)


def nested(
    *,
    outer: str = linear(2.0),
    units: tuple[str, str, str] = ("", "", ""),
    root_values: dict[str, float] | None = None,
    extra_connection: str = "",
) -> str:
    """Top: S (Source) -> Sub.u_in -> [Sub: A (Gain)] -> Sub.y_out -> B (Gain).

    Bindings: A's own (k = 2, c = 0.1), Sub's (A.k = 3, A.c = 0.2), the root's (``root_values``,
    default Sub.A.c = 0.3).  ``units``: the units of S.y, Sub.u_in and A.u (empty: none)."""

    def real(u: str) -> str:
        return f'<ssc:Real unit="{u}"/>' if u else ""

    root_values = {"Sub.A.c": 0.3} if root_values is None else root_values
    return (
        f'<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="Top">'
        '<ssd:System name="Top">'
        f"<ssd:ParameterBindings>{inline(root_values)}</ssd:ParameterBindings>"
        "<ssd:Elements>"
        '<ssd:Component name="S" source="resources/Source.fmu"><ssd:Connectors>'
        f'<ssd:Connector name="y" kind="output">{real(units[0])}</ssd:Connector>'
        "</ssd:Connectors></ssd:Component>"
        '<ssd:System name="Sub"><ssd:Connectors>'
        f'<ssd:Connector name="u_in" kind="input">{real(units[1])}</ssd:Connector>'
        '<ssd:Connector name="y_out" kind="output"/>'
        "</ssd:Connectors>"
        f"<ssd:ParameterBindings>{inline({'A.k': 3.0, 'A.c': 0.2})}</ssd:ParameterBindings>"
        "<ssd:Elements>"
        '<ssd:Component name="A" source="resources/Gain.fmu"><ssd:Connectors>'
        f'<ssd:Connector name="u" kind="input">{real(units[2])}</ssd:Connector>'
        '<ssd:Connector name="y" kind="output"/>'
        "</ssd:Connectors>"
        f"<ssd:ParameterBindings>{inline({'k': 2.0, 'c': 0.1})}</ssd:ParameterBindings>"
        "</ssd:Component></ssd:Elements>"
        "<ssd:Connections>"
        '<ssd:Connection startConnector="u_in" endElement="A" endConnector="u"/>'
        '<ssd:Connection startElement="A" startConnector="y" endConnector="y_out"/>'
        "</ssd:Connections></ssd:System>"
        '<ssd:Component name="B" source="resources/Gain.fmu"><ssd:Connectors>'
        '<ssd:Connector name="u" kind="input"/><ssd:Connector name="y" kind="output"/>'
        "</ssd:Connectors></ssd:Component>"
        "</ssd:Elements><ssd:Connections>"
        f'<ssd:Connection startElement="S" startConnector="y" endElement="Sub" '
        f'endConnector="u_in">{outer}</ssd:Connection>'
        '<ssd:Connection startElement="Sub" startConnector="y_out" endElement="B" '
        'endConnector="u"/>'
        f"{extra_connection}"
        "</ssd:Connections></ssd:System>"
        f"{UNITS}</ssd:SystemStructureDescription>"
    )


def package(tmp_path: Path, fmus: FmuSet, text: str, name: str = "n.ssp") -> Path:
    files = {"resources/Source.fmu": fmus.source, "resources/Gain.fmu": fmus.gain}
    return write_ssp(tmp_path / name, text, files)  # type: ignore[arg-type]


def test_nested_system_is_flattened_with_paths_and_direct_connections(
    tmp_path: Path, fmus: FmuSet
) -> None:
    with load_ssp(package(tmp_path, fmus, nested())) as s:
        assert list(s.components) == ["S", "Sub.A", "B"]
        assert s.nested_systems == ("Sub",)
        got = [(str(c.source), str(c.target), c.factor, c.offset) for c in s.connections]
        assert sorted(got) == [("S.y", "Sub.A.u", 2.0, 0.0), ("Sub.A.y", "B.u", 1.0, 0.0)]


def test_bindings_of_every_level_a_higher_level_wins(tmp_path: Path, fmus: FmuSet) -> None:
    """SSP 1.0 Sec. 5.2.3: the component's k = 2 loses to Sub's 3; c: 0.1 (component) < 0.2
    (Sub) < 0.3 (the root, by the hierarchical name Sub.A.c)."""
    with load_ssp(package(tmp_path, fmus, nested())) as s:
        a = s.parameters["Sub.A"]
        assert (a["k"].value, a["c"].value) == (3.0, 0.3)
    with load_ssp(package(tmp_path, fmus, nested(root_values={}))) as s:
        assert s.parameters["Sub.A"]["c"].value == 0.2
    bad = nested(root_values={"Sub.A.kk": 1.0})
    with pytest.raises(
        SSPError, match=r"parameter 'Sub.A.kk' is not a variable of component Sub.A"
    ):
        load_ssp(package(tmp_path, fmus, bad))


def test_nested_run_equals_its_flat_twin_bit_for_bit(tmp_path: Path, fmus: FmuSet) -> None:
    """The flat system a user would write by hand: S -> A (factor 2) -> B, A bound to the
    values the hierarchy resolves to."""
    a = Comp(
        "Sub.A",
        "resources/Gain.fmu",
        [("u", "input"), ("y", "output")],
        inline({"k": 3.0, "c": 0.3}),
    )
    flat = ssd(
        [
            Comp("S", "resources/Source.fmu", [("y", "output")]),
            a,
            Comp("B", "resources/Gain.fmu", [("u", "input"), ("y", "output")]),
        ],
        [("S.y", "Sub.A.u", linear(2.0)), ("Sub.A.y", "B.u")],
    )
    # ssd() splits "Sub.A.u" at the first dot: write the element names by hand
    flat = flat.replace(
        'endElement="Sub" endConnector="A.u"', 'endElement="Sub.A" endConnector="u"'
    )
    flat = flat.replace(
        'startElement="Sub" startConnector="A.y"', 'startElement="Sub.A" startConnector="y"'
    )
    runs = []
    for p in (package(tmp_path, fmus, nested(), "n.ssp"), package(tmp_path, fmus, flat, "f.ssp")):
        with Master(p, record=["B.y", "Sub.A.y"]) as m:
            runs.append(m.run(0.04))
            runs.append(m.run(0.04, engine="native"))
    for run in runs[1:]:
        for key in ("B.y", "Sub.A.y"):
            assert np.array_equal(runs[0][key], run[key]) and np.any(run[key] != 0)


def test_units_are_converted_along_the_hops(tmp_path: Path, fmus: FmuSet) -> None:
    """S.y in m -> Sub.u_in in mm: x 1000, then the connection's factor 2 (SSP: the unit
    conversion first); Sub.u_in -> A.u both mm: nothing more."""
    with load_ssp(package(tmp_path, fmus, nested(units=("m", "mm", "mm")))) as s:
        c = next(c for c in s.connections if str(c.target) == "Sub.A.u")
        assert (c.factor, c.offset) == (2000.0, 0.0)
    # a system connector without a unit passes the unit it receives: m -> (none) -> mm
    with load_ssp(package(tmp_path, fmus, nested(units=("m", "", "mm"), outer=""))) as s:
        c = next(c for c in s.connections if str(c.target) == "Sub.A.u")
        assert (c.factor, c.offset) == (1000.0, 0.0)
    # an offset: degC -> K is K = degC + 273.15
    with load_ssp(package(tmp_path, fmus, nested(units=("degC", "", "K"), outer=""))) as s:
        c = next(c for c in s.connections if str(c.target) == "Sub.A.u")
        assert (c.factor, c.offset) == (1.0, 273.15)
    with pytest.raises(SSPError, match=r"incompatible units: 'mm' is m, 's' is s"):
        load_ssp(package(tmp_path, fmus, nested(units=("m", "mm", "s"))))
    with pytest.raises(SSPError, match=r"units differ \('m' -> 'inch'\) and 'inch' is not defined"):
        load_ssp(package(tmp_path, fmus, nested(units=("m", "inch", ""))))
    suppressed = nested(units=("m", "mm", "mm")).replace(
        '<ssd:Connection startElement="S"',
        '<ssd:Connection suppressUnitConversion="true" startElement="S"',
    )
    with load_ssp(package(tmp_path, fmus, suppressed)) as s:
        c = next(c for c in s.connections if str(c.target) == "Sub.A.u")
        assert (c.factor, c.offset) == (2.0, 0.0)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (
            {
                "extra_connection": '<ssd:Connection startElement="S" startConnector="y" '
                'endElement="B" endConnector="u"/>'
            },
            r"line \d+: connection 3 \(S.y -> B.u\): input B.u is connected twice "
            r"\(also from Sub.y_out\)",
        ),
        (
            {
                "extra_connection": '<ssd:Connection startElement="S" startConnector="y" '
                'endElement="Sub" endConnector="nope"/>'
            },
            r"connection 3 \(S.y -> Sub.nope\): system Sub has no connector 'nope'",
        ),
    ],
)
def test_nested_connection_errors_name_file_line_and_connectors(
    tmp_path: Path, fmus: FmuSet, kw: dict[str, str], message: str
) -> None:
    with pytest.raises(SSPError, match=message):
        load_ssp(package(tmp_path, fmus, nested(**kw)))


def test_an_unfed_system_input_leaves_the_fmu_input_unconnected(
    tmp_path: Path, fmus: FmuSet
) -> None:
    text = nested().replace(
        '<ssd:Connection startElement="S" startConnector="y" endElement="Sub" '
        'endConnector="u_in"><ssc:LinearTransformation factor="2.0" offset="0.0"/>'
        "</ssd:Connection>",
        "",
    )
    with load_ssp(package(tmp_path, fmus, text)) as s:
        assert [(str(c.source), str(c.target)) for c in s.connections] == [("Sub.A.y", "B.u")]


def test_several_ssds_in_one_archive(tmp_path: Path, fmus: FmuSet) -> None:
    one = ssd([Comp("S", "resources/Source.fmu", [("y", "output")])], name="Alpha")
    two = nested()
    files = {
        "resources/Source.fmu": fmus.source,
        "resources/Gain.fmu": fmus.gain,
        "alpha.ssd": one,
        "beta.ssd": two,
    }
    p = write_ssp(tmp_path / "two.ssp", one, files)  # type: ignore[arg-type]
    with load_ssp(p, system="beta") as s:  # by file name
        assert s.name == "Top" and s.ssd == "beta.ssd"
    with load_ssp(p, system="Top") as s:  # by the SystemStructureDescription's name
        assert s.ssd == "beta.ssd"
    with pytest.raises(SSPError, match=r"no system 'gamma'; its .ssd files: SystemStructure.ssd"):
        load_ssp(p, system="gamma")
    # without SystemStructure.ssd the choice is the user's
    import zipfile

    q = tmp_path / "choose.ssp"
    with zipfile.ZipFile(p) as zin, zipfile.ZipFile(q, "w") as zout:
        for n in zin.namelist():
            if n != "SystemStructure.ssd":
                zout.writestr(n, zin.read(n))
    with pytest.raises(
        SSPError, match=r"no SystemStructure.ssd; choose one .*: alpha.ssd, beta.ssd"
    ):
        load_ssp(q)
    with load_ssp(q, system="alpha.ssd") as s:
        assert s.name == "Alpha"


def parameter_system(root_values: dict[str, float]) -> str:
    """Top has a parameter connector ``gain`` feeding Sub's parameter ``p`` and B.k; inside
    Sub, ``p`` feeds A.k; Sub binds p = 4, the root binds ``root_values``."""
    bindings = inline(root_values) if root_values else ""
    return (
        f'<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="Top">'
        '<ssd:System name="Top"><ssd:Connectors>'
        '<ssd:Connector name="gain" kind="parameter"><ssc:Real/></ssd:Connector>'
        "</ssd:Connectors>"
        f"<ssd:ParameterBindings>{bindings}</ssd:ParameterBindings>"
        "<ssd:Elements>"
        '<ssd:System name="Sub"><ssd:Connectors>'
        '<ssd:Connector name="p" kind="parameter"><ssc:Real/></ssd:Connector>'
        "</ssd:Connectors>"
        f"<ssd:ParameterBindings>{inline({'p': 4.0})}</ssd:ParameterBindings>"
        '<ssd:Elements><ssd:Component name="A" source="resources/Gain.fmu"><ssd:Connectors>'
        '<ssd:Connector name="k" kind="parameter"/></ssd:Connectors></ssd:Component>'
        "</ssd:Elements><ssd:Connections>"
        '<ssd:Connection startConnector="p" endElement="A" endConnector="k"/>'
        "</ssd:Connections></ssd:System>"
        '<ssd:Component name="B" source="resources/Gain.fmu"><ssd:Connectors>'
        '<ssd:Connector name="k" kind="parameter"/><ssd:Connector name="y" kind="output"/>'
        "</ssd:Connectors></ssd:Component>"
        "</ssd:Elements><ssd:Connections>"
        '<ssd:Connection startConnector="gain" endElement="Sub" endConnector="p"/>'
        '<ssd:Connection startConnector="gain" endElement="B" endConnector="k"/>'
        "</ssd:Connections></ssd:System></ssd:SystemStructureDescription>"
    ).replace("<ssd:ParameterBindings></ssd:ParameterBindings>", "")


def test_parameter_connectors_of_systems_pass_their_bindings_on(
    tmp_path: Path, fmus: FmuSet
) -> None:
    """SSP: a binding may parameterize a system connector; a parameter connection carries the
    value to every FMU variable it reaches, with the usual precedence."""
    with load_ssp(package(tmp_path, fmus, parameter_system({}))) as s:
        assert s.connections == ()  # parameter connections set values, they exchange nothing
        assert s.parameters["Sub.A"]["k"].value == 4.0  # Sub's binding of its p
        assert "k" not in s.parameters["B"]  # nothing binds gain
    with load_ssp(package(tmp_path, fmus, parameter_system({"gain": 7.0}))) as s:
        assert (s.parameters["Sub.A"]["k"].value, s.parameters["B"]["k"].value) == (7.0, 7.0)
    with load_ssp(package(tmp_path, fmus, parameter_system({"Sub.p": 5.0}))) as s:
        assert (s.parameters["Sub.A"]["k"].value, "k" in s.parameters["B"]) == (5.0, False)
    output = parameter_system({}).replace(
        '<ssd:Connection startConnector="gain" endElement="B" endConnector="k"/>',
        '<ssd:Connection startElement="B" startConnector="y" endElement="Sub" endConnector="p"/>',
    )
    with pytest.raises(SSPError, match=r"connects a output to a parameter; a parameter connection"):
        load_ssp(package(tmp_path, fmus, output))
