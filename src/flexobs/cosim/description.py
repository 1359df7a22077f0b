"""What the master needs to know about one FMU, read from its modelDescription.xml.

fmpy's :func:`fmpy.read_model_description` does the XSD validation and most of the parsing; this
module condenses its result into immutable records and fills the gaps that matter for a clocked
co-simulation:

* the clock attributes of FMI 3.0 (``intervalVariability``, ``intervalDecimal``,
  ``shiftDecimal``, ...; FMI 3.0 Sec. 2.4.7, the Clock type), which fmpy 0.3 declares but
  does not read from the XML, are read here with lxml;
* the output dependencies of ModelStructure (FMI 3.0 Sec. 2.4.8, FMI 2.0 Sec. 2.2.8) are mapped
  to input *names*; a missing ``dependencies`` attribute means "depends on all inputs", as both
  standards say, and an output missing from ModelStructure is treated the same way (conservative);
* FMI 3.0 ``<Alias>`` names (Sec. 2.4.7.6) resolve to their variable (:meth:`FmuDescription.
  resolve`), FMI 3.0 arrays (``<Dimension>``, Sec. 2.4.7.5) have their shape, and their
  elements are named ``name[i]`` / ``name[i,j]`` (1-based, row-major as FMI 3 serializes
  them: :meth:`FmuDescription.element`);
* ``lenient=True`` turns the defects of fmpy's semantic checks that do not prevent a correct run
  (an undefined unit, an Enumeration with continuous variability, ...) into one warning each;
  the XSD and everything a run depends on stay errors.
"""

from __future__ import annotations

import functools
import math
import re
import warnings
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from fmpy.model_description import ModelDescription, ValidationError, read_model_description
from lxml import etree

from flexobs.cosim.archive import MAX_DESCRIPTION_BYTES, check_member
from flexobs.cosim.units import BaseUnit, from_fmpy
from flexobs.errors import FlexobsError, FMUError, SSPError

__all__ = [
    "Variable",
    "Clock",
    "FmuDescription",
    "read_fmu_description",
    "SSP_TYPE",
    "DescriptionWarning",
]


class DescriptionWarning(UserWarning):
    """A modelDescription defect tolerated by ``lenient=True`` (one per defect)."""


#: ``name[i]`` / ``name[i,j]``: an element of an FMI 3 array variable
_ELEMENT = re.compile(r"(.+)\[(\d+(?:,\d+)*)\]")

#: (FMI version, integer type) -> the C type's range (FMI 2.0 Sec. 2.1: fmi2Integer is a C int,
#: 32 bits on every supported platform; FMI 3.0 Sec. 2.2: IntN/UIntN; FMI 3 enumerations are
#: accessed as Int64)
INTEGER_RANGES: Mapping[tuple[int, str], tuple[int, int]] = {
    (2, "Integer"): (-(2**31), 2**31 - 1),
    (2, "Enumeration"): (-(2**31), 2**31 - 1),
    (3, "Int8"): (-(2**7), 2**7 - 1),
    (3, "UInt8"): (0, 2**8 - 1),
    (3, "Int16"): (-(2**15), 2**15 - 1),
    (3, "UInt16"): (0, 2**16 - 1),
    (3, "Int32"): (-(2**31), 2**31 - 1),
    (3, "UInt32"): (0, 2**32 - 1),
    (3, "Int64"): (-(2**63), 2**63 - 1),
    (3, "UInt64"): (0, 2**64 - 1),
    (3, "Enumeration"): (-(2**63), 2**63 - 1),
}

#: FMI type name -> SSP 1.0 connector type (ssc:Real, ssc:Integer, ...); None: not connectable.
SSP_TYPE: Mapping[str, str | None] = {
    # FMI 2.0
    "Real": "Real",
    "Integer": "Integer",
    "Boolean": "Boolean",
    "String": "String",
    "Enumeration": "Enumeration",
    # FMI 3.0
    "Float64": "Real",
    "Float32": "Real",
    "Int8": "Integer",
    "UInt8": "Integer",
    "Int16": "Integer",
    "UInt16": "Integer",
    "Int32": "Integer",
    "UInt32": "Integer",
    "Int64": "Integer",
    "UInt64": "Integer",
    "Binary": "Binary",
    "Clock": None,
}


@dataclass(frozen=True)
class Variable:
    """One model variable (FMI 3.0 Sec. 2.4.7, FMI 2.0 Sec. 2.2.7)."""

    name: str
    value_reference: int
    type: str  # the FMI type name: 'Real' (FMI 2), 'Float64' (FMI 3), ...
    causality: str
    variability: str
    initial: str | None
    unit: str | None = None
    clocks: tuple[str, ...] = ()  # names of the clocks this variable is clocked by (FMI 3)
    scalar: bool = True
    enumeration_items: Mapping[str, int] = field(default_factory=dict)
    #: Integer/Enumeration variables: the values it can take, (lo, hi) inclusive -- its FMI
    #: type's range (FMI 2 Integer: Int32) narrowed by the declared min/max; None otherwise
    value_range: tuple[int, int] | None = None
    #: FMI 3 arrays: the size of each dimension (its ``start`` or its structural parameter's
    #: start value; -1 when neither is known); () for a scalar
    shape: tuple[int, ...] = ()
    #: FMI 3 arrays: the ``start`` attribute's values as written (row-major), () if none
    array_start: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """The number of values (1 for a scalar; -1 for an array of unknown size)."""
        n = 1
        for d in self.shape:
            if d < 0:
                return -1
            n *= d
        return n

    @property
    def ssp_type(self) -> str | None:
        """The SSP 1.0 type (Real, Integer, Boolean, String, Enumeration, Binary) or None."""
        return SSP_TYPE.get(self.type)

    @property
    def settable_before_initialization(self) -> bool:
        """May a parameter binding set it?  SSP 1.0 (ParameterBinding): variability !=
        constant and initial exact or approx (FMI 2.0 Sec. 2.2.7, FMI 3.0 Sec. 2.4.7)."""
        return (
            self.variability != "constant"
            and self.initial in ("exact", "approx")
            and self.causality not in ("output", "calculatedParameter", "independent")
        )


@dataclass(frozen=True)
class Clock:
    """An FMI 3.0 Clock variable (FMI 3.0 Sec. 2.4.7) with the attributes the master uses."""

    name: str
    value_reference: int
    causality: str
    interval_variability: str | None
    interval_decimal: float | None
    interval_text: str | None  # the attribute as written, for messages
    shift_decimal: float


@dataclass(frozen=True)
class FmuDescription:
    """The master's digest of one FMU's modelDescription.xml."""

    label: str  # how messages name the FMU, e.g. "resources/Plant.fmu"
    fmi_version: int  # 2 or 3
    model_name: str
    model_identifier: str
    instantiation_token: str
    variables: Mapping[str, Variable]
    #: output name -> names of the inputs it depends on at the same instant; None = all inputs
    output_dependencies: Mapping[str, tuple[str, ...] | None]
    step_size: float | None  # DefaultExperiment stepSize
    has_event_mode: bool
    clocks: tuple[Clock, ...]
    log_categories: tuple[str, ...]
    can_be_instantiated_only_once_per_process: bool
    #: FMI 3 ``<Alias>`` name -> the name of its variable
    aliases: Mapping[str, str] = field(default_factory=dict)
    #: the FMU's UnitDefinitions that have a BaseUnit
    units: Mapping[str, BaseUnit] = field(default_factory=dict)
    #: the defects ``lenient=True`` tolerated (empty when read strictly)
    tolerated: tuple[str, ...] = ()

    def resolve(self, name: str) -> Variable | None:
        """The variable named ``name`` or one of its FMI 3 aliases, else None."""
        var = self.variables.get(name)
        if var is None and name in self.aliases:
            var = self.variables[self.aliases[name]]
        return var

    def element(self, name: str) -> tuple[Variable, int] | None:
        """``name[i]`` / ``name[i,j]`` of an FMI 3 array variable (or alias) as (variable,
        0-based row-major offset), None when ``name`` is no such element.  Indices are 1-based
        like the scalar families of FMI 2 structured names; SSPError when out of range."""
        m = _ELEMENT.fullmatch(name)
        var = self.resolve(m.group(1)) if m else None
        if var is None or var.scalar or m is None:
            return None
        index = [int(i) for i in m.group(2).split(",")]
        if len(index) != len(var.shape) or any(
            not 1 <= i <= n for i, n in zip(index, var.shape, strict=True) if n >= 0
        ):
            raise SSPError(
                f"FMU {self.label}: {name}: {var.name} has shape "
                f"{'x'.join(str(n) for n in var.shape)}, indices are 1-based"
            )
        if any(n < 0 for n in var.shape):
            raise SSPError(f"FMU {self.label}: {name}: the size of {var.name} is not known")
        offset = 0
        for i, n in zip(index, var.shape, strict=True):
            offset = offset * n + (i - 1)
        return var, offset

    @property
    def inputs(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.variables.values() if v.causality == "input")

    @property
    def input_clocks(self) -> tuple[Clock, ...]:
        return tuple(c for c in self.clocks if c.causality == "input")

    def depends_on(self, output: str) -> tuple[str, ...]:
        """Inputs the output depends on at the same instant (all inputs when not declared)."""
        deps = self.output_dependencies.get(output)
        if deps is None:
            return tuple(i for i in self.inputs if self.variables[i].type != "Clock")
        return deps


def read_fmu_description(fmu: str | Path, label: str, *, lenient: bool = False) -> FmuDescription:
    """Read, validate (fmpy, i.e. the FMI XSD plus fmpy's checks) and digest an FMU's
    modelDescription.xml.  ``fmu`` is the .fmu archive or its unpacked directory.

    ``lenient``: fmpy's semantic checks (not the XSD) warn (:class:`DescriptionWarning`, one
    line per defect) instead of refusing the FMU."""
    fmu = Path(fmu)
    if not fmu.exists():
        raise SSPError(f"FMU {label} does not exist")
    if not fmu.is_dir():  # fmpy reads the member straight from the archive: bound it first
        check_member(fmu, "modelDescription.xml", f"FMU {label}", MAX_DESCRIPTION_BYTES)
    key = _cache_key(fmu)
    cached = _cache_load(key)
    if cached is not None:
        return replace(cached, label=label)
    desc = _read_description(fmu, label, lenient)
    if not desc.tolerated:  # a defective description is read (and warned about) every time
        _cache_store(key, desc)
    return desc


def _read_description(fmu: Path, label: str, lenient: bool = False) -> FmuDescription:
    tolerated: list[str] = []
    try:
        md = _read_validated(fmu, tolerated if lenient else None)
    except ValidationError as exc:
        raise FMUError(f"FMU {label}: invalid modelDescription.xml: {exc}") from None
    except (OSError, KeyError, zipfile.BadZipFile, etree.XMLSyntaxError) as exc:
        raise FMUError(f"FMU {label}: cannot read modelDescription.xml: {exc}") from None
    except Exception as exc:  # fmpy raises bare Exception for several model-description faults
        raise FMUError(f"FMU {label}: invalid modelDescription.xml: {exc}") from None
    if md.fmiVersion is None or md.fmiVersion.split(".")[0] not in ("2", "3"):
        raise FMUError(f"FMU {label}: FMI version {md.fmiVersion} is not supported (2.0 or 3.0)")
    if md.coSimulation is None and md.modelExchange is not None:
        # an ME FMU needs an ODE solver and event handling next to the other models' steps;
        # this master steps Co-Simulation FMUs only (ARCHITECTURE Sec. 5)
        raise FMUError(
            f"FMU {label} is a Model Exchange FMU: this master co-simulates Co-Simulation FMUs "
            "only (it integrates no ODEs); run this SSP in a tool that integrates Model "
            "Exchange FMUs, or use the Co-Simulation flavour (flexobs-fmi2.ssp, "
            "flexobs-fmi3.ssp)"
        )
    if md.coSimulation is None:
        raise FMUError(f"FMU {label} has no Co-Simulation interface")
    version = int(md.fmiVersion.split(".")[0])
    desc = _digest(md, version, label, _clock_attributes(fmu) if version == 3 else {})
    for problem in tolerated:
        line = " ".join(str(problem).split())
        warnings.warn(f"FMU {label}: tolerated (lenient): {line}", DescriptionWarning, 2)
    return replace(desc, tolerated=tuple(tolerated)) if tolerated else desc


# ------------------------------------------------------------------ the digests, cached
# Reading and validating a description is most of what loading an SSP costs a short run (the
# LPV Observer's 3353 variables: ~0.25 s of the 4 FMUs' 0.3 s). A digest is a pure function of
# the two members it reads, this module's code and fmpy's version, so it is kept in the user's
# cache under the SHA-256 of all of them; a valid description is digested once per machine.
# Refusals are never kept: an invalid FMU is read and refused every time.

#: bumped with the digest's layout (this module's hash changes with its code anyway)
_CACHE_FORMAT = 2


def _member_bytes(fmu: Path, name: str) -> bytes | None:
    """A member of the FMU (its archive or unpacked folder), None when it has none."""
    if fmu.is_dir():
        path = fmu / name
        return path.read_bytes() if path.is_file() else None
    with zipfile.ZipFile(fmu) as zf:
        return zf.read(name) if name in zf.namelist() else None


def _cache_key(fmu: Path) -> str | None:
    """SHA-256 over the cache format, this module's source, fmpy's version and the bytes of
    modelDescription.xml and sources/buildDescription.xml; None when unreadable (the reader
    then says why, in its own words)."""
    import hashlib

    import fmpy

    try:
        description = _member_bytes(fmu, "modelDescription.xml")
        build = _member_bytes(fmu, "sources/buildDescription.xml")
    except (OSError, zipfile.BadZipFile):
        return None
    if description is None:
        return None
    h = hashlib.sha256()
    for part in (
        str(_CACHE_FORMAT).encode(),
        Path(__file__).read_bytes(),
        fmpy.__version__.encode(),
        description,
        build or b"",
    ):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def _cache_file(key: str) -> Path:
    from flexobs.toolchain import cache_dir, private_dir

    return private_dir(cache_dir() / "descriptions") / f"{key}.pickle"


def _cache_load(key: str | None) -> FmuDescription | None:
    """The digest kept under ``key``, or None (missing, unreadable, another key inside, not a
    digest: the description is then read again and the file replaced)."""
    import pickle

    if key is None:
        return None
    try:
        stored_key, desc = pickle.loads(_cache_file(key).read_bytes())
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - a damaged or foreign file is a miss, never an error
        return None
    if stored_key != key or not isinstance(desc, FmuDescription):
        return None
    return desc


def _cache_store(key: str | None, desc: FmuDescription) -> None:
    """Keep the digest (atomically; a cache that cannot be written costs only time)."""
    import pickle

    from flexobs.outputs import write_atomic

    if key is None:
        return
    try:
        write_atomic(_cache_file(key), pickle.dumps((key, desc), pickle.HIGHEST_PROTOCOL))
    except (OSError, FlexobsError):
        pass


@functools.cache
def _fmpy_schema(relative: str) -> etree.XMLSchema:
    """One of the FMI XSDs fmpy ships, compiled once per process."""
    import fmpy

    return etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "schema" / relative))


def _member_root(fmu: Path, name: str) -> etree._Element | None:
    data = _member_bytes(fmu, name)
    return etree.fromstring(data) if data is not None else None


def _read_validated(fmu: Path, tolerated: list[str] | None = None) -> ModelDescription:
    """``fmpy.read_model_description(fmu, validate=True)``, the same checks in the same order
    (the FMI XSD, an FMI 3 buildDescription's XSD, fmpy's own rules), with the XSDs compiled
    once per process: fmpy compiles them on every call, ~10 ms each, twice per FMI 3 source
    FMU -- the largest part of loading the SSP of a short run."""
    from fmpy import validation

    root = _member_root(fmu, "modelDescription.xml")
    version = (root.get("fmiVersion") if root is not None else None) or ""
    xsd = {"2.0": "fmi2/fmi2ModelDescription.xsd"}.get(version)
    if version.startswith("3."):
        xsd = "fmi3/fmi3ModelDescription.xsd"
    if root is not None and xsd is not None:
        schema = _fmpy_schema(xsd)
        if not schema.validate(root):
            raise ValidationError(
                [
                    f"{e.level_name} (line {e.line}, column {e.column}): {e.message}"
                    for e in schema.error_log
                ]
            )
        build = (
            _member_root(fmu, "sources/buildDescription.xml") if xsd.startswith("fmi3") else None
        )
        if build is not None and (build.get("fmiVersion") or "").startswith("3.0"):
            schema = _fmpy_schema("fmi3/fmi3BuildDescription.xsd")
            if not schema.validate(build):
                message = "Failed to validate buildDescription.xml:"
                for e in schema.error_log:
                    message += f"\n{e.level_name} (line {e.line}, column {e.column}): {e.message}"
                raise Exception(message)  # as fmpy raises it
    md = read_model_description(str(fmu), validate=False)
    problems = validation.validate_model_description(
        md, validate_variable_names=False, validate_model_structure=False
    )
    if problems and tolerated is not None:
        tolerated.extend(problems)  # fmpy's own rules, beyond the XSD: lenient warns
    elif problems:
        raise ValidationError(problems)
    return md


def _digest(
    md: ModelDescription, version: int, label: str, clock_attrs: Mapping[int, dict[str, str]]
) -> FmuDescription:
    variables: dict[str, Variable] = {}
    aliases: dict[str, str] = {}
    clocks: list[Clock] = []
    for v in md.modelVariables:
        if getattr(v, "alias", None) is not None:
            continue  # FMI 3 alias entries repeat their base variable under another name
        for a in getattr(v, "aliases", ()) or ():
            if a.name and a.name != v.name:
                aliases[a.name] = v.name
        items: dict[str, int] = {}
        if v.type == "Enumeration" and v.declaredType is not None:
            items = {it.name: int(it.value) for it in getattr(v.declaredType, "items", [])}
        clocked_by: tuple[str, ...] = ()
        if version == 3 and v.clocks:
            clocked_by = tuple(c.name for c in v.clocks if hasattr(c, "name"))
        variables[v.name] = Variable(
            name=v.name,
            value_reference=int(v.valueReference),
            type=v.type,
            causality=v.causality,
            variability=v.variability,
            initial=v.initial,
            unit=getattr(v, "unit", None) or _declared_unit(v),
            clocks=clocked_by,
            scalar=not v.dimensions,
            enumeration_items=items,
            value_range=_value_range(v, version, label),
            shape=_shape(v, md),
            array_start=tuple(str(v.start).split()) if v.dimensions and v.start else (),
        )
        if v.type == "Clock":
            a = clock_attrs.get(int(v.valueReference), {})
            text = a.get("intervalDecimal")
            clocks.append(
                Clock(
                    name=v.name,
                    value_reference=int(v.valueReference),
                    causality=v.causality,
                    interval_variability=a.get("intervalVariability"),
                    interval_decimal=_float_or_none(text, label, v.name, "intervalDecimal"),
                    interval_text=text,
                    shift_decimal=_float_or_none(
                        a.get("shiftDecimal"), label, v.name, "shiftDecimal"
                    )
                    or 0.0,
                )
            )
    deps: dict[str, tuple[str, ...] | None] = {}
    for unknown in md.outputs:
        out = unknown.variable
        if unknown.dependencies is None:
            deps[out.name] = None  # attribute absent: depends on all knowns (FMI 2/3)
        else:
            # only data inputs matter for the ordering: states and parameters are known at t_k,
            # and an input Clock (FMI 3 lists it for clocked outputs) is activated by the master
            # before any input is set, so it orders nothing
            deps[out.name] = tuple(
                d.name for d in unknown.dependencies if d.causality == "input" and d.type != "Clock"
            )
    for v in variables.values():
        if v.causality == "output" and v.name not in deps:
            deps[v.name] = None
    cs = md.coSimulation
    de = md.defaultExperiment
    step = _float_or_none(de.stepSize if de is not None else None, label, "", "stepSize")
    return FmuDescription(
        label=label,
        fmi_version=version,
        model_name=md.modelName or cs.modelIdentifier,
        model_identifier=cs.modelIdentifier,
        instantiation_token=md.guid or "",
        variables=variables,
        output_dependencies=deps,
        step_size=step,
        has_event_mode=bool(getattr(cs, "hasEventMode", False)) if version == 3 else False,
        clocks=tuple(clocks),
        log_categories=tuple(c.name for c in md.logCategories),
        can_be_instantiated_only_once_per_process=bool(cs.canBeInstantiatedOnlyOncePerProcess),
        aliases={a: b for a, b in aliases.items() if a not in variables},
        units=from_fmpy(getattr(md, "unitDefinitions", ())),
    )


def _shape(v: object, md: ModelDescription) -> tuple[int, ...]:
    """An FMI 3 array's dimensions (FMI 3.0 Sec. 2.4.7.5): ``start``, else the start value of
    the structural parameter ``valueReference`` names; -1 where neither gives a size."""
    dims = getattr(v, "dimensions", None) or ()
    out = []
    for d in dims:
        text = getattr(d, "start", None)
        if text in (None, "") and getattr(d, "valueReference", None) is not None:
            ref = getattr(d, "variable", None)
            if ref is None:
                by_vr = {int(x.valueReference): x for x in md.modelVariables}
                ref = by_vr.get(int(d.valueReference))
            text = getattr(ref, "start", None)
        try:
            out.append(int(str(text)))
        except ValueError:
            out.append(-1)
    return tuple(out)


def _value_range(v: object, version: int, label: str) -> tuple[int, int] | None:
    """The values an Integer/Enumeration variable can take: its type's range narrowed by its
    (or its declared type's) min/max."""
    rng = INTEGER_RANGES.get((version, getattr(v, "type", "")))
    if rng is None:
        return None
    lo, hi = rng
    dt = getattr(v, "declaredType", None)
    for attr in ("min", "max"):
        text = getattr(v, attr, None)
        if text is None and dt is not None:
            text = getattr(dt, attr, None)
        if text is None or text == "":
            continue
        try:
            x = int(str(text))
        except ValueError:
            raise FMUError(
                f"FMU {label}: variable {getattr(v, 'name', '')}: {attr}={text!r} is not an integer"
            ) from None
        lo, hi = (max(lo, x), hi) if attr == "min" else (lo, min(hi, x))
    return lo, hi


def _declared_unit(v: object) -> str | None:
    dt = getattr(v, "declaredType", None)
    return getattr(dt, "unit", None) if dt is not None else None


def _float_or_none(text: object, label: str, var: str, attr: str) -> float | None:
    if text is None or text == "":
        return None
    try:
        x = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x):
        where = f"variable {var}" if var else "DefaultExperiment"
        raise FMUError(f"FMU {label}: {where}: {attr}={text!r} is not a finite number")
    return x


def _clock_attributes(fmu: Path) -> dict[int, dict[str, str]]:
    """valueReference -> attributes of every <Clock> element (FMI 3.0 Sec. 2.4.7)."""
    if fmu.is_dir():
        data = (fmu / "modelDescription.xml").read_bytes()
    else:
        with zipfile.ZipFile(fmu) as zf:
            data = zf.read("modelDescription.xml")
    root = etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
    out: dict[int, dict[str, str]] = {}
    for el in root.iterfind("ModelVariables/Clock"):
        out[int(el.get("valueReference"))] = dict(el.attrib)
    return out
