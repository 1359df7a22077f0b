"""SSP 2.0 documents: told apart from 1.0 by their ``version``, checked by their structure in code.

SSP 2.0 keeps the SSP 1.0 namespaces (``http://ssp-standard.org/SSP1/...``) and says
``version="2.0"`` (2.x); the 1.0 XSDs refuse it on that attribute alone.  We do not ship the
2.0 schemas: :func:`validate_document` checks a 2.0 SSD, SSV or SSM against the element
structure of SSP 2.0 (which elements may hold which, the required attributes, the values of
enumerated and numeric attributes), naming the file, element and line of the first faults,
and hands 1.0 documents to the XSD validation of :mod:`flexobs.cosim.xsd`.

What of 2.0 is run (the rest is refused in one line naming the feature and "SSP 2.0",
:func:`refuse_unrun`): the FMI 3 connector types (``ssc:Float64``, ``ssc:Int32``, ...), clock
connectors (``ssc:Clock``) on components and on the root system with clocked connections from
the root's input clocks to the FMUs' input clocks (the master activates each input clock at
the interval its FMU declares, ARCHITECTURE Sec. 5: a system clock whose ``intervalDecimal``
disagrees is refused), structural parameter connectors, and the FMI 3 value types of .ssv
files.  Array connectors may be declared; connections of arrays are refused.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from lxml import etree

from flexobs.cosim.xsd import NS, validate
from flexobs.errors import SSPError

__all__ = ["is_v2", "validate_document", "refuse_unrun", "check_clock", "ClockLink"]

_MAX_SHOWN = 5

_BOOL = ("true", "false", "1", "0")
_KINDS = (
    "input",
    "output",
    "parameter",
    "calculatedParameter",
    "structuralParameter",
    "local",
    "constant",
    "inout",
    "unspecified",
)
_TYPES = (
    "Real",
    "Float64",
    "Float32",
    "Integer",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
    "Enumeration",
    "Binary",
    "Clock",
)
_TRANSFORMS = (
    "LinearTransformation",
    "BooleanMappingTransformation",
    "IntegerMappingTransformation",
    "EnumerationMappingTransformation",
)
_META = ("ssc:MetaData", "ssc:Signature", "ssd:MetaData", "ssd:Signature")
_BASE = ("id", "description")
_TOP = (*_BASE, "author", "fileversion", "copyright", "license", "generationTool")
_TOP = (*_TOP, "generationDateAndTime")


@dataclass(frozen=True)
class Rule:
    """An element of SSP 2.0: required and optional attributes, allowed children (``None``:
    any content, e.g. annotations), and checks of attribute values."""

    required: tuple[str, ...] = ()
    optional: tuple[str, ...] | None = _BASE
    children: tuple[str, ...] | None = ()
    values: Mapping[str, tuple[str, ...] | str] | None = None  # attr -> allowed or "double"


_ELEMENT = ("ssd:Connectors", "ssd:ElementGeometry", "ssd:ParameterBindings", "ssd:Annotations")
_TYPE_CHILDREN = tuple(f"ssc:{t}" for t in _TYPES)

_RULES: dict[str, Rule] = {
    # --- SSD
    "ssd:SystemStructureDescription": Rule(
        ("version", "name"),
        _TOP,
        (
            "ssd:System",
            "ssd:Enumerations",
            "ssd:Units",
            "ssd:DefaultExperiment",
            "ssd:Annotations",
            "ssd:SSDVariant",
            *_META,
        ),
    ),
    "ssd:System": Rule(
        ("name",),
        _BASE,
        (
            *_ELEMENT,
            "ssd:Elements",
            "ssd:Connections",
            "ssd:SignalDictionaries",
            "ssd:SystemGeometry",
            "ssd:GraphicalElements",
            *_META,
        ),
    ),
    "ssd:Elements": Rule(children=("ssd:Component", "ssd:System", "ssd:SignalDictionaryReference")),
    "ssd:Component": Rule(
        ("name",),
        (*_BASE, "type", "source", "implementation"),
        (*_ELEMENT, *_META),
        {"implementation": ("any", "CoSimulation", "ModelExchange", "ScheduledExecution")},
    ),
    "ssd:SignalDictionaryReference": Rule(("name", "dictionary"), children=None),
    "ssd:Connectors": Rule(children=("ssd:Connector",)),
    "ssd:Connector": Rule(
        ("name", "kind"),
        children=(
            *_TYPE_CHILDREN,
            "ssc:Dimension",
            "ssd:Clock",
            "ssd:ConnectorGeometry",
            "ssd:Annotations",
            *_META,
        ),
        values={"kind": _KINDS},
    ),
    "ssd:Clock": Rule(("name",)),
    "ssd:ConnectorGeometry": Rule(("x", "y"), ("systemInnerX", "systemInnerY"), values={}),
    "ssd:ElementGeometry": Rule(children=None, optional=None),
    "ssd:SystemGeometry": Rule(children=None, optional=None),
    "ssd:GraphicalElements": Rule(children=None, optional=None),
    "ssd:SignalDictionaries": Rule(children=None, optional=None),
    "ssd:SSDVariant": Rule(("name", "baseSSD", "kind"), children=None),
    "ssd:ParameterBindings": Rule(children=("ssd:ParameterBinding",)),
    "ssd:ParameterBinding": Rule(
        (),
        (*_BASE, "type", "source", "sourceBase", "prefix"),
        ("ssd:ParameterValues", "ssd:ParameterMapping", "ssd:Annotations", *_META),
        {"sourceBase": ("SSD", "component")},
    ),
    "ssd:ParameterValues": Rule(children=None),
    "ssd:ParameterMapping": Rule(
        (),
        (*_BASE, "type", "source", "sourceBase"),
        None,
        {"sourceBase": ("SSD", "component")},
    ),
    "ssd:Connections": Rule(children=("ssd:Connection",)),
    "ssd:Connection": Rule(
        ("startConnector", "endConnector"),
        (
            *_BASE,
            "startElement",
            "endElement",
            "suppressUnitConversion",
            "startIndices",
            "endIndices",
        ),
        (
            *(f"ssc:{t}" for t in _TRANSFORMS),
            "ssd:ConnectionGeometry",
            "ssd:Annotations",
            *_META,
        ),
        {"suppressUnitConversion": _BOOL},
    ),
    "ssd:ConnectionGeometry": Rule(("pointsX", "pointsY")),
    "ssd:DefaultExperiment": Rule(
        (),
        (*_BASE, "startTime", "stopTime"),
        ("ssd:Annotations",),
        {"startTime": "double", "stopTime": "double"},
    ),
    "ssd:Units": Rule(children=("ssc:Unit",)),
    "ssd:Enumerations": Rule(children=("ssc:Enumeration",)),
    "ssd:Annotations": Rule(children=("ssc:Annotation",)),
    # --- SSC
    "ssc:Annotation": Rule(("type",), children=None),
    "ssc:Annotations": Rule(children=("ssc:Annotation",)),
    "ssc:MetaData": Rule(children=None, optional=None),
    "ssc:Signature": Rule(children=None, optional=None),
    "ssc:Unit": Rule(("name",), children=("ssc:BaseUnit", "ssc:Annotations")),
    "ssc:BaseUnit": Rule(
        (),
        ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset"),
        values={"factor": "double", "offset": "double"},
    ),
    "ssc:Enumeration": Rule(("name",), children=("ssc:Item", "ssc:Annotations")),
    "ssc:Item": Rule(("name", "value")),
    "ssc:Dimension": Rule((), ("size", "sizeConnector")),
    "ssc:LinearTransformation": Rule(
        (), ("factor", "offset"), values={"factor": "double", "offset": "double"}
    ),
    **{
        f"ssc:{t}": Rule(children=("ssc:MapEntry",))
        for t in _TRANSFORMS
        if t != "LinearTransformation"
    },
    "ssc:MapEntry": Rule(("source", "target")),
    **{f"ssc:{t}": Rule((), ("unit",)) for t in ("Real", "Float64", "Float32")},
    **{f"ssc:{t}": Rule() for t in _TYPES[3:14]},
    "ssc:Enumeration#type": Rule(("name",)),
    "ssc:Binary": Rule((), ("mime-type",)),
    "ssc:Clock": Rule(
        (),
        (
            "intervalVariability",
            "intervalDecimal",
            "shiftDecimal",
            "supportsFraction",
            "resolution",
            "intervalCounter",
            "shiftCounter",
            "priority",
        ),
        values={
            "intervalVariability": (
                "constant",
                "fixed",
                "tunable",
                "changing",
                "countdown",
                "triggered",
            ),
            "intervalDecimal": "double",
            "shiftDecimal": "double",
            "supportsFraction": _BOOL,
        },
    ),
    # --- SSV
    "ssv:ParameterSet": Rule(
        ("version", "name"),
        _TOP,
        ("ssv:Parameters", "ssv:Enumerations", "ssv:Units", "ssv:Annotations", *_META),
    ),
    "ssv:Parameters": Rule(children=("ssv:Parameter",)),
    "ssv:Parameter": Rule(
        ("name",),
        children=(*(f"ssv:{t}" for t in _TYPES[:-1]), "ssv:Annotations", *_META),
    ),
    **{f"ssv:{t}": Rule((), ("value", "unit", "name", "mime-type"), None) for t in _TYPES[:-1]},
    "ssv:Enumerations": Rule(children=("ssc:Enumeration",)),
    "ssv:Units": Rule(children=("ssc:Unit",)),
    "ssv:Annotations": Rule(children=("ssc:Annotation",)),
    # --- SSM
    "ssm:ParameterMapping": Rule(
        ("version",), _TOP, ("ssm:MappingEntry", "ssm:Annotations", *_META)
    ),
    "ssm:MappingEntry": Rule(
        ("source", "target"),
        (*_BASE, "suppressUnitConversion"),
        (*(f"ssc:{t}" for t in _TRANSFORMS), "ssm:Annotations", *_META),
        {"suppressUnitConversion": _BOOL},
    ),
    "ssm:Annotations": Rule(children=("ssc:Annotation",)),
}

_ROOTS = {
    "ssd": "ssd:SystemStructureDescription",
    "ssv": "ssv:ParameterSet",
    "ssm": "ssm:ParameterMapping",
}


def is_v2(root: etree._Element) -> bool:
    """Is the document SSP 2.x (``version="2.0"``, ``"2.0.1"`` ...)?"""
    return (root.get("version") or "").startswith("2.")


def validate_document(root: etree._Element, kind: str, where: str) -> None:
    """Validate an SSD, SSV or SSM (``kind``: 'ssd', 'ssv', 'ssm'): SSP 1.0 against its XSD,
    SSP 2.0 by its structure (see the module docstring).  An inline document (a
    ``ssv:ParameterSet`` inside an SSD) is judged by its own ``version``."""
    if not is_v2(root):
        validate(root, kind, where)
        return
    problems = list(_check(root, _ROOTS[kind]))
    if problems:
        shown = "; ".join(problems[:_MAX_SHOWN])
        more = len(problems) - _MAX_SHOWN
        if more > 0:
            shown += f"; and {more} more"
        raise SSPError(f"{where} is not a valid SSP 2.0 document: {shown}")


def _name(el: etree._Element) -> str | None:
    q = etree.QName(el)
    for prefix, uri in NS.items():
        if q.namespace == uri:
            return f"{prefix}:{q.localname}"
    return None


def _check(el: etree._Element, expected: str | None = None) -> Iterable[str]:
    name = _name(el)
    at = f"line {el.sourceline}"
    if expected is not None and name != expected:
        yield f"{at}: the root element is {etree.QName(el).text}, expected {expected}"
        return
    key = name
    # ssc:Enumeration is both a type choice (with a name) and a definition (with items)
    if name == "ssc:Enumeration" and _name(el.getparent()) == "ssd:Connector":
        key = "ssc:Enumeration#type"
    rule = _RULES.get(key or "")
    if rule is None:
        yield f"{at}: element {name or etree.QName(el).text} is not part of SSP 2.0 here"
        return
    for attr in rule.required:
        if el.get(attr) is None:
            yield f"{at}: {name} lacks the required attribute {attr!r}"
    if rule.optional is not None:
        allowed = set(rule.required) | set(rule.optional) | set(rule.values or {})
        for attr in el.attrib:
            if not attr.startswith("{") and attr not in allowed:
                yield f"{at}: {name} has no attribute {attr!r} in SSP 2.0"
    for attr, allowed_values in (rule.values or {}).items():
        value = el.get(attr)
        if value is None:
            continue
        if allowed_values == "double":
            try:
                float(value)
            except ValueError:
                yield f"{at}: {name} {attr}={value!r} is not a number"
        elif value not in allowed_values:
            yield f"{at}: {name} {attr}={value!r} is not one of {', '.join(allowed_values)}"
    if name == "ssd:SystemStructureDescription" and el.find("ssd:System", NS) is None:
        yield f"{at}: {name} has no ssd:System"
    if rule.children is None:
        return
    for child in el:
        if not isinstance(child.tag, str):
            continue
        cname = _name(child)
        if cname not in rule.children:
            yield (
                f"line {child.sourceline}: {cname or etree.QName(child).text} is not allowed "
                f"inside {name}"
            )
            continue
        yield from _check(child)


# ------------------------------------------------------------------- what is run, what not


def refuse_unrun(connector: object, owner: str, where: str, connected: bool) -> None:
    """Refuse, in one line naming the feature and "SSP 2.0", what of a connector the master does
    not run: connected arrays, ``inout``/``unspecified`` kinds on FMUs."""
    kind = getattr(connector, "kind", None)
    name = getattr(connector, "name", "")
    line = getattr(connector, "line", None)
    at = f"{where}: line {line}: {owner}.{name}"
    if connected and getattr(connector, "dimensions", 0):
        raise SSPError(f"{at}: connections of array connectors (SSP 2.0) are not supported")
    if kind in ("inout", "unspecified"):
        raise SSPError(f"{at}: connector kind {kind!r} (SSP 2.0) is not supported on FMUs")


@dataclass(frozen=True)
class ClockLink:
    """An SSP 2.0 clocked connection: the root system's clock connector that drives an FMU's
    input clock."""

    system_clock: str
    component: str
    clock: str
    interval: float | None  # the system clock's intervalDecimal, if it states one


def check_clock(
    link: ClockLink, fmu_interval: float | None, attrs: Mapping[str, str], ctx: str
) -> None:
    """The master activates an FMU's input clock at the interval the FMU declares
    (ARCHITECTURE Sec. 5): a system clock must be periodic and, where it states an interval,
    state that one."""
    variability = attrs.get("intervalVariability", "constant")
    if variability not in ("constant", "fixed"):
        raise SSPError(
            f"{ctx}: system clock {link.system_clock!r} has intervalVariability="
            f"{variability!r}: only periodic clocks (constant, fixed) are run (SSP 2.0 clocks)"
        )
    if float(attrs.get("shiftDecimal", "0") or 0) != 0.0:
        raise SSPError(
            f"{ctx}: system clock {link.system_clock!r} is shifted: only unshifted clocks are "
            f"run (SSP 2.0 clocks)"
        )
    if link.interval is not None and fmu_interval is not None and link.interval != fmu_interval:
        raise SSPError(
            f"{ctx}: system clock {link.system_clock!r} ticks every {link.interval!r} s but "
            f"{link.component}.{link.clock} declares {fmu_interval!r} s; the master activates "
            f"each input clock at its FMU's interval (SSP 2.0 clocks)"
        )
