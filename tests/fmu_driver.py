"""A minimal master for one or a few FMUs, driven tick by tick through fmpy's low-level APIs.

A tick is, in FMI 3 with the input clock: event mode, setClock, set inputs, get outputs,
updateDiscreteStates, enterStepMode, doStep; in FMI 2 and FMI 3 without clocks: set, get, doStep
(the latter optionally with Event Mode around the set and get, as an importer that signals input
changes does). The tests of the product FMUs and of the
build pipeline's fixture use it to compare FMUs with a Python reference without involving the
co-simulation master.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import itertools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave

TS = 0.0004
VR_TICK = 1
SCHEDULE_TICKS = 25  # the Observer's second input clock `schedule` (10 ms)

_LIBC = ctypes.CDLL(ctypes.util.find_library("c"))
_LIBC.calloc.restype = ctypes.c_void_p
_LIBC.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_LIBC.free.argtypes = [ctypes.c_void_p]


def _calloc(n: int, size: int) -> int:
    return _LIBC.calloc(n, size) or 0


def _free(p: int) -> None:
    _LIBC.free(p)


class Unzipped:
    """An extracted FMU and its model description (extract once, instantiate many times)."""

    def __init__(self, fmu: Path, where: Path) -> None:
        self.path = Path(fmu)
        self.dir = extract(str(fmu), unzipdir=str(where))
        self.md = read_model_description(self.dir)
        self.version = 3 if self.md.fmiVersion.startswith("3") else 2
        self.vars = {v.name: v for v in self.md.modelVariables}

    @property
    def clocked(self) -> bool:
        """FMI 3 with the input Clock tick (the fmi3-fixed flavour has none)."""
        return any(v.type == "Clock" for v in self.md.modelVariables)

    @property
    def schedule_vr(self) -> int | None:
        """The value reference of the input Clock `schedule`, if the FMU has it."""
        v = self.vars.get("schedule")
        return v.valueReference if v is not None and v.type == "Clock" else None


class Log:
    """Collects an instance's log messages with their status (fmpy raises on Error but drops the
    reason)."""

    def __init__(self) -> None:
        self.messages: list[tuple[int, str]] = []

    def fmi3(self, env: Any, status: int, category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode()))

    def fmi2(self, env: Any, name: bytes, status: int, category: bytes, message: bytes) -> None:
        self.messages.append((status, message.decode()))

    @property
    def text(self) -> str:
        return "\n".join(m for _, m in self.messages)


#: the FMI 3 names of the variable types, and their FMI 2 spelling in fmpy's get/set functions
_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32"}
_FMI2_TYPE = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}
_CAST: dict[str, Callable[[Any], Any]] = {
    "Float64": float,
    "Int32": int,
    "Boolean": bool,
    "String": str,
}


class Driver:
    """One FMU instance; ``tick(inputs)`` runs one tick and returns the requested outputs.

    ``event_mode`` (FMI 3): instantiate with eventModeUsed; None: exactly when the FMU has
    clocks (which need it)."""

    def __init__(
        self,
        u: Unzipped,
        name: str = "inst",
        outputs: list[str] | None = None,
        event_mode: bool | None = None,
    ) -> None:
        self.u = u
        self.version = u.version
        self.clocked = u.clocked
        self.event_mode = self.version == 3 and (u.clocked if event_mode is None else event_mode)
        self.log = Log()
        kw = dict(
            guid=u.md.guid,
            unzipDirectory=u.dir,
            modelIdentifier=u.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        if self.version == 3:
            self.fmu: Any = FMU3Slave(**kw)
            self.fmu.instantiate(eventModeUsed=self.event_mode, logMessage=self.log.fmi3)
        else:
            self.fmu = FMU2Slave(**kw)
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(self.log.fmi2)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)
            self._cb = cb  # the callbacks must outlive the instance
            self.fmu.instantiate(callbacks=cb)
        self.outputs = outputs or [v.name for v in u.md.modelVariables if v.causality == "output"]
        self.k = 0

    @property
    def messages(self) -> list[str]:
        """The log messages so far, without their status."""
        return [m for _, m in self.log.messages]

    def _type(self, name: str) -> str:
        t = self.u.vars[name].type
        return _FMI3_TYPE.get(t, t)

    def _function(self, verb: str, type_: str) -> Callable[..., Any]:
        """fmpy's ``getFloat64``, ``setInteger``, ... for this FMI version."""
        return getattr(self.fmu, verb + (type_ if self.version == 3 else _FMI2_TYPE[type_]))

    def set(self, values: Mapping[str, float | int | bool]) -> None:
        """Sets each variable with its type's setter, one call per variable, in the given order."""
        for name, value in values.items():
            type_ = self._type(name)
            self._function("set", type_)([self.u.vars[name].valueReference], [_CAST[type_](value)])

    def get(self, names: Sequence[str]) -> list[Any]:
        """The values of ``names``, read with one call per run of names of the same type."""
        out: list[Any] = []
        for type_, group in itertools.groupby(names, key=self._type):
            vrs = [self.u.vars[n].valueReference for n in group]
            values = self._function("get", type_)(vrs)
            out += [x.decode() if isinstance(x, bytes) else x for x in values]  # fmpy's FMI 2
        return out

    def initialize(self, parameters: Mapping[str, float | int | bool] | None = None) -> None:
        self.set(parameters or {})
        if self.version == 3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def begin_tick(self) -> None:
        if self.event_mode and self.k > 0:
            self.fmu.enterEventMode()  # after exitInitializationMode: in Event Mode already
        if self.clocked:
            # `schedule` fires with every 25th tick; activated first, as our master does
            if self.u.schedule_vr is not None and self.k % SCHEDULE_TICKS == 0:
                self.fmu.setClock([self.u.schedule_vr], [True])
            self.fmu.setClock([VR_TICK], [True])

    def end_tick(self) -> None:
        if self.event_mode:
            self.fmu.updateDiscreteStates()
            self.fmu.enterStepMode()
        self.fmu.doStep(self.k * TS, TS)
        self.k += 1

    def tick(self, inputs: Mapping[str, float] | None = None) -> list[float]:
        self.begin_tick()
        self.set(inputs or {})
        out = self.get(self.outputs)
        self.end_tick()
        return out

    def free(self) -> None:
        if (self.u.md.generationTool or "").startswith("PythonFMU"):
            # pythonfmu 0.7 finalises its interpreter when the last instance is freed and then
            # crashes the process on the next instantiation (NTNU-IHB/PythonFMU#213, fixed
            # upstream but unreleased): pythonfmu instances are left alive.
            return
        self.fmu.freeInstance()


def skip_shutdown() -> None:
    """End a fresh-process pythonfmu case once its results are printed, without the interpreter's
    shutdown: Driver.free leaves pythonfmu instances alive, and with one alive pythonfmu 0.6/0.7
    now and then corrupts the heap during shutdown ("corrupted double-linked list", about 1
    case in 50 under pytest), after the results are out. (Our master frees its instances; 25
    `flexobs simulate build/flexobs-pythonfmu.ssp` runs all exited 0.)"""
    import os
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
