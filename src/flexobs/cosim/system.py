"""Any system a user brings (issue 24 part 1): an .ssp or a single .fmu, what to record and
what to set.

A single FMU is wrapped in memory into a one-component :class:`~.ssp.SSP` (named after the
file, no connections, its DefaultExperiment's start and stop time), so that it runs through
the same master as a system.  Names are ``Component.variable`` everywhere: ``--record``
patterns (:mod:`fnmatch`, default every output of every component), ``--set`` assignments
and the parameters of a system-level ``.ssv``.
"""

from __future__ import annotations

import fnmatch
import math
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lxml import etree

from flexobs.cosim.archive import MAX_DESCRIPTION_BYTES
from flexobs.cosim.description import FmuDescription, read_fmu_description
from flexobs.cosim.parameters import Scalar, parse_ssv_bytes, resolve_parameters, split_name
from flexobs.cosim.plan import RECORD_DTYPES
from flexobs.cosim.ssp import SSP, Component, Connector, load_ssp
from flexobs.errors import InputError, SSPError

__all__ = [
    "component_names",
    "open_system",
    "parameter_overrides",
    "recorded",
    "single_fmu_ssp",
]

_SSD_NS = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"


def component_names(path: str | os.PathLike[str], ssd: str | None = None) -> list[str]:
    """The names of the FMU components of an .ssp (every level) or of a single .fmu, read
    without loading the FMUs: enough to tell whether the system is flexobs's own."""
    path = Path(path)
    if path.suffix.lower() == ".fmu":
        return [path.stem]
    name = ssd or "SystemStructure.ssd"
    try:
        if path.is_dir():
            data = (path / name).read_bytes()
        else:
            with zipfile.ZipFile(path) as z:
                if z.getinfo(name).file_size > MAX_DESCRIPTION_BYTES:
                    return []  # load_ssp refuses it, naming the limit
                data = z.read(name)
        root = etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
    except (OSError, KeyError, zipfile.BadZipFile, etree.XMLSyntaxError):
        return []  # load_ssp gives the real error
    # iter(etree.Element): elements only, not the comments, entities and PIs of a hostile SSD
    return [
        el.get("name", "")
        for el in root.iter(etree.Element)
        if etree.QName(el).localname == "Component"
    ]


def open_system(
    path: str | os.PathLike[str],
    *,
    ssd: str | None = None,
    system: str | None = None,
    lenient: bool = False,
) -> SSP:
    """Load an .ssp (``ssd``/``system`` select inside it) or wrap a single .fmu.

    ``system`` chooses one .ssd of an archive with several (by file name or SSD name);
    ``lenient`` turns tolerable modelDescription defects into warnings (:func:`~.ssp.load_ssp`)."""
    path = Path(path)
    if path.suffix.lower() == ".fmu":
        if ssd is not None or system is not None:
            raise SSPError(f"{path}: a single FMU has no system to choose (--system)")
        return single_fmu_ssp(path)
    if not path.exists():
        raise SSPError(f"{path}: no such file")
    kwargs: dict[str, Any] = {"system": system, "lenient": lenient}
    if ssd is not None:
        kwargs["ssd"] = ssd
    return load_ssp(path, **kwargs)


def single_fmu_ssp(path: str | os.PathLike[str]) -> SSP:
    """A one-component system in memory: the FMU as component ``<file stem>``, every
    variable of causality input/output a connector, no connections, the FMU's
    DefaultExperiment start and stop time."""
    path = Path(path)
    if not path.is_file():
        raise SSPError(f"{path}: no such file")
    name = path.stem
    fmu = read_fmu_description(path, path.name)
    connectors = {
        v.name: Connector(v.name, v.causality, type=None, unit=None)
        for v in fmu.variables.values()
        if v.causality in ("input", "output")
    }
    comp = Component(name, path.name, path, fmu, connectors, ())
    start, stop = _default_experiment(path)
    parameters = resolve_parameters({name: fmu}, {name: ()})
    ssp = SSP(
        path=path,
        directory=path.parent,
        ssd="(a single FMU)",
        name=name,
        components={name: comp},
        connections=(),
        system_bindings=(),
        parameters=parameters,
        default_stop_time=stop,
        owned_dir=False,
    )
    return ssp.with_start_time(start)


def _default_experiment(path: Path) -> tuple[float, float | None]:
    """(startTime, stopTime or None) of an FMU's DefaultExperiment."""
    with zipfile.ZipFile(path) as z:
        root = etree.fromstring(
            z.read("modelDescription.xml"),
            etree.XMLParser(resolve_entities=False, no_network=True),
        )
    de = root.find("DefaultExperiment")
    if de is None:
        return 0.0, None
    start, stop = de.get("startTime"), de.get("stopTime")
    return (float(start) if start else 0.0), (float(stop) if stop else None)


def recorded(ssp: SSP, patterns: Sequence[str] = ()) -> list[str]:
    """The ``Component.variable`` names matching any of ``patterns`` (fnmatch, case
    sensitive), in component and variable order; no patterns: every output.  Only scalars of
    the recordable types; a pattern that matches nothing is an :class:`SSPError`."""
    names: list[str] = []
    outputs: list[str] = []
    for comp, c in ssp.components.items():
        for v in c.fmu.variables.values():
            if v.ssp_type in RECORD_DTYPES and v.scalar and v.causality != "independent":
                names.append(f"{comp}.{v.name}")
                if v.causality == "output":
                    outputs.append(f"{comp}.{v.name}")
    if not patterns:
        return outputs
    out: list[str] = []
    for p in patterns:
        hits = [n for n in names if fnmatch.fnmatchcase(n, p)]
        if not hits:
            raise SSPError(
                f"--record {p!r} matches no variable (Component.variable; components: "
                f"{', '.join(ssp.components)})"
            )
        out += [h for h in hits if h not in out]
    return out


def parameter_overrides(
    ssp: SSP, assignments: Sequence[str] = (), params: str | os.PathLike[str] | None = None
) -> dict[str, list[dict[str, Scalar]]]:
    """Run-time parameters per component: first the ``params`` .ssv (names
    ``Component.variable``; bare names in a single-component system), then each
    ``COMP.VAR=VALUE`` of ``assignments`` (typed by the variable)."""
    out: dict[str, list[dict[str, Scalar]]] = {}
    if params is not None:
        p = Path(params)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InputError(f"--params {p}: {exc.strerror or exc}") from None
        ps = parse_ssv_bytes(data, str(p))
        values: dict[str, dict[str, Scalar]] = {}
        for name, pv in ps.values.items():
            comp, var = _target(ssp, name, f"{p}: parameter")
            values.setdefault(comp, {})[var] = pv.value
        for comp, v in values.items():
            out.setdefault(comp, []).append(v)
    sets: dict[str, dict[str, Scalar]] = {}
    for a in assignments:
        name, eq, text = a.partition("=")
        if not eq:
            raise InputError(f"--set {a!r}: not of the form COMP.VAR=VALUE")
        comp, var = _target(ssp, name.strip(), "--set")
        sets.setdefault(comp, {})[var] = _typed(ssp.components[comp].fmu, var, text.strip(), a)
    for comp, v in sets.items():
        out.setdefault(comp, []).append(v)
    return out


def _target(ssp: SSP, name: str, what: str) -> tuple[str, str]:
    parts = split_name(name, ssp.components)
    if parts is None and len(ssp.components) == 1:
        parts = (next(iter(ssp.components)), name)
    if parts is None:
        raise SSPError(
            f"{what} {name!r}: not of the form Component.variable (components: "
            f"{', '.join(ssp.components)})"
        )
    if parts[1] not in ssp.components[parts[0]].fmu.variables:
        raise SSPError(f"{what} {name!r}: component {parts[0]} has no such variable")
    return parts


def _typed(fmu: FmuDescription, var: str, text: str, whole: str) -> Scalar:
    """``text`` as a value of the variable's type."""
    t = fmu.variables[var].ssp_type
    try:
        if t == "Real":
            x = float(text)
            if not math.isfinite(x):
                raise ValueError
            return x
        if t == "Boolean":
            low = text.lower()
            if low in ("true", "1"):
                return True
            if low in ("false", "0"):
                return False
            raise ValueError
        if t in ("Integer", "Enumeration"):
            try:
                return int(text, 10)
            except ValueError:
                if t == "Enumeration":
                    return text  # an item's name
                raise
    except ValueError:
        raise InputError(f"--set {whole!r}: {text!r} is not a {t} value") from None
    return text
