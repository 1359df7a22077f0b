"""The XML side of an FMU: ``modelDescription.xml`` (FMI 3.0 and 2.0), ``buildDescription.xml``.

Both flavours are written from the same :class:`~flexobs.fmu.spec.ModelSpec` and declare the same
variables, value references, clock and output dependencies; the pythonfmu flavour reuses
:func:`default_experiment` and :func:`fmi2_model_structure` to correct the description pythonfmu
writes (:mod:`flexobs.fmu.pythonfmu.build`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from fractions import Fraction

from flexobs.errors import FMUError
from flexobs.fmu.codegen_c import GENERATION_TOOL
from flexobs.fmu.spec import VR_TICK, VR_TIME, ModelSpec, Variable

__all__ = [
    "build_description_xml",
    "default_experiment",
    "fmi2_model_structure",
    "model_description_xml",
]


def _xml_number(value: float | int | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def _to_bytes(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _units(parent: ET.Element, spec: ModelSpec) -> None:
    if not spec.units:
        return
    defs = ET.SubElement(parent, "UnitDefinitions")
    for name, exponents in spec.units.items():
        unit = ET.SubElement(defs, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})


def _log_categories(parent: ET.Element) -> None:
    cats = ET.SubElement(parent, "LogCategories")
    ET.SubElement(
        cats,
        "Category",
        name="logEvents",
        description="Debug trace: mode changes, ticks, state save and restore",
    )
    ET.SubElement(
        cats,
        "Category",
        name="logStatusError",
        description="Errors: refused calls and arguments, with the reason",
    )


def default_experiment(spec: ModelSpec) -> ET.Element:
    """``<DefaultExperiment>``: from 0 to the description's stop time, one tick per step."""
    return ET.Element(
        "DefaultExperiment",
        startTime="0.0",
        stopTime=repr(spec.stop_time),
        stepSize=repr(spec.sample_time),
    )


def _unknown(parent: ET.Element, tag: str, key: str, ref: int, dependencies: Iterable[int]) -> None:
    """An output or initial unknown that depends on exactly ``dependencies`` (references)."""
    deps = sorted(dependencies)
    ET.SubElement(
        parent,
        tag,
        {
            key: str(ref),
            "dependencies": " ".join(map(str, deps)),
            "dependenciesKind": " ".join("dependent" for _ in deps),
        },
    )


def fmi2_model_structure(structure: ET.Element, spec: ModelSpec, index: Mapping[str, int]) -> None:
    """Fills an FMI 2 ``<ModelStructure>``: the outputs' dependencies at a tick and at init.

    ``index`` maps variable names to their 1-based position among the ScalarVariables, which is
    how FMI 2 refers to variables here (the Unknowns listed in that order, as FMI 2 requires).
    """
    outputs = sorted(spec.outputs, key=lambda v: index[v.name])
    if not outputs:
        return
    el = ET.SubElement(structure, "Outputs")
    for v in outputs:
        _unknown(el, "Unknown", "index", index[v.name], (index[d] for d in v.depends_on or ()))
    el = ET.SubElement(structure, "InitialUnknowns")
    for v in outputs:
        deps = (index[d] for d in v.initial_depends_on or ())
        _unknown(el, "Unknown", "index", index[v.name], deps)


def _root(spec: ModelSpec, fmi_version: str, token: tuple[str, str], **extra: str) -> ET.Element:
    """``<fmiModelDescription>``; ``token`` is (attribute, value): FMI 3 names it
    ``instantiationToken``, FMI 2 ``guid``."""
    attrs = {"fmiVersion": fmi_version, "modelName": spec.name}
    if spec.description:
        attrs["description"] = spec.description
    if spec.author:
        attrs["author"] = spec.author
    if spec.version:
        attrs["version"] = spec.version
    attrs[token[0]] = token[1]
    attrs["generationTool"] = GENERATION_TOOL
    attrs["variableNamingConvention"] = "structured"
    return ET.Element("fmiModelDescription", {**attrs, **extra})


def _variable_attributes(
    v: Variable, clocks: bool, schedule_vr: int | None = None
) -> dict[str, str]:
    """A variable's identity; with ``clocks`` (FMI 3) also the clocks a clocked one belongs to:
    ``tick``, and ``schedule`` for a clocked input when the model has that clock (the schedule
    reads the inputs of its instant)."""
    attrs = {
        "name": v.name,
        "valueReference": str(v.vr),
        "causality": v.causality,
        "variability": v.variability,
    }
    if clocks and v.clocked:
        refs = [VR_TICK]
        if schedule_vr is not None and v.causality == "input":
            refs.append(schedule_vr)
        attrs["clocks"] = " ".join(map(str, refs))
    if v.description:
        attrs["description"] = v.description
    return attrs


def _type_attributes(v: Variable) -> dict[str, str]:
    """Unit, bounds and start value: the attributes of the type element."""
    attrs: dict[str, str] = {}
    if v.unit:
        attrs["unit"] = v.unit
    if v.min is not None:
        attrs["min"] = _xml_number(v.min)
    if v.max is not None:
        attrs["max"] = _xml_number(v.max)
    if isinstance(v.start, str):  # a String (packed tables): FMI 2's start attribute
        attrs["start"] = v.start
    elif v.start is not None:
        attrs["start"] = _xml_number(v.start)
    return attrs


def document(
    spec: ModelSpec,
    fmi_version: str,
    token: tuple[str, str],
    interface: str,
    flags: Mapping[str, str],
    source_files: Sequence[str] = (),
    **extra: str,
) -> ET.Element:
    """``<fmiModelDescription>`` up to ``<DefaultExperiment>``: the interface element
    (``CoSimulation`` or ``ModelExchange``) with ``flags`` and, if any, its ``<SourceFiles>``
    (FMI 2), the units, log categories and default experiment."""
    root = _root(spec, fmi_version, token, **extra)
    element = ET.SubElement(root, interface, {"modelIdentifier": spec.identifier, **flags})
    if source_files:
        files = ET.SubElement(element, "SourceFiles")
        for name in source_files:
            ET.SubElement(files, "File", name=name)
    _units(root, spec)
    _log_categories(root)
    root.append(default_experiment(spec))
    return root


def fmi3_variables(
    variables: ET.Element,
    spec: ModelSpec,
    clocks: bool,
    derivative: Mapping[str, int] | None = None,
) -> None:
    """The FMI 3 elements of ``spec``'s variables; ``derivative`` maps a derivative's name to
    the value reference of its state (FMI 3.0 Sec. 2.4.7.4)."""
    for v in spec.variables:
        attrs = _variable_attributes(v, clocks=clocks, schedule_vr=spec.schedule_vr)
        attrs.update(_type_attributes(v))
        if derivative and v.name in derivative:
            attrs["derivative"] = str(derivative[v.name])
        if v.type == "String":  # FMI 3.0 Sec. 2.4.7.5: a String's start is a <Start> child
            start = attrs.pop("start")
            ET.SubElement(ET.SubElement(variables, v.type, attrs), "Start", value=start)
        else:
            ET.SubElement(variables, v.type, attrs)


def fmi2_variables(
    root: ET.Element, spec: ModelSpec, derivative: Mapping[str, str] | None = None
) -> None:
    """``<ModelVariables>`` of FMI 2; ``derivative`` maps a derivative's name to the name of its
    state, referred to by 1-based index (FMI 2.0 Sec. 2.2.7)."""
    index = {v.name: i for i, v in enumerate(spec.variables, 1)}
    variables = ET.SubElement(root, "ModelVariables")
    type_elements = {
        "Float64": "Real",
        "Int32": "Integer",
        "Boolean": "Boolean",
        "String": "String",
    }
    for v in spec.variables:
        sv = ET.SubElement(variables, "ScalarVariable", _variable_attributes(v, clocks=False))
        attrs = _type_attributes(v)
        if derivative and v.name in derivative:
            attrs["derivative"] = str(index[derivative[v.name]])
        ET.SubElement(sv, type_elements[v.type], attrs)


def fmi3_time(variables: ET.Element) -> None:
    """The independent variable ``time`` (value reference 0)."""
    ET.SubElement(
        variables,
        "Float64",
        name="time",
        valueReference=str(VR_TIME),
        causality="independent",
        variability="continuous",
        description="Simulation time [s]",
    )


def _fmi3(spec: ModelSpec, token: str, clocks: bool) -> bytes:
    """FMI 3.0 CS; ``clocks``: the input Clock ``tick``, else the fixed-step flavour, whose
    communication step is whole ticks (so its fixedInternalStepSize is Ts, not the sub-step)."""
    by_name = {v.name: v for v in spec.variables}
    flags = {
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "canHandleVariableCommunicationStepSize": "false",
        "fixedInternalStepSize": repr(spec.substep if clocks else spec.sample_time),
        "hasEventMode": "true",
    }
    root = document(spec, "3.0", ("instantiationToken", token), "CoSimulation", flags)
    variables = ET.SubElement(root, "ModelVariables")
    fmi3_time(variables)
    if clocks:
        _tick_clock(variables, spec)
    fmi3_variables(variables, spec, clocks=clocks)
    if clocks and spec.schedule_ticks:
        _schedule_clock(variables, spec)
    _fmi3_arrays(variables, spec)
    structure = ET.SubElement(root, "ModelStructure")
    for v in spec.outputs:
        deps = [by_name[d].vr for d in v.depends_on or ()]
        if clocks and v.clocked:  # FMI 3.0 Sec. 2.4.8: also the dependencies on clocks
            deps.append(VR_TICK)
        _unknown(structure, "Output", "valueReference", v.vr, deps)
    for v in spec.outputs:
        if clocks and v.clocked:
            continue  # clocked outputs are no InitialUnknowns (their clock has not ticked)
        deps = (by_name[d].vr for d in v.initial_depends_on or ())
        _unknown(structure, "InitialUnknown", "valueReference", v.vr, deps)
    return _to_bytes(root)


def _fmi3_arrays(variables: ET.Element, spec: ModelSpec) -> None:
    """The packed tables as Float64 arrays (FMI 3.0 Sec. 2.4.7.6, fixed ``<Dimension>``s):
    set with one fmi3SetFloat64 of the elements, row-major; the String carries the same."""
    for v in spec.fmi3_arrays:
        attrs = _variable_attributes(v, clocks=False)
        attrs["start"] = " ".join(["0.0"] * math.prod(v.shape))
        array = ET.SubElement(variables, "Float64", attrs)
        for size in v.shape:
            ET.SubElement(array, "Dimension", start=str(size))


def _tick_clock(variables: ET.Element, spec: ModelSpec) -> None:
    """The input Clock ``tick``: constant interval Ts (FMI 3.0 Sec. 2.4.7, Clock)."""
    ET.SubElement(
        variables,
        "Clock",
        name="tick",
        valueReference=str(VR_TICK),
        causality="input",
        variability="discrete",
        description=f"Sample clock: a tick every Ts = {spec.sample_time!r} s",
        intervalVariability="constant",
        intervalDecimal=repr(spec.sample_time),
    )


def _schedule_clock(variables: ET.Element, spec: ModelSpec) -> None:
    """The second input Clock ``schedule``: constant interval schedule_ticks * Ts, unshifted, so
    that it fires together with every schedule_ticks-th ``tick``; the FMU handles it first at
    such an instant (FMI 3.0 Sec. 2.4.7, Clock; the order is the model's and is stated in the
    description, since SSP 1.0 and FMI 3.0 CS leave it to the FMU)."""
    interval = float(Fraction(repr(spec.sample_time)) * spec.schedule_ticks)
    text = (
        f"Schedule clock: every {spec.schedule_ticks} ticks ({interval!r} s); when it fires "
        "with 'tick' at the same instant it is handled first"
    )
    if spec.schedule_description:
        text += f". {spec.schedule_description}"
    ET.SubElement(
        variables,
        "Clock",
        name="schedule",
        valueReference=str(spec.schedule_vr),
        causality="input",
        variability="discrete",
        description=text,
        intervalVariability="constant",
        intervalDecimal=repr(interval),
    )


#: what every FMI 2.0 flavour of ours can (FMI 2.0 Sec. 3.3.1, 4.3.1): many instances, the
#: importer's memory functions unused, FMU state get/set and serialization
FMI2_CAPABILITIES = {
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "false",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
}


def fmi2_document(
    spec: ModelSpec,
    token: str,
    interface: str,
    flags: Mapping[str, str],
    source_files: Sequence[str],
) -> ET.Element:
    """The FMI 2.0 :func:`document` (``guid`` token, no event indicators) of ``interface``."""
    return document(
        spec, "2.0", ("guid", token), interface, flags, source_files, numberOfEventIndicators="0"
    )


def _fmi2(spec: ModelSpec, token: str, source_files: Sequence[str]) -> bytes:
    index = {v.name: i for i, v in enumerate(spec.variables, 1)}
    flags = {
        "canHandleVariableCommunicationStepSize": "false",
        "canInterpolateInputs": "false",
        **FMI2_CAPABILITIES,
    }
    root = fmi2_document(spec, token, "CoSimulation", flags, source_files)
    fmi2_variables(root, spec)
    fmi2_model_structure(ET.SubElement(root, "ModelStructure"), spec, index)
    return _to_bytes(root)


def model_description_xml(
    spec: ModelSpec,
    fmi_version: int,
    token: str,
    source_files: Sequence[str] = (),
    clocks: bool = True,
) -> bytes:
    """``modelDescription.xml`` for FMI 3.0 or 2.0.

    ``source_files`` (FMI 2 only) lists the C files of ``sources/`` in ``<SourceFiles>``, which is
    where FMI 2 importers (and ``fmpy compile``) look for them.  ``clocks`` (FMI 3 only): the
    input Clock ``tick``, or the fixed-step flavour without clocks.
    """
    if fmi_version == 3:
        return _fmi3(spec, token, clocks)
    if fmi_version == 2:
        return _fmi2(spec, token, source_files)
    raise FMUError(f"FMI version {fmi_version!r} is not supported (2 or 3)")


def build_description_xml(spec: ModelSpec, source_files: Sequence[str]) -> bytes:
    """``sources/buildDescription.xml`` (FMI 3.0 format) for importers that compile the FMU."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(
        root,
        "BuildConfiguration",
        modelIdentifier=spec.identifier,
        description="Compile all files into one shared library; the FMI headers come from "
        "the importer. Results assume no floating-point contraction (no FMA).",
    )
    file_set = ET.SubElement(
        config, "SourceFileSet", language="C99", compilerOptions="-ffp-contract=off"
    )
    for name in source_files:
        ET.SubElement(file_set, "SourceFile", name=name)
    return _to_bytes(root)
