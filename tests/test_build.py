"""The FMU build pipeline and the shared C framework, on the toy model tests/fixtures/counter.

The fixture is built once per session (FMI 3.0 and 2.0) and then driven tick by tick through
fmpy's low-level APIs, against a Python transcription of its equations: the framework must give
the same numbers in both FMI versions, to the bit, and refuse everything the FMI state machine
and our semantics forbid.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu
from fmu_driver import Driver, Log, Unzipped

from flexobs.errors import FMUError
from flexobs.fmu.build import FMI3_FIXED, build_fmus, fmus_root
from flexobs.fmu.spec import VR_TICK, load_model

FIXTURE = Path(__file__).parent / "fixtures" / "counter"
TS = 0.0004
N_SUB = 8
H = TS / N_SUB
K_DEFAULT = ((1.0, 0.5), (0.25, 2.0))
CLOCKED_REAL = ["y", "zk", "w[1]", "w[2]", "w[3]", "kz[1]", "kz[2]"]


# ------------------------------------------------------------------------------------------------
# the reference: the fixture's equations in Python, in the C code's order of operations
# ------------------------------------------------------------------------------------------------


def inputs(n: int) -> list[tuple[float, bool, float]]:
    """(u, hold, offset) per tick: irregular, with holds and an offset switched on at tick 10."""
    return [
        (math.sin(0.37 * k) + 0.1 * (k % 5), k % 7 == 3, 0.25 if k >= 10 else 0.0) for k in range(n)
    ]


def reference(
    seq: list[tuple[float, bool, float]], gain: float = 1.0, tau: float = 0.002, delay: int = 3
) -> list[dict[str, float]]:
    acc = z = 0.0
    hist = [0.0, 0.0]
    ticks = 0
    rows = []
    for u, hold, offset in seq:
        row: dict[str, float] = {"y": acc if hold else acc + gain * u, "count": ticks, "zk": z}
        for i in range(3):
            row[f"w[{i + 1}]"] = float(i + 1) * u
        for i in range(2):
            row[f"kz[{i + 1}]"] = K_DEFAULT[i][0] * z + K_DEFAULT[i][1] * u
        if not hold:
            acc = acc + gain * u
        ticks += 1
        hist = [hist[1], u]
        for s in range(N_SUB):
            v = hist[0] if s < delay else hist[1]
            k1 = (v - z) / tau
            k2 = (v - (z + 0.5 * H * k1)) / tau
            k3 = (v - (z + 0.5 * H * k2)) / tau
            k4 = (v - (z + H * k3)) / tau
            z = z + H / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        row["z_out"] = z + offset
        rows.append(row)
    return rows


# ------------------------------------------------------------------------------------------------
# fixtures and drivers
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    out = tmp_path_factory.mktemp("fmus")
    return build_fmus(out, [FIXTURE])["Counter"]


@pytest.fixture(scope="session")
def unzipped(
    built: dict[int, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[int, Unzipped]:
    return {v: Unzipped(path, tmp_path_factory.mktemp(f"fmi{v}")) for v, path in built.items()}


class Counter(Driver):
    """An instance of the fixture, with its inputs set as a master would at every tick."""

    def row(self, u: float, hold: bool, offset: float) -> dict[str, float]:
        """One tick: inputs at t_k, outputs at t_k, then the step to t_k + Ts."""
        # the unclocked input is set in Step Mode (FMI 3; at t = 0 already in Event Mode)
        self.set({"offset": offset})
        self.begin_tick()
        self.set({"u": u, "hold": hold})
        row = dict(zip(CLOCKED_REAL, self.get(CLOCKED_REAL), strict=True))
        (row["count"],) = self.get(["count"])
        self.end_tick()
        (row["z_out"],) = self.get(["z_out"])
        return row

    def run(self, seq: list[tuple[float, bool, float]]) -> list[dict[str, float]]:
        return [self.row(*x) for x in seq]

    @classmethod
    def started(cls, unzipped: Unzipped, parameters: dict | None = None) -> Counter:
        """An instance out of Initialization Mode (with ``parameters`` set), ready to tick."""
        d = cls(unzipped)
        d.initialize(parameters)
        return d


def refused(call: Callable[[], Any]) -> None:
    with pytest.raises(FMICallException):
        call()


# ------------------------------------------------------------------------------------------------
# the build
# ------------------------------------------------------------------------------------------------


def test_archive_layout(built: dict[int, Path]) -> None:
    for version, platform in ((3, "x86_64-linux"), (2, "linux64")):
        names = set(zipfile.ZipFile(built[version]).namelist())
        assert f"binaries/{platform}/Counter.so" in names
        assert "modelDescription.xml" in names
        for source in (
            "model.c",
            "model_vars.h",
            "model_vars.c",
            "fmu_core.c",
            "fmu_core.h",
            "fmu_model.h",
            f"fmi{version}_api.c",
            "buildDescription.xml",
        ):
            assert f"sources/{source}" in names, source
        other = 2 if version == 3 else 3
        assert f"sources/fmi{other}_api.c" not in names
        assert not any(
            n.startswith(
                (
                    "sources/fmi2Function",
                    "sources/fmi3Function",
                    "sources/fmi2Types",
                    "sources/fmi3Platform",
                )
            )
            for n in names
        )
        assert built[version].with_name("Counter.fmu.sha256").is_file()


@pytest.mark.parametrize("version", [3, 2])
def test_fmpy_validates(built: dict[int, Path], version: int) -> None:
    assert validate_fmu(str(built[version])) == []


@pytest.mark.parametrize("version", [3, 2])
def test_declared_structure(
    built: dict[int, Path], unzipped: dict[int, Unzipped], version: int
) -> None:
    md = unzipped[version].md
    deps = {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
    # FMI 3: a clocked output also depends on its clock (FMI 3.0.2 Sec. 2.4.8)
    clocked = {o.variable.name for o in md.outputs if getattr(o.variable, "clocks", None)}
    deps = {n: [d for d in ds if d != "tick"] for n, ds in deps.items()}
    assert all(
        "tick" in (d.name for d in o.dependencies) for o in md.outputs if o.variable.name in clocked
    )
    assert deps["y"] == ["hold", "u"]
    assert deps["count"] == [] and deps["zk"] == []
    assert deps["w[2]"] == ["u"] and deps["z_out"] == ["offset"]
    assert (version == 3) == bool(clocked) and "z_out" not in clocked
    variables = {v.name: v for v in md.modelVariables}
    assert float(variables["K[2,1]"].start) == 0.25
    assert variables["u"].variability == "discrete"
    if version == 3:
        assert md.coSimulation.hasEventMode
        # fmpy 0.3 reads the FMU-state flags under their FMI 2 spelling only: check the XML
        xml = ET.fromstring(zipfile.ZipFile(built[3]).read("modelDescription.xml"))
        cs = xml.find("CoSimulation")
        assert cs is not None
        assert cs.get("canGetAndSetFMUState") == "true" == cs.get("canSerializeFMUState")
        tick = xml.find("ModelVariables/Clock")
        assert tick is not None and tick.get("name") == "tick"
        assert tick.get("valueReference") == str(VR_TICK) and tick.get("causality") == "input"
        assert tick.get("intervalVariability") == "constant"
        assert float(tick.get("intervalDecimal", "nan")) == TS
        assert variables["y"].clocks == [variables["tick"]]
        # clocked outputs have no initial value; the unclocked one is an InitialUnknown
        assert [u.variable.name for u in md.initialUnknowns] == ["z_out"]
    else:
        assert not md.coSimulation.canHandleVariableCommunicationStepSize
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        assert float(md.defaultExperiment.stepSize) == TS
        sources = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert "model.c" in sources and "fmi2_api.c" in sources


def test_rebuild_only_when_inputs_change(built: dict[int, Path], tmp_path: Path) -> None:
    out = built[3].parents[1]
    before = {v: p.stat().st_mtime_ns for v, p in built.items()}
    again = build_fmus(out, [FIXTURE])["Counter"]
    assert {v: p.stat().st_mtime_ns for v, p in again.items()} == before
    # a copy of the model with an edited source is rebuilt, and gets a new token
    model = tmp_path / "counter"
    shutil.copytree(FIXTURE, model)
    first = build_fmus(tmp_path / "out", [model], fmi_versions=(3,))["Counter"][3]
    mtime = first.stat().st_mtime_ns
    token = read_model_description(str(first)).guid
    with open(model / "model.c", "a") as f:
        f.write("\n/* edited */\n")
    second = build_fmus(tmp_path / "out", [model], fmi_versions=(3,))["Counter"][3]
    assert second.stat().st_mtime_ns != mtime
    assert read_model_description(str(second)).guid != token
    forced = build_fmus(tmp_path / "out", [model], fmi_versions=(3,), force=True)["Counter"][3]
    assert forced.is_file()


def test_interrupted_build_keeps_the_old_fmu(tmp_path: Path, monkeypatch) -> None:
    """A build stopped while packaging (Ctrl-C, disk full) leaves the previous FMU and its stamp
    intact and no temporary file; a damaged stamp makes the next build rebuild (issue 14, 4)."""
    model = tmp_path / "counter"
    shutil.copytree(FIXTURE, model)
    out = tmp_path / "out"
    first = build_fmus(out, [model], fmi_versions=(3,))["Counter"][3]
    old, stamp = first.read_bytes(), first.with_name(first.name + ".sha256")
    old_stamp = stamp.read_bytes()
    with open(model / "model.c", "a") as f:
        f.write("\n/* edited */\n")
    real = zipfile.ZipFile.writestr

    def interrupted(self, info, data, *a, **k):
        real(self, info, data[: len(data) // 2], *a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(zipfile.ZipFile, "writestr", interrupted)
    with pytest.raises(KeyboardInterrupt):
        build_fmus(out, [model], fmi_versions=(3,))
    monkeypatch.undo()
    assert first.read_bytes() == old and stamp.read_bytes() == old_stamp
    assert sorted(p.name for p in first.parent.iterdir()) == [first.name, stamp.name]
    rebuilt = build_fmus(out, [model], fmi_versions=(3,))["Counter"][3]
    assert rebuilt.read_bytes() != old
    mtime = rebuilt.stat().st_mtime_ns
    assert build_fmus(out, [model], fmi_versions=(3,))["Counter"][3].stat().st_mtime_ns == mtime
    stamp.write_text(stamp.read_text()[:10])  # half a stamp: never taken for a match
    again = build_fmus(out, [model], fmi_versions=(3,))["Counter"][3]
    assert again.stat().st_mtime_ns != mtime


def test_compiler_error_is_reported(tmp_path: Path) -> None:
    model = tmp_path / "broken"
    shutil.copytree(FIXTURE, model)
    with open(model / "model.c", "a") as f:
        f.write("\nint this_is_not_c(\n")
    with pytest.raises(FMUError, match=r"compilation failed[\s\S]*model\.c"):
        build_fmus(tmp_path / "out", [model], fmi_versions=(2,))


def _description_errors(tmp_path: Path, description: str) -> str:
    """The message load_model refuses a model with this description.toml with."""
    model = tmp_path / "bad"
    model.mkdir()
    (model / "description.toml").write_text(description)
    with pytest.raises(FMUError) as info:
        load_model(model)
    return str(info.value)


def test_description_errors_are_all_reported(tmp_path: Path) -> None:
    text = _description_errors(
        tmp_path,
        """
[model]
name = "Bad"
sample_time = 0.0004

[[variable]]
name = "u"
causality = "input"
start = 0.0
unti = "A"

[[variable]]
name = "y"
causality = "output"

[[variable]]
name = "e"
causality = "output"
depends_on = ["y"]

[[variable]]
name = "P[i,j]"
shape = [2]
causality = "parameter"
start = 1.0
""",
    )
    assert "'y'" in text and "must declare depends_on" in text
    assert "is a output, not input" in text
    assert "'P[i,j]'" in text and "shape" in text
    assert "unknown key 'unti' (did you mean 'unit'?)" in text


def test_entries_that_are_no_table_are_reported_by_their_place(tmp_path: Path) -> None:
    text = _description_errors(
        tmp_path,
        """
variable = [1, {name = "y", causality = "output"}]
internal = ["x", {name = "s", size = 2}]

[model]
name = "Bad"
sample_time = 0.0004
""",
    )
    assert "variable #1: must be a table" in text and "internal #1: must be a table" in text
    assert "internal #2: unknown key 'size'" in text


def test_family_names_and_starts() -> None:
    spec = load_model(FIXTURE)
    names = [v.name for v in spec.variables if v.base == "K"]
    assert names == ["K[1,1]", "K[1,2]", "K[2,1]", "K[2,2]"]
    assert [spec.variable(n).start for n in names] == [1.0, 0.5, 0.25, 2.0]
    assert spec.variable("K[1,2]").c_field == "K[0][1]"
    assert spec.variable("w[3]").description == "3 * u"
    assert len({v.vr for v in spec.variables}) == len(spec.variables)


def test_fmus_root() -> None:
    root = fmus_root()
    assert (root / "common" / "fmu_core.c").is_file()


# ------------------------------------------------------------------------------------------------
# semantics
# ------------------------------------------------------------------------------------------------


def test_tick_by_tick_matches_reference_in_both_versions(unzipped: dict[int, Unzipped]) -> None:
    """FMI 3 with the clock, FMI 2, and FMI 3 without clocks (fmi3-fixed, a tick per fmi3DoStep
    of Ts; the clocked variables are plain discrete ones there) compute the same bits."""
    seq = inputs(60)
    expected = reference(seq)
    results = {}
    for version in (3, 2, FMI3_FIXED):
        d = Counter.started(unzipped[version])
        results[version] = d.run(seq)
        d.free()
    assert results[3] == expected  # exact: same operations in the same order
    assert results[2] == results[3] == results[FMI3_FIXED]


def test_parameters_reach_the_model(unzipped: dict[int, Unzipped]) -> None:
    seq = inputs(20)
    expected = reference(seq, gain=2.5, tau=0.001, delay=0)
    for version in (3, 2):
        d = Counter.started(unzipped[version], {"gain": 2.5, "tau": 0.001, "delay_substeps": 0})
        assert d.run(seq) == expected
        d.free()


def test_sub_steps_equal_one_whole_step(unzipped: dict[int, Unzipped]) -> None:
    seq = inputs(12)
    expected = reference(seq)
    d = Counter.started(unzipped[3])
    fmu = d.fmu
    for k, (u, hold, offset) in enumerate(seq):
        d.set({"offset": offset})
        if k > 0:
            fmu.enterEventMode()
        fmu.setClock([VR_TICK], [True])
        d.set({"u": u, "hold": hold})
        fmu.updateDiscreteStates()
        fmu.enterStepMode()
        for s in range(N_SUB):
            fmu.doStep(k * TS + s * H, H)
        assert d.get(["z_out"])[0] == expected[k]["z_out"]
    d.free()


@pytest.mark.parametrize("version", [3, 2])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused(
    unzipped: dict[int, Unzipped], version: int, bad: float
) -> None:
    seq = inputs(8)
    expected = reference(seq)
    d = Counter.started(unzipped[version])
    d.run(seq[:5])
    state = d.fmu.getFMUState()
    if version == 3:
        d.fmu.enterEventMode()
        d.fmu.setClock([VR_TICK], [True])
    before = d.get(["u"])[0]
    refused(lambda: d.set({"u": bad}))
    assert "not finite; value not taken" in d.log.text
    assert d.get(["u"])[0] == before  # still readable (Terminated / Error), unchanged
    refused(lambda: d.fmu.doStep(5 * TS, TS))  # the instance is out of business ...
    d.fmu.setFMUState(state)  # ... until a saved state is restored
    assert d.run(seq[5:]) == expected[5:]
    d.free()


def test_out_of_order_calls_are_refused(unzipped: dict[int, Unzipped]) -> None:
    cases3: list[tuple[Callable[[Counter], Any], str]] = [
        (lambda d: d.fmu.doStep(0.0, TS), "fmi3DoStep called in state Event Mode"),
        (lambda d: (d.fmu.enterStepMode(), d.fmu.doStep(0.0, TS)), "has not been handled"),
        (
            lambda d: (d.fmu.updateDiscreteStates(), d.fmu.enterStepMode(), d.get(["y"])),
            "can only be read while the clock is active",
        ),
        (
            lambda d: (d.fmu.enterStepMode(), d.set({"u": 1.0})),
            "can only be set while the clock is active",
        ),
        (
            lambda d: (d.fmu.setClock([VR_TICK], [True]), d.fmu.enterStepMode()),
            "call fmi3UpdateDiscreteStates first",
        ),
        (
            lambda d: d.fmu.exitInitializationMode(),
            "fmi3ExitInitializationMode called in state Event Mode",
        ),
        (lambda d: d.set({"gain": 2.0}), "fixed parameter"),
        (lambda d: d.set({"y": 2.0}), "is an output and cannot be set"),
        (
            lambda d: (
                d.fmu.setClock([VR_TICK], [True]),
                d.fmu.updateDiscreteStates(),
                d.fmu.setClock([VR_TICK], [True]),
            ),
            "has already been handled",
        ),
    ]
    for call, message in cases3:
        d = Counter.started(unzipped[3])
        refused(lambda d=d, call=call: call(d))
        assert message in d.log.text, (message, d.log.text)
        d.free()
    cases2: list[tuple[Callable[[Counter], Any], str]] = [
        (lambda d: d.fmu.doStep(0.0, TS), "fmi2DoStep called in state Initialization Mode"),
        (lambda d: d.fmu.exitInitializationMode(), "fmi2ExitInitializationMode called in state"),
    ]
    for call, message in cases2:
        d = Counter(unzipped[2])
        d.fmu.setupExperiment(startTime=0.0)
        if "DoStep" in message:
            d.fmu.enterInitializationMode()
        refused(lambda d=d, call=call: call(d))
        assert message in d.log.text, (message, d.log.text)
        d.free()
    d = Counter.started(unzipped[2])
    refused(lambda: d.set({"gain": 3.0}))
    assert "fixed parameter" in d.log.text
    d.free()


@pytest.mark.parametrize("version", [3, 2])
def test_invalid_parameters_are_refused(unzipped: dict[int, Unzipped], version: int) -> None:
    d = Counter(unzipped[version])
    d.set({"gain": -1.0})  # taken: parameters are checked as a set, at exitInitializationMode
    refused(lambda: d.initialize())
    assert "invalid parameters: gain = -1 must be > 0" in d.log.text
    d.free()
    d = Counter(unzipped[version])
    refused(lambda: d.set({"delay_substeps": 9}))  # outside the declared min/max: not taken
    assert "above its maximum 8" in d.log.text
    d.free()


@pytest.mark.parametrize("version", [3, 2])
def test_tunable_parameter_change_is_validated(unzipped: dict[int, Unzipped], version: int) -> None:
    d = Counter.started(unzipped[version])
    d.run(inputs(3))
    d.set({"tau": 0.004})  # tunable: accepted in Step Mode
    assert d.get(["tau"]) == [0.004]
    refused(lambda: d.set({"tau": -1.0}))
    assert "parameter change refused: tau = -1 must be > 0" in d.log.text
    assert d.get(["tau"]) == [0.004]
    d.free()


def test_step_sizes_are_checked(unzipped: dict[int, Unzipped]) -> None:
    d = Counter.started(unzipped[2])
    refused(lambda: d.fmu.doStep(0.0, TS / 2))
    assert "differs from the fixed communication step Ts" in d.log.text
    d.free()
    d = Counter.started(unzipped[2])
    refused(lambda: d.fmu.doStep(TS, TS))
    assert "differs from the FMU's time" in d.log.text
    d.free()
    for step, message in ((1.5 * TS, "crosses the tick"), (TS / 3, "not a positive multiple")):
        d = Counter.started(unzipped[3])
        d.fmu.setClock([VR_TICK], [True])
        d.fmu.updateDiscreteStates()
        d.fmu.enterStepMode()
        refused(lambda d=d, step=step: d.fmu.doStep(0.0, step))
        assert message in d.log.text
        d.free()
    # a master that accumulates its time in floats is accepted (relative tolerance)
    d = Counter.started(unzipped[2])
    t = 0.0
    for _ in range(100):
        d.fmu.doStep(t, TS)
        t += TS
    d.free()


def test_fifty_instances_are_independent(unzipped: dict[int, Unzipped]) -> None:
    """50 instances of each version in one process, stepped in turn: no shared state."""
    seq = inputs(12)
    gains = [0.5 + 0.1 * i for i in range(50)]
    drivers = [Counter(unzipped[v], name=f"c{v}_{i}") for v in (3, 2) for i in range(50)]
    for d, g in zip(drivers, gains * 2, strict=True):
        d.initialize({"gain": g})
    rows: list[list[dict[str, float]]] = [[] for _ in drivers]
    for x in seq:  # interleaved: every instance advances one tick in turn
        for i, d in enumerate(drivers):
            rows[i].append(d.row(*x))
    for i, d in enumerate(drivers):
        assert rows[i] == reference(seq, gain=gains[i % 50]), d.fmu.instanceName
        d.free()


@pytest.mark.parametrize("version", [3, 2])
def test_fmu_state_replays_bit_identically(unzipped: dict[int, Unzipped], version: int) -> None:
    seq = inputs(30)
    d = Counter.started(unzipped[version])
    d.run(seq[:10])
    fmu = d.fmu  # fmpy gives FMI 2 the FMI 3 names too: getFMUState, serializeFMUState, ...
    state = fmu.getFMUState()
    blob = fmu.serializeFMUState(state)
    first = d.run(seq[10:])
    # 1. restore the saved state
    d.k = 10
    fmu.setFMUState(state)
    assert d.run(seq[10:]) == first
    # 2. deserialize into a fresh instance, then replay there
    other = Counter(unzipped[version], name="other")
    restored = other.fmu.deserializeFMUState(blob)
    assert other.fmu.serializeFMUState(restored) == blob
    other.fmu.setFMUState(restored)
    other.k = 10
    assert other.run(seq[10:]) == first
    assert first == reference(seq)[10:]
    # 3. a truncated blob is refused
    refused(lambda: other.fmu.deserializeFMUState(blob[:-1]))
    assert "differs from the serialized state size" in other.log.text
    fmu.freeFMUState(state)
    d.free()
    other.free()


def test_reset_starts_over(unzipped: dict[int, Unzipped]) -> None:
    seq = inputs(10)
    for version in (3, 2):
        d = Counter.started(unzipped[version])
        first = d.run(seq)
        d.fmu.reset()
        d.k = 0
        d.initialize()
        assert d.run(seq) == first
        d.free()


@pytest.mark.parametrize("version", [3, 2])
def test_debug_logging_only_when_asked(unzipped: dict[int, Unzipped], version: int) -> None:
    quiet = Counter.started(unzipped[version])
    quiet.run(inputs(2))
    assert quiet.log.messages == []  # errors are always logged, debug messages not by default
    loud = Counter(unzipped[version])
    loud.fmu.setDebugLogging(True, ["logEvents"])
    loud.initialize()
    loud.run(inputs(2))
    assert "tick 1 handled" in loud.log.text
    assert all(status == 0 for status, _ in loud.log.messages)
    refused(lambda: loud.fmu.setDebugLogging(True, ["logEverything"]))
    assert "unknown log category 'logEverything'" in loud.log.text
    quiet.free()
    loud.free()


def test_instantiation_is_checked(unzipped: dict[int, Unzipped]) -> None:
    u = unzipped[3]
    log = Log()
    fmu = FMU3Slave(
        guid=u.md.guid, unzipDirectory=u.dir, modelIdentifier="Counter", instanceName="x"
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(eventModeUsed=False, logMessage=log.fmi3)
    assert "eventModeUsed must be true" in log.text
    fmu = FMU3Slave(
        guid="{wrong}", unzipDirectory=u.dir, modelIdentifier="Counter", instanceName="x"
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(eventModeUsed=True, logMessage=log.fmi3)
    assert "does not match this binary" in log.text


def test_fmpy_simulates_the_fmi2_fmu(built: dict[int, Path]) -> None:
    from fmpy import simulate_fmu

    result = simulate_fmu(str(built[2]), output=["z_out", "count"])
    assert len(result) == round(0.02 / TS) + 1
    # FMI 2 outputs are those of the current time: at t_k, k ticks have been handled
    assert list(result["count"]) == list(range(len(result)))


# ------------------------------------------------------------------------------------------------
# the binaries
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("version", [3, 2])
def test_binary_links_no_python_and_exports_only_fmi(
    unzipped: dict[int, Unzipped], version: int
) -> None:
    directory = Path(unzipped[version].dir)
    library = next((directory / "binaries").rglob("Counter.so"))
    readelf = shutil.which("readelf")
    nm = shutil.which("nm")
    if readelf is None or nm is None:
        pytest.skip("binutils not installed")
    dynamic = subprocess.run([readelf, "-d", library], capture_output=True, text=True).stdout
    needed = [line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line]
    assert needed and not any("python" in n for n in needed), needed
    assert set(needed) <= {"libm.so.6", "libc.so.6"}, needed
    symbols = subprocess.run(
        [nm, "-D", "--defined-only", library], capture_output=True, text=True
    ).stdout.split("\n")
    exported = [s.split()[-1] for s in symbols if s.strip() and s.split()[1] in "TDBR"]
    assert exported and all(s.startswith(f"fmi{version}") for s in exported), exported
    assert f"fmi{version}DoStep" in exported


@pytest.mark.parametrize("version", [3, 2])
def test_source_fmu_rebuilds_with_fmpy(
    built: dict[int, Path], tmp_path: Path, version: int
) -> None:
    """What `fmpy compile` does: CMake over sources/ (no flexobs involved), then it must run."""
    if shutil.which("cmake") is None:
        pytest.skip("cmake not installed")
    from fmpy.build import build_platform_binary

    u = Unzipped(built[version], tmp_path / "fmu")
    shutil.rmtree(Path(u.dir) / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(u.dir, build_dir=tmp_path / "build")
    d = Counter(u)
    d.initialize()
    seq = inputs(20)
    assert d.run(seq) == reference(seq)
    d.free()
