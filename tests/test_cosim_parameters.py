"""flexobs.cosim: parameter bindings (component / system level, inline, prefix, .ssm mappings),
their SSP 1.0 precedence, run-time overrides, and the refusal of unknown or ill-typed names."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from cosim_fixtures.support import Comp, FmuSet, linear, session_fmus, ssd, ssm, ssv, write_ssp

from flexobs.cosim import Master, load_ssp
from flexobs.errors import SSPError


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


def body(xml: str) -> str:
    """The root element of an XML document, for inline use in an SSD."""
    return xml.split("?>", 1)[1]


def binding(source: str = "", inline: str = "", prefix: str = "", mapping: str = "") -> str:
    attrs = (f' source="{source}"' if source else "") + (f' prefix="{prefix}"' if prefix else "")
    values = f"<ssd:ParameterValues>{body(inline)}</ssd:ParameterValues>" if inline else ""
    return f"<ssd:ParameterBinding{attrs}>{values}{mapping}</ssd:ParameterBinding>"


def system(
    tmp_path: Path,
    fmus: FmuSet,
    *,
    a_bindings: str = "",
    system_bindings: str = "",
    files: dict[str, str | bytes | Path] | None = None,
    fmu: Path | None = None,
) -> Path:
    """Source (a=1: y = t) -> A (Gain y = k*u + c)."""
    text = ssd(
        [
            Comp("S", "resources/Source.fmu", [("y", "output")]),
            Comp("A", "resources/Gain.fmu", [("u", "input"), ("y", "output")], a_bindings),
        ],
        [("S.y", "A.u")],
        system_bindings=system_bindings,
    )
    res: dict[str, str | bytes | Path] = {
        "resources/Source.fmu": fmus.source,
        "resources/Gain.fmu": fmu or fmus.gain,
    }
    res.update(files or {})
    return write_ssp(tmp_path / "p.ssp", text, res)


def applied(p: Path, **kw: object) -> dict[str, float]:
    with Master(p, **kw) as m:  # type: ignore[arg-type]
        return {n: a.value for n, a in m.parameters["A"].items()}  # type: ignore[misc]


def test_component_binding_external_and_inline_later_wins(tmp_path: Path, fmus: FmuSet) -> None:
    p = system(
        tmp_path,
        fmus,
        a_bindings=binding("resources/a.ssv") + binding(inline=ssv({"c": 0.25, "k": 3.0})),
        files={"resources/a.ssv": ssv({"k": 2.0})},
    )
    assert applied(p) == {"k": 3.0, "c": 0.25}
    with Master(p, record=["S.y", "A.y"]) as m:
        assert "inline parameter set" in m.parameters["A"]["k"].origin
        r = m.run(0.002)
    np.testing.assert_allclose(r["A.y"], 3.0 * r["S.y"] + 0.25, rtol=0, atol=1e-15)


def test_system_binding_beats_component_binding_and_resolves_names(
    tmp_path: Path, fmus: FmuSet
) -> None:
    """SSP 1.0: bindings at system level take precedence over component-level ones."""
    p = system(
        tmp_path,
        fmus,
        a_bindings=binding(inline=ssv({"k": 2.0, "c": 1.0})),
        system_bindings=binding("resources/sys.ssv"),
        files={"resources/sys.ssv": ssv({"A.k": 5.0, "S.b": 0.5})},
    )
    with Master(p) as m:
        assert m.parameters["A"]["k"].value == 5.0
        assert m.parameters["A"]["c"].value == 1.0  # only the component level sets c
        assert m.parameters["S"]["b"].value == 0.5
        assert "resources/sys.ssv (system Test)" in m.parameters["A"]["k"].origin


def test_prefix_applies_a_bare_name_set_at_system_level(tmp_path: Path, fmus: FmuSet) -> None:
    p = system(
        tmp_path,
        fmus,
        system_bindings=binding("resources/a.ssv", prefix="A."),
        files={"resources/a.ssv": ssv({"k": 7.0})},
    )
    assert applied(p) == {"k": 7.0}


def test_ssm_mapping_renames_and_transforms(tmp_path: Path, fmus: FmuSet) -> None:
    mapping = ssm([("gain_percent", "k", linear(0.01)), ("offset_mV", "c", linear(1e-3, 0.25))])
    p = system(
        tmp_path,
        fmus,
        a_bindings=binding(
            "resources/a.ssv", mapping='<ssd:ParameterMapping source="resources/a.ssm"/>'
        ),
        files={
            "resources/a.ssv": ssv({"gain_percent": 250.0, "offset_mV": 500.0}),
            "resources/a.ssm": mapping,
        },
    )
    got = applied(p)
    assert got["k"] == pytest.approx(2.5, rel=1e-15)
    assert got["c"] == pytest.approx(0.75, rel=1e-15)
    with Master(p, record=["S.y", "A.y"]) as m:
        r = m.run(0.002)
    np.testing.assert_allclose(r["A.y"], 2.5 * r["S.y"] + 0.75, rtol=1e-15)


def test_inline_ssm_at_system_level_with_prefix(tmp_path: Path, fmus: FmuSet) -> None:
    """The prefix is prepended before mapping (SSP 1.0), so the mapping sees 'A.gain'."""
    inline_map = (
        f"<ssd:ParameterMapping>{body(ssm([('A.gain', 'A.k', linear(2.0))]))}"
        "</ssd:ParameterMapping>"
    )
    p = system(
        tmp_path,
        fmus,
        system_bindings=binding(
            inline=ssv({"gain": 1.5, "c": 0.5}), prefix="A.", mapping=inline_map
        ),
    )
    assert applied(p) == {"k": 3.0, "c": 0.5}  # unmapped names pass through unchanged


def test_source_base_component_reads_inside_the_fmu(tmp_path: Path, fmus: FmuSet) -> None:
    fmu = tmp_path / "GainWithDefaults.fmu"
    fmu.write_bytes(fmus.gain.read_bytes())
    with zipfile.ZipFile(fmu, "a") as zf:
        zf.writestr("resources/defaults.ssv", ssv({"k": 4.0}))
    p = system(
        tmp_path,
        fmus,
        fmu=fmu,
        a_bindings='<ssd:ParameterBinding source="resources/defaults.ssv" sourceBase="component"/>',
    )
    assert applied(p) == {"k": 4.0}


def test_source_base_component_member_is_bounded(tmp_path: Path, fmus: FmuSet) -> None:
    """An .ssv read straight from inside an FMU passes the unpacking limits: a zip bomb there
    is one SSPError, not 30 MB parsed (issue 14, item 7)."""
    fmu = tmp_path / "GainWithDefaults.fmu"
    fmu.write_bytes(fmus.gain.read_bytes())
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("resources/defaults.ssv", ssv({"k": 4.0}) + " " * (30 << 20))
    p = system(
        tmp_path,
        fmus,
        fmu=fmu,
        a_bindings='<ssd:ParameterBinding source="resources/defaults.ssv" sourceBase="component"/>',
    )
    with pytest.raises(SSPError, match=r"resources/defaults.ssv.*zip bomb"):
        applied(p)


def test_run_time_overrides(tmp_path: Path, fmus: FmuSet) -> None:
    """extra_parameters: an .ssv inside the SSP, a file, a dict; in order, above everything."""
    outside = tmp_path / "outside.ssv"
    outside.write_text(ssv({"c": 2.0}))
    p = system(
        tmp_path,
        fmus,
        system_bindings=binding("resources/sys.ssv"),
        files={"resources/sys.ssv": ssv({"A.k": 5.0}), "resources/v.ssv": ssv({"k": 6.0})},
    )
    assert applied(p, extra_parameters={"A": "resources/v.ssv"}) == {"k": 6.0}
    got = applied(p, extra_parameters={"A": ["resources/v.ssv", outside, {"k": 8}]})
    assert got == {"k": 8.0, "c": 2.0}
    assert isinstance(got["k"], float)  # an int given for a Real variable becomes a float
    with pytest.raises(SSPError, match="'resources/nope.ssv' is neither in the SSP nor a file"):
        Master(p, extra_parameters={"A": "resources/nope.ssv"})
    with pytest.raises(SSPError, match="extra parameters for 'X': no such component"):
        Master(p, extra_parameters={"X": {"k": 1.0}})


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (
            {
                "a_bindings": binding("resources/a.ssv"),
                "files": {"resources/a.ssv": ssv({"K": 1.0})},
            },
            r"^resources/a.ssv \(component A\): line \d+: parameter 'K' is not a variable of "
            r"component A "
            r"\(FMU resources/Gain.fmu\); close matches: k$",
        ),
        (
            {
                "system_bindings": binding("resources/s.ssv"),
                "files": {"resources/s.ssv": ssv({"A.gain": 1.0})},
            },
            r"resources/s.ssv \(system Test\): line \d+: parameter 'A.gain' is not a variable of "
            r"component A",
        ),
        (
            {
                "system_bindings": binding("resources/s.ssv"),
                "files": {"resources/s.ssv": ssv({"k": 1.0})},
            },
            r"parameter 'k' does not name a component's variable as <Component>.<variable>",
        ),
        (
            {"a_bindings": binding(inline=ssv({"y": 1.0}))},
            r"A.y \(causality=output.*\) cannot be set by a parameter binding",
        ),
        (
            {"a_bindings": binding(inline=ssv({"k": True}))},
            r"type mismatch: A.k is Real \(SSP Real\) but the parameter is Boolean",
        ),
        (
            {"a_bindings": binding("resources/missing.ssv")},
            r"'resources/missing.ssv' is missing from the SSP",
        ),
        (
            {
                "a_bindings": binding(
                    "resources/a.ssv", mapping='<ssd:ParameterMapping source="resources/a.ssm"/>'
                ),
                "files": {
                    "resources/a.ssv": ssv({"g": 1.0}),
                    "resources/a.ssm": ssm([("g", "kk")]),
                },
            },
            r"parameter 'kk' \(mapped from 'g' by resources/a.ssm\) is not a variable",
        ),
    ],
)
def test_bad_parameters_refused_at_load(
    tmp_path: Path, fmus: FmuSet, kw: dict[str, object], message: str
) -> None:
    with pytest.raises(SSPError, match=message):
        load_ssp(system(tmp_path, fmus, **kw))  # type: ignore[arg-type]


def test_integer_parameter_type_check(tmp_path: Path, fmus: FmuSet) -> None:
    text = ssd([Comp("F", "resources/Faulty.fmu")])
    p = write_ssp(tmp_path / "f.ssp", text, {"resources/Faulty.fmu": fmus.faulty})
    with Master(p, extra_parameters={"F": {"fail_at": 7}}) as m:
        assert m.parameters["F"]["fail_at"].value == 7
    with pytest.raises(
        SSPError,
        match=r"F.fail_at is Integer \(SSP Integer\) but the parameter "
        r"is Real",
    ):
        Master(p, extra_parameters={"F": {"fail_at": 2.5}})


def test_a_value_in_another_unit_is_converted_before_the_mapping(
    tmp_path: Path, fmus: FmuSet
) -> None:
    """Counter.tau is in s; a set gives it in ms, defined by its own ssv:Units: converted
    (x 0.001), then the mapping's LinearTransformation (offset 0.5 s) applies, as SSP orders
    them; an incompatible unit is refused naming both."""
    if fmus.counter3 is None:
        pytest.skip(fmus.counter_error)

    def values(unit: str, base: str) -> str:
        text = ssv({"tau": 2.0}).replace('value="2.0"/>', f'value="2.0" unit="{unit}"/>')
        units = f'<ssv:Units><ssc:Unit name="{unit}">{base}</ssc:Unit></ssv:Units>'
        return text.replace("</ssv:ParameterSet>", f"{units}</ssv:ParameterSet>")

    def load(ssv_text: str, mapping: str = "") -> float:
        bind = binding("resources/p.ssv", mapping=mapping)
        text = ssd([Comp("A", "resources/C3.fmu", [], bind)])
        files = {"resources/C3.fmu": fmus.counter3, "resources/p.ssv": ssv_text}
        files["resources/m.ssm"] = ssm([("tau", "tau", linear(1.0, 0.5))])
        with load_ssp(write_ssp(tmp_path / "u.ssp", text, files)) as s:  # type: ignore[arg-type]
            return s.parameters["A"]["tau"].value

    ms = values("ms", '<ssc:BaseUnit s="1" factor="0.001"/>')
    assert load(ms) == 0.001 * 2.0
    assert load(ms, '<ssd:ParameterMapping source="resources/m.ssm"/>') == 0.001 * 2.0 + 0.5
    with pytest.raises(SSPError, match=r"incompatible units: 'mm' is m, 's' is s"):
        load(values("mm", '<ssc:BaseUnit m="1" factor="0.001"/>'))
