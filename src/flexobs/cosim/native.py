"""The native engine: the tick loop compiled to C (``Master.run(engine="native")``).

Python still does everything but the ticks: fmpy loads the FMUs, :class:`~.master.Master`
instantiates, parameterises and initialises them and builds the plan of the run
(:class:`~.plan.Plan`: the batched get/set transfers with their ctypes value-reference and
value arrays, the copies along the connections, the recorders into preallocated numpy arrays).
This module hands that very plan to a small C loop (``native_loop.c``) as raw pointers -- the
FMI function pointers fmpy resolved (``ctypes.cast(dll.fmi3DoStep, c_void_p)``), the instance
handles, the addresses of the ctypes buffers -- and the loop runs the ticks in the Python
loop's order (:mod:`.loop`):

* FMI 3 with input clocks: ``[k > 0: fmi3EnterEventMode] -> fmi3SetClock``;
* the exchange in schedule order (copies into an input buffer, then its ``fmi*Set*``; or an
  ``fmi*Get*``), the extra gets for recording, the recorders;
* ``fmi3UpdateDiscreteStates`` (repeated while the FMU asks, at most 100 times)
  ``-> fmi3EnterStepMode``; ``fmi3DoStep(t_k, h)`` for every FMI 3 FMU, then
  ``fmi2DoStep(t_k, h)`` for every FMI 2 FMU; t_k = t0 + k * Ts, h = period * Ts, and an FMU
  of period m > 1 is set, read and stepped at the ticks k = j * m only (:mod:`.plan`).

Because the buffers, the order and the arithmetic (a copy is a copy; an affine connection is
``x * factor + offset`` in double, compiled without fused multiply-add) are the Python loop's,
the results are the same bit for bit; ``tests/test_native.py`` checks it.  A status worse than
Warning, a request to terminate, an early return or too many event iterations stops the loop;
the C side returns the tick, the FMU, the call and the status, and Python raises the same
:class:`~flexobs.errors.FMUError` as its own loop (with the FMU's log).  The FMUs' logger
callbacks run in Python as before (ctypes releases the GIL around the C loop and the callbacks
take it back), and the FMUs are freed by the master in any case.

The loop runs in chunks of :data:`CHUNK` ticks, so that the progress bar moves and Ctrl-C is
seen between chunks.

Building: at first use the C file is compiled with the system compiler and the flags of
:mod:`flexobs.toolchain` (the FMUs' own) against the FMI headers of the installed fmpy into
``native/`` in the user's cache folder (``$FLEXOBS_CACHE_DIR``, else
``$XDG_CACHE_HOME/flexobs``, else ``~/.cache/flexobs``), under a name that hashes the source,
the flags, the compiler's version and the headers; later runs load the cached library.
:func:`build_native` does it explicitly.

Not supported (refused with an :class:`~flexobs.errors.FMUError` before the run starts):
String variables in the exchange or the recording (the Python engine handles them) and copies
the Python engine would refuse at run time too (a float into an integer input).  pythonfmu
FMUs are ordinary FMI 2 shared libraries and do run natively, but their Python slaves dominate
the cost, so the native engine gains little on them.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexobs import toolchain
from flexobs.cosim.hierarchy import MappedSource
from flexobs.cosim.plan import MAX_EVENT_ITERATIONS, Plan
from flexobs.cosim.progress import Progress
from flexobs.errors import FMUError

if TYPE_CHECKING:
    from flexobs.cosim.fmu import Transfer

__all__ = ["CHUNK", "ENGINE", "SOURCE", "NativeEngine", "NativeRun", "build_native"]

#: the C loop
SOURCE = Path(__file__).with_name("native_loop.c")

#: ticks per call of the C loop (progress and Ctrl-C between calls)
CHUNK = 4096

_HEADERS = ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h", "fmi3FunctionTypes.h",
            "fmi3PlatformTypes.h")  # fmt: skip

# element type codes (native_loop.c: NL_F64 ...)
_F64, _F32, _I8, _U8, _I16, _U16, _I32, _U32, _I64, _U64, _BOOL = range(11)
_CTYPE_CODES: dict[Any, int] = {
    ctypes.c_double: _F64,
    ctypes.c_float: _F32,
    ctypes.c_int8: _I8,
    ctypes.c_uint8: _U8,
    ctypes.c_int16: _I16,
    ctypes.c_uint16: _U16,
    ctypes.c_int32: _I32,
    ctypes.c_uint32: _U32,
    ctypes.c_int64: _I64,
    ctypes.c_uint64: _U64,
    ctypes.c_bool: _BOOL,
}
_NUMPY_CODES = {
    np.dtype(np.float64): _F64,
    np.dtype(np.int64): _I64,
    np.dtype(np.bool_): _BOOL,
}
_FLOATS = (_F64, _F32)
# get/set function kinds (native_loop.c: transfer())
_API3 = {
    "Float64": _F64,
    "Float32": _F32,
    "Int8": _I8,
    "UInt8": _U8,
    "Int16": _I16,
    "UInt16": _U16,
    "Int32": _I32,
    "UInt32": _U32,
    "Int64": _I64,
    "UInt64": _U64,
    "Boolean": _BOOL,
}
_API2 = {"Real": 100, "Integer": 101, "Boolean": 102}

# calls and reasons (native_loop.c)
_ENTER_EVENT_MODE, _SET_CLOCK, _TRANSFER, _RECORD_GET = 1, 2, 3, 4
_UPDATE, _ENTER_STEP_MODE, _DO_STEP3, _DO_STEP2 = 5, 6, 7, 8
_STATUS, _TERMINATE, _EARLY_RETURN, _EVENT_ITERATIONS, _BAD_PLAN = 1, 2, 3, 4, 5

_p = ctypes.c_void_p
_i32 = ctypes.c_int32

#: the flags an FMI 3 FMU writes in fmi3UpdateDiscreteStates / fmi3DoStep: ctypes objects of
#: the instance (:class:`~.fmu.Fmi3Instance`), pointed to by the NlFmu fields of the same name
_FLAGS = (
    "need_update",
    "terminate_requested",
    "nominals_changed",
    "values_changed",
    "next_event_defined",
    "event_handling_needed",
    "early_return",
    "next_event_time",
    "last_successful_time",
)


class _Fmu(ctypes.Structure):
    _fields_ = [
        ("version", _i32),
        ("clocked", _i32),
        ("instance", _p),
        ("enter_event_mode", _p),
        ("set_clock", _p),
        ("update_discrete_states", _p),
        ("enter_step_mode", _p),
        ("do_step", _p),
        ("clock_vrs", _p),
        ("n_clocks", ctypes.c_size_t),
        ("clock_values", _p),
        *((flag, _p) for flag in _FLAGS),
        ("n_slow", _i32),
        ("slow_periods", _p),
        ("slow_vrs", _p),
        ("period", ctypes.c_int64),
        ("last_start", ctypes.c_int64),
        ("step", ctypes.c_double),
    ]


class _Transfer(ctypes.Structure):
    _fields_ = [
        ("api", _i32),
        ("set", _i32),
        ("fmu", _i32),
        ("fn", _p),
        ("instance", _p),
        ("vrs", _p),
        ("n", ctypes.c_size_t),
        ("values", _p),
        ("first_copy", _i32),
        ("n_copies", _i32),
        ("watch_code", _i32),
    ]


class _Copy(ctypes.Structure):
    _fields_ = [
        ("dst", _p),
        ("src", _p),
        ("dst_type", _i32),
        ("src_type", _i32),
        ("src_is_samples", _i32),
        ("affine", _i32),
        ("factor", ctypes.c_double),
        ("offset", ctypes.c_double),
    ]


class _Record(ctypes.Structure):
    _fields_ = [("out", _p), ("src", _p), ("out_type", _i32), ("src_type", _i32)]


class _PlanStruct(ctypes.Structure):
    _fields_ = [
        ("ts", ctypes.c_double),
        ("t0", ctypes.c_double),
        ("max_event_iterations", _i32),
        ("n_fmus", _i32),
        ("fmus", ctypes.POINTER(_Fmu)),
        ("n_exchange", _i32),
        ("exchange", ctypes.POINTER(_Transfer)),
        ("n_record_gets", _i32),
        ("record_gets", ctypes.POINTER(_Transfer)),
        ("copies", ctypes.POINTER(_Copy)),
        ("n_records", _i32),
        ("records", ctypes.POINTER(_Record)),
        ("profile", ctypes.POINTER(ctypes.c_double)),
        ("watch", _p),
        ("watch_codes", ctypes.c_int64 * 9),
    ]


class _Error(ctypes.Structure):
    _fields_ = [
        ("tick", ctypes.c_int64),
        ("fmu", _i32),
        ("call", _i32),
        ("op", _i32),
        ("status", _i32),
        ("reason", _i32),
    ]


_STRUCTS = (_PlanStruct, _Fmu, _Transfer, _Copy, _Record, _Error)  # flexobs_native_sizeof order

# ------------------------------------------------------------------------------- building


def _headers_dir() -> Path:
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in _HEADERS if not (path / h).is_file()]
    if missing:
        raise FMUError(f"native engine: {path} lacks the FMI headers {', '.join(missing)}")
    return path


def build_native(directory: str | os.PathLike[str] | None = None, *, force: bool = False) -> Path:
    """Compile ``native_loop.c`` into ``directory`` (default ``native/`` in the user's cache
    folder, :func:`flexobs.toolchain.cache_dir`) unless an identical build is there; returns the
    shared library's path."""
    try:
        compiler = toolchain.find_compiler()
    except FMUError as e:
        raise FMUError(f"native engine: {e}, or use engine='python'") from None
    cc = compiler.path
    headers = _headers_dir()
    digest = hashlib.sha256()
    for part in (
        SOURCE.read_bytes(),
        " ".join(toolchain.COMPILE_FLAGS).encode(),
        compiler.version.encode(),
    ):
        digest.update(part)
        digest.update(b"\0")
    for h in _HEADERS:
        digest.update((headers / h).read_bytes())
    ext = ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" else ".so"
    out_dir = Path(directory) if directory is not None else toolchain.cache_dir() / "native"
    lib = out_dir / f"flexobs_native-{digest.hexdigest()[:20]}{ext}"
    try:
        toolchain.private_dir(out_dir)
    except FMUError as e:
        raise FMUError(f"native engine: {e}") from None
    # the library is loaded into this process: only an intact build of ours is reused
    if not force and toolchain.cache_load(lib) is not None:
        return lib
    try:
        fd, tmp = tempfile.mkstemp(prefix=".flexobs_native-", suffix=ext, dir=out_dir)
        os.close(fd)
    except OSError as e:
        raise FMUError(f"native engine: cannot write to {out_dir}: {e}") from None
    cmd = [cc, *toolchain.COMPILE_FLAGS, f"-I{headers}", str(SOURCE), "-o", tmp]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if r.returncode != 0:
            raise FMUError(
                f"native engine: compiling {SOURCE.name} failed (exit status {r.returncode}):\n"
                f"{(r.stderr or r.stdout).strip()}"
            )
        toolchain.cache_store(lib, Path(tmp).read_bytes())  # atomic, with the digest of its bytes
    except (OSError, subprocess.SubprocessError) as e:
        raise FMUError(f"native engine: running {cc} failed: {e}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return lib


@functools.lru_cache(maxsize=1)
def _library() -> ctypes.CDLL:
    lib = ctypes.CDLL(str(build_native()))
    lib.flexobs_native_sizeof.argtypes = [ctypes.c_int]
    lib.flexobs_native_sizeof.restype = ctypes.c_size_t
    for i, s in enumerate(_STRUCTS):
        size = lib.flexobs_native_sizeof(i)
        if size != ctypes.sizeof(s):
            raise FMUError(
                f"native engine: {s.__name__} is {ctypes.sizeof(s)} bytes in Python but "
                f"{size} in native_loop.c (the two must be edited together)"
            )
    f = lib.flexobs_native_run
    f.argtypes = [
        ctypes.POINTER(_PlanStruct),
        ctypes.c_int64,
        ctypes.c_int64,
        ctypes.POINTER(_Error),
    ]
    f.restype = ctypes.c_int
    return lib


# ----------------------------------------------------------------------------------- plan


def _address(func: Any) -> int:
    return int(ctypes.cast(func, ctypes.c_void_p).value or 0)


def _element(array: Any, index: int) -> tuple[int, int]:
    """(address, type code) of element ``index`` of a ctypes array."""
    return ctypes.addressof(array) + index * ctypes.sizeof(array._type_), _CTYPE_CODES[array._type_]


class _NativePlan:
    """The C mirror of one :class:`~.plan.Plan`; keeps every buffer it points to alive."""

    def __init__(self, plan: Plan):
        from flexobs.cosim.isolation import call_code

        self.instances = plan.instances
        index = {id(inst): i for i, inst in enumerate(self.instances)}
        self.keep: list[Any] = []

        # FMUs, in the plan's order (the order of every per-FMU phase)
        fmus = (_Fmu * len(plan.fmus))()
        for f, calls in zip(fmus, plan.fmus, strict=True):
            inst = calls.instance
            f.version = inst.fmi_version
            f.instance = inst.handle.value if inst.handle is not None else None
            f.do_step = _address(calls.do_step)
            f.period, f.last_start = calls.period, calls.last_start
            f.step = calls.period * plan.tick  # the Python loop's double
            if calls.clocked:
                tr = calls.set_clock
                f.clocked = 1
                f.enter_event_mode = _address(calls.enter_event_mode)
                f.set_clock = _address(tr.func)
                f.update_discrete_states = _address(calls.update_discrete_states)
                f.enter_step_mode = _address(calls.enter_step_mode)
                vrs, count, values = tr.args[1], tr.args[2], tr.args[3]
                f.clock_vrs = ctypes.addressof(vrs)
                f.n_clocks = count.value
                f.clock_values = ctypes.addressof(values)
                if calls.slow_clocks:  # one vr each; activated with the same `true` value
                    periods = (ctypes.c_int64 * len(calls.slow_clocks))(
                        *(m for m, _ in calls.slow_clocks)
                    )
                    slow = (ctypes.c_uint32 * len(calls.slow_clocks))(
                        *(tr.args[1][0] for _, tr in calls.slow_clocks)
                    )
                    self.keep += [periods, slow]
                    f.n_slow = len(calls.slow_clocks)
                    f.slow_periods = ctypes.addressof(periods)
                    f.slow_vrs = ctypes.addressof(slow)
            if inst.fmi_version == 3:
                for flag in _FLAGS:
                    setattr(f, flag, ctypes.addressof(getattr(inst, flag)))
        self.fmus = fmus

        # input_override samples: the copies read them from the feeds' one-element buffers,
        # the C loop from the samples themselves
        samples: dict[int, np.ndarray] = {}
        for feed in plan.override_feeds:
            a = np.ascontiguousarray(feed.samples)
            if a.dtype not in _NUMPY_CODES:
                raise FMUError(f"native engine: input_override samples of dtype {a.dtype}")
            self.keep.append(a)
            samples[id(feed.buffer)] = a

        copies: list[_Copy] = []

        def source(src: Any, si: int) -> tuple[int, int, int]:
            if isinstance(src, MappedSource):
                raise FMUError(
                    "native engine: a connection with a mapping transformation (SSC) is not "
                    "run natively; use engine='python'"
                )
            if id(src) in samples:
                a = samples[id(src)]
                return a.ctypes.data, _NUMPY_CODES[a.dtype], 1
            return (*_element(src, si), 0)

        def add_copy(tr: Transfer, dst: Any, di: int, src: Any, si: int, affine: Any) -> None:
            d_addr, d_type = _element(dst, di)
            s_addr, s_type, is_samples = source(src, si)
            float_result = affine is not None or s_type in _FLOATS
            if float_result and d_type not in _FLOATS and d_type != _BOOL:
                var = tr.variables[di]
                raise FMUError(
                    f"native engine: FMU {tr.instance.name}: {var.name} ({var.type}) would be "
                    f"set from a floating-point value; the Python engine refuses that as well"
                )
            c = _Copy(dst=d_addr, src=s_addr, dst_type=d_type, src_type=s_type)
            c.src_is_samples = is_samples
            if affine is not None:
                c.affine = 1
                c.factor, c.offset = float(affine[0]), float(affine[1])
            copies.append(c)

        def transfer(tr: Transfer, first: int, count: int) -> _Transfer:
            direction, suffix = tr.call[4:7], tr.call[7:]  # "fmi3GetFloat64": "Get", "Float64"
            api = (_API3 if tr.instance.fmi_version == 3 else _API2).get(suffix)
            if api is None or tr.values._type_ not in _CTYPE_CODES:
                names = ", ".join(v.name for v in tr.variables)
                raise FMUError(
                    f"native engine: FMU {tr.instance.name}: {tr.call} ({names}) is not "
                    f"supported natively; use engine='python'"
                )
            if len(tr.values) != tr.args[2].value:  # nValues != nValueReferences: an array
                raise FMUError(
                    f"native engine: FMU {tr.instance.name}: the array {tr.variables[0].name} is "
                    f"recorded by the Python engine only; use engine='python'"
                )
            t = _Transfer(api=api, set=int(direction == "Set"), fmu=index[id(tr.instance)])
            t.fn = _address(tr.func)
            t.instance = tr.args[0].value
            t.vrs = ctypes.addressof(tr.args[1])
            t.n = tr.args[2].value
            t.values = ctypes.addressof(tr.values)
            t.first_copy, t.n_copies = first, count
            t.watch_code = call_code(tr.call)
            return t

        self.exchange_transfers: list[Transfer] = []
        exchange: list[_Transfer] = []
        for tr, plain, affine in plan.exchange:
            first = len(copies)
            for dst, di, src, si in plain:
                add_copy(tr, dst, di, src, si, None)
            for dst, di, src, si, fa, of in affine:
                add_copy(tr, dst, di, src, si, (fa, of))
            exchange.append(transfer(tr, first, len(copies) - first))
            self.exchange_transfers.append(tr)
        self.record_transfers: list[Transfer] = list(plan.record_gets)
        record_gets = [transfer(tr, 0, 0) for tr in self.record_transfers]

        records: list[_Record] = []
        for out, src, si in plan.recorders:
            if not (isinstance(out, np.ndarray) and out.flags.c_contiguous):
                raise FMUError("native engine: a record array is not a contiguous numpy array")
            s_addr, s_type = _element(src, si)
            records.append(
                _Record(out=out.ctypes.data, src=s_addr, out_type=_NUMPY_CODES[out.dtype],
                        src_type=s_type)
            )  # fmt: skip

        def array(cls: Any, items: Sequence[Any]) -> Any:
            a = (cls * max(1, len(items)))(*items)
            self.keep.append(a)
            return a

        self.exchange = array(_Transfer, exchange)
        self.record_gets = array(_Transfer, record_gets)
        self.copies = array(_Copy, copies)
        self.records = array(_Record, records)
        self.struct = _PlanStruct(
            ts=plan.tick,
            t0=plan.start_time,
            max_event_iterations=MAX_EVENT_ITERATIONS,
            n_fmus=len(self.instances),
            fmus=self.fmus,
            n_exchange=len(exchange),
            exchange=self.exchange,
            n_record_gets=len(record_gets),
            record_gets=self.record_gets,
            copies=self.copies,
            n_records=len(records),
            records=self.records,
        )
        if plan.watch is not None:  # an isolated run (.isolation): [tick, fmu, call code]
            if plan.watch.dtype != np.int64 or not plan.watch.flags.c_contiguous:
                raise FMUError("native engine: the watch must be a contiguous int64 array")
            self.keep.append(plan.watch)
            self.struct.watch = plan.watch.ctypes.data
            names = {_ENTER_EVENT_MODE: "fmi3EnterEventMode", _SET_CLOCK: "fmi3SetClock",
                     _UPDATE: "fmi3UpdateDiscreteStates", _ENTER_STEP_MODE: "fmi3EnterStepMode",
                     _DO_STEP3: "fmi3DoStep", _DO_STEP2: "fmi2DoStep"}  # fmt: skip
            for call, name in names.items():
                self.struct.watch_codes[call] = call_code(name)

    def error(self, e: _Error) -> FMUError:
        """The FMUError the Python loop raises for the same failure."""
        k, status, call = int(e.tick), int(e.status), int(e.call)
        if call in (_TRANSFER, _RECORD_GET):
            tr = (self.exchange_transfers if call == _TRANSFER else self.record_transfers)[e.op]
            if e.reason == _BAD_PLAN:
                return FMUError(f"native engine: bad plan for {tr.call} of {tr.instance.name}")
            return tr.instance.error(tr.call, status, k)
        inst = self.instances[e.fmu]
        name = {
            _ENTER_EVENT_MODE: "fmi3EnterEventMode",
            _SET_CLOCK: "fmi3SetClock",
            _UPDATE: "fmi3UpdateDiscreteStates",
            _ENTER_STEP_MODE: "fmi3EnterStepMode",
            _DO_STEP3: "fmi3DoStep",
            _DO_STEP2: "fmi2DoStep",
        }.get(call, f"call {call}")
        if e.reason == _STATUS:
            return (
                inst.step_error(name, status, k)
                if call == _DO_STEP2
                else inst.error(name, status, k)
            )
        if e.reason == _TERMINATE:
            return inst.terminated(name, k)
        if e.reason == _EARLY_RETURN:
            return inst.error(name, 0, k, "returned early (earlyReturnAllowed = false)")
        if e.reason == _EVENT_ITERATIONS:
            return inst.error(
                name,
                0,
                k,
                f"still needs updates after {MAX_EVENT_ITERATIONS} event iterations",
            )
        return FMUError(
            f"native engine: {name} of {inst.name} stopped the loop (reason {e.reason})"
        )


class NativeRun:
    """A prepared native run: :meth:`run` executes the ticks (the caller frees the FMUs).

    With ``profile=True`` every FMI call is timed (two CLOCK_MONOTONIC reads per call, so the
    run is slower), and :attr:`profile` holds ns per tick spent inside each component's FMI
    calls and, under ``"(master)"``, the rest of the loop (copies, recording, dispatch); the
    timer's own cost, measured at the start of each chunk as the time of an empty timed call,
    is taken off every call and reported under ``"(timer per call)"``.
    """

    def __init__(
        self,
        lib: ctypes.CDLL,
        plan: _NativePlan,
        n: int,
        progress: bool | None,
        *,
        profile: bool = False,
    ) -> None:
        self.lib, self.plan, self.n, self.progress = lib, plan, n, progress
        self._acc = (ctypes.c_double * (2 * len(plan.instances) + 2))() if profile else None
        self.profile: dict[str, float] | None = None

    def run(self) -> None:
        err = _Error()
        run = self.lib.flexobs_native_run
        self.plan.struct.profile = self._acc  # None: a NULL pointer
        struct = ctypes.byref(self.plan.struct)
        bar = Progress(self.n, self.progress)
        try:
            k = 0
            while k < self.n:
                k1 = min(self.n, k + CHUNK)
                if run(struct, k, k1, ctypes.byref(err)):
                    raise self.plan.error(err)
                k = k1
                bar.update(k)
        finally:
            bar.close()
        if self._acc is not None:
            m = len(self.plan.instances)
            acc, timer = list(self._acc), self._acc[2 * m + 1]
            inside = [(acc[i] - acc[m + i] * timer) / self.n for i in range(m)]
            self.profile = {inst.name: inside[i] for i, inst in enumerate(self.plan.instances)}
            calls = sum(acc[m : 2 * m]) / self.n
            # each timed call costs two clock reads, one inside its interval, one outside
            self.profile["(master)"] = acc[2 * m] / self.n - sum(inside) - 2 * calls * timer
            self.profile["(timer per call)"] = timer


class NativeEngine:
    """The tick loop in C (see the module docstring)."""

    name = "native"
    profiles = True

    def load(self) -> None:
        """Compile the loop (first use) and load it, before any FMU is instantiated."""
        _library()

    def prepare(self, plan: Plan, *, progress: bool | None, profile: bool = False) -> NativeRun:
        """The C mirror of ``plan`` (checks what the native loop supports)."""
        return NativeRun(_library(), _NativePlan(plan), plan.n, progress, profile=profile)


#: the engine this module provides (:func:`.engines.get_engine`)
ENGINE = NativeEngine()
