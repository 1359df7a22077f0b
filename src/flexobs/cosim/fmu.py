"""Thin bindings around fmpy's FMI runtime, named like the C API, for one FMU instance each.

fmpy's :class:`fmpy.fmi2.FMU2Slave` / :class:`fmpy.fmi3.FMU3Slave` load the shared library and
declare the ctypes signatures of every ``fmi2*`` / ``fmi3*`` function.  Their convenience methods
build new ctypes arrays on every call and raise a generic exception; per-call overhead is what a
co-simulation master pays every tick, so the master calls the *raw* ctypes functions
(``dll.fmi3GetFloat64`` etc.) with value-reference and value arrays built once
(:class:`Transfer`).  The methods named like C functions (``fmi2Instantiate``,
``fmi3EnterInitializationMode``, ...) are for the set-up phase and check the status themselves:
anything worse than Warning becomes an :class:`FMUError` naming the component, the call, the
tick and the FMU's last log messages (:meth:`FmuInstance.error`, which the tick loops use too).

Logging: the FMU's messages are kept per instance (and forwarded to the ``flexobs.cosim``
logger).  FMI 3.0 (fmi3InstantiateCoSimulation, ``loggingOn``) says that with logging off the
FMU does not call the logger at all, and pythonfmu honours that even for errors; so when the FMU
declares the recommended ``logStatus*`` categories (FMI 3.0 Sec. 2.4, LogCategories) logging is
switched on for them alone, to capture warnings and errors without the cost of debug tracing;
``debug_logging=True`` enables every category.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import os
import tempfile
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy
from fmpy import fmi2, fmi3

from flexobs.cosim.archive import Unpacker, remove_unpacked
from flexobs.cosim.description import FmuDescription, Variable
from flexobs.cosim.parameters import AppliedParameter
from flexobs.errors import FMUError

__all__ = [
    "FmuInstance",
    "Fmi2Instance",
    "Fmi3Instance",
    "Transfer",
    "LogMessage",
    "Terminated",
    "open_fmu",
]

log = logging.getLogger("flexobs.cosim")

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


def _accessors(ctypes_by_type: dict[str, Any], enumeration: str) -> dict[str, tuple[Any, str]]:
    """type -> (ctypes element type, suffix of fmiNGet*/fmiNSet*): each type is read and written
    by the functions of its own name, an Enumeration by those of ``enumeration``."""
    table = {name: (ctype, name) for name, ctype in ctypes_by_type.items()}
    table["Enumeration"] = table[enumeration]
    return table


#: FMI 2.0 types (FMI 2.0 Sec. 2.1); enumerations are accessed as Integer
_FMI2_TYPES = _accessors(
    {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
     "String": ctypes.c_char_p},
    enumeration="Integer",
)  # fmt: skip

#: FMI 3.0 types (FMI 3.0 Sec. 2.2); enumerations are accessed as Int64
_FMI3_TYPES = _accessors(
    {"Float64": ctypes.c_double, "Float32": ctypes.c_float, "Int8": ctypes.c_int8,
     "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16,
     "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32, "Int64": ctypes.c_int64,
     "UInt64": ctypes.c_uint64, "Boolean": ctypes.c_bool, "String": ctypes.c_char_p},
    enumeration="Int64",
)  # fmt: skip


class Terminated(FMUError):
    """An FMU asked to end the simulation (FMI 3 ``terminateSimulation``, FMI 2 ``fmi2Discard``
    with ``fmi2Terminated``) at ``tick``: the run ends there with the results so far."""

    def __init__(self, text: str, component: str, call: str, tick: int, time: float) -> None:
        super().__init__(text)
        self.component, self.call, self.tick, self.time = component, call, tick, time


@dataclass(frozen=True)
class LogMessage:
    """One message an FMU passed to the logger callback."""

    status: str
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{self.status}] {self.category}: {self.message}"


@dataclass
class Transfer:
    """A prebuilt get or set call: ``func(*args)`` moves ``values`` to/from the FMU.

    ``values`` is the ctypes array the FMU reads (set) or writes (get); element i belongs to
    ``variables[i]``.  Built once, called every tick.
    """

    instance: FmuInstance
    call: str  # the C function name, for messages
    func: Callable[..., int]
    args: tuple[Any, ...]
    values: Any  # ctypes array
    variables: tuple[Variable, ...]


# The FMI 2 logger is variadic in C; fmpy's native proxy formats the message and calls ONE
# Python function per process (the last one registered).  So there is one dispatcher, and each
# instance is found through its componentEnvironment pointer, which the proxy passes through.
_fmi2_sinks: dict[int, FmuInstance] = {}
_fmi2_ids = itertools.count(1)


def _fmi2_logger(
    env: int | None, instance: bytes, status: int, category: bytes, msg: bytes
) -> None:
    sink = _fmi2_sinks.get(env or 0)
    if sink is not None:
        sink._log(status, category, msg)


_fmi2_logger_c = fmi2.fmi2CallbackLoggerTYPE(_fmi2_logger)


class FmuInstance:
    """Common part of one instantiated FMU: library, log, error reporting, cleanup."""

    fmi_version: int = 0
    #: FMI type -> (ctypes element type, suffix of the fmiXGet*/fmiXSet* function)
    TYPES: Mapping[str, tuple[Any, str]] = {}
    #: the folder under ``binaries/`` with this platform's shared library
    PLATFORM: str = ""
    _SLAVE: Any = None  # fmpy's slave class for this FMI version

    def __init__(
        self,
        name: str,
        description: FmuDescription,
        fmu_path: Path,
        *,
        debug_logging: bool = False,
        keep_messages: int = 200,
        tick_length: float = 0.0,
    ) -> None:
        self.name = name
        self.description = description
        #: Ts, to give the time of a failing tick in messages
        self.tick_length = tick_length
        #: the run's start time t0 (t_k = t0 + k * Ts)
        self.start_time = 0.0
        self.messages: deque[LogMessage] = deque(maxlen=keep_messages)
        self.debug_logging = debug_logging
        self.handle: ctypes.c_void_p | None = None
        self.initialized = False  # past enterInitializationMode: needs terminate
        self.fatal = False
        self._log_categories: list[str] = []
        self._tmpdir: Path | None = None
        if Path(fmu_path).is_dir():
            self.unzipdir = Path(fmu_path)
        else:
            self._tmpdir = Path(tempfile.mkdtemp(prefix=f"flexobs-{name}-"))
            self._owner_pid = os.getpid()
            try:
                unpacker = Unpacker(Path(fmu_path), self._tmpdir, description.label, what="FMU")
                # what running needs (FMI 3.0 Sec. 2.5.1, FMI 2.0 Sec. 2.4.4): the model
                # description, this platform's binaries and the resources handed to the FMU;
                # not the other platforms' binaries, the sources or the documentation
                unpacker.extract(
                    k
                    for k in unpacker.members
                    if k == "modelDescription.xml"
                    or k.startswith((f"binaries/{self.PLATFORM}/", "resources/"))
                )
            except Exception as exc:
                self._cleanup_dir()
                raise FMUError(f"FMU {name} ({description.label}): cannot unpack: {exc}") from None
            self.unzipdir = self._tmpdir
        try:
            self.slave = self._load()
        except Exception as exc:
            self._cleanup_dir()
            if isinstance(exc, FMUError):
                raise
            raise FMUError(
                f"FMU {name} ({description.label}): cannot load its shared library: {exc}"
            ) from None
        self.dll = self.slave.dll
        self._raw: dict[str, Callable[..., int]] = {}

    def raw(self, name: str) -> Callable[..., int]:
        """The C function ``name`` WITHOUT ctypes argtypes, for the tick loop.

        fmpy declares argtypes on its function objects, and ctypes then converts and checks
        every argument on every call: ~0.9 us of a ~1.4 us fmi3GetFloat64 (measured).  Without
        argtypes ctypes passes the objects as they are, so callers must pass exactly typed
        ctypes objects (c_void_p handle, c_size_t counts, c_double times, arrays), never bare
        Python ints or floats.
        """
        f = self._raw.get(name)
        if f is None:
            f = self.dll[name]  # a new function object, independent of fmpy's (argtyped) one
            f.restype = ctypes.c_int
            self._raw[name] = f
        return f

    def _load(self) -> Any:
        """fmpy's slave object for this FMU's binary (FMI 2 ``fmpy.fmi2.FMU2Slave`` or FMI 3
        ``fmpy.fmi3.FMU3Slave``), from ``binaries/<PLATFORM>/``."""
        d = self.description
        library = d.model_identifier + fmpy.sharedLibraryExtension
        if not (self.unzipdir / "binaries" / self.PLATFORM / library).is_file():
            raise FMUError(f"FMU {self.name} ({d.label}) has no binary for {self.PLATFORM}")
        return self._SLAVE(
            guid=d.instantiation_token,
            unzipDirectory=str(self.unzipdir),
            modelIdentifier=d.model_identifier,
            instanceName=self.name,
        )

    def _instantiated(self, call: str, handle: int | None, categories: Sequence[str]) -> None:
        """Keep the handle ``call`` returned (NULL: it failed) and switch on the log
        ``categories`` (see :meth:`_categories_to_enable`)."""
        if not handle:
            raise self.error(call, 3)
        self.handle = ctypes.c_void_p(handle)
        self._log_categories = list(categories)
        self._enable_log_categories()

    def _enable_log_categories(self) -> None:
        categories = self._log_categories
        if categories:
            cats = (ctypes.c_char_p * len(categories))(*[c.encode() for c in categories])
            name = f"fmi{self.fmi_version}SetDebugLogging"
            self._check(name, getattr(self.dll, name)(self.handle, True, len(categories), cats))

    def reset(self) -> bool:
        """Make the instance as good as a new one for the next run: terminate it (if it was
        initialised and has not failed), then ``fmi3Reset`` / ``fmi2Reset`` (FMI 3.0 Sec.
        2.3.1 and FMI 2.0 Sec. 2.1.6: "the FMU goes into the same state as if newly
        instantiated", start values included), the log categories switched on again and the
        kept log messages dropped.  False when that is not possible: no instance, a Fatal
        status seen (only freeInstance is allowed then), or the FMU refused the reset -- the
        caller frees it and makes a new one."""
        if self.handle is None or self.fatal:
            return False
        if self.initialized:
            self._terminate()  # its status does not matter: reset is allowed in every state
        status = int(self.dll[f"fmi{self.fmi_version}Reset"](self.handle))
        self.initialized = False
        self.messages.clear()
        if status > 1:
            return False
        try:
            self._enable_log_categories()
        except Exception:
            return False
        return True

    # -- to be provided by the FMI-version classes

    def _free_instance(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _terminate(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- logging and errors
    def _log(self, status: int, category: bytes | None, msg: bytes | None) -> None:
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        m = LogMessage(label, _text(category), _text(msg))
        self.messages.append(m)
        # warnings do not stop the run, so they are shown; errors end up in the FMUError
        (log.warning if status == 1 else log.debug)("%s: %s", self.name, m)

    def _categories_to_enable(self) -> tuple[bool, list[str]]:
        """(loggingOn, categories for setDebugLogging) -- see the module docstring."""
        if self.debug_logging:
            return True, []
        status = [c for c in self.description.log_categories if c.startswith("logStatus")]
        return (True, status) if status else (False, [])

    def error(
        self, call: str, status: int, tick: int | None = None, what: str | None = None
    ) -> FMUError:
        """The FMUError for a failed call, with the FMU's recent log messages.  ``what``
        replaces "returned <status>" (e.g. "requested to terminate the simulation")."""
        if status == 4:
            self.fatal = True  # FMI: after Fatal only freeInstance may be called
        if what is None:
            label = _STATUS[status] if 0 <= status < len(_STATUS) else f"status {status}"
            what = f"returned {label}"
        when = ""
        if tick is not None:
            when = f" at tick {tick} (t = {self.time_of(tick):.9g} s)"
        text = f"FMU {self.name} ({self.description.label}): {call} {what}{when}"
        recent = list(self.messages)[-10:]
        if recent:
            text += "\n  FMU log:\n" + "\n".join(f"    {m}" for m in recent)
        else:
            text += " (the FMU logged nothing)"
        return FMUError(text)

    def time_of(self, tick: int) -> float:
        """t_k = t0 + k * Ts."""
        return self.start_time + tick * self.tick_length

    def terminated(self, call: str, tick: int) -> Terminated:
        """The :class:`Terminated` for this FMU's request to end the run at ``tick``."""
        t = self.time_of(tick)
        return Terminated(
            f"{self.name} ended the simulation ({call} at t = {t:.9g} s)", self.name, call, tick, t
        )

    def step_error(self, call: str, status: int, tick: int) -> FMUError:
        """The error of a failed doStep: :class:`Terminated` when an FMI 2 FMU discards the
        step because it terminated (FMI 2.0 Sec. 4.2.3, fmi2GetBooleanStatus(fmi2Terminated))
        without having logged an error (pythonfmu reports every refused step as terminated),
        else :meth:`error`."""
        failed = any(m.status in ("Error", "Fatal") for m in self.messages)
        if status == 2 and self.fmi_version == 2 and not failed:
            flag = ctypes.c_int(0)
            get = getattr(self.dll, "fmi2GetBooleanStatus", None)
            if get is not None and get(self.handle, 3, ctypes.byref(flag)) <= 1 and flag.value:
                return self.terminated(call, tick)
        return self.error(call, status, tick)

    def _check(self, call: str, status: int, tick: int | None = None) -> None:
        if status > 1:
            raise self.error(call, status, tick)

    # -- prebuilt transfers
    def by_call(self, variables: Sequence[Variable]) -> list[list[Variable]]:
        """Split variables into groups served by one fmiXGet*/fmiXSet* function (one C type),
        in order of first appearance."""
        groups: dict[str, list[Variable]] = {}
        for v in variables:
            if v.type not in self.TYPES:
                raise FMUError(
                    f"FMU {self.name}: {v.name} has type {v.type}, which cannot be exchanged"
                )
            groups.setdefault(self.TYPES[v.type][1], []).append(v)
        return list(groups.values())

    def transfer(self, direction: str, variables: Sequence[Variable]) -> Transfer:
        """A prebuilt get (``direction="Get"``) or set (``"Set"``) of variables of one type."""
        types = self.TYPES
        kinds = {types[v.type][1] for v in variables if v.type in types}
        if len(kinds) != 1 or any(v.type not in types for v in variables):
            raise FMUError(f"FMU {self.name}: cannot transfer {[v.type for v in variables]}")
        ctype, suffix = types[variables[0].type]
        n = len(variables)
        vrs = (ctypes.c_uint32 * n)(*[v.value_reference for v in variables])
        values = (ctype * n)()
        call = f"fmi{self.fmi_version}{direction}{suffix}"
        count = ctypes.c_size_t(n)
        args: tuple[Any, ...] = (self.handle, vrs, count, values)
        if self.fmi_version == 3:
            args += (count,)  # FMI 3 passes nValues as well (array variables)
        func = self.raw(call)
        return Transfer(self, call, func, args, values, tuple(variables))

    def array_transfer(self, direction: str, var: Variable) -> Transfer:
        """A prebuilt get or set of one FMI 3 array variable: one value reference, all its
        values in row-major order (FMI 3.0: nValues counts the values, not the references)."""
        if self.fmi_version != 3 or var.type not in self.TYPES or var.size < 1:
            raise FMUError(f"FMU {self.name}: cannot transfer the array {var.name} ({var.type})")
        ctype, suffix = self.TYPES[var.type]
        vrs = (ctypes.c_uint32 * 1)(var.value_reference)
        values = (ctype * var.size)()
        call = f"fmi3{direction}{suffix}"
        args = (self.handle, vrs, ctypes.c_size_t(1), values, ctypes.c_size_t(var.size))
        return Transfer(self, call, self.raw(call), args, values, (var,))

    def set_start_values(self, applied: Iterable[AppliedParameter]) -> None:
        """Set parameter/start values before initialisation (SSP 1.0 ParameterBinding:
        FMI 2.0 "before entering initialization mode"; FMI 3.0 in state Instantiated); an FMI 3
        array is set whole (its elements as the bindings left them)."""
        groups: dict[str, list[AppliedParameter]] = {}
        types = self.TYPES
        applied = list(applied)
        for a in [a for a in applied if not a.variable.scalar]:
            t = self.array_transfer("Set", a.variable)
            t.values[:] = list(a.value)  # type: ignore[arg-type]
            status = t.func(*t.args)
            if status > 1:
                err = self.error(t.call, status)
                raise FMUError(f"{err} while setting the array {a.variable.name}") from None
        for a in [a for a in applied if a.variable.scalar]:
            if a.variable.type not in types:
                raise FMUError(
                    f"FMU {self.name}: cannot set {a.variable.name} of type {a.variable.type}"
                )
            groups.setdefault(types[a.variable.type][1], []).append(a)
        for items in groups.values():  # checked before any set call: ctypes wraps silently
            for a in items:
                rng = a.variable.value_range
                v = a.value
                if rng is not None and not (
                    isinstance(v, int) and not isinstance(v, bool) and rng[0] <= v <= rng[1]
                ):
                    raise FMUError(
                        f"FMU {self.name} ({self.description.label}): {a.variable.name} = {v!r} "
                        f"({a.origin}) is out of range: {a.variable.type}, allowed "
                        f"{rng[0]}..{rng[1]}"
                    )
        for items in groups.values():
            t = self.transfer("Set", [a.variable for a in items])
            for i, a in enumerate(items):
                v = a.value
                t.values[i] = v.encode("utf-8") if isinstance(v, str) else v
            status = t.func(*t.args)
            if status > 1:
                names = ", ".join(f"{a.variable.name} = {a.value!r}" for a in items[:6])
                err = self.error(t.call, status)
                raise FMUError(
                    f"{err} while setting start values ({names}{', ...' if len(items) > 6 else ''})"
                ) from None

    # -- cleanup
    def free(self) -> None:
        """terminate (if initialised) and freeInstance; never raises (used in finally blocks)."""
        try:
            if self.handle is not None:
                if self.initialized and not self.fatal:
                    try:
                        status = self._terminate()
                        if status > 1:  # expected after an error; the error is reported already
                            log.debug("%s: terminate returned %s", self.name, _STATUS[status])
                    except Exception as exc:  # pragma: no cover - defensive
                        log.warning("%s: terminate failed: %s", self.name, exc)
                try:
                    self._free_instance()
                except Exception as exc:  # pragma: no cover - defensive
                    log.warning("%s: freeInstance failed: %s", self.name, exc)
                self.handle = None
                self.initialized = False
            try:
                self.slave.freeLibrary()
            except Exception:  # pragma: no cover - defensive
                pass
        finally:
            self._unregister()
            self._cleanup_dir()

    def _unregister(self) -> None:
        pass

    def _cleanup_dir(self) -> None:
        if self._tmpdir is not None:
            remove_unpacked(self._tmpdir, self._owner_pid)
            self._tmpdir = None


class Fmi2Instance(FmuInstance):
    """An FMI 2.0 Co-Simulation instance (FMI 2.0 Sec. 4)."""

    fmi_version = 2
    TYPES = _FMI2_TYPES
    PLATFORM = fmpy.platform
    _SLAVE = fmi2.FMU2Slave

    def fmi2Instantiate(self) -> None:
        self._env = next(_fmi2_ids)
        _fmi2_sinks[self._env] = self
        cb = fmi2.fmi2CallbackFunctions()
        cb.logger = _fmi2_logger_c
        cb.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        cb.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
        cb.componentEnvironment = ctypes.c_void_p(self._env)
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(cb))
        self._callbacks = cb  # keep alive as long as the instance
        logging_on, categories = self._categories_to_enable()
        resources = (self.unzipdir / "resources").as_uri()
        h = self.dll.fmi2Instantiate(
            self.name.encode(),
            fmi2.fmi2CoSimulation,
            self.description.instantiation_token.encode(),
            resources.encode(),
            ctypes.byref(cb),
            fmi2.fmi2False,
            fmi2.fmi2True if logging_on else fmi2.fmi2False,
        )
        self._instantiated("fmi2Instantiate", h, categories)

    def fmi2SetupExperiment(self, start_time: float, stop_time: float | None) -> None:
        self._check(
            "fmi2SetupExperiment",
            self.dll.fmi2SetupExperiment(
                self.handle,
                fmi2.fmi2False,
                0.0,
                start_time,
                fmi2.fmi2True if stop_time is not None else fmi2.fmi2False,
                stop_time or 0.0,
            ),
        )

    def fmi2EnterInitializationMode(self) -> None:
        self.initialized = True
        self._check(
            "fmi2EnterInitializationMode", self.dll.fmi2EnterInitializationMode(self.handle)
        )

    def fmi2ExitInitializationMode(self) -> None:
        self._check("fmi2ExitInitializationMode", self.dll.fmi2ExitInitializationMode(self.handle))

    def _terminate(self) -> int:
        return int(self.dll.fmi2Terminate(self.handle))

    def _free_instance(self) -> None:
        self.dll.fmi2FreeInstance(self.handle)

    def _unregister(self) -> None:
        _fmi2_sinks.pop(getattr(self, "_env", 0), None)


class Fmi3Instance(FmuInstance):
    """An FMI 3.0 Co-Simulation instance (FMI 3.0 Sec. 4), optionally with Event Mode."""

    fmi_version = 3
    TYPES = _FMI3_TYPES
    PLATFORM = fmpy.platform_tuple
    _SLAVE = fmi3.FMU3Slave

    def fmi3InstantiateCoSimulation(self, event_mode_used: bool) -> None:
        def on_log(env: Any, status: int, category: bytes, message: bytes) -> None:
            self._log(status, category, message)

        self._log_c = fmi3.fmi3LogMessageCallback(on_log)  # keep alive
        self._intermediate_c = fmi3.fmi3IntermediateUpdateCallback()  # NULL: not used
        self._required = (ctypes.c_uint32 * 0)()
        logging_on, categories = self._categories_to_enable()
        resources = str(self.unzipdir / "resources") + "/"
        h = self.dll.fmi3InstantiateCoSimulation(
            self.name.encode(),
            self.description.instantiation_token.encode(),
            resources.encode(),
            False,  # visible
            logging_on,
            event_mode_used,
            False,  # earlyReturnAllowed
            self._required,
            0,
            None,
            self._log_c,
            self._intermediate_c,
        )
        self._instantiated("fmi3InstantiateCoSimulation", h, categories)
        # flags written by fmi3UpdateDiscreteStates / fmi3DoStep, allocated once
        self.need_update = ctypes.c_bool()
        self.terminate_requested = ctypes.c_bool()
        self.nominals_changed = ctypes.c_bool()
        self.values_changed = ctypes.c_bool()
        self.next_event_defined = ctypes.c_bool()
        self.next_event_time = ctypes.c_double()
        self.event_handling_needed = ctypes.c_bool()
        self.early_return = ctypes.c_bool()
        self.last_successful_time = ctypes.c_double()
        self.update_args = (
            self.handle,
            ctypes.byref(self.need_update),
            ctypes.byref(self.terminate_requested),
            ctypes.byref(self.nominals_changed),
            ctypes.byref(self.values_changed),
            ctypes.byref(self.next_event_defined),
            ctypes.byref(self.next_event_time),
        )
        self.step_flags = (
            ctypes.byref(self.event_handling_needed),
            ctypes.byref(self.terminate_requested),
            ctypes.byref(self.early_return),
            ctypes.byref(self.last_successful_time),
        )

    def fmi3EnterInitializationMode(self, start_time: float, stop_time: float | None) -> None:
        self.initialized = True
        self._check(
            "fmi3EnterInitializationMode",
            self.dll.fmi3EnterInitializationMode(
                self.handle, False, 0.0, start_time, stop_time is not None, stop_time or 0.0
            ),
        )

    def fmi3ExitInitializationMode(self) -> None:
        self._check("fmi3ExitInitializationMode", self.dll.fmi3ExitInitializationMode(self.handle))

    def clock_activation(self, clocks: Sequence[int]) -> Transfer:
        """A prebuilt ``fmi3SetClock(..., true)`` for the given input clocks."""
        n = len(clocks)
        vrs = (ctypes.c_uint32 * n)(*clocks)
        values = (ctypes.c_bool * n)(*([True] * n))
        func = self.raw("fmi3SetClock")
        args = (self.handle, vrs, ctypes.c_size_t(n), values)
        return Transfer(self, "fmi3SetClock", func, args, values, ())

    def check_step_flags(self, tick: int | None) -> None:
        if self.terminate_requested.value:
            raise self.terminated("fmi3DoStep", tick or 0)
        if self.early_return.value:
            raise self.error("fmi3DoStep", 0, tick, "returned early (earlyReturnAllowed = false)")

    def _terminate(self) -> int:
        return int(self.dll.fmi3Terminate(self.handle))

    def _free_instance(self) -> None:
        self.dll.fmi3FreeInstance(self.handle)


def open_fmu(
    name: str,
    description: FmuDescription,
    fmu_path: Path,
    *,
    debug_logging: bool = False,
    tick_length: float = 0.0,
) -> FmuInstance:
    """Unpack and load the FMU for component ``name`` (not yet instantiated)."""
    cls = Fmi3Instance if description.fmi_version == 3 else Fmi2Instance
    return cls(name, description, fmu_path, debug_logging=debug_logging, tick_length=tick_length)


def _text(b: bytes | None) -> str:
    if b is None:
        return ""
    return b.decode("utf-8", errors="replace")
