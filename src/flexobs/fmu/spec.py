"""One description per FMU: ``fmus/<name>/description.toml`` -> everything that must agree.

The C struct a model file works on, the variable table the C framework reads and writes through,
the FMI 3.0 and the FMI 2.0 ``modelDescription.xml`` and the source FMU's
``buildDescription.xml`` must agree on every name, value reference, type, causality, clock and
output dependency.  Writing them by hand invites silent disagreement (a wrong value reference
reads another variable; a missing dependency list makes an importer assume "depends on
everything" and see false algebraic loops), so they are all generated from this one file.

The format is documented in ``fmus/README.md``.  This module only reads and generates text; it
never compiles (that is :mod:`flexobs.fmu.build`).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import re
import sys
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from flexobs import __version__
from flexobs.errors import FMUError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "VR_FIRST",
    "VR_TICK",
    "VR_TIME",
    "Field",
    "ModelSpec",
    "Variable",
    "build_description_xml",
    "c_header",
    "c_table",
    "load_model",
    "make_token",
    "model_description_xml",
]

#: Value references: FMI 3 reserves 0 for ``time`` and 1 for the input clock ``tick``; the model
#: variables start at 2 in both FMI versions, so that a name has the same reference in both.
VR_TIME = 0
VR_TICK = 1
VR_FIRST = 2

GENERATION_TOOL = f"flexobs {__version__}"
#: Bumped whenever the generated C or XML changes meaning; part of the instantiation token.
GENERATOR_FORMAT = "1"

_C_TYPES = {"Float64": "double", "Int32": "int32_t", "Boolean": "bool"}
_C_ENUM_TYPES = {"Float64": "FMU_FLOAT64", "Int32": "FMU_INT32", "Boolean": "FMU_BOOLEAN"}
_INTERNAL_TYPES = {
    "double": "double",
    "int32": "int32_t",
    "int64": "int64_t",
    "uint32": "uint32_t",
    "uint64": "uint64_t",
    "bool": "bool",
}
_CAUSALITIES = ("parameter", "input", "output", "local")
_VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
_SECTION_TITLES = {
    "parameter": "parameters",
    "input": "inputs",
    "output": "outputs",
    "local": "local variables",
    "internal": "internal state (not FMI variables)",
}

#: SI base-unit exponents of the units the robot models use; a description may add more.
BUILTIN_UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "m": {"m": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "A": {"A": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
}
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_NAME_RE = re.compile(rf"^({_IDENT})(?:\[\s*([a-z](?:\s*,\s*[a-z])*)\s*\])?$")
_REF_RE = re.compile(rf"^({_IDENT})(?:\[\s*([^\]]*)\])?$")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary bool true false".split()
)
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class Variable:
    """One scalar FMI variable (a family ``Phi[i,j]`` expands into one per element)."""

    name: str  #: FMI name, e.g. ``Phi[1,2]`` (1-based indices)
    base: str  #: C field name, e.g. ``Phi``
    index: tuple[int, ...]  #: 1-based element index, ``()`` for a scalar
    vr: int
    type: str  #: ``Float64``, ``Int32`` or ``Boolean``
    causality: str
    variability: str
    clocked: bool
    start: float | int | bool | None
    unit: str | None
    description: str
    min: float | int | None
    max: float | int | None
    #: inputs an output depends on at the same tick (names; empty = none); outputs only
    depends_on: tuple[str, ...] | None
    #: knowns an output depends on during initialization (inputs and parameters)
    initial_depends_on: tuple[str, ...] | None

    @property
    def c_field(self) -> str:
        """The C lvalue inside ModelData, 0-based: ``Phi[0][1]``."""
        return self.base + "".join(f"[{i - 1}]" for i in self.index)


@dataclass(frozen=True)
class Field:
    """One member of the generated C struct ModelData."""

    name: str
    c_type: str
    shape: tuple[int, ...]
    section: str  #: a causality, or ``internal``
    comment: str


@dataclass(frozen=True)
class ModelSpec:
    """A parsed and checked description.toml."""

    directory: Path
    name: str  #: modelName, also the FMU's file name
    identifier: str  #: modelIdentifier: shared-library name
    description: str
    sample_time: float  #: Ts [s], the interval of the input clock ``tick``
    substeps: int  #: continuous sub-steps per tick
    stop_time: float
    author: str | None
    version: str | None
    variables: tuple[Variable, ...]
    fields: tuple[Field, ...]
    units: Mapping[str, Mapping[str, int]]  #: the units the variables use

    @property
    def substep(self) -> float:
        """The internal step h = Ts / substeps, computed exactly as the C code does."""
        return self.sample_time / float(self.substeps)

    def variable(self, name: str) -> Variable:
        """The variable called ``name`` (FMI name, e.g. ``Phi[1,2]``)."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    @property
    def outputs(self) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.causality == "output")

    @property
    def source_files(self) -> tuple[Path, ...]:
        """The model's own C sources and headers (model.c first)."""
        files = sorted(
            p for p in self.directory.iterdir() if p.suffix in (".c", ".h") and p.is_file()
        )
        return tuple(sorted(files, key=lambda p: p.name != "model.c"))


# ------------------------------------------------------------------------------------------------
# parsing
# ------------------------------------------------------------------------------------------------


class _Errors:
    """Collects every problem of a description, so that one run reports all of them."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.items: list[str] = []

    def add(self, where: str, message: str) -> None:
        self.items.append(f"{where}: {message}")

    def raise_if_any(self) -> None:
        if self.items:
            lines = "\n  ".join(self.items)
            raise FMUError(f"{self.path}: invalid FMU description:\n  {lines}")


def _check_keys(errors: _Errors, where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    for key in table:
        if key not in allowed:
            errors.add(where, f"unknown key {key!r} (allowed: {', '.join(sorted(allowed))})")


def _identifier(errors: _Errors, where: str, name: Any) -> bool:
    if not isinstance(name, str) or not re.fullmatch(_IDENT, name):
        errors.add(where, f"{name!r} is not a C identifier")
        return False
    if name in _C_KEYWORDS or name in ("time", "tick"):
        errors.add(where, f"{name!r} is reserved")
        return False
    if name.startswith(("MODEL_", "FMU_", "fmi", "fmu_")):
        errors.add(where, f"{name!r}: prefixes MODEL_, FMU_, fmi and fmu_ are reserved")
        return False
    return True


def _convert_scalar(
    errors: _Errors, where: str, what: str, vtype: str, value: Any
) -> float | int | bool | None:
    if vtype == "Boolean":
        if not isinstance(value, bool):
            errors.add(where, f"{what} {value!r} is not a boolean")
            return None
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        errors.add(where, f"{what} {value!r} is not a number")
        return None
    if vtype == "Int32":
        if not isinstance(value, int) or not _INT32_MIN <= value <= _INT32_MAX:
            errors.add(where, f"{what} {value!r} is not a 32-bit integer")
            return None
        return value
    value = float(value)
    if not math.isfinite(value):
        errors.add(where, f"{what} {value!r} is not finite")
        return None
    return value


def _element_value(value: Any, index: tuple[int, ...]) -> Any:
    """``value`` for element ``index`` (1-based): a scalar applies to all elements."""
    for i in index:
        if not isinstance(value, list):
            return value
        value = value[i - 1]
    return value


def _shape_ok(value: Any, shape: tuple[int, ...]) -> bool:
    """A scalar (applies to every element) or a nested list of exactly ``shape``."""
    if not isinstance(value, list):
        return True
    return _full_shape(value, shape)


def _full_shape(value: Any, shape: tuple[int, ...]) -> bool:
    if not shape:
        return not isinstance(value, list)
    return (
        isinstance(value, list)
        and len(value) == shape[0]
        and all(_full_shape(v, shape[1:]) for v in value)
    )


def _resolve_reference(
    ref: str,
    placeholders: Sequence[str],
    index: tuple[int, ...],
    families: Mapping[str, tuple[str, ...]],
) -> tuple[str, ...] | str:
    """Scalar names a depends_on entry means, or an error message."""
    m = _REF_RE.match(ref.strip()) if isinstance(ref, str) else None
    if not m:
        return f"{ref!r} is not a variable reference"
    base, subscript = m.group(1), m.group(2)
    if base not in families:
        return f"{ref!r}: no variable {base!r}"
    if subscript is None:
        return families[base]
    values = []
    for part in subscript.split(","):
        part = part.strip()
        if part in placeholders:
            values.append(str(index[placeholders.index(part)]))
        elif part.isdigit():
            values.append(str(int(part)))
        else:
            return f"{ref!r}: index {part!r} is neither a number nor a placeholder of this family"
    name = f"{base}[{','.join(values)}]"
    if name not in families[base]:
        return f"{ref!r}: {name} does not exist"
    return (name,)


def load_model(directory: str | Path) -> ModelSpec:
    """Reads and checks ``<directory>/description.toml``.

    Every problem found is reported in one :class:`~flexobs.errors.FMUError`, because fixing a
    description one error per build is slow.
    """
    directory = Path(directory).resolve()
    path = directory / "description.toml"
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise FMUError(f"{path}: no description.toml in {directory}") from None
    except tomllib.TOMLDecodeError as e:
        raise FMUError(f"{path}: not valid TOML: {e}") from None
    errors = _Errors(path)
    _check_keys(errors, "top level", data, {"model", "units", "variable", "internal"})
    model = _parse_model_table(errors, data.get("model", {}))
    units = _parse_units(errors, data.get("units", {}))
    raw_variables = data.get("variable", [])
    if not isinstance(raw_variables, list) or not raw_variables:
        errors.add("[[variable]]", "at least one variable is required")
        raw_variables = []
    raw_internals = data.get("internal", [])
    if not isinstance(raw_internals, list):
        errors.add("[[internal]]", "must be an array of tables")
        raw_internals = []
    variables, fields, used_units, seen = _parse_variables(errors, raw_variables, units)
    fields += _parse_internals(errors, raw_internals, seen)
    errors.raise_if_any()
    return ModelSpec(
        directory=directory,
        variables=tuple(variables),
        fields=tuple(fields),
        units={u: used_units[u] for u in sorted(used_units)},
        **model,
    )


def _positive_number(errors: _Errors, where: str, value: Any, default: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        errors.add(where, f"{value!r} must be a positive number of seconds")
        return default
    return float(value)


def _parse_model_table(errors: _Errors, model: Any) -> dict[str, Any]:
    """The [model] table: the ModelSpec fields other than variables, fields and units."""
    if not isinstance(model, dict):
        errors.add("[model]", "must be a table")
        model = {}
    _check_keys(
        errors,
        "[model]",
        model,
        {
            "name",
            "identifier",
            "description",
            "sample_time",
            "substeps",
            "stop_time",
            "author",
            "version",
        },
    )
    name = model.get("name")
    if not isinstance(name, str) or not re.fullmatch(_IDENT, name):
        errors.add("[model] name", f"{name!r} must be an identifier (it names the .fmu file)")
        name = "invalid"
    identifier = model.get("identifier", name)
    if not _identifier(errors, "[model] identifier", identifier):
        identifier = "invalid"
    description = model.get("description", "")
    if not isinstance(description, str):
        errors.add("[model] description", "must be a string")
        description = ""
    substeps = model.get("substeps", 1)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 10**6:
        errors.add("[model] substeps", f"{substeps!r} must be an integer >= 1")
        substeps = 1
    strings = {}
    for key in ("author", "version"):
        value = model.get(key)
        if value is not None and not isinstance(value, str):
            errors.add(f"[model] {key}", "must be a string")
            value = None
        strings[key] = value
    return {
        "name": name,
        "identifier": identifier,
        "description": description,
        "sample_time": _positive_number(
            errors, "[model] sample_time", model.get("sample_time"), 1.0
        ),
        "substeps": substeps,
        "stop_time": _positive_number(
            errors, "[model] stop_time", model.get("stop_time", 1.0), 1.0
        ),
        **strings,
    }


def _parse_units(errors: _Errors, custom: Any) -> dict[str, dict[str, int]]:
    """The built-in units plus the [units] table."""
    units = dict(BUILTIN_UNITS)
    if not isinstance(custom, dict):
        errors.add("[units]", "must be a table")
        custom = {}
    for unit, exponents in custom.items():
        if not isinstance(exponents, dict) or not all(
            k in _BASE_UNITS and isinstance(e, int) and not isinstance(e, bool)
            for k, e in exponents.items()
        ):
            errors.add(f"[units] {unit}", f"must map base units {_BASE_UNITS} to integers")
            continue
        units[unit] = dict(exponents)
    return units


def _parse_variables(
    errors: _Errors, raw_variables: list[Any], units: Mapping[str, dict[str, int]]
) -> tuple[list[Variable], list[Field], dict[str, dict[str, int]], set[str]]:
    """The [[variable]] tables: scalars (families expanded), struct fields, units used, names."""
    # first pass: names and shapes, so that depends_on may refer forwards
    seen: set[str] = set()
    families: dict[str, tuple[str, ...]] = {}
    parsed: list[tuple[dict[str, Any], str, tuple[str, ...], tuple[int, ...]]] = []
    for n, raw in enumerate(raw_variables, 1):
        where = f"variable #{n}"
        if not isinstance(raw, dict):
            errors.add(where, "must be a table")
            continue
        vname = raw.get("name")
        m = _NAME_RE.match(vname) if isinstance(vname, str) else None
        if not m:
            errors.add(where, f"name {vname!r} must be `x` or `x[i]`, `x[i,j]`, ...")
            continue
        where = f"variable {vname!r}"
        base = m.group(1)
        placeholders = tuple(p.strip() for p in m.group(2).split(",")) if m.group(2) else ()
        if len(set(placeholders)) != len(placeholders):
            errors.add(where, "index placeholders must differ")
        shape_raw = raw.get("shape")
        if placeholders:
            if not (
                isinstance(shape_raw, list)
                and len(shape_raw) == len(placeholders)
                and all(
                    isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in shape_raw
                )
            ):
                errors.add(where, f"needs shape = [n1, ...] with {len(placeholders)} sizes >= 1")
                continue
            shape = tuple(shape_raw)
        else:
            if shape_raw is not None:
                errors.add(where, "shape given for a scalar; write the name as x[i]")
            shape = ()
        if not _identifier(errors, where, base):
            continue
        if base in seen:
            errors.add(where, f"{base!r} is declared twice")
            continue
        seen.add(base)
        elements = (
            tuple(
                f"{base}[{','.join(map(str, idx))}]"
                for idx in itertools.product(*(range(1, s + 1) for s in shape))
            )
            if shape
            else (base,)
        )
        families[base] = elements
        parsed.append((raw, base, placeholders, shape))

    causality_of: dict[str, str] = {}
    for raw, base, _, _ in parsed:
        causality_of[base] = raw.get("causality", "")

    variables: list[Variable] = []
    fields: list[Field] = []
    used_units: dict[str, dict[str, int]] = {}
    vr = VR_FIRST
    allowed_keys = {
        "name",
        "type",
        "causality",
        "variability",
        "clocked",
        "start",
        "unit",
        "description",
        "min",
        "max",
        "shape",
        "depends_on",
        "initial_depends_on",
    }
    parameter_names = [
        e
        for raw, base, _, _ in parsed
        if raw.get("causality") == "parameter"
        for e in families[base]
    ]
    for raw, base, placeholders, shape in parsed:
        where = f"variable {raw['name']!r}"
        _check_keys(errors, where, raw, allowed_keys)
        vtype = raw.get("type", "Float64")
        if vtype not in _C_TYPES:
            errors.add(where, f"type {vtype!r} must be one of {', '.join(_C_TYPES)}")
            continue
        causality = raw.get("causality")
        if causality not in _CAUSALITIES:
            errors.add(where, f"causality {causality!r} must be one of {', '.join(_CAUSALITIES)}")
            continue
        clocked = raw.get("clocked", False)
        if not isinstance(clocked, bool):
            errors.add(where, "clocked must be true or false")
            clocked = False
        if causality == "parameter":
            default_variability = "fixed"
        elif clocked or vtype != "Float64":
            default_variability = "discrete"
        else:
            default_variability = "continuous"
        variability = raw.get("variability", default_variability)
        if variability not in _VARIABILITIES:
            errors.add(where, f"variability {variability!r} must be one of {_VARIABILITIES}")
            continue
        if causality == "parameter":
            if variability not in ("fixed", "tunable"):
                errors.add(where, "a parameter is fixed or tunable")
            if clocked:
                errors.add(where, "a parameter cannot be clocked")
        elif variability not in ("discrete", "continuous"):
            errors.add(where, f"an {causality} is discrete or continuous, not {variability}")
        if clocked and variability != "discrete":
            errors.add(where, "a clocked variable is discrete")
        if vtype != "Float64" and variability == "continuous":
            errors.add(where, f"a {vtype} variable cannot be continuous")

        start = raw.get("start")
        if causality in ("parameter", "input"):
            if start is None:
                errors.add(where, f"an {causality} needs a start value")
        elif start is not None:
            errors.add(where, f"an {causality} is calculated; it cannot have a start value")
            start = None
        if start is not None and not _shape_ok(start, shape):
            errors.add(where, f"start must be a scalar or a nested list of shape {list(shape)}")
            start = None

        unit = raw.get("unit")
        if unit == "":
            unit = None
        if unit is not None:
            if vtype != "Float64":
                errors.add(where, "only Float64 variables have units")
                unit = None
            elif unit not in units:
                errors.add(where, f"unit {unit!r} is not defined (add it under [units])")
                unit = None
            else:
                used_units[unit] = units[unit]

        bounds: dict[str, float | int | None] = {}
        for key in ("min", "max"):
            value = raw.get(key)
            if value is not None and vtype == "Boolean":
                errors.add(where, f"a Boolean has no {key}")
                value = None
            if value is not None:
                value = _convert_scalar(errors, where, key, vtype, value)
            bounds[key] = value
        vmin, vmax = bounds["min"], bounds["max"]
        if vmin is not None and vmax is not None and vmin > vmax:
            errors.add(where, f"min {vmin} > max {vmax}")

        description_raw = raw.get("description", "")
        if not isinstance(description_raw, str):
            errors.add(where, "description must be a string")
            description_raw = ""

        deps_raw = raw.get("depends_on")
        init_raw = raw.get("initial_depends_on")
        if causality == "output":
            if deps_raw is None:
                errors.add(
                    where,
                    "an output must declare depends_on (a list of inputs; [] = "
                    "depends on no input at the same tick)",
                )
                deps_raw = []
            if not isinstance(deps_raw, list):
                errors.add(where, "depends_on must be a list")
                deps_raw = []
            if init_raw is not None and not isinstance(init_raw, list):
                errors.add(where, "initial_depends_on must be a list")
                init_raw = None
        else:
            for key, value in (("depends_on", deps_raw), ("initial_depends_on", init_raw)):
                if value is not None:
                    errors.add(where, f"only outputs have {key}")
            deps_raw = init_raw = None

        fields.append(
            Field(
                name=base,
                c_type=_C_TYPES[vtype],
                shape=shape,
                section=causality,
                comment=_field_comment(description_raw, unit, placeholders),
            )
        )
        indices = list(itertools.product(*(range(1, s + 1) for s in shape))) if shape else [()]
        for idx in indices:
            ename = f"{base}[{','.join(map(str, idx))}]" if idx else base
            ewhere = f"variable {ename!r}"
            start_value = None
            if start is not None:
                start_value = _convert_scalar(
                    errors, ewhere, "start", vtype, _element_value(start, idx)
                )
                if start_value is not None and not isinstance(start_value, bool):
                    if vmin is not None and start_value < vmin:
                        errors.add(ewhere, f"start {start_value} < min {vmin}")
                    if vmax is not None and start_value > vmax:
                        errors.add(ewhere, f"start {start_value} > max {vmax}")
            if placeholders:
                try:
                    edesc = description_raw.format(**dict(zip(placeholders, idx, strict=True)))
                except (KeyError, IndexError, ValueError) as e:
                    errors.add(where, f"description placeholders: {e}")
                    edesc = description_raw
            else:
                edesc = description_raw
            depends = initial = None
            if deps_raw is not None:
                depends = _resolve_list(
                    errors,
                    ewhere,
                    "depends_on",
                    deps_raw,
                    placeholders,
                    idx,
                    families,
                    causality_of,
                    ("input",),
                )
                if init_raw is None:
                    initial = tuple(dict.fromkeys((*depends, *parameter_names)))
                else:
                    initial = _resolve_list(
                        errors,
                        ewhere,
                        "initial_depends_on",
                        init_raw,
                        placeholders,
                        idx,
                        families,
                        causality_of,
                        ("input", "parameter"),
                    )
            variables.append(
                Variable(
                    name=ename,
                    base=base,
                    index=idx,
                    vr=vr,
                    type=vtype,
                    causality=causality,
                    variability=variability,
                    clocked=clocked,
                    start=start_value,
                    unit=unit,
                    description=edesc,
                    min=vmin,
                    max=vmax,
                    depends_on=depends,
                    initial_depends_on=initial,
                )
            )
            vr += 1
    return variables, fields, used_units, seen


def _parse_internals(errors: _Errors, raw_internals: list[Any], seen: set[str]) -> list[Field]:
    """The [[internal]] tables: model state that is not an FMI variable."""
    fields: list[Field] = []
    for n, raw in enumerate(raw_internals, 1):
        where = f"internal #{n}"
        if not isinstance(raw, dict):
            errors.add(where, "must be a table")
            continue
        _check_keys(errors, where, raw, {"name", "type", "shape", "description"})
        iname = raw.get("name")
        where = f"internal {iname!r}"
        if not isinstance(iname, str) or not _identifier(errors, where, iname):
            continue
        if iname in seen:
            errors.add(where, f"{iname!r} is declared twice")
            continue
        seen.add(iname)
        itype = raw.get("type", "double")
        if itype not in _INTERNAL_TYPES:
            errors.add(where, f"type {itype!r} must be one of {', '.join(_INTERNAL_TYPES)}")
            continue
        ishape = raw.get("shape", [])
        if not isinstance(ishape, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in ishape
        ):
            errors.add(where, "shape must be a list of sizes >= 1")
            continue
        idesc = raw.get("description", "")
        fields.append(
            Field(
                name=iname,
                c_type=_INTERNAL_TYPES[itype],
                shape=tuple(ishape),
                section="internal",
                comment=idesc if isinstance(idesc, str) else "",
            )
        )
    return fields


def _field_comment(description: str, unit: str | None, placeholders: Sequence[str]) -> str:
    text = description
    if placeholders:
        text = re.sub(r"\{(\w)\}", lambda m: m.group(1), text)
    if unit:
        text = f"[{unit}] {text}"
    return text


def _resolve_list(
    errors: _Errors,
    where: str,
    key: str,
    entries: list[Any],
    placeholders: Sequence[str],
    index: tuple[int, ...],
    families: Mapping[str, tuple[str, ...]],
    causality_of: Mapping[str, str],
    allowed: tuple[str, ...],
) -> tuple[str, ...]:
    names: list[str] = []
    for entry in entries:
        if not isinstance(entry, str):
            errors.add(where, f"{key} entry {entry!r} is not a string")
            continue
        resolved = _resolve_reference(entry, placeholders, index, families)
        if isinstance(resolved, str):
            errors.add(where, f"{key}: {resolved}")
            continue
        base = _REF_RE.match(entry.strip()).group(1)  # type: ignore[union-attr]
        if causality_of.get(base) not in allowed:
            errors.add(
                where,
                f"{key} entry {entry!r} is a {causality_of.get(base)}, not {' or '.join(allowed)}",
            )
            continue
        names.extend(resolved)
    return tuple(dict.fromkeys(names))


# ------------------------------------------------------------------------------------------------
# instantiation token
# ------------------------------------------------------------------------------------------------


def make_token(parts: Iterable[bytes]) -> str:
    """A GUID-shaped instantiation token from the bytes that define the FMU's behaviour.

    Derived from a hash (not random) so that identical inputs give identical FMUs, and any
    change of description or source gives a token that old binaries refuse.
    """
    h = hashlib.sha256()
    h.update(GENERATOR_FORMAT.encode())
    for part in parts:
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=5)) + "}"


# ------------------------------------------------------------------------------------------------
# C code
# ------------------------------------------------------------------------------------------------


def _c_double(x: float) -> str:
    text = repr(float(x))
    return text if any(c in text for c in ".en") else text + ".0"


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_comment(text: str) -> str:
    return text.replace("*/", "* /").replace("\n", " ")


def _c_value(v: Variable, value: float | int | bool) -> str:
    if v.type == "Boolean":
        return "true" if value else "false"
    if v.type == "Int32":
        return f"INT32_C({int(value)})"
    return _c_double(float(value))


def c_header(spec: ModelSpec, token: str) -> str:
    """``model_vars.h``: ModelData and the MODEL_* constants the framework and model use."""
    ts_fraction = Fraction(repr(spec.sample_time))
    lines = [
        f"/* Generated by {GENERATION_TOOL} from {spec.directory.name}/description.toml:",
        " * do not edit. */",
        "#ifndef MODEL_VARS_H",
        "#define MODEL_VARS_H",
        "",
        "#include <stdbool.h>",
        "#include <stdint.h>",
        "",
        f"#define MODEL_NAME {_c_string(spec.name)}",
        f"#define MODEL_IDENTIFIER {_c_string(spec.identifier)}",
        f"#define MODEL_TOKEN {_c_string(token)}",
        f"#define MODEL_TS {_c_double(spec.sample_time)} /* [s] interval of the clock tick */",
        f"#define MODEL_TS_COUNTER UINT64_C({ts_fraction.numerator})",
        f"#define MODEL_TS_RESOLUTION UINT64_C({ts_fraction.denominator})",
        f"#define MODEL_SUBSTEPS {spec.substeps} /* continuous sub-steps per tick */",
        f"#define MODEL_NUM_VARIABLES {len(spec.variables)}u",
        f"#define MODEL_NUM_CALCULATED_F64 {len(_calculated_f64(spec))}u",
        f"#define MODEL_VR_TIME {VR_TIME}u",
        f"#define MODEL_VR_TICK {VR_TICK}u",
        f"#define MODEL_VR_FIRST {VR_FIRST}u",
        "",
        "typedef struct ModelData {",
    ]
    first_vr: dict[str, int] = {}
    last_vr: dict[str, int] = {}
    for v in spec.variables:
        first_vr.setdefault(v.base, v.vr)
        last_vr[v.base] = v.vr
    for section in ("parameter", "input", "output", "local", "internal"):
        members = [f for f in spec.fields if f.section == section]
        if not members:
            continue
        lines.append(f"    /* {_SECTION_TITLES[section]} */")
        for f in members:
            dims = "".join(f"[{s}]" for s in f.shape)
            refs = ""
            if f.name in first_vr:
                a, b = first_vr[f.name], last_vr[f.name]
                refs = f"vr {a}" if a == b else f"vr {a}..{b}"
            comment = "; ".join(x for x in (refs, _c_comment(f.comment)) if x)
            lines.append(
                f"    {f.c_type} {f.name}{dims};" + (f" /* {comment} */" if comment else "")
            )
    lines += ["} ModelData;", "", "#endif /* MODEL_VARS_H */", ""]
    return "\n".join(lines)


def _calculated_f64(spec: ModelSpec) -> list[int]:
    """Indices into the variable table of the Float64 outputs and locals."""
    return [
        i
        for i, v in enumerate(spec.variables)
        if v.type == "Float64" and v.causality in ("output", "local")
    ]


def c_table(spec: ModelSpec) -> str:
    """``model_vars.c``: the variable table and the start values, read by fmu_core.c."""
    lines = [
        f"/* Generated by {GENERATION_TOOL} from {spec.directory.name}/description.toml:",
        " * do not edit. */",
        '#include "fmu_core.h"',
        "",
        "#include <string.h>",
        "",
        "const FmuVariable fmu_variables[MODEL_NUM_VARIABLES] = {",
    ]
    for v in spec.variables:
        bounds = []
        for bound in (v.min, v.max):
            bounds += ["false", "0.0"] if bound is None else ["true", _c_double(float(bound))]
        lines.append(
            f"    {{{v.vr}u, {_c_string(v.name)}, {_C_ENUM_TYPES[v.type]}, "
            f"FMU_{v.causality.upper()}, FMU_{v.variability.upper()}, "
            f"{'true' if v.clocked else 'false'}, offsetof(ModelData, {v.c_field}), "
            f"{', '.join(bounds)}}},"
        )
    calculated = _calculated_f64(spec)
    lines += [
        "};",
        "",
        "/* the Float64 outputs and locals, whose finiteness fmu_core.c checks after every",
        " * model_outputs() -- listed so that the check need not walk the whole table */",
        "const uint32_t fmu_calculated_f64[MODEL_NUM_CALCULATED_F64 + 1] = {"
        + "".join(f"{i}u, " for i in calculated)
        + "0u};",
        "",
        "void fmu_set_start_values(ModelData *m) {",
        "    memset(m, 0, sizeof *m);",
    ]
    for v in spec.variables:
        if v.start is not None:
            lines.append(f"    m->{v.c_field} = {_c_value(v, v.start)};")
    lines += ["}", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# XML
# ------------------------------------------------------------------------------------------------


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


def _default_experiment(parent: ET.Element, spec: ModelSpec) -> None:
    ET.SubElement(
        parent,
        "DefaultExperiment",
        startTime="0.0",
        stopTime=repr(spec.stop_time),
        stepSize=repr(spec.sample_time),
    )


def _root_attributes(spec: ModelSpec) -> dict[str, str]:
    attrs = {"modelName": spec.name}
    if spec.description:
        attrs["description"] = spec.description
    if spec.author:
        attrs["author"] = spec.author
    if spec.version:
        attrs["version"] = spec.version
    return attrs


def _type_attributes(v: Variable, start: bool = True) -> dict[str, str]:
    attrs: dict[str, str] = {}
    if v.unit:
        attrs["unit"] = v.unit
    if v.min is not None:
        attrs["min"] = _xml_number(v.min)
    if v.max is not None:
        attrs["max"] = _xml_number(v.max)
    if start and v.start is not None:
        attrs["start"] = _xml_number(v.start)
    return attrs


def _fmi3(spec: ModelSpec, token: str) -> bytes:
    by_name = {v.name: v for v in spec.variables}
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "3.0",
            **_root_attributes(spec),
            "instantiationToken": token,
            "generationTool": GENERATION_TOOL,
            "variableNamingConvention": "structured",
        },
    )
    ET.SubElement(
        root,
        "CoSimulation",
        modelIdentifier=spec.identifier,
        canBeInstantiatedOnlyOncePerProcess="false",
        canGetAndSetFMUState="true",
        canSerializeFMUState="true",
        canHandleVariableCommunicationStepSize="false",
        fixedInternalStepSize=repr(spec.substep),
        hasEventMode="true",
    )
    _units(root, spec)
    _log_categories(root)
    _default_experiment(root, spec)
    variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(
        variables,
        "Float64",
        name="time",
        valueReference=str(VR_TIME),
        causality="independent",
        variability="continuous",
        description="Simulation time [s]",
    )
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
    for v in spec.variables:
        attrs = {
            "name": v.name,
            "valueReference": str(v.vr),
            "causality": v.causality,
            "variability": v.variability,
        }
        if v.clocked:
            attrs["clocks"] = str(VR_TICK)
        if v.description:
            attrs["description"] = v.description
        attrs.update(_type_attributes(v))
        ET.SubElement(variables, v.type, attrs)
    structure = ET.SubElement(root, "ModelStructure")
    for v in spec.outputs:
        deps = [by_name[d].vr for d in v.depends_on or ()]
        ET.SubElement(
            structure,
            "Output",
            valueReference=str(v.vr),
            dependencies=" ".join(map(str, sorted(deps))),
            dependenciesKind=" ".join("dependent" for _ in deps),
        )
    for v in spec.outputs:
        if v.clocked:
            continue  # clocked outputs have no value before the first tick
        deps = sorted(by_name[d].vr for d in v.initial_depends_on or ())
        ET.SubElement(
            structure,
            "InitialUnknown",
            valueReference=str(v.vr),
            dependencies=" ".join(map(str, deps)),
            dependenciesKind=" ".join("dependent" for _ in deps),
        )
    return _to_bytes(root)


def _fmi2(spec: ModelSpec, token: str, source_files: Sequence[str]) -> bytes:
    index = {v.name: i for i, v in enumerate(spec.variables, 1)}
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            **_root_attributes(spec),
            "guid": token,
            "generationTool": GENERATION_TOOL,
            "variableNamingConvention": "structured",
            "numberOfEventIndicators": "0",
        },
    )
    cs = ET.SubElement(
        root,
        "CoSimulation",
        modelIdentifier=spec.identifier,
        canHandleVariableCommunicationStepSize="false",
        canInterpolateInputs="false",
        canBeInstantiatedOnlyOncePerProcess="false",
        canNotUseMemoryManagementFunctions="false",
        canGetAndSetFMUstate="true",
        canSerializeFMUstate="true",
    )
    if source_files:
        files = ET.SubElement(cs, "SourceFiles")
        for name in source_files:
            ET.SubElement(files, "File", name=name)
    _units(root, spec)
    _log_categories(root)
    _default_experiment(root, spec)
    variables = ET.SubElement(root, "ModelVariables")
    type_elements = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
    for v in spec.variables:
        attrs = {
            "name": v.name,
            "valueReference": str(v.vr),
            "causality": v.causality,
            "variability": v.variability,
        }
        if v.description:
            attrs["description"] = v.description
        sv = ET.SubElement(variables, "ScalarVariable", attrs)
        ET.SubElement(sv, type_elements[v.type], _type_attributes(v))
    structure = ET.SubElement(root, "ModelStructure")
    outputs = spec.outputs
    if outputs:
        el = ET.SubElement(structure, "Outputs")
        for v in outputs:
            deps = sorted(index[d] for d in v.depends_on or ())
            ET.SubElement(
                el,
                "Unknown",
                index=str(index[v.name]),
                dependencies=" ".join(map(str, deps)),
                dependenciesKind=" ".join("dependent" for _ in deps),
            )
        el = ET.SubElement(structure, "InitialUnknowns")
        for v in outputs:
            deps = sorted(index[d] for d in v.initial_depends_on or ())
            ET.SubElement(
                el,
                "Unknown",
                index=str(index[v.name]),
                dependencies=" ".join(map(str, deps)),
                dependenciesKind=" ".join("dependent" for _ in deps),
            )
    return _to_bytes(root)


def model_description_xml(
    spec: ModelSpec, fmi_version: int, token: str, source_files: Sequence[str] = ()
) -> bytes:
    """``modelDescription.xml`` for FMI 3.0 or 2.0.

    ``source_files`` (FMI 2 only) lists the C files of ``sources/`` in ``<SourceFiles>``, which is
    where FMI 2 importers (and ``fmpy compile``) look for them.
    """
    if fmi_version == 3:
        return _fmi3(spec, token)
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
