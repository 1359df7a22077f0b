"""The Model Exchange flavour: a model with continuous states as FMI 2.0 / 3.0 ME FMU.

A model directory with a ``model_exchange.toml`` beside its ``description.toml`` (today the
Plant, issue 15 item 3) is also built as ``<out>/fmi2-me/<Name>.fmu`` and
``<out>/fmi3-me/<Name>.fmu``: the importer integrates the continuous states with its own solver
(FMI 2.0 Sec. 3, FMI 3.0 Sec. 3); the 400 us sampling and the delayed switch of the applied
input are time events on the sub-step grid (``fmus/common/fmu_core.h``, "Model Exchange").
Same ``model.c``, same framework and front ends, compiled with a ``model_vars.h`` that defines
``MODEL_NX``; the right-hand side is the one the CS flavour's RK4 uses.

The ME description is derived from the CS one: the same variables and value references, no
clock (a sampled input or output is ``discrete``), plus the states that are not CS outputs and
the derivative variables ``der(<state>)`` with new value references after the last CS one.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from flexobs.errors import FMUError
from flexobs.fmu import build as _build
from flexobs.fmu import model_xml as _xml
from flexobs.fmu.codegen_c import c_header, c_table, make_token
from flexobs.fmu.spec import BUILTIN_UNITS, Field, ModelSpec, Variable, load_model
from flexobs.fmu.spec_checks import Errors, check_keys, each_table

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["ME_FILE", "ME_FOLDERS", "MESpec", "build_me_fmus", "load_me", "me_models", "me_plans"]

#: the file beside description.toml that makes a model a Model Exchange FMU too
ME_FILE = "model_exchange.toml"
#: FMI version -> the folder of ``<out>`` the ME FMUs go to
ME_FOLDERS = {2: "fmi2-me", 3: "fmi3-me"}
#: unit of a state -> unit of its derivative
_DERIVATIVE_UNITS = {"rad": "rad/s", "rad/s": "rad/s2", "m": "m/s"}


@dataclass(frozen=True)
class MESpec:
    """A model's ME description: the derived :class:`ModelSpec` and its continuous states."""

    spec: ModelSpec  #: the CS variables (unclocked) + state locals + derivatives
    states: tuple[str, ...]  #: FMI names of x[0], x[1], ... (model.c's order)
    derivatives: tuple[str, ...]  #: ``der(<state>)``, in the same order
    derivative_depends_on: Mapping[str, tuple[str, ...]]  #: der name -> the states it reads
    output_depends_on: Mapping[str, tuple[str, ...]]  #: output -> states/inputs (CT mode)
    source: bytes  #: the model_exchange.toml, part of the instantiation token


def me_models(root: Path | None = None) -> list[Path]:
    """The model directories that have a ``model_exchange.toml``."""
    return [d for d in _build.discover_models(root) if (d / ME_FILE).is_file()]


def load_me(directory: str | os.PathLike[str]) -> MESpec:
    """Reads ``<directory>/model_exchange.toml`` against the model's ``description.toml``.

    Raises:
        FMUError: a missing or malformed file, or a state, dependency or output that the
            description does not have (all problems in one message).
    """
    directory = Path(directory)
    cs = load_model(directory)
    path = directory / ME_FILE
    try:
        source = path.read_bytes()
        data = tomllib.loads(source.decode())
    except FileNotFoundError:
        raise FMUError(f"{path}: no {ME_FILE} in {directory}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise FMUError(f"{path}: not valid TOML: {e}") from None
    errors = Errors(path)
    check_keys(errors, "top level", data, {"description", "state", "output_depends_on"})
    description = data.get("description", cs.description)  # what the ME flavour cannot do
    if not isinstance(description, str) or not description:
        errors.add("description", "must be a non-empty string (the ME FMU's description)")
    by_name = {v.name: v for v in cs.variables}
    raw_states = data.get("state", [])
    if not isinstance(raw_states, list) or not raw_states:
        errors.add("[[state]]", "at least one continuous state is required")
        raw_states = []
    names = [s.get("name") if isinstance(s, dict) else None for s in raw_states]
    new_vars: list[Variable] = []
    new_fields: list[Field] = []
    units = dict(cs.units)
    vr = max(v.vr for v in cs.variables) + 1
    deps: dict[str, tuple[str, ...]] = {}
    template = by_name[cs.outputs[0].name] if cs.outputs else None
    for where, raw in each_table(
        errors, raw_states, "state", {"name", "unit", "description", "depends_on"}
    ):
        name = raw.get("name")
        if not isinstance(name, str) or names.count(name) > 1:
            errors.add(where, f"name {name!r} must be a string, given once")
            continue
        state_unit = raw.get("unit")
        if name in by_name:
            v = by_name[name]
            if v.causality != "output" or v.variability != "continuous" or v.type != "Float64":
                errors.add(where, f"{name!r} must be a continuous Float64 output of the model")
                continue
            if state_unit is not None or "description" in raw:
                errors.add(where, f"{name!r} is a variable of description.toml: no unit here")
            state_unit = v.unit
        elif template is not None:  # a state that is no CS variable: a local of the ME flavour
            if state_unit not in BUILTIN_UNITS or not isinstance(raw.get("description"), str):
                errors.add(where, f"the new local {name!r} needs a built-in unit and a description")
                continue
            units[state_unit] = BUILTIN_UNITS[state_unit]
            new_vars.append(_local(template, name, name, vr, state_unit, raw["description"]))
            new_fields.append(Field(name, "double", (), "local", raw["description"]))
            vr += 1
        dep = raw.get("depends_on")
        if not isinstance(dep, list) or not all(d in names for d in dep):
            errors.add(where, f"depends_on {dep!r} must list states of {ME_FILE}")
            dep = []
        deps[f"der({name})"] = tuple(dep)
    outputs_raw = data.get("output_depends_on", {})
    output_deps: dict[str, tuple[str, ...]] = {}
    if not isinstance(outputs_raw, dict) or set(outputs_raw) != {v.name for v in cs.outputs}:
        errors.add("[output_depends_on]", "must list every output of description.toml")
        outputs_raw = {}
    for out, dep in outputs_raw.items():
        inputs = {v.name for v in cs.variables if v.causality == "input"}
        if not isinstance(dep, list) or not all(d in names or d in inputs for d in dep):
            errors.add(f"[output_depends_on] {out}", "must list states and inputs")
            continue
        output_deps[out] = tuple(dep)
    errors.raise_if_any()
    derivatives = tuple(f"der({s})" for s in names)
    for state, der in zip(names, derivatives, strict=True):
        state_var = by_name.get(state) or next(v for v in new_vars if v.name == state)
        der_unit = _DERIVATIVE_UNITS.get(state_var.unit or "")
        if der_unit is None:
            raise FMUError(f"{path}: no derivative unit known for {state!r} [{state_var.unit}]")
        units[der_unit] = BUILTIN_UNITS[der_unit]
        field = f"der_{state}"
        text = f"time derivative of {state}"
        new_vars.append(_local(state_var, der, field, vr, der_unit, text))
        new_fields.append(Field(field, "double", (), "local", text))
        vr += 1
    variables = [dataclasses.replace(v, clocked=False) for v in cs.variables] + new_vars
    spec = dataclasses.replace(
        cs,
        description=description,
        variables=tuple(variables),
        fields=(*cs.fields, *new_fields),
        units={u: units[u] for u in sorted(units)},
    )
    return MESpec(spec, tuple(names), derivatives, deps, output_deps, source)


def _local(like: Variable, name: str, field: str, vr: int, unit: str, text: str) -> Variable:
    """A continuous Float64 local variable (a state or a derivative) shaped after ``like``."""
    return dataclasses.replace(
        like,
        name=name,
        base=field,
        index=(),
        vr=vr,
        type="Float64",
        causality="local",
        variability="continuous",
        clocked=False,
        start=None,
        unit=unit,
        description=text,
        min=None,
        max=None,
        depends_on=None,
    )


# ------------------------------------------------------------------------------------------------
# modelDescription.xml
# ------------------------------------------------------------------------------------------------


def _initial_unknowns(me: MESpec) -> list[Variable]:
    """FMI 2.0 Sec. 3.1.3 / FMI 3.0 Sec. 2.4.8: the outputs, the states with initial
    "calculated" (the new locals) and all derivatives, each depending on the parameters as the
    CS flavour's outputs do."""
    spec = me.spec
    cs_names = {v.name for v in spec.variables if v.causality != "local"}
    chosen = {v.name for v in spec.outputs}
    chosen |= {s for s in me.states if s not in cs_names} | set(me.derivatives)
    return [v for v in spec.variables if v.name in chosen]


def _initial_dependencies(me: MESpec) -> tuple[str, ...]:
    first = me.spec.outputs[0]
    return tuple(first.initial_depends_on or ())


def _fmi2(me: MESpec, token: str, source_files: Sequence[str]) -> bytes:
    spec = me.spec
    index = {v.name: i for i, v in enumerate(spec.variables, 1)}
    flags = {
        "completedIntegratorStepNotNeeded": "true",
        **_xml.FMI2_CAPABILITIES,
        "providesDirectionalDerivative": "false",
    }
    root = _xml.fmi2_document(spec, token, "ModelExchange", flags, source_files)
    _xml.fmi2_variables(root, spec, dict(zip(me.derivatives, me.states, strict=True)))
    structure = ET.SubElement(root, "ModelStructure")
    _structure(me, structure, index, "index", ("Outputs", "Derivatives", "InitialUnknowns"))
    return _xml._to_bytes(root)


def _fmi3(me: MESpec, token: str) -> bytes:
    spec = me.spec
    vr = {v.name: v.vr for v in spec.variables}
    flags = {
        "needsCompletedIntegratorStep": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false",
    }
    root = _xml.document(spec, "3.0", ("instantiationToken", token), "ModelExchange", flags)
    variables = ET.SubElement(root, "ModelVariables")
    _xml.fmi3_time(variables)
    derivative = {d: vr[s] for d, s in zip(me.derivatives, me.states, strict=True)}
    _xml.fmi3_variables(variables, spec, clocks=False, derivative=derivative)
    structure = ET.SubElement(root, "ModelStructure")
    _structure(me, structure, vr, "valueReference", None)
    return _xml._to_bytes(root)


def _structure(
    me: MESpec,
    structure: ET.Element,
    ref: Mapping[str, int],
    key: str,
    groups: tuple[str, str, str] | None,
) -> None:
    """Outputs, derivatives and initial unknowns with their dependencies, referred to by
    ``ref`` under the attribute ``key``: FMI 2 in the ``groups`` elements (``Outputs``,
    ``Derivatives``, ``InitialUnknowns``, each of ``Unknown``s), FMI 3 (``groups=None``) as
    ``Output``, ``ContinuousStateDerivative``, ``InitialUnknown`` in this order."""
    lists = (
        [(v.name, me.output_depends_on[v.name]) for v in me.spec.outputs],
        [(d, me.derivative_depends_on[d]) for d in me.derivatives],
        [(v.name, _initial_dependencies(me)) for v in _initial_unknowns(me)],
    )
    tags = ("Output", "ContinuousStateDerivative", "InitialUnknown")
    for n, unknowns in enumerate(lists):
        parent = structure if groups is None else ET.SubElement(structure, groups[n])
        tag = tags[n] if groups is None else "Unknown"
        for name, deps in unknowns:
            _xml._unknown(parent, tag, key, ref[name], (ref[d] for d in deps))


def me_model_description_xml(
    me: MESpec, fmi_version: int, token: str, source_files: Sequence[str] = ()
) -> bytes:
    """``modelDescription.xml`` of the FMI 2.0 or 3.0 Model Exchange FMU."""
    if fmi_version == 2:
        return _fmi2(me, token, source_files)
    if fmi_version == 3:
        return _fmi3(me, token)
    raise FMUError(f"FMI version {fmi_version!r} is not supported (2 or 3)")


# ------------------------------------------------------------------------------------------------
# build
# ------------------------------------------------------------------------------------------------


def _generated(me: MESpec, token: str) -> dict[str, bytes]:
    """model_vars.[ch] of the ME flavour: the CS ones plus MODEL_NX, which selects the Model
    Exchange code of the framework, the front ends and model.c."""
    header = c_header(me.spec, token)
    marker = "typedef struct ModelData {"
    define = f"#define MODEL_NX {len(me.states)}u /* continuous states: Model Exchange */\n\n"
    return {
        "model_vars.h": header.replace(marker, define + marker, 1).encode(),
        "model_vars.c": c_table(me.spec).encode(),
    }


def build_me_fmus(
    out_dir: str | os.PathLike[str],
    models: Iterable[str | os.PathLike[str]] | None = None,
    fmi_versions: Sequence[int] = (2, 3),
    force: bool = False,
    cross: bool | None = None,
    jobs: int | None = None,
) -> dict[str, dict[int, Path]]:
    """Builds ``out_dir/fmi2-me/<Name>.fmu`` and ``out_dir/fmi3-me/<Name>.fmu`` for every model
    with a ``model_exchange.toml`` (arguments as :func:`flexobs.fmu.build.build_fmus`)."""
    return _build.execute_plans(out_dir, me_plans(models, fmi_versions), force, cross, jobs)


def me_plans(
    models: Iterable[str | os.PathLike[str]] | None = None, fmi_versions: Sequence[int] = (2, 3)
) -> list[_build.FlavourPlan]:
    """What :func:`build_me_fmus` builds, for :func:`flexobs.fmu.build.execute_plans`."""
    dirs = me_models() if models is None else _build._resolve_models(models)
    plans = []
    for directory in dirs:
        me = load_me(directory)
        token = make_token([_build._token(me.spec).encode(), me.source, b"model exchange"])
        generated = _generated(me, token)
        for version in fmi_versions:
            plans.append(
                _build.FlavourPlan(
                    me.spec,
                    version,
                    version,
                    generated,
                    ME_FOLDERS[version],
                    lambda files, v=version, me=me, token=token: me_model_description_xml(
                        me, v, token, files
                    ),
                )
            )
    return plans
