"""Reading and validating an SSP 1.0 or 2.0 system: the .ssp archive, its .ssd, .ssv and .ssm.

:func:`load_ssp` validates every XML file (SSP 1.0: the XSDs that fmpy ships), parses the
SSD with lxml and checks it against the FMUs it references, so that a run never starts on a
system that cannot be right.  It reads the SSD itself rather than through
``fmpy.ssp.ssd.read_ssd``, which (fmpy 0.3.x) gets several things wrong or ignores them:

* connection transformations are ``ssc:LinearTransformation`` in SSP 1.0 (the transformation
  group lives in the SSC namespace); ``read_ssd`` looks for ``ssd:LinearTransformation`` and drops
  every factor/offset without a word;
* it reads ``prefix`` and system-level bindings but nothing applies them, ignores ``sourceBase``
  and inline ``ssm:ParameterMapping`` content (an inline mapping becomes an empty one), and
  reads no connector types or units;
* it only opens ``SystemStructure.ssd`` inside a zip (no unpacked directories, no variant SSDs)
  and raises bare ``Exception`` on validation errors.

What is supported (and what is refused with an :class:`SSPError` saying so, docs/ssp.md): a
system of FMU components (FMI 2.0 / 3.0 Co-Simulation), nested systems flattened at load
(:mod:`flexobs.cosim.hierarchy`), SSP 2.0 documents checked by their structure
(:mod:`flexobs.cosim.ssp2`), unit conversion (:mod:`flexobs.cosim.units`); signal
dictionaries and SSD/SSP components are refused.
Semantic checks (SSP 1.0, SSD "Connectors", "Connection", "ParameterBinding"):
unknown components or connectors, connectors that are not variables of the FMU or have the
wrong kind for the variable's causality or the wrong type, inputs connected twice, type or
incompatible unit mismatches across a connection, transformations on non-Real connections, FMU
files missing from the archive, and every parameter name (see :mod:`flexobs.cosim.parameters`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any
from urllib.parse import unquote, urlparse

from lxml import etree

from flexobs.cosim.archive import (
    MAX_DESCRIPTION_BYTES,
    Unpacker,
    check_member,
    remove_unpacked,
)
from flexobs.cosim.description import FmuDescription, read_fmu_description
from flexobs.cosim.hierarchy import Connector, Flat, Node, compose, flatten, read_connector
from flexobs.cosim.parameters import (
    AppliedParameter,
    LinearTransformation,
    MappingTransformation,
    ParameterBinding,
    ParameterMapping,
    ParameterSet,
    parse_parameter_mapping,
    parse_parameter_set,
    parse_ssm_bytes,
    parse_ssv_bytes,
    resolve_parameters,
)
from flexobs.cosim.ssp2 import ClockLink, check_clock, refuse_unrun, validate_document
from flexobs.cosim.units import BaseUnit, parse_units
from flexobs.cosim.variants import choose_ssd, default_ssd
from flexobs.cosim.xsd import NS, parse_xml
from flexobs.errors import SSPError, close_matches

__all__ = [
    "SSP",
    "Component",
    "Connector",
    "Connection",
    "Endpoint",
    "load_ssp",
    "read_parameter_source",
]

#: SSP 2.0 connector types that are the very FMI 2 types (IEEE double, 32-bit int)
_SAME = {"Real": "Float64", "Integer": "Int32"}

_FMU_MIME = "application/x-fmu-sharedlibrary"
_SSV_MIME = "application/x-ssp-parameter-set"
_SSM_MIME = "application/x-ssp-parameter-mapping"

#: connector kind -> FMU causalities it may stand for (SSP 1.0, Connector/@kind)
_KIND_CAUSALITY = {
    "input": ("input",),
    "output": ("output",),
    "parameter": ("parameter", "structuralParameter"),
    "calculatedParameter": ("calculatedParameter",),
    # SSP 2.0
    "structuralParameter": ("structuralParameter",),
    "local": ("local",),
    "constant": ("output", "local"),
    "inout": (),
    "unspecified": (),
}


@dataclass(frozen=True)
class Endpoint:
    """A variable of a component, ``Component.variable``."""

    component: str
    variable: str

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"


@dataclass(frozen=True)
class Component:
    """An FMU component of the system."""

    name: str
    source: str  # as written in the SSD
    fmu_path: Path  # the FMU file on disk (inside the unpacked SSP)
    fmu: FmuDescription
    connectors: Mapping[str, Connector]
    bindings: tuple[ParameterBinding, ...]


@dataclass(frozen=True)
class Connection:
    """A connection, oriented from the output (``source``) to the input (``target``)."""

    source: Endpoint
    target: Endpoint
    transformation: LinearTransformation | MappingTransformation | None = None
    suppress_unit_conversion: bool = False

    @property
    def factor(self) -> float:
        tr = self.transformation
        return tr.factor if isinstance(tr, LinearTransformation) else 1.0

    @property
    def offset(self) -> float:
        tr = self.transformation
        return tr.offset if isinstance(tr, LinearTransformation) else 0.0

    @property
    def mapping(self) -> Mapping[int | bool, int | bool] | None:
        """A Boolean/Integer/Enumeration mapping's table on the values the FMUs exchange
        (enumeration items as their values), None for none."""
        tr = self.transformation
        return tr.table if isinstance(tr, MappingTransformation) else None


class SSP:
    """A loaded, validated SSP: system structure, FMU descriptions, resolved parameters.

    Holds the unpacked archive in a temporary directory until :meth:`close` (or garbage
    collection, or the end of a ``with`` block).
    """

    def __init__(
        self,
        path: Path,
        directory: Path,
        ssd: str,
        name: str,
        components: dict[str, Component],
        connections: tuple[Connection, ...],
        system_bindings: tuple[ParameterBinding, ...],
        parameters: dict[str, dict[str, AppliedParameter]],
        default_stop_time: float | None,
        owned_dir: bool,
    ) -> None:
        self.path = path
        self.directory = directory
        self.ssd = ssd
        self.name = name
        self.components = components
        self.connections = connections
        self.system_bindings = system_bindings
        #: component -> variable -> value from the SSD's bindings (SSP precedence applied)
        self.parameters = parameters
        self.default_stop_time = default_stop_time
        #: DefaultExperiment startTime (0 when not given; the master starts there)
        self.default_start_time = 0.0
        #: the SSD's version attribute ("1.0", "2.0", ...)
        self.version = "1.0"
        #: SSP 2.0: the root system's clocks that drive the FMUs' input clocks
        self.clock_links: tuple[ClockLink, ...] = ()
        #: the paths of the nested systems that were flattened ("Sub", "Sub.Inner", ...)
        self.nested_systems: tuple[str, ...] = ()
        #: unpacks further members of the archive on demand (None: an unpacked directory)
        self._unpacker: Unpacker | None = None
        #: parameter sets read from the archive (:func:`read_parameter_source`)
        self._parameter_sets: dict[str, ParameterSet] = {}
        #: what runs of this system compute again and again, kept for the next ones: the
        #: parameter sets checked against a component (``apply_overrides(memo=...)``) and the
        #: tick's schedule by the set of overridden endpoints
        self._applied_sets: dict[tuple[str, int], Any] = {}
        self._schedules: dict[frozenset[Endpoint], Any] = {}
        self._finalizer = (
            weakref.finalize(self, remove_unpacked, str(directory), os.getpid())
            if owned_dir
            else None
        )

    def with_start_time(self, start: float) -> SSP:
        """This SSP, its DefaultExperiment startTime set."""
        self.default_start_time = start
        return self

    def resource(self, relative: str) -> Path | None:
        """The file for a package-relative reference (e.g. ``resources/x.ssv``), if it exists
        (unpacked from the archive on first use: :func:`load_ssp` unpacks only what the SSD
        references)."""
        try:
            p = _resolve(self.directory, relative, "resource")
        except SSPError:
            return None
        if not p.is_file() and self._unpacker is not None:
            key = p.relative_to(self.directory).as_posix()
            if self._unpacker.has(key):
                self._unpacker.extract([key])
        return p if p.is_file() else None

    def unpack_all(self) -> None:
        """Unpack the rest of the archive now (within the same limits), so that later runs read
        nothing more from the archive file, whatever becomes of it."""
        if self._unpacker is not None:
            self._unpacker.extract(list(self._unpacker.members))  # skips what is unpacked

    def close(self) -> None:
        """Remove the unpacked archive (a no-op for an unpacked directory)."""
        if self._finalizer is not None:
            self._finalizer()

    def __enter__(self) -> SSP:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SSP({str(self.path)!r}, system={self.name!r}, components={list(self.components)})"


def load_ssp(
    path: str | os.PathLike[str],
    *,
    ssd: str = "SystemStructure.ssd",
    system: str | None = None,
    lenient: bool = False,
) -> SSP:
    """Load and validate an SSP 1.0 or 2.0 package (a ``.ssp`` zip or its unpacked directory).

    ``ssd`` selects the system structure inside the package (SSP allows variant SSDs; the
    default one is ``SystemStructure.ssd``); ``system`` does the same by the file name of an
    .ssd in the package (``"Variant"`` or ``"Variant.ssd"``) or by the ``name`` of its
    SystemStructureDescription, and wins over ``ssd``.  Nested systems are flattened
    (:mod:`flexobs.cosim.hierarchy`).  ``lenient`` turns the modelDescription defects that do
    not prevent a correct run into one :class:`~flexobs.cosim.description.DescriptionWarning`
    each.  Raises :class:`SSPError` for anything malformed or inconsistent and
    :class:`flexobs.errors.FMUError` for an unreadable FMU.
    """
    path = Path(path)
    unpacker: Unpacker | None = None
    if path.is_dir():
        directory, owned = path, False
    elif path.is_file():
        directory, owned = Path(tempfile.mkdtemp(prefix="flexobs-ssp-")), True
    else:
        raise SSPError(f"SSP {path} does not exist")
    try:
        if system is not None:
            ssd = choose_ssd(path, system)
        elif owned and ssd == "SystemStructure.ssd":
            ssd = default_ssd(path)
        if owned:
            unpacker = _unpack_referenced(path, directory, ssd)
        ssp = _load(path, directory, ssd, owned, lenient)
        ssp._unpacker = unpacker
        return ssp
    except BaseException:
        if owned:
            shutil.rmtree(directory, ignore_errors=True)
        raise


def _unpack_referenced(archive: Path, directory: Path, ssd: str) -> Unpacker:
    """Unpack the SSD and the files it references (components' FMUs, parameter sets and
    mappings with ``sourceBase="SSD"``), within the limits of :mod:`flexobs.cosim.archive`;
    other members are unpacked only when asked for (:meth:`SSP.resource`)."""
    unpacker = Unpacker(archive, directory, str(archive), what="SSP archive")
    ssd_key = _resolve(PurePosixPath("."), ssd, "SSD").as_posix()
    unpacker.extract([ssd_key])
    ssd_file = directory / ssd_key
    if not ssd_file.is_file():
        return unpacker  # _load says so
    try:
        root = parse_xml(ssd_file.read_bytes(), ssd)
    except SSPError:
        return unpacker  # _load says so, with the usual label
    base = PurePosixPath(ssd_key).parent
    refs = []
    for el in root.iter():
        if not isinstance(el.tag, str):
            continue
        local = etree.QName(el).localname
        source = el.get("source")
        if not source or local not in ("Component", "ParameterBinding", "ParameterMapping"):
            continue
        if local != "Component" and el.get("sourceBase", "SSD") == "component":
            continue  # inside the FMU
        try:
            rel = _resolve(base, source, "reference")
        except SSPError:
            continue  # _load refuses it with context
        refs.append(rel.as_posix())
    unpacker.extract(refs)
    return unpacker


def _resolve(base: Path, uri: str, what: str) -> Path:
    """An SSD-relative URI (SSP 1.0: relative URIs resolve against the SSD) as a path."""
    u = urlparse(uri)
    if u.scheme not in ("", "file") or u.netloc:
        raise SSPError(f"{what} {uri!r}: only relative references inside the SSP are supported")
    rel = PurePosixPath(unquote(u.path))
    if rel.is_absolute() or ".." in rel.parts:
        raise SSPError(f"{what} {uri!r}: must be a relative path inside the SSP")
    return base.joinpath(*rel.parts)


def _load(path: Path, directory: Path, ssd_name: str, owned: bool, lenient: bool = False) -> SSP:
    ssd_file = _resolve(directory, ssd_name, "SSD")
    label = f"{path.name}/{ssd_name}" if path.is_file() else str(ssd_file)
    if not ssd_file.is_file():
        raise SSPError(f"{path} contains no {ssd_name}")
    root = parse_xml(ssd_file.read_bytes(), label)
    validate_document(root, "ssd", label)
    base = ssd_file.parent
    system = root.find("ssd:System", NS)
    sys_name = system.get("name")

    def component(el: etree._Element, flat_name: str) -> Component:
        return _component(el, base, label, flat_name, lenient)

    def bindings(el: etree._Element, where: str, scope: str) -> list[ParameterBinding]:
        return _bindings(el, base, label, where, None, scope)

    flat = flatten(system, label, component, bindings)
    components: dict[str, Component] = flat.components
    for comp in components.values():
        for other in components.values():
            if other is comp:
                break
            if (
                other.fmu_path == comp.fmu_path
                and comp.fmu.can_be_instantiated_only_once_per_process
            ):
                raise SSPError(
                    f"{label}: components {other.name} and {comp.name} both use {comp.source}, "
                    f"which can be instantiated only once per process"
                )
    if not components:
        raise SSPError(f"{label}: the system has no components")

    units = {u: b for c in components.values() for u, b in c.fmu.units.items()}
    units.update(parse_units(root, NS["ssc"], label))  # the SSD's own definitions first
    connections, clocks = _connections(flat, components, units, label)
    sys_bindings = flat.system_bindings()
    fmus = {c.name: c.fmu for c in components.values()}
    parameters = resolve_parameters(
        fmus,
        {c.name: c.bindings for c in components.values()},
        sys_bindings,
        connector_names=flat.connector_names(),
    )

    start, stop = 0.0, None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        start = float(de.get("startTime", "0"))
        if de.get("stopTime") is not None:
            stop = float(de.get("stopTime"))
    ssp = SSP(
        path=path,
        directory=directory,
        ssd=ssd_name,
        name=sys_name,
        components=components,
        connections=connections,
        system_bindings=sys_bindings,
        parameters=parameters,
        default_stop_time=stop,
        owned_dir=owned,
    ).with_start_time(start)
    ssp.version = root.get("version")
    ssp.clock_links = clocks
    ssp.nested_systems = tuple(flat.systems)
    return ssp


def _component(
    el: etree._Element, base: Path, label: str, flat_name: str, lenient: bool = False
) -> Component:
    name = el.get("name")
    source = el.get("source")
    mime = el.get("type", _FMU_MIME)
    at = f"{label}: line {el.sourceline}: component {flat_name}"
    if mime != _FMU_MIME:
        raise SSPError(f"{at}: type {mime!r} is not supported (FMUs only)")
    impl = el.get("implementation", "any")
    if impl == "ModelExchange":
        raise SSPError(f"{label}: component {name}: Model Exchange is not supported")
    if impl == "ScheduledExecution":
        raise SSPError(f"{at}: implementation 'ScheduledExecution' (FMI 3) is not supported")
    if source is None:
        raise SSPError(f"{at}: has no source")
    fmu_path = _resolve(base, source, f"component {name}: source")
    if not fmu_path.exists():
        raise SSPError(f"{label}: component {name}: FMU {source!r} is missing from the SSP")
    fmu = read_fmu_description(fmu_path, source, lenient=lenient)

    connectors: dict[str, Connector] = {}
    for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
        con = read_connector(c)
        where = f"{label}: line {c.sourceline}: component {flat_name}: connector {con.name!r}"
        if con.name in connectors:
            raise SSPError(f"{where} is declared twice")
        var = fmu.resolve(con.name)  # a variable or an FMI 3 alias (SSP 2.0: either)
        if var is None:
            hint = close_matches(con.name, fmu.variables)
            also = f"; close matches: {', '.join(hint)}" if hint else ""
            raise SSPError(f"{where} is not a variable of its FMU {source}{also}")
        refuse_unrun(con, flat_name, label, connected=False)
        if con.kind not in _KIND_CAUSALITY or var.causality not in _KIND_CAUSALITY[con.kind]:
            raise SSPError(
                f"{where} has kind {con.kind!r} but the FMU variable has causality "
                f"{var.causality!r}"
            )
        if con.type is not None and con.type not in (var.ssp_type, var.type, _SAME.get(var.type)):
            raise SSPError(
                f"{where}: type mismatch: the connector is {con.type}, the FMU variable is "
                f"{var.type}"
            )
        connectors[con.name] = con
    bindings = tuple(_bindings(el, base, label, f"component {flat_name}", fmu_path))
    return Component(flat_name, source, fmu_path, fmu, connectors, bindings)


def _bindings(
    el: etree._Element,
    base: Path,
    label: str,
    where: str,
    fmu_path: Path | None,
    scope: str = "",
) -> list[ParameterBinding]:
    out = []
    for i, b in enumerate(el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS), 1):
        ctx = f"{label}: {where}, parameter binding {i}"
        mime = b.get("type", _SSV_MIME)
        if mime != _SSV_MIME:
            raise SSPError(f"{ctx}: type {mime!r} is not supported")
        inline = b.find("ssd:ParameterValues", NS)
        source = b.get("source")
        if source and inline is not None:
            raise SSPError(f"{ctx}: has both a source and inline ParameterValues")
        if source:
            data, origin = _read_ref(source, b.get("sourceBase", "SSD"), base, fmu_path, ctx)
            values = parse_ssv_bytes(data, origin)
        elif inline is not None:
            ps = inline.find("ssv:ParameterSet", NS)
            if ps is None:
                raise SSPError(f"{ctx}: ParameterValues holds no ssv:ParameterSet")
            origin = f"inline parameter set ({label}, {where})"
            validate_document(ps, "ssv", origin)
            values = parse_parameter_set(ps, origin)
        else:
            raise SSPError(f"{ctx}: has neither a source nor inline ParameterValues")
        mapping = _mapping(b, base, fmu_path, ctx, label, where)
        out.append(ParameterBinding(values, b.get("prefix", ""), mapping, where, scope))
    return out


def _mapping(
    b: etree._Element, base: Path, fmu_path: Path | None, ctx: str, label: str, where: str
) -> ParameterMapping | None:
    m = b.find("ssd:ParameterMapping", NS)
    if m is None:
        return None
    mime = m.get("type", _SSM_MIME)
    if mime != _SSM_MIME:
        raise SSPError(f"{ctx}: parameter mapping type {mime!r} is not supported")
    source = m.get("source")
    inline = m.find("ssm:ParameterMapping", NS)
    if source and inline is not None:
        raise SSPError(f"{ctx}: the parameter mapping has both a source and inline content")
    if source:
        data, origin = _read_ref(source, m.get("sourceBase", "SSD"), base, fmu_path, ctx)
        return parse_ssm_bytes(data, origin)
    if inline is None:
        raise SSPError(f"{ctx}: the parameter mapping has neither a source nor inline content")
    origin = f"inline parameter mapping ({label}, {where})"
    validate_document(inline, "ssm", origin)
    return parse_parameter_mapping(inline, origin)


def _read_ref(
    uri: str, source_base: str, base: Path, fmu_path: Path | None, ctx: str
) -> tuple[bytes, str]:
    """The bytes of a referenced .ssv/.ssm and how to name it; ``sourceBase="component"``
    resolves inside the FMU (SSP 1.0, ParameterBinding/@sourceBase)."""
    if source_base == "component":
        if fmu_path is None:
            raise SSPError(f"{ctx}: sourceBase='component' is only meaningful on a component")
        rel = _resolve(Path("."), uri, f"{ctx}: source").as_posix()
        try:
            if fmu_path.is_dir():
                return (fmu_path / rel).read_bytes(), f"{fmu_path.name}/{rel}"
            # read straight from the FMU: bounded like every member we unpack
            check_member(fmu_path, rel, f"{ctx}: FMU {fmu_path.name}", MAX_DESCRIPTION_BYTES)
            with zipfile.ZipFile(fmu_path) as zf:
                return zf.read(rel), f"{fmu_path.name}/{rel}"
        except (KeyError, OSError):
            raise SSPError(f"{ctx}: {uri!r} is not inside the FMU {fmu_path.name}") from None
        except (zipfile.BadZipFile, zlib.error) as exc:
            raise SSPError(
                f"{ctx}: {uri!r} inside the FMU {fmu_path.name} is corrupt: {exc}"
            ) from None
    p = _resolve(base, uri, f"{ctx}: source")
    if not p.is_file():
        raise SSPError(f"{ctx}: {uri!r} is missing from the SSP")
    return p.read_bytes(), uri


def _connections(
    flat: Flat, components: Mapping[str, Component], units: Mapping[str, BaseUnit], label: str
) -> tuple[tuple[Connection, ...], tuple[ClockLink, ...]]:
    """The flat connections (each FMU input traced back through system connectors to the FMU
    output that feeds it) and the SSP 2.0 clock links; checks types, units, transformations."""
    out: list[Connection] = []
    clocks: list[ClockLink] = []

    def unit_of(node: Node) -> str | None:
        con = flat.connectors[node]
        if con.unit or node.system:
            return con.unit
        var = components[node.owner].fmu.resolve(node.connector)
        return var.unit if var is not None else None

    for target, last in flat.fed_by.items():
        if target.system:
            continue  # a relay: reached from the FMU inputs it feeds
        hops = flat.trace(target)
        if hops is None:
            continue  # fed by a relay nothing feeds: the input keeps its start value
        first = hops[0].source
        ctx = last.ctx
        dst_comp = components[target.owner]
        vd = dst_comp.fmu.resolve(target.connector)
        if vd.type == "Clock":
            clocks.append(_clock_link(flat, first, target, vd, dst_comp, ctx))
            continue
        if first.system and flat.connectors[first].type == "Clock":
            raise SSPError(f"{ctx}: the clock {first} feeds {target}, which is no clock")
        if first.system:
            continue  # a root system input (or parameter) nobody feeds: bindings set it
        src_comp = components[first.owner]
        vs = src_comp.fmu.resolve(first.connector)
        src, dst = Endpoint(first.owner, vs.name), Endpoint(target.owner, vd.name)
        for hop in hops:
            for node in (hop.source, hop.target):
                refuse_unrun(flat.connectors[node], node.owner.rstrip("."), label, True)
        if vs.type == "Clock":
            raise SSPError(
                f"{ctx}: {src} is an output clock: clocks driven by FMUs (SSP 2.0) are not "
                f"supported"
            )
        if vs.ssp_type != vd.ssp_type:
            raise SSPError(f"{ctx}: type mismatch: {src} is {vs.type}, {dst} is {vd.type}")
        if vs.ssp_type not in ("Real", "Integer", "Boolean", "Enumeration"):
            raise SSPError(f"{ctx}: {vs.type} connections are not supported")
        if not (vs.scalar and vd.scalar):
            raise SSPError(f"{ctx}: array variables cannot be connected")
        real = vs.ssp_type == "Real"
        try:
            tr, suppress = compose(hops, unit_of(first), unit_of(target), units, unit_of, real)
        except SSPError as exc:
            if "LinearTransformation needs Real" in str(exc):
                raise SSPError(f"{exc} (not {vs.ssp_type})") from None
            raise
        if isinstance(tr, MappingTransformation):
            tr = _exchanged_table(tr, vs, vd, ctx)
        out.append(Connection(src, dst, tr, suppress))
    return tuple(out), tuple(clocks)


def _exchanged_table(
    tr: MappingTransformation, vs: Any, vd: Any, ctx: str
) -> MappingTransformation | None:
    """A connection's mapping table on the values the FMUs exchange (SSC: Boolean mappings for
    Boolean, Integer mappings for integer and Enumeration connectors, Enumeration mappings by
    item names); None for an identity table."""
    want = {"Boolean": ("Boolean",), "Integer": ("Integer", "Enumeration")}
    want["Enumeration"] = ("Enumeration",)
    if vs.ssp_type not in want[tr.kind]:
        raise SSPError(f"{ctx}: a {tr.kind}MappingTransformation cannot map {vs.type} values")
    table = dict(tr.table)
    if tr.kind == "Enumeration":
        try:
            table = {vs.enumeration_items[a]: vd.enumeration_items[b] for a, b in table.items()}
        except KeyError as exc:
            raise SSPError(f"{ctx}: enumeration item {exc} is not an item of its type") from None
    if all(k == v for k, v in table.items()):
        return None
    rng = vd.value_range
    if rng is not None and any(not rng[0] <= v <= rng[1] for v in table.values()):
        raise SSPError(
            f"{ctx}: a mapped value is out of the range of {vd.name} ({rng[0]}..{rng[1]})"
        )
    return MappingTransformation(tr.kind, table)


def _clock_link(
    flat: Flat, first: Node, target: Node, var: Any, comp: Component, ctx: str
) -> ClockLink:
    """An FMU input clock fed through clocked connections: from the root system's input clock
    (the master drives it, SSP 2.0) or refused."""
    if not first.system or first.owner != "":
        raise SSPError(
            f"{ctx}: {target} is fed by {first}: only the root system's input clocks may drive "
            f"FMU input clocks (SSP 2.0 clocks)"
        )
    attrs = flat.connectors[first].clock
    if flat.connectors[first].type != "Clock":
        raise SSPError(f"{ctx}: {target} is a clock but the system connector {first} is not")
    text = attrs.get("intervalDecimal")
    link = ClockLink(first.connector, comp.name, var.name, float(text) if text else None)
    declared = next((c for c in comp.fmu.clocks if c.name == var.name), None)
    check_clock(link, declared.interval_decimal if declared else None, attrs, ctx)
    return link


def read_parameter_source(ssp: SSP, source: str | os.PathLike[str], component: str) -> ParameterSet:
    """Read a run-time .ssv: an SSP-relative reference (``resources/x.ssv``) inside the package
    if it exists there, otherwise a path on the file system."""
    if isinstance(source, str):
        if source in ssp._parameter_sets:
            return ssp._parameter_sets[source]
        inside = ssp.resource(source)
        if inside is not None:
            ps = parse_ssv_bytes(inside.read_bytes(), f"{source} (in {ssp.path.name})")
            if ssp._unpacker is not None:
                # unpacked from the archive into the SSP's own folder: it cannot change, so
                # many runs of one loaded SSP parse and validate each set once
                ssp._parameter_sets[source] = ps
            return ps
    p = Path(source)
    if not p.is_file():
        raise SSPError(
            f"extra parameters for {component}: {str(source)!r} is neither in the SSP nor a file"
        )
    return parse_ssv_bytes(p.read_bytes(), str(p))
