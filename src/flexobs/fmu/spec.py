"""One description per FMU: ``fmus/<name>/description.toml`` -> a checked :class:`ModelSpec`.

The C struct a model file works on, the variable table the C framework reads and writes through,
the FMI 3.0 and the FMI 2.0 ``modelDescription.xml`` and the source FMU's
``buildDescription.xml`` must agree on every name, value reference, type, causality, clock and
output dependency.  Writing them by hand invites silent disagreement (a wrong value reference
reads another variable; a missing dependency list makes an importer assume "depends on
everything" and see false algebraic loops), so they are all generated from this one file:
:mod:`flexobs.fmu.codegen_c` writes the C, :mod:`flexobs.fmu.model_xml` the XML.

The format is documented in ``fmus/README.md``.  This module reads and checks the description
(the ``[[variable]]`` tables in :mod:`flexobs.fmu.spec_variables`); it never writes a file.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexobs.errors import FMUError
from flexobs.fmu.spec_checks import IDENT, Errors, check_identifier, check_keys, each_table
from flexobs.fmu.spec_variables import VR_FIRST, VR_TICK, VR_TIME, Field, Variable, parse_variables

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "BUILTIN_UNITS",
    "VR_FIRST",
    "VR_TICK",
    "VR_TIME",
    "Field",
    "ModelSpec",
    "Variable",
    "load_model",
]

_INTERNAL_TYPES = {
    "double": "double",
    "int32": "int32_t",
    "int64": "int64_t",
    "uint32": "uint32_t",
    "uint64": "uint64_t",
    "bool": "bool",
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


@dataclass(frozen=True)
class ModelSpec:
    """A parsed and checked description.toml."""

    directory: Path
    name: str  #: modelName, also the FMU's file name
    identifier: str  #: modelIdentifier: shared-library name
    description: str
    sample_time: float  #: Ts [s], the interval of the input clock ``tick``
    substeps: int  #: continuous sub-steps per tick
    #: ticks per period of the second input clock ``schedule`` (0: none); FMI 3 activates it
    #: every ``schedule_ticks`` Ts and handles it before ``tick`` at the same instant, the
    #: clockless flavours run it inside every schedule_ticks-th tick, before its update
    schedule_ticks: int
    schedule_description: str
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
    def schedule_vr(self) -> int | None:
        """Value reference of the clock ``schedule``: the one after the last variable."""
        return self.variables[-1].vr + 1 if self.schedule_ticks else None

    def packed_shapes(self, v: Variable) -> tuple[tuple[int, ...], ...]:
        """The shapes of the arrays the String ``v`` packs, in order (flexobs.packed)."""
        fields = {f.name: f for f in self.fields}
        return tuple(fields[name].shape for name in v.packs)

    @property
    def fmi3_arrays(self) -> tuple[Variable, ...]:
        """The Float64 array variables of the FMI 3 flavours: each array a String with
        ``fmi3_arrays = true`` packs, with the String's variability, value references after
        every other (after ``schedule``'s, if any), so that all other references stay those of
        FMI 2. An FMI 3 importer sets a table with one fmi3SetFloat64 of its elements."""
        fields = {f.name: f for f in self.fields}
        vr = (self.schedule_vr or self.variables[-1].vr) + 1
        out = []
        for v in self.variables:
            if not v.fmi3_arrays:
                continue
            for name in v.packs:
                out.append(
                    dataclasses.replace(
                        v,
                        name=name,
                        base=name,
                        vr=vr,
                        type="Float64",
                        start=0.0,
                        description=fields[name].comment,
                        packs=(name,),
                        fmi3_arrays=False,
                        shape=fields[name].shape,
                    )
                )
                vr += 1
        return tuple(out)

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
    errors = Errors(path)
    check_keys(errors, "top level", data, {"model", "units", "variable", "internal"})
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
    variables, fields, used_units, seen = parse_variables(errors, raw_variables, units)
    fields += _parse_internals(errors, raw_internals, seen)
    _check_packs(errors, variables, fields)
    errors.raise_if_any()
    return ModelSpec(
        directory=directory,
        variables=tuple(variables),
        fields=tuple(fields),
        units={u: used_units[u] for u in sorted(used_units)},
        **model,
    )


def _positive_number(errors: Errors, where: str, value: Any, default: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        errors.add(where, f"{value!r} must be a positive number of seconds")
        return default
    return float(value)


def _parse_model_table(errors: Errors, model: Any) -> dict[str, Any]:
    """The [model] table: the ModelSpec fields other than variables, fields and units."""
    if not isinstance(model, dict):
        errors.add("[model]", "must be a table")
        model = {}
    check_keys(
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
            "schedule_ticks",
            "schedule_description",
        },
    )
    name = model.get("name")
    if not isinstance(name, str) or not re.fullmatch(IDENT, name):
        errors.add("[model] name", f"{name!r} must be an identifier (it names the .fmu file)")
        name = "invalid"
    identifier = model.get("identifier", name)
    if not check_identifier(errors, "[model] identifier", identifier):
        identifier = "invalid"
    description = model.get("description", "")
    if not isinstance(description, str):
        errors.add("[model] description", "must be a string")
        description = ""
    substeps = model.get("substeps", 1)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 10**6:
        errors.add("[model] substeps", f"{substeps!r} must be an integer >= 1")
        substeps = 1
    schedule = model.get("schedule_ticks", 0)
    if isinstance(schedule, bool) or not isinstance(schedule, int) or not 0 <= schedule <= 10**6:
        errors.add("[model] schedule_ticks", f"{schedule!r} must be an integer >= 0")
        schedule = 0
    schedule_description = model.get("schedule_description", "")
    if not isinstance(schedule_description, str):
        errors.add("[model] schedule_description", "must be a string")
        schedule_description = ""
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
        "schedule_ticks": schedule,
        "schedule_description": schedule_description,
        "stop_time": _positive_number(
            errors, "[model] stop_time", model.get("stop_time", 1.0), 1.0
        ),
        **strings,
    }


def _parse_units(errors: Errors, custom: Any) -> dict[str, dict[str, int]]:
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


def _check_packs(errors: Errors, variables: list[Variable], fields: list[Field]) -> None:
    """A String's packs name [[internal]] double arrays, each in one String at most."""
    internal = {f.name: f for f in fields if f.section == "internal"}
    owner: dict[str, str] = {}
    for v in variables:
        for name in v.packs:
            f = internal.get(name)
            if f is None or f.c_type != "double":
                errors.add(f"variable {v.name!r}", f"packs {name!r}: no [[internal]] double")
            elif name in owner:
                errors.add(f"variable {v.name!r}", f"packs {name!r}, packed by {owner[name]!r}")
            owner[name] = v.name


def _parse_internals(errors: Errors, raw_internals: list[Any], seen: set[str]) -> list[Field]:
    """The [[internal]] tables: model state that is not an FMI variable."""
    fields: list[Field] = []
    keys = {"name", "type", "shape", "description"}
    for where, raw in each_table(errors, raw_internals, "internal", keys):
        iname = raw.get("name")
        where = f"internal {iname!r}"
        if not isinstance(iname, str) or not check_identifier(errors, where, iname):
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
