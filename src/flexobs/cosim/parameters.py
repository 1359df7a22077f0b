"""Parameter values (.ssv), parameter mappings (.ssm) and how bindings resolve to FMU start values.

SSP 1.0 semantics implemented (SSD ``ssd:ParameterBinding`` and the SSV/SSM formats):

* a binding takes its values from an external .ssv (``source``, resolved against the SSD or,
  with ``sourceBase="component"``, against the FMU) or inline (``ssd:ParameterValues`` holding
  an ``ssv:ParameterSet``);
* ``prefix`` is prepended to every name of the parameter source *before* mapping and name
  resolution (so a component's bare-name .ssv can be bound at system level with
  ``prefix="Plant."``);
* an optional ``ssd:ParameterMapping`` (external .ssm or inline ``ssm:ParameterMapping``) renames
  entries (``source`` -> ``target``) and transforms their values (``ssc:LinearTransformation``
  for Real, ``ssc:IntegerMappingTransformation`` / ``ssc:BooleanMappingTransformation``,
  ``ssc:EnumerationMappingTransformation``); names without a mapping entry are used as they are;
* component-level names are the FMU's variable names (or FMI 3 aliases); system-level names
  are hierarchical, ``<Component>.<variable>``, relative to the system that holds the binding
  (a nested system's binding has the system's path as its ``scope``);
* SSP 2.0 parameter sets may type values with the FMI 3 names (``ssv:Float64``, ``ssv:Int32``,
  ...): they are read as Real and Integer.

Precedence (lowest to highest), following SSP 1.0's ParameterBinding rules:

1. the FMU's own start values;
2. component-level bindings, in document order (a later binding overrides an earlier one);
3. system-level bindings, the innermost system first and the root system last, each system's
   in document order ("bindings at a higher hierarchy level take precedence over lower levels",
   SSP 1.0 Sec. 5.2.3);
4. run-time overrides (:class:`flexobs.cosim.Master`'s ``extra_parameters``), in the order given.

Units: a Real value given in another unit than its variable's is converted (SSP: before a
mapping's LinearTransformation) through the ``ssv:Units`` of its parameter set and the FMU's
UnitDefinitions (:mod:`flexobs.cosim.units`); incompatible or undefined units are refused.

Deliberate strictness beyond SSP 1.0: the standard says names that match no variable "are
ignored".  Here they are an :class:`SSPError` naming the file, the name and the component, because a
silently ignored typo in a parameter set is the costliest kind of mistake.  Setting a variable that
may not be set before initialisation (outputs, calculated parameters, constants, initial =
"calculated") and type mismatches are errors too.
"""

from __future__ import annotations

import math
from collections.abc import Container, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from lxml import etree

from flexobs.cosim.description import FmuDescription, Variable
from flexobs.cosim.ssp2 import validate_document
from flexobs.cosim.units import BaseUnit, conversion, parse_units
from flexobs.cosim.xsd import NS, parse_xml, qname
from flexobs.errors import SSPError, close_matches

__all__ = [
    "ParameterValue",
    "ParameterSet",
    "LinearTransformation",
    "MappingTransformation",
    "MappingEntry",
    "ParameterMapping",
    "ParameterBinding",
    "AppliedParameter",
    "parse_parameter_set",
    "parse_parameter_mapping",
    "parse_transformation",
    "parameter_set_from_mapping",
    "resolve_parameters",
    "apply_overrides",
    "split_name",
]

Scalar = float | int | bool | str

_SSV_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
#: SSP 2.0's FMI 3 value types and the SSP 1.0 kind they are read as
_SSV2_TYPES = {
    "Float64": "Real",
    "Float32": "Real",
    **{t: "Integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32")},
    **{t: "Integer" for t in ("Int64", "UInt64")},
}


@dataclass(frozen=True)
class ParameterValue:
    """One ``ssv:Parameter``: its SSP type, its value and (Real only) its unit."""

    type: str  # Real, Integer, Boolean, String, Enumeration
    value: Scalar
    unit: str | None = None
    line: int | None = field(default=None, compare=False)  # of its ssv:Parameter, for messages


@dataclass(frozen=True)
class ParameterSet:
    """An ``ssv:ParameterSet``; ``origin`` names it in messages (file or inline location)."""

    name: str
    values: Mapping[str, ParameterValue]
    origin: str
    #: the set's own ``ssv:Units`` definitions
    units: Mapping[str, BaseUnit] = field(default_factory=dict)


@dataclass(frozen=True)
class LinearTransformation:
    """``ssc:LinearTransformation``: target = factor * source + offset (SSP 1.0, SSC)."""

    factor: float = 1.0
    offset: float = 0.0

    def __call__(self, x: float) -> float:
        return self.factor * x + self.offset


@dataclass(frozen=True)
class MappingTransformation:
    """``ssc:{Boolean,Integer,Enumeration}MappingTransformation``: a table source -> target."""

    kind: str  # Boolean, Integer, Enumeration
    table: Mapping[Scalar, Scalar]


Transformation = LinearTransformation | MappingTransformation


@dataclass(frozen=True)
class MappingEntry:
    """``ssm:MappingEntry``."""

    source: str
    target: str
    transformation: Transformation | None = None
    suppress_unit_conversion: bool = False


@dataclass(frozen=True)
class ParameterMapping:
    """``ssm:ParameterMapping``: source name -> entry."""

    entries: Mapping[str, MappingEntry]
    origin: str


@dataclass(frozen=True)
class ParameterBinding:
    """One resolved ``ssd:ParameterBinding`` (its values already read)."""

    values: ParameterSet
    prefix: str = ""
    mapping: ParameterMapping | None = None
    where: str = ""  # "component Plant" or "system Sys", for messages
    #: the path of the nested system that holds the binding (``"Sub."``), prepended to every
    #: name after prefix and mapping: the flat system's name of what it binds
    scope: str = ""


@dataclass(frozen=True)
class AppliedParameter:
    """The value a variable gets before initialisation, converted to the variable's type."""

    variable: Variable
    value: Scalar
    origin: str  # which binding / file supplied it


# ----------------------------------------------------------------------------------- parsing


def parse_parameter_set(root: etree._Element, origin: str) -> ParameterSet:
    """An ``ssv:ParameterSet`` element (already XSD-validated) as a :class:`ParameterSet`."""
    if root.tag != qname("ssv", "ParameterSet"):
        raise SSPError(f"{origin}: expected an ssv:ParameterSet, found {etree.QName(root).text}")
    values: dict[str, ParameterValue] = {}
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        if name in values:
            raise SSPError(f"{origin}: parameter {name!r} is given twice")
        typed = [c for c in p if etree.QName(c).namespace == NS["ssv"]]
        typed = [c for c in typed if etree.QName(c).localname in (*_SSV_TYPES, *_SSV2_TYPES)]
        if not typed:
            raise SSPError(f"{origin}: parameter {name!r} has no value")
        el = typed[0]
        kind = etree.QName(el).localname
        if el.find("ssc:Dimension", NS) is not None or el.find("ssv:Dimension", NS) is not None:
            raise SSPError(
                f"{origin}: line {el.sourceline}: parameter {name!r}: array parameter values "
                f"(SSP 2.0) are not supported; give the elements as scalars name[i]"
            )
        pv = _parameter_value(_SSV2_TYPES.get(kind, kind), el, origin, name)
        values[name] = replace(pv, line=p.sourceline)
    units = parse_units(root, NS["ssc"], origin)
    return ParameterSet(name=root.get("name", ""), values=values, origin=origin, units=units)


def _parameter_value(kind: str, el: etree._Element, origin: str, name: str) -> ParameterValue:
    text = el.get("value")
    try:
        if kind == "Real":
            x = float(text)
            if not math.isfinite(x):
                raise ValueError
            return ParameterValue("Real", x, el.get("unit"))
        if kind == "Integer":
            return ParameterValue("Integer", int(text))
        if kind == "Boolean":
            if text not in ("true", "false", "1", "0"):
                raise ValueError
            return ParameterValue("Boolean", text in ("true", "1"))
        if kind in ("String", "Enumeration"):
            return ParameterValue(kind, text)
    except (TypeError, ValueError):
        raise SSPError(f"{origin}: parameter {name!r}: {kind} value {text!r} is invalid") from None
    raise SSPError(f"{origin}: parameter {name!r}: {kind} parameters are not supported")


def parse_transformation(el: etree._Element | None, where: str) -> Transformation | None:
    """The ``ssc:`` transformation child of a connection or mapping entry, if any.

    SSP 1.0 puts the transformation choice (GTransformationChoice) in the *SSC* namespace, so a
    connection's factor/offset is ``ssc:LinearTransformation`` -- fmpy 0.3's ``read_ssd`` looks
    for ``ssd:LinearTransformation`` and silently drops it.
    """
    if el is None:
        return None
    for child in el:
        if etree.QName(child).namespace != NS["ssc"]:
            continue
        local = etree.QName(child).localname
        if local == "LinearTransformation":
            return LinearTransformation(
                float(child.get("factor", "1.0")), float(child.get("offset", "0.0"))
            )
        if local in (
            "BooleanMappingTransformation",
            "IntegerMappingTransformation",
            "EnumerationMappingTransformation",
        ):
            kind = local.removesuffix("MappingTransformation")
            table: dict[Scalar, Scalar] = {}
            for entry in child.iterfind("ssc:MapEntry", NS):
                s, t = entry.get("source"), entry.get("target")
                if kind == "Boolean":
                    table[s in ("true", "1")] = t in ("true", "1")
                elif kind == "Integer":
                    table[int(s)] = int(t)
                else:
                    table[s] = t
            return MappingTransformation(kind, table)
    return None


def parse_parameter_mapping(root: etree._Element, origin: str) -> ParameterMapping:
    """An ``ssm:ParameterMapping`` element (already XSD-validated)."""
    if root.tag != qname("ssm", "ParameterMapping"):
        raise SSPError(f"{origin}: expected an ssm:ParameterMapping, found {root.tag}")
    entries: dict[str, MappingEntry] = {}
    for m in root.iterfind("ssm:MappingEntry", NS):
        src, tgt = m.get("source"), m.get("target")
        if src in entries:
            raise SSPError(f"{origin}: parameter {src!r} is mapped twice")
        try:
            tr = parse_transformation(m, origin)
        except ValueError as exc:
            raise SSPError(f"{origin}: mapping of {src!r}: invalid transformation: {exc}") from None
        entries[src] = MappingEntry(
            source=src,
            target=tgt,
            transformation=tr,
            suppress_unit_conversion=m.get("suppressUnitConversion", "false") in ("true", "1"),
        )
    return ParameterMapping(entries=entries, origin=origin)


def parse_ssv_bytes(data: bytes, origin: str) -> ParameterSet:
    """Parse and validate the bytes of an .ssv file."""
    root = parse_xml(data, origin)
    validate_document(root, "ssv", origin)
    return parse_parameter_set(root, origin)


def parse_ssm_bytes(data: bytes, origin: str) -> ParameterMapping:
    """Parse and validate the bytes of an .ssm file."""
    root = parse_xml(data, origin)
    validate_document(root, "ssm", origin)
    return parse_parameter_mapping(root, origin)


def parameter_set_from_mapping(
    values: Mapping[str, Scalar], fmu: FmuDescription, component: str, origin: str
) -> ParameterSet:
    """A run-time ``{name: value}`` dict as a :class:`ParameterSet`, typed by the FMU's variables.

    Unknown names are left for :func:`resolve_parameters` to refuse with the usual message.
    """
    out: dict[str, ParameterValue] = {}
    for name, v in values.items():
        var = fmu.variables.get(name)
        if isinstance(v, bool):
            kind = "Boolean"
        elif isinstance(v, str):
            kind = "Enumeration" if var is not None and var.ssp_type == "Enumeration" else "String"
        elif isinstance(v, int) and not (var is not None and var.ssp_type == "Real"):
            kind = "Integer"
        else:
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise SSPError(f"{origin}: parameter {name!r}: {v!r} is not a number") from None
            if not math.isfinite(v):
                raise SSPError(f"{origin}: parameter {name!r}: {v} is not finite")
            kind = "Real"
        out[name] = ParameterValue(kind, v)
    return ParameterSet(name=f"overrides of {component}", values=out, origin=origin)


# -------------------------------------------------------------------------------- resolution


def resolve_parameters(
    fmus: Mapping[str, FmuDescription],
    component_bindings: Mapping[str, Sequence[ParameterBinding]],
    system_bindings: Sequence[ParameterBinding] = (),
    overrides: Mapping[str, Sequence[ParameterSet]] | None = None,
    connector_names: Mapping[str, Sequence[tuple[str, str]]] | None = None,
) -> dict[str, dict[str, AppliedParameter]]:
    """Apply all bindings in SSP 1.0 precedence order (see the module docstring).

    ``connector_names``: hierarchical names of system connectors -> the (component, variable)
    pairs they are connected to; a system binding that names one sets all of them.

    Returns component -> variable name -> :class:`AppliedParameter`, every value checked
    against the FMU's variable (exists, may be set before initialisation, compatible type/unit).
    """
    out: dict[str, dict[str, AppliedParameter]] = {c: {} for c in fmus}
    for comp, bindings in component_bindings.items():
        for b in bindings:
            for target, pv, entry in _mapped(b):
                shown = _shown(target, entry, b)
                _assign(out, fmus, comp, target, pv, entry, b, shown)
    for b in system_bindings:
        for target, pv, entry in _mapped(b):
            shown = _shown(target, entry, b)
            reached = (connector_names or {}).get(b.scope + target)
            for comp, var in reached or [_split_system_name(b.scope + target, fmus, b)]:
                _assign(out, fmus, comp, var, pv, entry, b, shown)
    return apply_overrides(out, fmus, overrides or {})


def apply_overrides(
    resolved: Mapping[str, Mapping[str, AppliedParameter]],
    fmus: Mapping[str, FmuDescription],
    overrides: Mapping[str, Sequence[ParameterSet]],
    *,
    memo: dict[tuple[str, int], Any] | None = None,
    lasting: Container[int] = (),
) -> dict[str, dict[str, AppliedParameter]]:
    """``resolved`` (e.g. an SSP's own bindings, :attr:`flexobs.cosim.ssp.SSP.parameters`,
    not changed) with the run-time ``overrides`` applied after them, checked like bindings:
    the same result as :func:`resolve_parameters` with those overrides, without resolving
    the SSD's bindings again.  ``memo`` keeps the sets whose ``id`` is in ``lasting`` (objects
    that live as long as the memo, e.g. an SSP's parsed .ssv files) checked against their
    component for later calls with the same set (the many runs of one system)."""
    out = {c: dict(resolved.get(c, {})) for c in fmus}
    for comp, sets in overrides.items():
        if comp not in fmus:
            raise SSPError(
                f"extra parameters for {comp!r}: no such component (components: {', '.join(fmus)})"
            )
        for ps in sets:
            hit = memo.get((comp, id(ps))) if memo is not None else None
            if hit is not None and hit[0] is ps:  # the very set (it is kept alive here)
                out[comp].update(hit[1])
                continue
            # an array's elements change the array as the earlier bindings left it
            arrays = {k: a for k, a in out[comp].items() if not a.variable.scalar}
            one: dict[str, dict[str, AppliedParameter]] = {comp: dict(arrays)}
            for name, pv in ps.values.items():
                binding = ParameterBinding(ps, where=f"component {comp}")
                _assign(one, fmus, comp, name, pv, None, binding)
            out[comp].update(one[comp])
            touched = any(not a.variable.scalar for a in one[comp].values())
            if memo is not None and id(ps) in lasting and not touched:
                memo[(comp, id(ps))] = (ps, one[comp])  # (a set with arrays depends on them)
    return out


def _mapped(
    b: ParameterBinding,
) -> Iterable[tuple[str, ParameterValue, MappingEntry | None]]:
    """(target name, value, mapping entry) for every value of a binding; a mapping table is
    applied here, a LinearTransformation by :func:`_assign`, after the unit conversion."""
    for name, pv in b.values.values.items():
        full = b.prefix + name  # SSP 1.0: the prefix applies before mapping and resolution
        entry = b.mapping.entries.get(full) if b.mapping is not None else None
        if entry is None:
            yield full, pv, None
            continue
        if isinstance(entry.transformation, LinearTransformation):
            yield entry.target, pv, entry
            continue
        yield entry.target, _transform(pv, entry, b), entry


def _shown(target: str, entry: MappingEntry | None, b: ParameterBinding) -> str:
    """How a message names a parameter: as written, and where a mapping renamed it."""
    if entry is None or b.mapping is None:
        return repr(target)
    return f"{target!r} (mapped from {entry.source!r} by {b.mapping.origin})"


def _transform(pv: ParameterValue, entry: MappingEntry, b: ParameterBinding) -> ParameterValue:
    tr = entry.transformation
    where = f"{b.mapping.origin if b.mapping else ''} (mapping of {entry.source!r})"
    if tr is None:
        return pv
    if isinstance(tr, LinearTransformation):
        if pv.type not in ("Real", "Integer"):
            raise SSPError(f"{where}: a LinearTransformation needs a Real value, not {pv.type}")
        return replace(pv, type="Real", value=tr(float(pv.value)))
    if tr.kind != pv.type:
        raise SSPError(f"{where}: a {tr.kind}MappingTransformation cannot map a {pv.type} value")
    if pv.value not in tr.table:
        raise SSPError(f"{where}: value {pv.value!r} has no entry in the mapping table")
    return replace(pv, value=tr.table[pv.value])


def split_name(name: str, components: Iterable[str]) -> tuple[str, str] | None:
    """``Component.variable`` -> (component, variable), or None if no component matches; the
    longest matching component wins, since variable names may contain dots (structured naming)
    and so may element names."""
    best = ""
    for comp in components:
        if name.startswith(comp + ".") and len(comp) > len(best):
            best = comp
    return (best, name[len(best) + 1 :]) if best else None


def _split_system_name(
    name: str, fmus: Mapping[str, FmuDescription], b: ParameterBinding
) -> tuple[str, str]:
    parts = split_name(name, fmus)
    if parts is None:
        raise SSPError(
            f"{b.values.origin} ({b.where}): parameter {name!r} does not name a component's "
            f"variable as <Component>.<variable> (components: {', '.join(fmus)})"
        )
    return parts


def _assign(
    out: dict[str, dict[str, AppliedParameter]],
    fmus: Mapping[str, FmuDescription],
    comp: str,
    name: str,
    pv: ParameterValue,
    entry: MappingEntry | None,
    b: ParameterBinding,
    shown: str | None = None,
) -> None:
    fmu = fmus[comp]
    var = fmu.resolve(name)  # a name or an FMI 3 alias
    ctx = f"{b.values.origin} ({b.where})" + (f": line {pv.line}" if pv.line else "")
    element = fmu.element(name) if var is None else None  # an FMI 3 array's name[i,j]
    var = element[0] if element else var
    if var is None:
        hint = close_matches(name, fmu.variables)
        also = f"; close matches: {', '.join(hint)}" if hint else ""
        raise SSPError(
            f"{ctx}: parameter {shown or repr(name)} is not a variable of component {comp} "
            f"(FMU {fmu.label}){also}"
        )
    if not var.settable_before_initialization:
        raise SSPError(
            f"{ctx}: {comp}.{name} (causality={var.causality}, variability={var.variability}, "
            f"initial={var.initial}) cannot be set by a parameter binding"
        )
    if not var.scalar and element is None:
        raise SSPError(
            f"{ctx}: {comp}.{name} is an array; set its elements {var.name}[i] one by one"
        )
    suppress = entry is not None and entry.suppress_unit_conversion
    if pv.unit and var.unit and pv.unit != var.unit and not suppress and pv.type == "Real":
        where = (
            f"{ctx}: {comp}.{name} has unit {var.unit!r} but the parameter is given in {pv.unit!r}"
        )
        f, o = conversion(pv.unit, var.unit, {**fmu.units, **b.values.units}, where)
        pv = replace(pv, type="Real", value=f * float(pv.value) + o, unit=var.unit)
    if entry is not None and isinstance(entry.transformation, LinearTransformation):
        pv = _transform(pv, entry, b)  # SSP: after the unit conversion
    value = _convert(pv, var, ctx, f"{comp}.{name}")
    if element is not None:  # the whole array, this element changed
        prev = out[comp].get(var.name)
        values = list(prev.value) if prev is not None else _array_start(var, ctx)  # type: ignore[arg-type]
        values[element[1]] = value
        value = tuple(values)  # type: ignore[assignment]
    out[comp][var.name] = AppliedParameter(variable=var, value=value, origin=ctx)


def _array_start(var: Variable, ctx: str) -> list[Scalar]:
    """An FMI 3 array's start values (its other elements keep them when one is set)."""
    if len(var.array_start) != var.size:
        raise SSPError(
            f"{ctx}: the array {var.name} states {len(var.array_start)} start values for "
            f"{var.size} elements: its elements cannot be set one by one"
        )
    if var.ssp_type == "Real":
        return [float(x) for x in var.array_start]
    if var.ssp_type == "Boolean":
        return [x in ("true", "1") for x in var.array_start]
    return [int(x) for x in var.array_start]


def _convert(pv: ParameterValue, var: Variable, ctx: str, full: str) -> Scalar:
    want = var.ssp_type
    if want == "Real" and pv.type in ("Real", "Integer"):
        return float(pv.value)  # an Integer value into a Real variable is exact
    if want == "Integer" and pv.type == "Integer":
        return _in_range(int(pv.value), var, ctx, full)
    if want == "Boolean" and pv.type == "Boolean":
        return bool(pv.value)
    if want == "String" and pv.type == "String":
        return str(pv.value)
    if want == "Enumeration":
        if pv.type == "Integer":
            return _in_range(int(pv.value), var, ctx, full)
        if pv.type in ("Enumeration", "String"):
            items = var.enumeration_items
            if pv.value not in items:
                raise SSPError(
                    f"{ctx}: {full}: {pv.value!r} is not an item of its enumeration "
                    f"({', '.join(items)})"
                )
            return _in_range(items[pv.value], var, ctx, full)
    raise SSPError(
        f"{ctx}: type mismatch: {full} is {var.type} (SSP {want}) but the parameter is {pv.type}"
    )


def _in_range(value: int, var: Variable, ctx: str, full: str) -> int:
    """``value`` if ``var`` can hold it (its FMI type and declared min/max), else SSPError:
    ctypes would wrap an out-of-range integer silently (2**32 arrives as 0)."""
    rng = var.value_range
    if rng is not None and not rng[0] <= value <= rng[1]:
        raise SSPError(
            f"{ctx}: {full} = {value} is out of range: {var.type} variable, "
            f"allowed {rng[0]}..{rng[1]}"
        )
    return value
