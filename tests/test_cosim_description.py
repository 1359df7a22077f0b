"""flexobs.cosim.description: the digests of valid modelDescriptions are kept in the user's
cache under the SHA-256 of what they are made from; a hit equals a fresh read, a changed or
damaged entry is a miss, a refusal is never kept."""

from __future__ import annotations

import zipfile

import pytest

from flexobs.cosim import description
from flexobs.cosim.description import read_fmu_description
from flexobs.errors import FMUError


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FLEXOBS_CACHE_DIR", str(folder))
    return folder / "descriptions"


def _entries(cache):
    return sorted(cache.glob("*.pickle")) if cache.is_dir() else []


def test_a_second_read_is_the_cached_digest_with_its_own_label(built_fmus, cache, monkeypatch):
    fmu = built_fmus["Observer"][3]
    first = read_fmu_description(fmu, "resources/Observer.fmu")
    (entry,) = _entries(cache)

    def refuse(*a, **k):  # a hit reads nothing
        raise AssertionError("the description was read again")

    monkeypatch.setattr(description, "_read_description", refuse)
    again = read_fmu_description(fmu, "another label")
    assert again.label == "another label"
    assert again == first.__class__(**{**first.__dict__, "label": "another label"})
    assert _entries(cache) == [entry]


def test_a_changed_description_or_a_damaged_entry_is_read_again(built_fmus, cache, tmp_path):
    src = built_fmus["Plant"][2]
    first = read_fmu_description(src, "Plant")
    (entry,) = _entries(cache)
    entry.write_bytes(b"not a pickle")  # damaged: a miss, then replaced
    assert read_fmu_description(src, "Plant") == first
    assert entry.read_bytes() != b"not a pickle"
    # the same FMU with one description attribute changed: another key, another digest
    changed = tmp_path / "Plant.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(changed, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'modelName="Plant"', b'modelName="Plant2"', 1)
                assert b'modelName="Plant2"' in data
            zout.writestr(item, data)
    assert read_fmu_description(changed, "Plant").model_name == "Plant2"
    assert len(_entries(cache)) == 2


def test_a_refused_description_is_never_kept(built_fmus, cache, tmp_path):
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(built_fmus["Plant"][2]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'fmiVersion="2.0"', b'fmiVersion="2.0" bogus="1"', 1)
            zout.writestr(item, data)
    for _ in range(2):
        with pytest.raises(FMUError, match="invalid modelDescription.xml"):
            read_fmu_description(broken, "Broken")
    assert _entries(cache) == []


# ------------------------------------------- FMI 3 aliases and arrays, lenient descriptions


def rewrite(src, dst, edit):
    """A copy of the FMU ``src`` whose modelDescription.xml is ``edit(text)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


@pytest.fixture(scope="module")
def fixture_fmus(tmp_path_factory):
    from cosim_fixtures.support import session_fmus

    return session_fmus(tmp_path_factory.mktemp("cosim"))


def _aliased(text):
    """Counter with FMI 3 aliases u_alias (of u) and gain_alias (of gain), a 2x3 array M and
    an array v sized by the structural parameter n = 4."""
    text = text.replace(
        'description="sampled input" unit="A" start="0.0" />',
        'description="sampled input" unit="A" start="0.0"><Alias name="u_alias"/></Float64>',
    )
    text = text.replace(
        'must be &gt; 0" start="1.0" />',
        'must be &gt; 0" start="1.0"><Alias name="gain_alias"/></Float64>',
        1,
    )
    arrays = (
        '<UInt64 name="n" valueReference="98" causality="structuralParameter" '
        'variability="fixed" start="4"/>'
        '<Float64 name="M" valueReference="99" causality="local" variability="discrete">'
        '<Dimension start="2"/><Dimension start="3"/></Float64>'
        '<Float64 name="v" valueReference="97" causality="local" variability="discrete">'
        '<Dimension valueReference="98"/></Float64>'
    )
    return text.replace("</ModelVariables>", f"{arrays}</ModelVariables>")


def test_fmi3_aliases_resolve_and_arrays_have_shapes(fixture_fmus, tmp_path):
    if fixture_fmus.counter3 is None:
        pytest.skip(fixture_fmus.counter_error)
    fmu = rewrite(fixture_fmus.counter3, tmp_path / "C.fmu", _aliased)
    d = read_fmu_description(fmu, "C.fmu")
    assert d.resolve("u_alias") is d.variables["u"] and d.resolve("nope") is None
    assert "u_alias" not in d.variables and d.inputs.count("u") == 1
    assert d.variables["M"].shape == (2, 3) and d.variables["v"].shape == (4,)
    assert d.element("M[1,1]") == (d.variables["M"], 0)
    assert d.element("M[2,3]") == (d.variables["M"], 5)  # row-major, 1-based
    assert d.element("v[4]") == (d.variables["v"], 3)
    assert d.element("u") is None and d.element("K[1,1]") is None  # scalars
    with pytest.raises(description.SSPError, match=r"M\[3,1\]: M has shape 2x3"):
        d.element("M[3,1]")


def test_aliases_in_an_ssd_and_a_parameter_set(fixture_fmus, tmp_path):
    import numpy as np
    from cosim_fixtures.support import COUNTER_CONNECTORS, Comp, ssd, ssv, write_ssp

    from flexobs.cosim import Master, load_ssp

    if fixture_fmus.counter3 is None:
        pytest.skip(fixture_fmus.counter_error)
    fmu = rewrite(fixture_fmus.counter3, tmp_path / "C.fmu", _aliased)
    a = Comp(
        "A",
        "resources/C.fmu",
        COUNTER_CONNECTORS,
        '<ssd:ParameterBinding source="resources/a.ssv"/>',
    )
    b = Comp("B", "resources/C.fmu", [("u_alias", "input"), ("y", "output")])
    text = ssd([a, b], [("A.y", "B.u_alias")])
    files = {"resources/C.fmu": fmu, "resources/a.ssv": ssv({"gain_alias": 2.5})}
    p = write_ssp(tmp_path / "alias.ssp", text, files)
    with load_ssp(p) as s:
        (c,) = s.connections
        assert (str(c.source), str(c.target)) == ("A.y", "B.u")  # the variable, not the alias
        assert s.parameters["A"]["gain"].value == 2.5
    with Master(p, record=["B.y", "B.u_alias"], input_override={"A.u": np.ones(10)}) as m:
        r = m.run(0.004)
        assert np.any(r["B.y"] != 0) and "B.u" in r  # recorded under the variable's name
    with pytest.raises(description.SSPError, match=r"'A.M': M is an array \(2x3\) of Float64"):
        Master(p, record=["A.M"])


def _undefined_unit(t):
    return t.replace("<Real ", '<Real unit="furlong" ', 1)


def _continuous_integer(t):
    i = t.index('name="ni"')
    return t[:i] + t[i:].replace('variability="discrete"', 'variability="continuous"', 1)


@pytest.mark.parametrize(
    ("edit", "defect"),
    [(_undefined_unit, "furlong"), (_continuous_integer, r'"ni" .* variability != "continuous"')],
)
def test_lenient_turns_tolerable_defects_into_one_warning_each(
    fixture_fmus, tmp_path, cache, edit, defect
):
    """An undefined unit, an Integer with continuous variability: fmpy's checks refuse them,
    other importers run the FMU; strict stays the default, lenient warns once per defect and
    reads it (never cached), and the FMU runs."""
    import re

    from cosim_fixtures.support import Comp, ssd, write_ssp

    from flexobs.cosim import Master, load_ssp

    bad = rewrite(fixture_fmus.gain, tmp_path / "G.fmu", edit)
    with pytest.raises(FMUError, match=defect):
        read_fmu_description(bad, "G.fmu")
    with pytest.warns(description.DescriptionWarning) as caught:
        d = read_fmu_description(bad, "G.fmu", lenient=True)
    assert len(caught) == 1 and re.search(defect, str(caught[0].message))
    assert "\n" not in str(caught[0].message) and d.tolerated
    assert _entries(cache) == []  # a tolerated description is read, and warned about, each time
    with pytest.raises(FMUError, match=defect):
        read_fmu_description(bad, "G.fmu")  # strict again: refused
    text = ssd([Comp("G", "resources/G.fmu", [("y", "output")])])
    p = write_ssp(tmp_path / "g.ssp", text, {"resources/G.fmu": bad})
    with pytest.raises(FMUError, match=defect):
        load_ssp(p)
    with pytest.warns(description.DescriptionWarning), load_ssp(p, lenient=True) as s:
        with Master(s, record=["G.y"]) as m:
            assert len(m.run(0.004)["G.y"]) == 10
