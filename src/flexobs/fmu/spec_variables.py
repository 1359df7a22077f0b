"""The ``[[variable]]`` tables of a description.toml -> :class:`Variable` and :class:`Field`.

A family such as ``Phi[i,j]`` with ``shape = [7, 7]`` expands into one scalar FMI variable per
element (value references in declaration order, row-major) and one C array member of the model
struct. ``depends_on`` entries may name whole families, elements or placeholder elements
(``x[i]``), and may refer forwards, so names and shapes are collected before anything else.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from flexobs.fmu.spec_checks import IDENT, Errors, check_identifier, check_keys, each_table

__all__ = ["VR_FIRST", "VR_TICK", "VR_TIME", "Field", "Variable", "parse_variables"]

#: Value references: FMI 3 reserves 0 for ``time`` and 1 for the input clock ``tick``; the model
#: variables start at 2 in both FMI versions, so that a name has the same reference in both.
VR_TIME = 0
VR_TICK = 1
VR_FIRST = 2

_C_TYPES = {"Float64": "double", "Int32": "int32_t", "Boolean": "bool"}
#: a String parameter has no C field: it packs [[internal]] double arrays (flexobs.packed)
_TYPES = (*_C_TYPES, "String")
_CAUSALITIES = ("parameter", "input", "output", "local")
_VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
_NAME_RE = re.compile(rf"^({IDENT})(?:\[\s*([a-z](?:\s*,\s*[a-z])*)\s*\])?$")
_REF_RE = re.compile(rf"^({IDENT})(?:\[\s*([^\]]*)\])?$")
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
    start: float | int | bool | str | None
    unit: str | None
    description: str
    min: float | int | None
    max: float | int | None
    #: inputs an output depends on at the same tick (names; empty = none); outputs only
    depends_on: tuple[str, ...] | None
    #: knowns an output depends on during initialization (inputs and parameters)
    initial_depends_on: tuple[str, ...] | None
    #: a String: the [[internal]] double arrays it carries, in order (flexobs.packed)
    packs: tuple[str, ...] = ()
    #: a String: FMI 3 also declares each packed array as a Float64 array variable
    fmi3_arrays: bool = False
    #: an FMI 3 array variable: its dimensions (``()``: a scalar)
    shape: tuple[int, ...] = ()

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


def _convert_scalar(
    errors: Errors, where: str, what: str, vtype: str, value: Any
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


def parse_variables(
    errors: Errors, raw_variables: list[Any], units: Mapping[str, dict[str, int]]
) -> tuple[list[Variable], list[Field], dict[str, dict[str, int]], set[str]]:
    """The [[variable]] tables: scalars (families expanded), struct fields, units used, names."""
    # first pass: names and shapes, so that depends_on may refer forwards
    seen: set[str] = set()
    families: dict[str, tuple[str, ...]] = {}
    parsed: list[tuple[dict[str, Any], str, tuple[str, ...], tuple[int, ...]]] = []
    for where, raw in each_table(errors, raw_variables, "variable"):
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
        if not check_identifier(errors, where, base):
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
        "packs",
        "fmi3_arrays",
    }
    parameter_names = [
        e
        for raw, base, _, _ in parsed
        if raw.get("causality") == "parameter"
        for e in families[base]
    ]
    for raw, base, placeholders, shape in parsed:
        where = f"variable {raw['name']!r}"
        check_keys(errors, where, raw, allowed_keys)
        vtype = raw.get("type", "Float64")
        if vtype not in _TYPES:
            errors.add(where, f"type {vtype!r} must be one of {', '.join(_TYPES)}")
            continue
        if vtype == "String" or "packs" in raw:
            packed = _packed_string(errors, where, raw, shape)
            if packed is not None:
                variables.append(replace(packed, vr=vr))
                vr += 1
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


def _packed_string(
    errors: Errors, where: str, raw: Mapping[str, Any], shape: tuple[int, ...]
) -> Variable | None:
    """A String parameter that packs [[internal]] arrays (checked against them in spec.py)."""
    ok = True
    if raw.get("type") != "String":
        errors.add(where, "packs is for a String parameter")
        ok = False
    if shape:
        errors.add(where, "a String is a scalar")
        ok = False
    if raw.get("causality") != "parameter":
        errors.add(where, "a String is a parameter")
        ok = False
    variability = raw.get("variability", "fixed")
    if variability not in ("fixed", "tunable"):
        errors.add(where, "a parameter is fixed or tunable")
        ok = False
    if raw.get("start") != "":
        errors.add(where, 'a String packs its arrays all zero at start: start = ""')
        ok = False
    for key in ("unit", "min", "max", "clocked", "depends_on", "initial_depends_on"):
        if key in raw:
            errors.add(where, f"a String has no {key}")
            ok = False
    packs = raw.get("packs")
    if not (isinstance(packs, list) and packs and all(isinstance(p, str) for p in packs)):
        errors.add(where, "a String needs packs = [names of [[internal]] double arrays]")
        ok = False
    fmi3_arrays = raw.get("fmi3_arrays", False)
    if not isinstance(fmi3_arrays, bool):
        errors.add(where, "fmi3_arrays must be true or false")
        ok = False
    description = raw.get("description", "")
    if not ok:
        return None
    return Variable(
        name=raw["name"],
        base=raw["name"],
        index=(),
        vr=0,
        type="String",
        causality="parameter",
        variability=variability,
        clocked=False,
        start="",
        unit=None,
        description=description if isinstance(description, str) else "",
        min=None,
        max=None,
        depends_on=None,
        initial_depends_on=None,
        packs=tuple(packs),
        fmi3_arrays=fmi3_arrays,
    )


def _field_comment(description: str, unit: str | None, placeholders: Sequence[str]) -> str:
    text = description
    if placeholders:
        text = re.sub(r"\{(\w)\}", lambda m: m.group(1), text)
    if unit:
        text = f"[{unit}] {text}"
    return text


def _resolve_list(
    errors: Errors,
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
