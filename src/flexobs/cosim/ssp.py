"""Reading and validating an SSP 1.0 system: the .ssp archive, its .ssd, .ssv and .ssm files.

:func:`load_ssp` validates every XML file against the SSP 1.0 XSDs that fmpy ships, parses the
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

What is supported (and what is refused with an :class:`SSPError` saying so): a flat
``ssd:System`` of FMU components (FMI 2.0 / 3.0 Co-Simulation) connected output -> input; system
connectors, nested systems, signal dictionaries, parameter connections and SSD/SSP components
are refused.  Semantic checks (SSP 1.0, SSD "Connectors", "Connection", "ParameterBinding"):
unknown components or connectors, connectors that are not variables of the FMU or have the
wrong kind for the variable's causality or the wrong type, inputs connected twice, type or unit
mismatches across a connection, transformations on non-Real connections, FMU files missing from
the archive, and every parameter name (see :mod:`flexobs.cosim.parameters`).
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
from flexobs.cosim.parameters import (
    AppliedParameter,
    LinearTransformation,
    ParameterBinding,
    ParameterMapping,
    ParameterSet,
    parse_parameter_mapping,
    parse_parameter_set,
    parse_ssm_bytes,
    parse_ssv_bytes,
    parse_transformation,
    resolve_parameters,
)
from flexobs.cosim.xsd import NS, parse_xml, validate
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

_FMU_MIME = "application/x-fmu-sharedlibrary"
_SSV_MIME = "application/x-ssp-parameter-set"
_SSM_MIME = "application/x-ssp-parameter-mapping"

#: connector kind -> FMU causalities it may stand for (SSP 1.0, Connector/@kind)
_KIND_CAUSALITY = {
    "input": ("input",),
    "output": ("output",),
    "parameter": ("parameter", "structuralParameter"),
    "calculatedParameter": ("calculatedParameter",),
}


@dataclass(frozen=True)
class Endpoint:
    """A variable of a component, ``Component.variable``."""

    component: str
    variable: str

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"


@dataclass(frozen=True)
class Connector:
    """An ``ssd:Connector`` of a component."""

    name: str
    kind: str
    type: str | None = None  # ssc type (Real, Integer, ...) if the SSD gives one
    unit: str | None = None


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
    transformation: LinearTransformation | None = None
    suppress_unit_conversion: bool = False

    @property
    def factor(self) -> float:
        return 1.0 if self.transformation is None else self.transformation.factor

    @property
    def offset(self) -> float:
        return 0.0 if self.transformation is None else self.transformation.offset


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

    #: the SSD's DefaultExperiment startTime (the master starts there)
    default_start_time: float = 0.0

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


def load_ssp(path: str | os.PathLike[str], *, ssd: str = "SystemStructure.ssd") -> SSP:
    """Load and validate an SSP 1.0 package (a ``.ssp`` zip or its unpacked directory).

    ``ssd`` selects the system structure inside the package (SSP 1.0 allows variant SSDs; the
    default one is ``SystemStructure.ssd``).  Raises :class:`SSPError` for anything malformed
    or inconsistent and :class:`flexobs.errors.FMUError` for an unreadable FMU.
    """
    path = Path(path)
    unpacker: Unpacker | None = None
    if path.is_dir():
        directory, owned = path, False
    elif path.is_file():
        directory, owned = Path(tempfile.mkdtemp(prefix="flexobs-ssp-")), True
        try:
            unpacker = _unpack_referenced(path, directory, ssd)
        except BaseException:
            shutil.rmtree(directory, ignore_errors=True)
            raise
    else:
        raise SSPError(f"SSP {path} does not exist")
    try:
        ssp = _load(path, directory, ssd, owned)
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


def _load(path: Path, directory: Path, ssd_name: str, owned: bool) -> SSP:
    ssd_file = _resolve(directory, ssd_name, "SSD")
    label = f"{path.name}/{ssd_name}" if path.is_file() else str(ssd_file)
    if not ssd_file.is_file():
        raise SSPError(f"{path} contains no {ssd_name}")
    root = parse_xml(ssd_file.read_bytes(), label)
    validate(root, "ssd", label)
    base = ssd_file.parent
    system = root.find("ssd:System", NS)
    sys_name = system.get("name")

    # system connectors are allowed as long as nothing connects to them (see _connections)
    for el in system.iterfind("ssd:Elements/*", NS):
        local = etree.QName(el).localname
        if local == "System":
            raise SSPError(
                f"{label}: nested system {el.get('name')!r}: only flat systems are supported"
            )
        if local == "SignalDictionaryReference":
            raise SSPError(f"{label}: signal dictionaries are not supported ({el.get('name')!r})")
    if system.find("ssd:SignalDictionaries", NS) is not None:
        raise SSPError(f"{label}: signal dictionaries are not supported")

    components: dict[str, Component] = {}
    for el in system.iterfind("ssd:Elements/ssd:Component", NS):
        comp = _component(el, base, label)
        if comp.name in components:
            raise SSPError(f"{label}: two components are named {comp.name!r}")
        for other in components.values():
            if (
                other.fmu_path == comp.fmu_path
                and comp.fmu.can_be_instantiated_only_once_per_process
            ):
                raise SSPError(
                    f"{label}: components {other.name} and {comp.name} both use {comp.source}, "
                    f"which can be instantiated only once per process"
                )
        components[comp.name] = comp
    if not components:
        raise SSPError(f"{label}: the system has no components")

    connections = _connections(system, components, label)
    sys_bindings = tuple(_bindings(system, base, label, f"system {sys_name}", None))
    fmus = {c.name: c.fmu for c in components.values()}
    parameters = resolve_parameters(
        fmus, {c.name: c.bindings for c in components.values()}, sys_bindings
    )

    stop = None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        start = float(de.get("startTime", "0"))
        if de.get("stopTime") is not None:
            stop = float(de.get("stopTime"))
    return SSP(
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
    ).with_start_time(start if de is not None else 0.0)


def _component(el: etree._Element, base: Path, label: str) -> Component:
    name = el.get("name")
    source = el.get("source")
    mime = el.get("type", _FMU_MIME)
    if mime != _FMU_MIME:
        raise SSPError(f"{label}: component {name}: type {mime!r} is not supported (FMUs only)")
    impl = el.get("implementation", "any")
    if impl == "ModelExchange":
        raise SSPError(f"{label}: component {name}: Model Exchange is not supported")
    fmu_path = _resolve(base, source, f"component {name}: source")
    if not fmu_path.exists():
        raise SSPError(f"{label}: component {name}: FMU {source!r} is missing from the SSP")
    fmu = read_fmu_description(fmu_path, source)

    connectors: dict[str, Connector] = {}
    for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
        con = _connector(c)
        where = f"{label}: component {name}: connector {con.name!r}"
        if con.name in connectors:
            raise SSPError(f"{where} is declared twice")
        var = fmu.variables.get(con.name)
        if var is None:
            hint = close_matches(con.name, fmu.variables)
            also = f"; close matches: {', '.join(hint)}" if hint else ""
            raise SSPError(f"{where} is not a variable of its FMU {source}{also}")
        if con.kind not in _KIND_CAUSALITY or var.causality not in _KIND_CAUSALITY[con.kind]:
            raise SSPError(
                f"{where} has kind {con.kind!r} but the FMU variable has causality "
                f"{var.causality!r}"
            )
        if con.type is not None and con.type != var.ssp_type:
            raise SSPError(
                f"{where}: type mismatch: the connector is {con.type}, the FMU variable is "
                f"{var.type}"
            )
        connectors[con.name] = con
    bindings = tuple(_bindings(el, base, label, f"component {name}", fmu_path))
    return Component(name, source, fmu_path, fmu, connectors, bindings)


def _connector(c: etree._Element) -> Connector:
    kind_el = None
    for child in c:
        if etree.QName(child).namespace == NS["ssc"]:
            kind_el = child
            break
    return Connector(
        name=c.get("name"),
        kind=c.get("kind"),
        type=etree.QName(kind_el).localname if kind_el is not None else None,
        unit=kind_el.get("unit") if kind_el is not None else None,
    )


def _bindings(
    el: etree._Element, base: Path, label: str, where: str, fmu_path: Path | None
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
            validate(ps, "ssv", origin)
            values = parse_parameter_set(ps, origin)
        else:
            raise SSPError(f"{ctx}: has neither a source nor inline ParameterValues")
        mapping = _mapping(b, base, fmu_path, ctx, label, where)
        out.append(ParameterBinding(values, b.get("prefix", ""), mapping, where))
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
    validate(inline, "ssm", origin)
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
    system: etree._Element, components: Mapping[str, Component], label: str
) -> tuple[Connection, ...]:
    out: list[Connection] = []
    fed: dict[Endpoint, Endpoint] = {}
    for i, c in enumerate(system.iterfind("ssd:Connections/ssd:Connection", NS), 1):
        se, sc = c.get("startElement"), c.get("startConnector")
        ee, ec = c.get("endElement"), c.get("endConnector")
        ctx = f"{label}: connection {i} ({se or '<system>'}.{sc} -> {ee or '<system>'}.{ec})"
        if se is None or ee is None:
            raise SSPError(f"{ctx}: connections to system connectors are not supported")
        a = _endpoint(se, sc, components, ctx)
        b = _endpoint(ee, ec, components, ctx)
        ka, kb = components[se].connectors[sc].kind, components[ee].connectors[ec].kind
        # SSP 1.0: start/end do not denote direction; information flows output -> input
        if (ka, kb) == ("output", "input"):
            src, dst = a, b
        elif (ka, kb) == ("input", "output"):
            src, dst = b, a
        elif {ka, kb} == {"calculatedParameter", "parameter"}:
            raise SSPError(f"{ctx}: parameter connections are not supported")
        else:
            raise SSPError(
                f"{ctx}: connects a {ka} to a {kb}; one end must be an output, the other an input"
            )
        vs = components[src.component].fmu.variables[src.variable]
        vd = components[dst.component].fmu.variables[dst.variable]
        if vs.ssp_type != vd.ssp_type:
            raise SSPError(f"{ctx}: type mismatch: {src} is {vs.type}, {dst} is {vd.type}")
        if vs.ssp_type not in ("Real", "Integer", "Boolean", "Enumeration"):
            raise SSPError(f"{ctx}: {vs.type} connections are not supported")
        if not (vs.scalar and vd.scalar):
            raise SSPError(f"{ctx}: array variables cannot be connected")
        try:
            tr = parse_transformation(c, ctx)
        except ValueError as exc:
            raise SSPError(f"{ctx}: invalid transformation: {exc}") from None
        if tr is not None and not isinstance(tr, LinearTransformation):
            raise SSPError(f"{ctx}: {tr.kind}MappingTransformation on connections is not supported")
        if tr is not None and vs.ssp_type != "Real":
            raise SSPError(
                f"{ctx}: a LinearTransformation needs Real connectors, not {vs.ssp_type}"
            )
        suppress = c.get("suppressUnitConversion", "false") in ("true", "1")
        us = components[src.component].connectors[src.variable].unit or vs.unit
        ud = components[dst.component].connectors[dst.variable].unit or vd.unit
        if us and ud and us != ud and not suppress:
            raise SSPError(
                f"{ctx}: units differ ({us!r} -> {ud!r}) and unit conversion is not supported; "
                f'set suppressUnitConversion="true" (with a LinearTransformation if needed)'
            )
        if dst in fed:
            raise SSPError(f"{ctx}: input {dst} is connected twice (also from {fed[dst]})")
        fed[dst] = src
        out.append(Connection(src, dst, tr, suppress))
    return tuple(out)


def _endpoint(
    element: str, connector: str, components: Mapping[str, Component], ctx: str
) -> Endpoint:
    comp = components.get(element)
    if comp is None:
        raise SSPError(
            f"{ctx}: unknown component {element!r} (components: {', '.join(components)})"
        )
    if connector not in comp.connectors:
        extra = ""
        if connector in comp.fmu.variables:
            extra = " (the FMU has such a variable: declare it in the component's ssd:Connectors)"
        raise SSPError(f"{ctx}: component {element} has no connector {connector!r}{extra}")
    return Endpoint(element, connector)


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
