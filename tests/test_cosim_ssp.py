"""flexobs.cosim: reading and validating SSP 1.0 packages (XSD and semantic checks)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import Comp, FmuSet, linear, session_fmus, ssd, ssv, write_ssp
from fmpy.ssp.ssd import read_ssd

from flexobs.cosim import Master, load_ssp
from flexobs.errors import FMUError, SSPError


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


def chain(**kw: object) -> str:
    comps = [
        Comp("S", "resources/Source.fmu", [("y", "output"), ("n", "output")]),
        Comp("A", "resources/Gain.fmu", [("u", "input"), ("y", "output"), ("ni", "input")]),
    ]
    return ssd(comps, kw.pop("connections", [("S.y", "A.u")]), **kw)  # type: ignore[arg-type]


def package(
    tmp_path: Path, fmus: FmuSet, text: str, files: dict[str, Path | bytes] | None = None
) -> Path:
    res: dict[str, Path | bytes] = {
        "resources/Source.fmu": fmus.source,
        "resources/Gain.fmu": fmus.gain,
    }
    res.update(files or {})
    return write_ssp(tmp_path / "t.ssp", text, res)


def test_loads_zip_and_unpacked_directory(tmp_path: Path, fmus: FmuSet) -> None:
    p = package(tmp_path, fmus, chain(connections=[("S.y", "A.u", linear(2.0, 0.5))]))
    with load_ssp(p) as s:
        assert list(s.components) == ["S", "A"]
        (c,) = s.connections
        assert (str(c.source), str(c.target), c.factor, c.offset) == ("S.y", "A.u", 2.0, 0.5)
        unpacked = s.directory
        assert unpacked.is_dir()
    assert not unpacked.exists()  # the temporary unpacking is removed on close
    d = tmp_path / "unpacked"
    with zipfile.ZipFile(p) as zf:
        zf.extractall(d)
    with load_ssp(d) as s:
        assert s.connections[0].factor == 2.0
    assert d.is_dir()  # a user's directory is never removed


def test_fmpy_read_ssd_drops_the_ssc_linear_transformation(tmp_path: Path, fmus: FmuSet) -> None:
    """Why we parse the SSD ourselves: SSP 1.0 puts LinearTransformation in the ssc namespace;
    fmpy 0.3 looks for ssd:LinearTransformation and silently loses factor and offset."""
    p = package(tmp_path, fmus, chain(connections=[("S.y", "A.u", linear(2.0, 0.5))]))
    (conn,) = read_ssd(str(p)).system.connections
    assert not hasattr(conn, "linearTransformation")
    with load_ssp(p) as s:
        assert s.connections[0].transformation is not None


def test_malformed_ssd_refused_by_the_xsd(tmp_path: Path, fmus: FmuSet) -> None:
    text = chain().replace(' version="1.0" name=', " name=", 1)  # version is required
    with pytest.raises(SSPError, match=r"does not validate against SystemStructureDescription"):
        load_ssp(package(tmp_path, fmus, text))
    text = chain().replace('kind="input"', 'kind="sideways"', 1)
    with pytest.raises(SSPError, match=r"line \d+:.*sideways"):
        load_ssp(package(tmp_path, fmus, text))
    with pytest.raises(SSPError, match="not well-formed"):
        load_ssp(package(tmp_path, fmus, chain()[:-20]))


def test_malformed_ssv_refused_by_the_xsd(tmp_path: Path, fmus: FmuSet) -> None:
    bad = ssv({"k": 2.0}).replace("<ssv:Real", "<ssv:Double")
    text = ssd(
        [
            Comp(
                "A",
                "resources/Gain.fmu",
                bindings='<ssd:ParameterBinding source="resources/a.ssv"/>',
            )
        ]
    )
    with pytest.raises(
        SSPError,
        match=r"resources/a.ssv does not validate against "
        r"SystemStructureParameterValues",
    ):
        load_ssp(package(tmp_path, fmus, text, {"resources/a.ssv": bad.encode()}))


def test_missing_fmu_and_missing_ssd(tmp_path: Path, fmus: FmuSet) -> None:
    text = chain().replace("resources/Gain.fmu", "resources/Nope.fmu")
    with pytest.raises(SSPError, match=r"component A: FMU 'resources/Nope.fmu' is missing"):
        load_ssp(package(tmp_path, fmus, text))
    p = package(tmp_path, fmus, chain())
    with pytest.raises(SSPError, match="contains no Variant.ssd"):
        load_ssp(p, ssd="Variant.ssd")
    with pytest.raises(SSPError, match="does not exist"):
        load_ssp(tmp_path / "nothing.ssp")
    (tmp_path / "junk.ssp").write_text("not a zip")
    with pytest.raises(SSPError, match="not a zip"):
        load_ssp(tmp_path / "junk.ssp")


@pytest.mark.parametrize(
    ("connections", "message"),
    [
        ([("S.y", "X.u")], r"unknown component 'X'"),
        ([("S.y", "A.c")], r"component A has no connector 'c' \(the FMU has such a variable"),
        ([("S.y", "A.nope")], r"component A has no connector 'nope'$"),
        ([("S.y", "S.n")], r"connects a output to a output"),
        ([("S.y", "A.u"), ("S.y", "A.u")], r"input A.u is connected twice \(also from S.y\)"),
        ([("S.n", "A.u")], r"type mismatch: S.n is Integer, A.u is Real"),
        ([("S.n", "A.ni", linear(2.0))], r"LinearTransformation needs Real connectors"),
    ],
)
def test_connection_checks(
    tmp_path: Path, fmus: FmuSet, connections: list[tuple[str, ...]], message: str
) -> None:
    with pytest.raises(SSPError, match=message):
        load_ssp(package(tmp_path, fmus, chain(connections=connections)))


def test_input_output_order_of_a_connection_does_not_matter(tmp_path: Path, fmus: FmuSet) -> None:
    """SSP 1.0: start/end do not denote direction; the kinds do."""
    with load_ssp(package(tmp_path, fmus, chain(connections=[("A.u", "S.y")]))) as s:
        (c,) = s.connections
        assert (str(c.source), str(c.target)) == ("S.y", "A.u")


@pytest.mark.parametrize(
    ("connector", "message"),
    [
        (("q", "input"), r"connector 'q' is not a variable of its FMU resources/Gain.fmu"),
        (
            ("y", "input"),
            r"connector 'y' has kind 'input' but the FMU variable has causality "
            r"'output'",
        ),
        (("k", "input"), r"has kind 'input' but .* causality 'parameter'"),
        (
            ("u", "input", "Integer"),
            r"type mismatch: the connector is Integer, the FMU "
            r"variable is Real",
        ),
    ],
)
def test_connector_checks(
    tmp_path: Path, fmus: FmuSet, connector: tuple[str, ...], message: str
) -> None:
    text = ssd([Comp("A", "resources/Gain.fmu", [connector])])
    with pytest.raises(SSPError, match=message):
        load_ssp(package(tmp_path, fmus, text))


def test_unsupported_structures_are_named(tmp_path: Path, fmus: FmuSet) -> None:
    nested = chain().replace("</ssd:Elements>", '<ssd:System name="Inner"/></ssd:Elements>', 1)
    with load_ssp(package(tmp_path, fmus, nested)) as s:  # nested systems are flattened
        assert s.nested_systems == ("Inner",) and list(s.components) == ["S", "A"]
    dictionary = chain().replace(
        "</ssd:Elements>",
        '<ssd:SignalDictionaryReference name="D" dictionary="bus"/></ssd:Elements>',
        1,
    )
    with pytest.raises(SSPError, match=r"line \d+: signal dictionaries are not supported \('D'\)"):
        load_ssp(package(tmp_path, fmus, dictionary))
    mapping = chain(
        connections=[
            (
                "S.y",
                "A.u",
                '<ssc:BooleanMappingTransformation><ssc:MapEntry source="true" target="false"/>'
                "</ssc:BooleanMappingTransformation>",
            )
        ]
    )
    with pytest.raises(SSPError, match="a BooleanMappingTransformation cannot map Real values"):
        load_ssp(package(tmp_path, fmus, mapping))


def test_zip_slip_refused(tmp_path: Path, fmus: FmuSet) -> None:
    p = package(tmp_path, fmus, chain(), {"../evil.txt": b"x"})
    with pytest.raises(SSPError, match="points outside the archive"):
        load_ssp(p)


def test_unreadable_fmu_is_an_fmu_error(tmp_path: Path, fmus: FmuSet) -> None:
    with zipfile.ZipFile(tmp_path / "Empty.fmu", "w") as zf:
        zf.writestr("hello.txt", "no model description")
    text = ssd([Comp("A", "resources/Empty.fmu")])
    with pytest.raises(FMUError, match="resources/Empty.fmu: cannot read modelDescription"):
        load_ssp(package(tmp_path, fmus, text, {"resources/Empty.fmu": tmp_path / "Empty.fmu"}))


def test_mapping_transformations_on_connections(tmp_path: Path, fmus: FmuSet) -> None:
    """SSC: a Boolean mapping negates S.even into A.bi (so A.bo = not bi = even again); an
    Integer mapping sends n = 2 to 20 and passes the values its partial table lacks; the
    Python engine runs them, the native one refuses in one line."""
    negate = (
        "<ssc:BooleanMappingTransformation>"
        '<ssc:MapEntry source="true" target="false"/><ssc:MapEntry source="false" target="true"/>'
        "</ssc:BooleanMappingTransformation>"
    )
    two = (
        "<ssc:IntegerMappingTransformation>"
        '<ssc:MapEntry source="2" target="20"/></ssc:IntegerMappingTransformation>'
    )
    comps = [
        Comp("S", "resources/Source.fmu", [("n", "output"), ("even", "output")]),
        Comp("A", "resources/Gain.fmu", [("ni", "input"), ("bi", "input")]),
    ]
    text = ssd(comps, [("S.even", "A.bi", negate), ("S.n", "A.ni", two)])
    p = package(tmp_path, fmus, text)
    with load_ssp(p) as s:
        tables = {str(c.target): c.mapping for c in s.connections}
        assert tables == {"A.bi": {True: False, False: True}, "A.ni": {2: 20}}
    with Master(p, record=["S.n", "S.even", "A.bi", "A.bo", "A.ni"]) as m:
        r = m.run(0.004)
        n = r["S.n"]
        assert np.array_equal(r["A.bi"], ~r["S.even"]) and np.array_equal(r["A.bo"], r["S.even"])
        assert np.array_equal(r["A.ni"], np.where(n == 2, 20, n)) and 2 in n
        with pytest.raises(FMUError, match=r"mapping transformation \(SSC\) is not run natively"):
            m.run(0.004, engine="native")
    identity = ssd(comps, [("S.n", "A.ni", two.replace('target="20"', 'target="2"'))])
    with load_ssp(package(tmp_path, fmus, identity)) as s:
        assert s.connections[0].transformation is None  # an identity table is no mapping


def _as_enumeration(src: Path, dst: Path, names: tuple[str, ...]) -> Path:
    """A copy of an FMI 2 test FMU whose Integer variables ``names`` are of the enumeration
    type Mode (off = 0, on = 1, boost = 2): FMI 2 accesses both through fmi2Get/SetInteger."""
    from lxml import etree

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                root = etree.fromstring(data)
                types = etree.fromstring(
                    '<TypeDefinitions><SimpleType name="Mode"><Enumeration>'
                    '<Item name="off" value="0"/><Item name="on" value="1"/>'
                    '<Item name="boost" value="2"/></Enumeration></SimpleType></TypeDefinitions>'
                )
                root.find("LogCategories").addprevious(types)
                for sv in root.iterfind("ModelVariables/ScalarVariable"):
                    if sv.get("name") in names:
                        sv.find("Integer").tag = "Enumeration"
                        sv.find("Enumeration").set("declaredType", "Mode")
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            zout.writestr(item, data)
    return dst


def test_enumeration_mapping_on_a_connection_maps_item_names(tmp_path: Path, fmus: FmuSet) -> None:
    source = _as_enumeration(fmus.source, tmp_path / "ESource.fmu", ("n",))
    gain = _as_enumeration(fmus.gain, tmp_path / "EGain.fmu", ("ni",))
    on_to_boost = (
        "<ssc:EnumerationMappingTransformation>"
        '<ssc:MapEntry source="on" target="boost"/></ssc:EnumerationMappingTransformation>'
    )
    comps = [
        Comp("S", "resources/ESource.fmu", [("n", "output")]),
        Comp("A", "resources/EGain.fmu", [("ni", "input")]),
    ]
    files = {"resources/ESource.fmu": source, "resources/EGain.fmu": gain}
    p = write_ssp(tmp_path / "e.ssp", ssd(comps, [("S.n", "A.ni", on_to_boost)]), files)
    with load_ssp(p) as s:
        assert s.connections[0].mapping == {1: 2}  # on -> boost, as the values exchanged
    with Master(p, record=["S.n", "A.ni"]) as m:
        r = m.run(0.002)
    assert r["S.n"].tolist() == [0, 1, 2, 3, 4] and r["A.ni"].tolist() == [0, 2, 2, 3, 4]
    bad = ssd(comps, [("S.n", "A.ni", on_to_boost.replace('"boost"', '"turbo"'))])
    with pytest.raises(SSPError, match=r"enumeration item 'turbo' is not an item of its type"):
        load_ssp(write_ssp(tmp_path / "bad.ssp", bad, files))
