"""Hostile FMU states and dead instance handles (issue 14, reliability of the C FMUs).

- A restored state must pass the checks a parameter set passes, plus its own invariants, or be
  refused with Error: for each native FMU, FMI 3 and FMI 2, a state serialized after a few ticks
  has every 4-byte field of its bytes overwritten (one field at a time) with hostile values and
  seeded random ones; each blob is deserialized, restored and stepped a few ticks, then the good
  state is restored again.  Nothing may crash, and afterwards the instance still replays the good
  state's future bit for bit.
- Freeing an instance twice, or calling any function on a freed handle, returns Error (void
  functions: nothing) without touching the freed memory or its callbacks.

Each case runs in a child process (this file run as a script), so that a crash fails the test
with the field, value and phase it died in instead of killing pytest.
"""

from __future__ import annotations

import ctypes
import json
import mmap
import os
import random
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

NAMES = ("Excitation", "Plant", "Observer", "DisturbanceObserver")
VERSIONS = (3, 2)
TS = 0.0004
VR_TIME, VR_TICK = 0, 1
HEADER = 24  # bytes before the FmuState copy in a serialized state (fmus/common/fmu_state.c)
TICKS_BEFORE = 5  # ticks run before the state is taken
TICKS_AFTER = 2  # ticks stepped after each accepted restore
#: written over one 4-byte field at a time: zero, a small count, the int32 extremes, -1, the high
#: words of NaN and of -inf (so that the double they belong to becomes NaN / -inf)
HOSTILE = (0x00000000, 0x00000010, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0x7FF80000, 0xFFF00000)
N_RANDOM = 1  # plus this many seeded random words per field
SEED = 14
PHASES = ("setup", "deserialize", "set state", "step", "restore the good state", "final check")
OK, ERROR = 0, 3  # fmi2OK / fmi3OK, fmi2Error / fmi3Error

# ------------------------------------------------------------------------------------------------
# a raw ctypes driver (no fmpy wrappers: they raise on Error and cost ~10x per call)
# ------------------------------------------------------------------------------------------------

c_void_pp = ctypes.POINTER(ctypes.c_void_p)
LOG3 = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
LOG2 = ctypes.CFUNCTYPE(
    None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p
)


class Callbacks2(ctypes.Structure):
    _fields_ = [
        ("logger", LOG2),
        ("allocateMemory", ctypes.c_void_p),  # NULL: the FMU uses calloc/free
        ("freeMemory", ctypes.c_void_p),
        ("stepFinished", ctypes.c_void_p),
        ("componentEnvironment", ctypes.c_void_p),
    ]


def _library(directory: Path, identifier: str, version: int) -> ctypes.CDLL:
    folder = "x86_64-linux" if version == 3 else "linux64"
    return ctypes.CDLL(str(directory / "binaries" / folder / f"{identifier}.so"))


class Raw:
    """One instance of an extracted native FMU, called through its C API directly."""

    def __init__(self, directory: str, version: int, env: int = 1) -> None:
        from fmpy import read_model_description

        self.dir = Path(directory)
        self.version = version
        md = read_model_description(str(self.dir))
        self.token = md.guid.encode()
        self.lib = _library(self.dir, md.coSimulation.modelIdentifier, version)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.inputs = [
            v.valueReference
            for v in md.modelVariables
            if v.causality == "input" and v.type in ("Float64", "Real")
        ]
        self.outputs = [
            v.valueReference
            for v in md.modelVariables
            if v.causality == "output" and v.type in ("Float64", "Real")
        ]
        self.messages: list[tuple[int | None, str]] = []  # (environment, message)
        self._alive: list = []  # the callbacks of every instance made, kept referenced
        self._prototypes()
        self.env = env
        self.instance = self.instantiate(env)

    def _prototypes(self) -> None:
        p = f"fmi{self.version}"
        L, vp, i, d, sz = self.lib, ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_size_t
        b = ctypes.c_bool if self.version == 3 else ctypes.c_int
        u32p = ctypes.POINTER(ctypes.c_uint32)
        dp = ctypes.POINTER(ctypes.c_double)
        bp = ctypes.POINTER(b)
        u8p = ctypes.POINTER(ctypes.c_uint8)
        sig = {
            "GetFMUState" if self.version == 3 else "GetFMUstate": [vp, c_void_pp],
            "SetFMUState" if self.version == 3 else "SetFMUstate": [vp, vp],
            "FreeFMUState" if self.version == 3 else "FreeFMUstate": [vp, c_void_pp],
            "SerializedFMUStateSize" if self.version == 3 else "SerializedFMUstateSize": [
                vp,
                vp,
                ctypes.POINTER(sz),
            ],
            "SerializeFMUState" if self.version == 3 else "SerializeFMUstate": [vp, vp, u8p, sz],
            "DeserializeFMUState" if self.version == 3 else "DeSerializeFMUstate": [
                vp,
                u8p,
                sz,
                c_void_pp,
            ],
            "ExitInitializationMode": [vp],
            "Reset": [vp],
            "Terminate": [vp],
            "SetDebugLogging": [vp, b, sz, ctypes.POINTER(ctypes.c_char_p)],
        }
        if self.version == 3:
            sig |= {
                "InstantiateCoSimulation": [
                    ctypes.c_char_p,
                    ctypes.c_char_p,
                    ctypes.c_char_p,
                    b,
                    b,
                    b,
                    b,
                    u32p,
                    sz,
                    vp,
                    LOG3,
                    vp,
                ],
                "EnterInitializationMode": [vp, b, d, d, b, d],
                "EnterEventMode": [vp],
                "SetClock": [vp, u32p, sz, bp],
                "SetFloat64": [vp, u32p, sz, dp, sz],
                "GetFloat64": [vp, u32p, sz, dp, sz],
                "UpdateDiscreteStates": [vp, bp, bp, bp, bp, bp, dp],
                "EnterStepMode": [vp],
                "DoStep": [vp, d, d, b, bp, bp, bp, dp],
                "FreeInstance": [vp],
            }
        else:
            sig |= {
                "Instantiate": [
                    ctypes.c_char_p,
                    i,
                    ctypes.c_char_p,
                    ctypes.c_char_p,
                    ctypes.POINTER(Callbacks2),
                    b,
                    b,
                ],
                "SetupExperiment": [vp, b, d, d, b, d],
                "EnterInitializationMode": [vp],
                "SetReal": [vp, u32p, sz, dp],
                "GetReal": [vp, u32p, sz, dp],
                "GetRealStatus": [vp, i, dp],
                "DoStep": [vp, d, d, b],
                "FreeInstance": [vp],
            }
        self.f = {}
        for name, args in sig.items():
            fn = getattr(L, p + name)
            fn.argtypes = args
            fn.restype = i
            if name.startswith("Instantiate"):
                fn.restype = vp
            elif name == "FreeInstance":
                fn.restype = None
            self.f[name.replace("FMUstate", "FMUState").replace("DeSerialize", "Deserialize")] = fn
        n_in, n_out = max(len(self.inputs), 1), max(len(self.outputs), 1)
        self.in_vrs = (ctypes.c_uint32 * n_in)(*self.inputs)
        self.in_values = (ctypes.c_double * n_in)(*[0.3] * len(self.inputs))
        self.out_vrs = (ctypes.c_uint32 * n_out)(*self.outputs)
        self.out_values = (ctypes.c_double * n_out)()
        self.tick_vr = (ctypes.c_uint32 * 1)(VR_TICK)
        self.time_vr = (ctypes.c_uint32 * 1)(VR_TIME)
        self.true = (ctypes.c_bool * 1)(True)
        self.flags = [ctypes.c_bool() for _ in range(8)]
        self.flag_refs = [ctypes.byref(x) for x in self.flags]
        self.real = ctypes.c_double()
        self.real_ref = ctypes.byref(self.real)

    def instantiate(self, env: int) -> int | None:
        if self.version == 3:
            log = LOG3(lambda e, status, cat, msg: self.messages.append((e, msg.decode())))
            self._alive.append(log)
            return self.f["InstantiateCoSimulation"](
                b"fuzz", self.token, None, False, False, True, False, None, 0, env, log, None
            )
        cb = Callbacks2()
        cb.logger = LOG2(lambda e, name, status, cat, msg: self.messages.append((e, msg.decode())))
        cb.componentEnvironment = env
        self._alive.append(cb)
        return self.f["Instantiate"](b"fuzz", 1, self.token, None, ctypes.byref(cb), False, False)

    def initialize(self, instance: int | None = None, start: float = 0.0) -> None:
        inst = self.instance if instance is None else instance
        if self.version == 3:
            assert self.f["EnterInitializationMode"](inst, False, 0.0, start, False, 0.0) == OK
        else:
            assert self.f["SetupExperiment"](inst, False, 0.0, start, False, 0.0) == OK
            assert self.f["EnterInitializationMode"](inst) == OK
        assert self.f["ExitInitializationMode"](inst) == OK

    def time(self) -> float | None:
        if self.version == 3:
            st = self.f["GetFloat64"](self.instance, self.time_vr, 1, self.real_ref, 1)
        else:  # fmi2LastSuccessfulTime
            st = self.f["GetRealStatus"](self.instance, 2, self.real_ref)
        return self.real.value if st == OK else None

    def tick(self, first: bool = False, t: float | None = None) -> int:
        """One tick from time t (default: the FMU's own time) as ARCHITECTURE Sec. 4 has it;
        the first failing status, else OK."""
        f, inst, ni, no = self.f, self.instance, len(self.inputs), len(self.outputs)
        t = self.time() if t is None else t
        if t is None:
            return ERROR
        if self.version == 3:
            fl = self.flag_refs
            return (
                (OK if first else f["EnterEventMode"](inst))
                or f["SetClock"](inst, self.tick_vr, 1, self.true)
                or f["SetFloat64"](inst, self.in_vrs, ni, self.in_values, ni)
                or f["GetFloat64"](inst, self.out_vrs, no, self.out_values, no)
                or f["UpdateDiscreteStates"](inst, *fl[:5], self.real_ref)
                or f["EnterStepMode"](inst)
                or f["DoStep"](inst, t, TS, True, *fl[5:8], self.real_ref)
            )
        return (
            f["SetReal"](inst, self.in_vrs, ni, self.in_values)
            or f["GetReal"](inst, self.out_vrs, no, self.out_values)
            or f["DoStep"](inst, t, TS, True)
        )

    def get_state(self, state: ctypes.c_void_p | None = None) -> ctypes.c_void_p:
        state = state or ctypes.c_void_p()
        assert self.f["GetFMUState"](self.instance, ctypes.byref(state)) == OK
        return state

    def set_state(self, state: ctypes.c_void_p) -> int:
        return self.f["SetFMUState"](self.instance, state)

    def free_state(self, state: ctypes.c_void_p) -> None:
        assert self.f["FreeFMUState"](self.instance, ctypes.byref(state)) == OK

    def serialize(self, state: ctypes.c_void_p) -> bytes:
        size = ctypes.c_size_t()
        assert self.f["SerializedFMUStateSize"](self.instance, state, ctypes.byref(size)) == OK
        buf = (ctypes.c_uint8 * size.value)()
        assert self.f["SerializeFMUState"](self.instance, state, buf, size.value) == OK
        return bytes(buf)

    def deserialize(self, buf, state: ctypes.c_void_p) -> int:
        return self.f["DeserializeFMUState"](self.instance, buf, len(buf), ctypes.byref(state))

    def free(self) -> None:
        self.f["FreeInstance"](self.instance)


# ------------------------------------------------------------------------------------------------
# the child processes
# ------------------------------------------------------------------------------------------------


def _outputs_after_ticks(fmu: Raw, n: int) -> list[list[float]]:
    rows = []
    for _ in range(n):
        assert fmu.tick() == OK, fmu.messages[-3:]
        rows.append(list(fmu.out_values))
    return rows


def fuzz_child(directory: str, version: int, progress_path: str) -> dict:
    """Every 4-byte field x every hostile value; returns counts (the progress file tells a
    parent which mutation a crash happened in)."""
    with open(progress_path, "r+b") as fh:
        progress = mmap.mmap(fh.fileno(), 16)

    def mark(offset: int, value: int, phase: int) -> None:
        struct.pack_into("<iIi", progress, 0, offset, value, phase)

    mark(-1, 0, 0)
    fmu = Raw(directory, version)
    assert fmu.instance, fmu.messages
    fmu.initialize()
    for k in range(TICKS_BEFORE):
        assert fmu.tick(first=k == 0) == OK, fmu.messages
    good = fmu.get_state()
    blob = fmu.serialize(good)
    future = _outputs_after_ticks(fmu, TICKS_AFTER)
    assert fmu.set_state(good) == OK
    rng = random.Random(SEED)
    buf = (ctypes.c_uint8 * len(blob)).from_buffer_copy(blob)
    trial = ctypes.c_void_p()
    counts = dict(fields=len(blob) // 4, mutations=0, refused=0, restored=0, stepped=0)
    reasons: dict[str, int] = {}
    n_messages = 0
    for offset in range(0, len(blob) - 3, 4):
        (original,) = struct.unpack_from("<I", blob, offset)
        values = [*HOSTILE, *(rng.getrandbits(32) for _ in range(N_RANDOM))]
        for value in values:
            if value == original:
                continue
            counts["mutations"] += 1
            struct.pack_into("<I", buf, offset, value)
            mark(offset, value, 1)
            st = fmu.deserialize(buf, trial)
            if st == OK:
                mark(offset, value, 2)
                if fmu.set_state(trial) == OK:
                    counts["restored"] += 1
                    mark(offset, value, 3)
                    t = fmu.time()
                    for j in range(TICKS_AFTER if t is not None else 0):
                        if fmu.tick(t=t + j * TS) != OK:
                            break
                        counts["stepped"] += 1
            else:
                assert st == ERROR, st
                counts["refused"] += 1
                assert len(fmu.messages) > n_messages, "a refused state must log why"
                key = re.sub(r"[-+]?\b\d[\w.+-]*|nan|inf", "#", fmu.messages[-1][1])[:90]
                reasons[key] = reasons.get(key, 0) + 1
            mark(offset, value, 4)
            assert fmu.set_state(good) == OK, fmu.messages[-1]
            n_messages = len(fmu.messages)
        struct.pack_into("<I", buf, offset, original)
    mark(-1, 0, 5)
    # the refused and the accepted restores left nothing behind: the good state replays exactly
    assert _outputs_after_ticks(fmu, TICKS_AFTER) == future
    assert fmu.set_state(good) == OK
    assert fmu.serialize(fmu.get_state(trial)) == blob
    fmu.free_state(trial)
    fmu.free_state(good)
    fmu.free()
    counts["reasons"] = dict(sorted(reasons.items(), key=lambda kv: -kv[1])[:12])
    return counts


def handles_child(directory: str, version: int) -> dict:
    """Dead handles: every entry point refuses them, free is harmless twice, and several threads
    instantiating and freeing at once keep the registry consistent."""
    fmu = Raw(directory, version, env=7)
    other = fmu.instantiate(8)  # stays alive throughout
    assert other
    fmu.initialize(other)
    dead = fmu.instance
    fmu.initialize(dead)
    state = fmu.get_state()
    fmu.free_state(state)
    fmu.f["FreeInstance"](dead)
    fmu.f["FreeInstance"](dead)  # twice: harmless
    before = len(fmu.messages)
    refused = 0
    p = ctypes.c_void_p()
    if version == 3:
        calls = {
            "EnterInitializationMode": (dead, False, 0.0, 0.0, False, 0.0),
            "ExitInitializationMode": (dead,),
            "EnterEventMode": (dead,),
            "SetClock": (dead, fmu.tick_vr, 1, fmu.true),
            "GetFloat64": (dead, fmu.out_vrs, 1, fmu.out_values, 1),
            "SetFloat64": (dead, fmu.in_vrs, 1, fmu.in_values, 1),
            "EnterStepMode": (dead,),
            "DoStep": (dead, 0.0, TS, True, None, None, None, None),
        }
    else:
        calls = {
            "SetupExperiment": (dead, False, 0.0, 0.0, False, 0.0),
            "EnterInitializationMode": (dead,),
            "ExitInitializationMode": (dead,),
            "GetReal": (dead, fmu.out_vrs, 1, fmu.out_values),
            "SetReal": (dead, fmu.in_vrs, 1, fmu.in_values),
            "GetRealStatus": (dead, 2, ctypes.byref(fmu.real)),
            "DoStep": (dead, 0.0, TS, True),
        }
    calls |= {
        "GetFMUState": (dead, ctypes.byref(p)),
        "SetFMUState": (dead, None),
        "FreeFMUState": (dead, ctypes.byref(p)),
        "SerializedFMUStateSize": (dead, None, ctypes.byref(ctypes.c_size_t())),
        "DeserializeFMUState": (dead, None, 0, ctypes.byref(p)),
        "SetDebugLogging": (dead, True, 0, None),
        "Reset": (dead,),
        "Terminate": (dead,),
    }
    for name, args in calls.items():
        st = fmu.f[name](*args)
        assert st == ERROR, f"fmi{version}{name} on a freed instance returned {st}"
        refused += 1
    # an unsupported entry point and one taking the handle unchecked by a macro
    unsupported = getattr(fmu.lib, f"fmi{version}CancelStep" if version == 2 else "fmi3SetTime")
    unsupported.argtypes = [ctypes.c_void_p] + ([] if version == 2 else [ctypes.c_double])
    unsupported.restype = ctypes.c_int
    assert unsupported(dead, *([] if version == 2 else [0.0])) == ERROR
    assert len(fmu.messages) == before, f"logged through a dead instance: {fmu.messages[before:]}"
    # a handle that never was an instance
    bogus = ctypes.c_void_p(0x1000)
    assert fmu.f["Reset"](bogus) == ERROR
    fmu.f["FreeInstance"](bogus)
    # the live instance is unaffected
    fmu.instance = other
    assert fmu.tick(first=True) == OK, fmu.messages
    # threads instantiating, using and freeing at once (ctypes drops the GIL in foreign calls);
    # no stale handles here: another thread may have been given the same address meanwhile
    errors: list[str] = []

    def worker(seed: int) -> None:
        try:
            for _ in range(300):
                inst = fmu.instantiate(100 + seed)
                assert inst, "instantiate failed"
                fmu.initialize(inst)
                assert fmu.f["Reset"](inst) == OK
                fmu.f["FreeInstance"](inst)
        except AssertionError as e:  # pragma: no cover - reported by the parent
            errors.append(f"thread {seed}: {e}")

    threads = [threading.Thread(target=worker, args=(s,)) for s in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert fmu.tick() == OK, fmu.messages
    fmu.f["FreeInstance"](other)
    assert fmu.f["Reset"](other) == ERROR
    return {"refused": refused + 2}


# ------------------------------------------------------------------------------------------------
# the tests
# ------------------------------------------------------------------------------------------------


def _child(args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-X", "faulthandler", __file__, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _death(returncode: int) -> str:
    if returncode < 0:
        try:
            return signal.Signals(-returncode).name
        except ValueError:
            return f"signal {-returncode}"
    return f"exit status {returncode}"


@pytest.fixture(scope="module")
def fuzz_runs(fmu, tmp_path_factory):
    """The eight fuzzing children, started at once, two at a time (they take 1-10 s each)."""
    pool = ThreadPoolExecutor(max_workers=2)

    def run(name: str, version: int) -> tuple[subprocess.CompletedProcess, bytes, float]:
        progress = tmp_path_factory.mktemp("fuzz") / "progress"
        progress.write_bytes(bytes(16))
        t0 = time.perf_counter()
        result = _child(["fuzz", str(fmu(name, version).dir), str(version), str(progress)])
        return result, progress.read_bytes(), time.perf_counter() - t0

    # the biggest state (Excitation) first, so that the pair of workers finishes together
    runs = {(n, v): pool.submit(run, n, v) for n in NAMES for v in VERSIONS}
    yield runs
    pool.shutdown(wait=True)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", NAMES)
def test_hostile_serialized_states_never_crash(fuzz_runs, name, version):
    result, progress, wall = fuzz_runs[name, version].result()
    if result.returncode != 0:
        offset, value, phase = struct.unpack_from("<iIi", progress)
        where = "no mutation"
        if offset >= 0:
            where = f"payload byte {offset - HEADER} (serialized {offset}) = {value:#010x}"
        pytest.fail(
            f"{name} FMI {version}: the fuzzing child died ({_death(result.returncode)}) with "
            f"{where}, in phase '{PHASES[phase]}'\n{result.stderr[-3000:]}"
        )
    counts = json.loads(result.stdout.splitlines()[-1])
    print(f"{name} FMI {version}: {wall:.1f} s, {json.dumps(counts)}")
    assert counts["mutations"] >= 6 * counts["fields"]
    assert counts["refused"] > 0 and counts["restored"] > 0


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", NAMES)
def test_states_of_every_mode_restore(fmu, name, version):
    """The checks refuse no state the FMU itself produces: Instantiated, Initialization Mode
    before and after the model's initialization, Event Mode with the clock active, between
    sub-steps, Terminated, after an Error; a negative start time, too."""
    r = Raw(str(fmu(name, version).dir), version)
    inst, f, no = r.instance, r.f, len(r.outputs)
    start = -16 * TS
    states = {}

    def keep(label: str) -> None:
        state = r.get_state()
        states[label] = (state, r.serialize(state))

    keep("Instantiated")
    if version == 2:
        assert f["SetupExperiment"](inst, False, 0.0, start, True, 1.0) == OK
        keep("set up")
        assert f["EnterInitializationMode"](inst) == OK
        keep("Initialization Mode")
        assert f["GetReal"](inst, r.out_vrs, no, r.out_values) == OK
        keep("Initialization Mode, initialized")
        assert f["ExitInitializationMode"](inst) == OK
    else:
        assert f["EnterInitializationMode"](inst, False, 0.0, start, True, 1.0) == OK
        keep("Initialization Mode")
        assert f["ExitInitializationMode"](inst) == OK
        keep("Event Mode")
        assert f["SetClock"](inst, r.tick_vr, 1, r.true) == OK
        assert f["SetFloat64"](inst, r.in_vrs, len(r.inputs), r.in_values, len(r.inputs)) == OK
        keep("Event Mode, clock active")
        assert f["UpdateDiscreteStates"](inst, *r.flag_refs[:5], r.real_ref) == OK
        assert f["EnterStepMode"](inst) == OK
        h = TS / 8 if name == "Plant" else TS
        assert f["DoStep"](inst, start, h, True, *r.flag_refs[5:], r.real_ref) == OK
        keep("Step Mode" + (", between sub-steps" if name == "Plant" else ""))
        if name == "Plant":
            assert f["DoStep"](inst, start + h, TS - h, True, *r.flag_refs[5:], r.real_ref) == OK
    for _ in range(3):
        assert r.tick() == OK, r.messages[-1:]
    keep("Step Mode after ticks")
    good = states["Step Mode after ticks"][0]
    assert f["Terminate"](inst) == OK
    keep("Terminated")
    assert r.set_state(good) == OK
    assert r.tick(t=5.0) == ERROR  # not the FMU's time
    keep("after an Error")
    for label, (state, blob) in states.items():
        assert r.set_state(state) == OK, (label, r.messages[-1:])
        trial = ctypes.c_void_p()
        buf = (ctypes.c_uint8 * len(blob)).from_buffer_copy(blob)
        assert r.deserialize(buf, trial) == OK, (label, r.messages[-1:])
        assert r.serialize(trial) == blob, label
        r.free_state(trial)
    for state, _ in states.values():
        r.free_state(state)
    r.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_refused_state_changes_no_data_and_a_good_one_resumes(fmu, version):
    """A refused restore takes nothing; like any Error it leaves the instance in the error mode
    (FMI 3 Terminated, FMI 2 error state), from which a valid state resumes exactly."""
    r = Raw(str(fmu("Observer", version).dir), version)
    r.initialize()
    for k in range(4):
        assert r.tick(first=k == 0) == OK
    good = r.get_state()
    blob = r.serialize(good)
    future = _outputs_after_ticks(r, 5)
    snapshot = ctypes.c_void_p()
    now = r.serialize(r.get_state(snapshot))
    bad = bytearray(blob)
    struct.pack_into("<i", bad, HEADER + 56, 16)  # n = 16: the Observer's first parameter
    bad_buf = (ctypes.c_uint8 * len(bad)).from_buffer(bad)
    trial = ctypes.c_void_p()
    assert r.deserialize(bad_buf, trial) == ERROR
    assert "value 16 for 'n' is above its maximum 7" in r.messages[-1][1]  # as a set says it
    assert not trial.value  # no state object made
    assert r.deserialize((ctypes.c_uint8 * len(blob)).from_buffer_copy(blob), trial) == OK
    ctypes.memmove(trial.value + 56, struct.pack("<i", 16), 4)  # the same in an FMU state
    assert r.set_state(trial) == ERROR
    assert "state refused" in r.messages[-1][1]
    after = r.serialize(r.get_state(snapshot))
    error_mode = 16 if version == 3 else 32  # FMU_TERMINATED / FMU_ERROR_STATE
    assert after[HEADER + 4 :] == now[HEADER + 4 :]  # everything but the mode: unchanged
    assert struct.unpack_from("<i", after, HEADER)[0] == error_mode
    assert r.tick() == ERROR  # an Error state refuses to step
    assert r.set_state(good) == OK
    assert _outputs_after_ticks(r, 5) == future
    for state in (trial, good, snapshot):
        r.free_state(state)
    r.free()


@pytest.mark.parametrize("version", VERSIONS)
def test_excitation_from_a_negative_start_time_equals_reference(fmu, version):
    """A negative tick indexed the multisine table below 0 (a truncating division; found by
    fuzzing the tick)."""
    import numpy as np

    from flexobs.reference import Excitation, ExcitationConfig

    r = Raw(str(fmu("Excitation", version).dir), version)
    seed, inst = (ctypes.c_uint32 * 1)(r.vr["seed"]), ctypes.c_void_p(r.instance)
    if version == 3:
        assert r.lib.fmi3SetInt32(inst, seed, 1, (ctypes.c_int32 * 1)(3), 1) == OK
    else:
        assert r.lib.fmi2SetInteger(inst, seed, 1, (ctypes.c_int * 1)(3)) == OK
    k0 = -40
    r.initialize(start=k0 * TS)
    got = []
    for k in range(60):
        assert r.tick(first=k == 0) == OK, r.messages[-1:]
        got.append(r.out_values[0])
    r.free()
    assert got == Excitation(ExcitationConfig(seed=3)).current(np.arange(k0, k0 + 60)).tolist()


@pytest.mark.parametrize("version", VERSIONS)
def test_freed_instance_handles_are_refused(fmu, version):
    u = fmu("Observer", version)
    result = _child(["handles", str(u.dir), str(version)])
    assert result.returncode == 0, (
        f"FMI {version}: the child died ({_death(result.returncode)})\n{result.stderr[-3000:]}"
    )
    assert json.loads(result.stdout.splitlines()[-1])["refused"] > 10


if __name__ == "__main__":
    mode, directory, version_text = sys.argv[1:4]
    if mode == "fuzz":
        out = fuzz_child(directory, int(version_text), sys.argv[4])
    else:
        out = handles_child(directory, int(version_text))
    sys.stdout.flush()
    print(json.dumps(out))
    sys.stdout.flush()
    os._exit(0)  # no interpreter shutdown: nothing to tear down in the FMUs but the process
