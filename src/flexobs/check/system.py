"""A scenario's run: the one place that turns a :class:`~flexobs.check.scenario.Scenario` into a
co-simulation (:func:`run_scenario_system`), and the check of its names before any run.

An .ssp runs through our master (:class:`flexobs.cosim.Master`), loaded once per thread and
its FMU instances kept between runs and reset, as sweeps do
(:func:`flexobs.batch.worker.loaded_system`).  The parameter sources of a run are applied in
this order, each after the SSD's own bindings: our system's options (``params``, ``variant``,
``excitation``, ``seed``: the same .ssv files and designs as ``flexobs simulate``), the
scenario's ``parameters`` files, then its ``set`` values.  A single .fmu runs as the
one-component system of the generic ``flexobs simulate`` (issue 24).  A scenario with
``timeout`` or ``isolate`` runs its ticks in a forked child
(:func:`flexobs.cosim.isolation.run_isolated`): the same bits, and a crash or hang there is
one line.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.check.scenario import Scenario
from flexobs.errors import FlexobsError, InputError, SSPError, unknown_name

__all__ = ["check_names", "run_scenario_system", "system_digest"]

#: our product's components (a scenario with variant/params/excitation/seed needs them)
_OURS = ("Excitation", "Plant", "Observer", "DisturbanceObserver")


def system_digest(path: Path) -> str:
    """SHA-256 of the system file (the golden files' header)."""
    from flexobs.toolchain import sha256_file

    return sha256_file(path)


def check_names(s: Scenario, variables: Mapping[str, set[str]]) -> None:
    """Every component and signal ``s`` names exists in the system (``variables``: component
    -> variable names); else a one-line error at the line that names it."""
    from flexobs.cosim.parameters import split_name

    def check(name: str, where: str, what: str) -> None:
        parts = split_name(name, variables)
        if parts is None:
            comp = name.split(".", 1)[0]
            known = unknown_name("component", comp, variables)
            raise InputError(f"{where}: {what} {name!r}: {known}")
        comp, var = parts
        if var not in variables[comp]:
            known = unknown_name(f"variable of {comp}", var, variables[comp])
            raise InputError(f"{where}: {what} {name!r}: {known}")

    for c in s.criteria:
        for n in c.signal_names():
            check(n, c.where, "signal")
    for n in s.record:
        check(n, s.where, "recorded signal")
    for n in s.set:
        check(n, s.where, "set")
    if s.input is not None:
        for n in _input_columns(s):
            check(n, s.where, f"input column of {s.input.name}")
    for comp in (*s.parameters, *s.step_sizes):
        if comp not in variables:
            raise InputError(f"{s.where}: {unknown_name('component', comp, variables)}")
    if s.our_system:
        missing = [c for c in _OURS if c not in variables]
        if missing:
            raise InputError(
                f"{s.where}: variant/params/excitation/seed are options of flexobs's own system;"
                f" this one lacks {', '.join(missing)}"
            )


def system_variables(s: Scenario) -> dict[str, set[str]]:
    """Component -> variable names of the scenario's system (read, not run)."""
    from flexobs.cosim.system import open_system

    with open_system(s.system) as ssp:
        return {n: set(c.fmu.variables) for n, c in ssp.components.items()}


def _our_parameters(s: Scenario, members: set[str]) -> dict[str, list[Any]]:
    """Our system's options as parameter sources (``flexobs simulate``'s choices)."""
    from flexobs.ssp.simulation import variant_parameters
    from flexobs.ssp.system import DEFAULT_VARIANT

    out: dict[str, list[Any]] = {}
    design_on = "nominal"
    if s.params in ("nominal", "identified", "two-axis"):
        out["Plant"] = [f"resources/{s.params}.ssv"]
        design_on = "identified" if s.params == "identified" else "nominal"
    elif s.params is not None:
        plant = (s.file.parent / s.params).resolve()
        if not plant.is_file():
            raise InputError(f"{s.where}: params {s.params!r}: no such .ssv file")
        out["Plant"] = [str(plant)]
    designed = variant_parameters(s.variant or DEFAULT_VARIANT, members, design_on)
    for comp, src in designed.items():
        out[comp] = [src]
    if s.excitation is not None:
        out["Excitation"] = [f"resources/{s.excitation}.Excitation.ssv"]
    if s.seed is not None:
        out.setdefault("Excitation", []).append({"seed": s.seed, "seed3": s.seed})
    return out


def _input_samples(s: Scenario, tick: float) -> dict[str, np.ndarray]:
    """The input CSV's ``Component.variable`` columns, on the tick grid."""
    from flexobs.cosim.csvlog import read_csv_columns

    assert s.input is not None
    return read_csv_columns(s.input, _input_columns(s), time_column="time", tick=tick)


def _input_columns(s: Scenario) -> list[str]:
    """The input CSV's columns besides ``time``: the endpoints it drives."""
    assert s.input is not None
    try:
        with s.input.open(newline="", encoding="utf-8-sig") as f:
            header = [h.strip() for h in next(csv.reader(f), [])]
    except OSError as exc:
        raise InputError(f"cannot read {s.input}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{s.input} is not a UTF-8 text file") from None
    columns = [h for h in header if h != "time"]
    if not columns:
        raise InputError(f"{s.where}: input {s.input.name}: no column besides time")
    return columns


def run_scenario_system(
    s: Scenario, also: Sequence[str] = (), *, timeout: float | None = None, isolate: bool = False
) -> dict[str, np.ndarray]:
    """Run ``s``'s system from ``start_time`` to ``stop_time`` and return ``{"time": t_k, name:
    samples}`` for :meth:`Scenario.signals` and ``also`` (an .fmu runs as a one-component
    system, :func:`flexobs.cosim.system.single_fmu_ssp`).

    ``timeout`` (s) and ``isolate`` are the defaults of a scenario without its own keys: with
    either, the ticks run in a child process (:func:`flexobs.cosim.isolation.run_isolated`,
    issue 24 part 6), the same bits; a crash or hang there is a :class:`FlexobsError` naming
    the component, the FMI call and the simulated time."""
    from flexobs.batch.worker import loaded_system
    from flexobs.cosim import Master
    from flexobs.cosim.timebase import time_base

    system = loaded_system(str(s.system))
    extra: dict[str, list[Any]] = _our_parameters(s, system.members) if s.our_system else {}
    for comp, files in s.parameters.items():
        extra.setdefault(comp, []).extend(files)
    by_comp: dict[str, dict[str, Any]] = {}
    from flexobs.cosim.parameters import split_name

    for name, value in s.set.items():
        parts = split_name(name, system.ssp.components)
        if parts is None:
            raise InputError(f"{s.where}: set {name!r}: no such component")
        by_comp.setdefault(parts[0], {})[parts[1]] = value
    for comp, values in by_comp.items():
        extra.setdefault(comp, []).append(values)
    kwargs: dict[str, Any] = {"start_time": s.start_time}
    if s.step_size is not None:
        kwargs["step_size"] = s.step_size
    if s.step_sizes:
        kwargs["component_steps"] = dict(s.step_sizes)
    override = None
    if s.input is not None:
        fmus = {n: c.fmu for n, c in system.ssp.components.items()}
        tick = time_base(fmus, s.step_size, s.step_sizes or None).tick
        cols = _input_samples(s, tick)
        cols.pop("time")
        override = cols
    names = tuple(dict.fromkeys((*s.signals(), *also)))
    try:
        master = Master(
            system.ssp,
            extra_parameters=extra,
            record=names,
            input_override=override,
            progress=False,
            pool=system.pool,
            **kwargs,
        )
    except SSPError as exc:
        raise SSPError(f"{s.where}: scenario {s.name!r}: {exc}") from None
    timeout = s.timeout if s.timeout is not None else timeout
    isolate = s.isolate if s.isolate is not None else isolate
    with master as m:
        if timeout is not None or isolate:
            from flexobs.cosim.isolation import run_isolated

            iso = run_isolated(m, s.stop_time, timeout=timeout, engine=s.engine)
            if iso.failure is not None:
                raise FlexobsError(iso.failure)
            raw = iso.results
        else:
            raw = m.run(s.stop_time, engine=s.engine)
    return {"time": raw["time"], **{n: raw[n] for n in names}}
