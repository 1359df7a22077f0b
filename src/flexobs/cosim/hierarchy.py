"""Nested systems flattened once, at load: the flat components, connections and bindings.

SSP 1.0/2.0 (SSD, System): a system holds components and systems, each with connectors; a
connection joins two connectors of the system itself or of its direct elements.  The master
runs a flat set of FMUs, so :func:`flatten` walks the hierarchy once:

* a component of a nested system ``Sub`` is named by its path, ``Sub.Gain`` (the hierarchical
  names of SSP's parameter bindings, so a root-level binding of ``Sub.Gain.k`` reaches it);
* system connectors only relay: each FMU input is traced back through them to the FMU output
  that feeds it, and the connections along the way become one direct connection whose factor
  and offset are the composition of every hop's unit conversion and LinearTransformation, in
  flow order (SSP: a connection converts the units first, then applies its transformation);
  a system connector without a unit passes the unit it receives;
* an input fed twice, a relay loop, or a relay fed by nothing the run computes is refused or
  left unconnected exactly as an unconnected FMU input is (SSP: it keeps its start value);
* a nested system's bindings keep its path as their scope, ordered innermost first so that a
  higher level wins (SSP 1.0 Sec. 5.2.3, see :mod:`flexobs.cosim.parameters`);
* SSP 2.0 clock connections (``ssc:Clock`` connectors) are traced the same way to the root
  system's input clock that drives them; they are checked here and kept apart from the data
  connections (:mod:`flexobs.cosim.ssp2`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from lxml import etree

from flexobs.cosim.parameters import (
    LinearTransformation,
    MappingTransformation,
    ParameterBinding,
    parse_transformation,
)
from flexobs.cosim.units import BaseUnit, conversion
from flexobs.cosim.xsd import NS
from flexobs.errors import SSPError

__all__ = ["Connector", "Flat", "MappedSource", "Node", "compose", "flatten", "read_connector"]

#: connector kinds that deliver a value into a connection from an FMU (SSP 2.0 "Allowed
#: Connections": output, and local/constant used like one)
_FMU_SOURCE_KINDS = ("output", "local", "constant")
_PARAMETER_KINDS = ("parameter", "calculatedParameter", "structuralParameter")
#: a connector's role in a connection by its kind: seen from inside its own system, and as an
#: element's (a component's or a nested system's, seen from outside)
_OWN_ROLE = {
    "input": "source",
    "output": "target",
    "parameter": "psource",
    "structuralParameter": "psource",
}
_ELEMENT_ROLE = {
    "input": "target",
    "output": "source",
    "parameter": "ptarget",
    "structuralParameter": "ptarget",
}
#: (role of the source end, role of the target end) of the connections that are run (SSP
#: "Allowed Connections": outputs feed inputs; a system's parameter feeds its elements'
#: parameters and inputs)
_FLOWS = {("source", "target"), ("psource", "ptarget"), ("psource", "target")}


@dataclass(frozen=True)
class Node:
    """A connector in the hierarchy: of a component (``system=False``, ``owner`` its flat
    name) or of a system (``owner`` its path, ``""`` for the root, ``"Sub."`` nested)."""

    owner: str
    connector: str
    system: bool

    def __str__(self) -> str:
        if not self.system:
            return f"{self.owner}.{self.connector}"
        return f"{self.owner or '<system>.'}{self.connector}"


@dataclass(frozen=True)
class Connector:
    """What a connection needs of an ``ssd:Connector``."""

    name: str
    kind: str
    type: str | None
    unit: str | None
    clock: Mapping[str, str] = field(default_factory=dict)  # ssc:Clock attributes
    dimensions: int = 0  # the number of ssc:Dimension children (SSP 2.0 arrays)
    line: int | None = None


@dataclass(frozen=True)
class Hop:
    """One ``ssd:Connection`` oriented in the direction of flow."""

    source: Node
    target: Node
    element: etree._Element
    ctx: str


@dataclass
class Flat:
    """The flattened hierarchy: components by flat name and the oriented hops between nodes."""

    components: dict[str, Any] = field(default_factory=dict)
    #: node -> Connector, for every connector of every system and component
    connectors: dict[Node, Connector] = field(default_factory=dict)
    #: target node -> the hop that feeds it
    fed_by: dict[Node, Hop] = field(default_factory=dict)
    #: (depth, binding) of every system, for the precedence order
    bindings: list[tuple[int, ParameterBinding]] = field(default_factory=list)
    systems: list[str] = field(default_factory=list)  # paths of the nested systems

    def system_bindings(self) -> tuple[ParameterBinding, ...]:
        """Innermost first, the root's last; each system's in document order."""
        ordered = sorted(enumerate(self.bindings), key=lambda p: (-p[1][0], p[0]))
        return tuple(b for _, (_, b) in ordered)

    def relays(self, target: Node) -> list[Node]:
        """The system connectors on the chain that feeds ``target``, nearest first (also when
        nothing feeds the chain's far end)."""
        out: list[Node] = []
        node = target
        while (hop := self.fed_by.get(node)) is not None and hop.source.system:
            node = hop.source
            if node in out:
                raise SSPError(f"{hop.ctx}: the system connectors form a loop through {node}")
            out.append(node)
        return out

    def connector_names(self) -> dict[str, list[tuple[str, str]]]:
        """Hierarchical system connector name (``p`` at the root, ``Sub.p`` nested) -> the FMU
        variables it reaches: SSP lets a binding parameterize a system connector, "compatible
        with the variable in the connected FMU"."""
        names: dict[str, list[tuple[str, str]]] = {}
        for target in self.fed_by:
            if target.system:
                continue
            for node in self.relays(target):
                names.setdefault(node.owner + node.connector, []).append(
                    (target.owner, target.connector)
                )
        return names

    def trace(self, target: Node) -> list[Hop] | None:
        """The hops from the FMU connector (or root system connector) that feeds ``target``,
        in flow order; None when a relay on the way is fed by nothing."""
        chain: list[Hop] = []
        node, seen = target, {target}
        while True:
            hop = self.fed_by.get(node)
            if hop is None:
                return None if node.system and node.owner != "" or not chain else chain[::-1]
            chain.append(hop)
            node = hop.source
            if not node.system:
                return chain[::-1]
            if node in seen:
                raise SSPError(f"{hop.ctx}: the system connectors form a loop through {node}")
            seen.add(node)


def read_connector(c: etree._Element) -> Connector:
    """An ``ssd:Connector``: name, kind, type element (SSC), unit, clock, dimensions."""
    kind_el = None
    dims = 0
    for child in c:
        if not isinstance(child.tag, str) or etree.QName(child).namespace != NS["ssc"]:
            continue
        local = etree.QName(child).localname
        if local == "Dimension":
            dims += 1
        elif local != "ConnectorGeometry" and kind_el is None:
            kind_el = child
    typ = etree.QName(kind_el).localname if kind_el is not None else None
    return Connector(
        name=c.get("name"),
        kind=c.get("kind"),
        type=typ,
        unit=kind_el.get("unit") if kind_el is not None else None,
        clock=dict(kind_el.attrib) if typ == "Clock" else {},
        dimensions=dims,
        line=c.sourceline,
    )


def flatten(
    system: etree._Element,
    label: str,
    read_component: Callable[[etree._Element, str], Any],
    read_bindings: Callable[[etree._Element, str, str], list[ParameterBinding]],
) -> Flat:
    """Walk ``system`` and its nested systems (see the module docstring).

    ``read_component(element, flat_name)`` reads one FMU component (its connectors in
    ``.connectors`` as :class:`Connector`-like records with ``kind``);
    ``read_bindings(element, where, scope)`` reads an element's bindings."""
    flat = Flat()
    _walk(flat, system, "", 0, label, read_component, read_bindings)
    return flat


def _walk(
    flat: Flat,
    sys_el: etree._Element,
    path: str,
    depth: int,
    label: str,
    read_component: Callable[[etree._Element, str], Any],
    read_bindings: Callable[[etree._Element, str, str], list[ParameterBinding]],
) -> None:
    name = sys_el.get("name")
    where = f"system {path[:-1] or name}"
    if sys_el.find("ssd:SignalDictionaries", NS) is not None:
        raise SSPError(f"{label}: {where}: signal dictionaries are not supported")
    own: dict[str, Connector] = {}
    for c in sys_el.iterfind("ssd:Connectors/ssd:Connector", NS):
        info = read_connector(c)
        if info.name in own:
            raise SSPError(f"{label}: line {c.sourceline}: {where}: connector {info.name!r} twice")
        own[info.name] = info
        flat.connectors[Node(path, info.name, True)] = info
    elements: dict[str, bool] = {}  # name -> is a system
    for el in sys_el.iterfind("ssd:Elements/*", NS):
        local = etree.QName(el).localname
        ename = el.get("name")
        if local == "SignalDictionaryReference":
            raise SSPError(
                f"{label}: line {el.sourceline}: signal dictionaries are not supported ({ename!r})"
            )
        if ename in elements:
            raise SSPError(
                f"{label}: line {el.sourceline}: {where}: two elements are named {ename!r}"
            )
        if local == "System":
            elements[ename] = True
            flat.systems.append(path + ename)
            _walk(flat, el, f"{path}{ename}.", depth + 1, label, read_component, read_bindings)
        elif local == "Component":
            elements[ename] = False
            comp = read_component(el, path + ename)
            if comp.name in flat.components:
                raise SSPError(f"{label}: two components are named {comp.name!r}")
            flat.components[comp.name] = comp
            for cname, con in comp.connectors.items():
                flat.connectors[Node(comp.name, cname, False)] = con
    for b in read_bindings(sys_el, where, path):
        flat.bindings.append((depth, b))
    for i, c in enumerate(sys_el.iterfind("ssd:Connections/ssd:Connection", NS), 1):
        _connection(flat, c, i, path, elements, own, label)


def _connection(
    flat: Flat,
    c: etree._Element,
    i: int,
    path: str,
    elements: Mapping[str, bool],
    own: Mapping[str, Connector],
    label: str,
) -> None:
    se, sc = c.get("startElement"), c.get("startConnector")
    ee, ec = c.get("endElement"), c.get("endConnector")
    inside = f" in system {path[:-1]}" if path else ""
    ctx = (
        f"{label}: line {c.sourceline}: connection {i}{inside} "
        f"({se or '<system>'}.{sc} -> {ee or '<system>'}.{ec})"
    )
    for attr in ("startIndices", "endIndices"):
        if c.get(attr) is not None:
            raise SSPError(
                f"{ctx}: {attr} (connections of array elements, SSP 2.0) are not supported"
            )
    a, ra = _end(se, sc, path, elements, own, flat, ctx)
    b, rb = _end(ee, ec, path, elements, own, flat, ctx)
    ka, kb = flat.connectors[a].kind, flat.connectors[b].kind
    # SSP: start/end do not denote direction; the kinds (and the owner) do
    if (ra, rb) in _FLOWS:
        src, dst = a, b
    elif (rb, ra) in _FLOWS:
        src, dst = b, a
    elif "calculatedParameter" in (ka, kb):
        raise SSPError(
            f"{ctx}: connections from calculated parameters (computed at initialization) are "
            f"not supported"
        )
    elif ka in _PARAMETER_KINDS or kb in _PARAMETER_KINDS:
        raise SSPError(
            f"{ctx}: connects a {ka} to a {kb}; a parameter connection runs from a system's "
            f"parameter connector to an element's parameter or input"
        )
    else:
        raise SSPError(
            f"{ctx}: connects a {ka} to a {kb}; one end must be an output, the other an input"
        )
    if dst in flat.fed_by:
        prev = flat.fed_by[dst].source
        what = "input" if not dst.system else "system connector"
        raise SSPError(f"{ctx}: {what} {dst} is connected twice (also from {prev})")
    flat.fed_by[dst] = Hop(src, dst, c, ctx)


def _end(
    element: str | None,
    connector: str,
    path: str,
    elements: Mapping[str, bool],
    own: Mapping[str, Connector],
    flat: Flat,
    ctx: str,
) -> tuple[Node, str]:
    """The node of one end of a connection and its role there: 'source' (a value leaves it
    into the connection) or 'target'."""
    if element is None:
        info = own.get(connector)
        if info is None:
            raise SSPError(f"{ctx}: the system has no connector {connector!r}")
        role = _OWN_ROLE.get(info.kind, info.kind)
        return Node(path, connector, True), role
    if element not in elements:
        names = ", ".join(elements)
        raise SSPError(f"{ctx}: unknown component {element!r} (components: {names})")
    if elements[element]:  # a nested system, seen from outside
        node = Node(f"{path}{element}.", connector, True)
        info = flat.connectors.get(node)
        if info is None:
            raise SSPError(f"{ctx}: system {path}{element} has no connector {connector!r}")
        role = _ELEMENT_ROLE.get(info.kind, info.kind)
        return node, role
    comp = flat.components[path + element]
    if connector not in comp.connectors:
        extra = ""
        if comp.fmu.resolve(connector) is not None:
            extra = " (the FMU has such a variable: declare it in the component's ssd:Connectors)"
        raise SSPError(f"{ctx}: component {element} has no connector {connector!r}{extra}")
    kind = comp.connectors[connector].kind
    role = "source" if kind in _FMU_SOURCE_KINDS else _ELEMENT_ROLE.get(kind, kind)
    return Node(comp.name, connector, False), role


def compose(
    hops: list[Hop],
    start_unit: str | None,
    end_unit: str | None,
    units: Mapping[str, BaseUnit],
    unit_of: Callable[[Node], str | None],
    real: bool,
) -> tuple[LinearTransformation | MappingTransformation | None, bool]:
    """The one transformation of a traced chain: every hop's unit conversion (unless
    suppressed) then its transformation, in flow order; and whether every hop suppressed unit
    conversion.  A Real chain composes to factor/offset; a mapping chain to one table."""
    factor, offset, touched = 1.0, 0.0, False
    mapping: MappingTransformation | None = None
    unit = start_unit
    all_suppressed = True
    for k, hop in enumerate(hops):
        last = k == len(hops) - 1
        declared = end_unit if last else unit_of(hop.target)
        target_unit = declared or unit
        suppress = hop.element.get("suppressUnitConversion", "false") in ("true", "1")
        all_suppressed = all_suppressed and suppress
        if real and not suppress and unit and target_unit and unit != target_unit:
            f, o = conversion(unit, target_unit, units, hop.ctx)
            factor, offset, touched = f * factor, f * offset + o, True
        unit = target_unit
        try:
            tr = parse_transformation(hop.element, hop.ctx)
        except ValueError as exc:
            raise SSPError(f"{hop.ctx}: invalid transformation: {exc}") from None
        if isinstance(tr, LinearTransformation):
            if not real:
                raise SSPError(f"{hop.ctx}: a LinearTransformation needs Real connectors")
            factor, offset, touched = tr.factor * factor, tr.factor * offset + tr.offset, True
        elif tr is not None:
            mapping = tr if mapping is None else _then(mapping, tr, hop.ctx)
    if mapping is not None:
        return mapping, all_suppressed
    return (LinearTransformation(factor, offset) if touched else None), all_suppressed


class MappedSource:
    """The value a connection with a mapping transformation delivers: ``source[i]`` looked up
    in the table (SSC: values a partial table does not list pass unchanged).  The Python tick
    loop's copy ``dst[di] = src[si]`` reads through it, so the loop needs no other code."""

    __slots__ = ("source", "table")

    def __init__(self, source: Any, table: Mapping[Any, Any]) -> None:
        self.source, self.table = source, dict(table)

    def __getitem__(self, i: int) -> Any:
        v = self.source[i]
        return self.table.get(v, v)


def _then(first: MappingTransformation, second: MappingTransformation, ctx: str) -> Any:
    """Two mapping tables applied one after the other (values a table misses pass unchanged)."""
    if first.kind != second.kind:
        raise SSPError(f"{ctx}: a {second.kind} mapping follows a {first.kind} mapping")
    keys = set(first.table) | set(second.table)
    table = {}
    for k in keys:
        v = first.table.get(k, k)
        table[k] = second.table.get(v, v)
    return MappingTransformation(first.kind, table)
