"""Issue 14 (reliability): out-of-range integers, unbounded stop times, unsafe .ssp archives."""

from __future__ import annotations

import pytest

from flexobs.errors import FMUError, ParameterError, SSPError

# ------------------------------------------------------- integers beyond the FMI type's range


@pytest.mark.parametrize("flavour", ["fmi3", "fmi2"])
def test_seed_beyond_int32_is_refused_before_any_fmu_call(ssps, flavour, monkeypatch):
    from flexobs.cosim import fmu as cosim_fmu
    from flexobs.ssp.simulation import simulate_ssp

    def no_fmu(*a, **k):
        raise AssertionError("an FMU was opened")

    monkeypatch.setattr(cosim_fmu.Fmi3Instance, "__init__", no_fmu)
    monkeypatch.setattr(cosim_fmu.Fmi2Instance, "__init__", no_fmu)
    msg = r"Excitation\.seed = 4294967296 is out of range.*0\.\.2147483647"
    with pytest.raises(SSPError, match=msg):
        simulate_ssp(ssps[flavour], seed=2**32, stop_time=0.04, progress=False)
    # the declared max of encoder_bits (40), and the Int32 range, for a plant override
    with pytest.raises(SSPError, match=r"Plant\.encoder_bits = 4294967306 is out of range"):
        simulate_ssp(ssps[flavour], plant_overrides={"encoder_bits": 2**32 + 10}, stop_time=0.04)
    with pytest.raises(SSPError, match=r"Plant\.encoder_bits = 41 is out of range.*0\.\.40"):
        simulate_ssp(ssps[flavour], plant_overrides={"encoder_bits": 41}, stop_time=0.04)
    with pytest.raises(SSPError, match=r"Plant\.seed = -1 is out of range"):
        simulate_ssp(ssps[flavour], plant_overrides={"seed": -1}, stop_time=0.04)


def test_seed_within_range_still_runs(ssps):
    from flexobs.ssp.simulation import simulate_ssp

    r = simulate_ssp(ssps["fmi3"], seed=2**31 - 1, stop_time=0.04, progress=False)
    assert len(r.signals["time"]) == 100


def test_set_start_values_refuses_out_of_range_before_setting(built_fmus):
    """The FMU layer checks too (defence in depth), before any fmiXSet* call."""
    from flexobs.cosim.description import read_fmu_description
    from flexobs.cosim.fmu import open_fmu
    from flexobs.cosim.parameters import AppliedParameter

    d = read_fmu_description(built_fmus["Plant"][3], "Plant.fmu")
    inst = open_fmu("Plant", d, built_fmus["Plant"][3])
    try:
        bad = AppliedParameter(d.variables["seed"], 2**32, "test")
        with pytest.raises(FMUError, match=r"seed = 4294967296 .*out of range"):
            inst.set_start_values([bad])
        assert inst.handle is None  # nothing was instantiated or set
    finally:
        inst.free()


def test_reference_refuses_the_same_integers():
    from flexobs.reference import Plant
    from flexobs.reference.excitation import ExcitationConfig

    for bad in (2**32, 2**31, -1):
        with pytest.raises(ParameterError, match="seed"):
            Plant(seed=bad)
        with pytest.raises(ParameterError, match="seed"):
            ExcitationConfig(seed=bad)
    with pytest.raises(ParameterError, match="encoder_bits"):
        Plant(encoder_bits=2**32 + 10)
    Plant(seed=2**31 - 1)
    ExcitationConfig(seed=2**31 - 1)


# --------------------------------------------------------------------- unpacking an .ssp / .fmu


def _copy_zip(src, dst, extra=(), stored=()):
    """``src``'s members into ``dst`` plus ``extra`` (name, bytes) members; ``stored``: names
    written without compression (so that their bytes appear verbatim in the file)."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, zin.read(info))
        for name, data in extra:
            kind = zipfile.ZIP_STORED if name in stored else zipfile.ZIP_DEFLATED
            zout.writestr(name, data, compress_type=kind, compresslevel=1)
    return dst


def _size(folder):
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def test_unreferenced_member_is_not_unpacked(ssps, tmp_path):
    from flexobs.cosim import load_ssp

    big = 30 << 20  # zeros: ~30 KB compressed, beyond the zip-bomb ratio too
    p = _copy_zip(ssps["fmi3"], tmp_path / "big.ssp", [("resources/zeros.bin", bytes(big))])
    assert p.stat().st_size < 10 << 20
    with load_ssp(p) as s:
        assert _size(s.directory) < 10 << 20
        assert not (s.directory / "resources" / "zeros.bin").exists()
        # members the SSD does not name are still there on demand (run-time .ssv files) ...
        assert s.resource("resources/nominal.ssv") is not None
        # ... within the same limits
        with pytest.raises(SSPError, match=r"'resources/zeros.bin' unpacks .* zip bomb"):
            s.resource("resources/zeros.bin")


def test_product_ssp_still_runs_from_referenced_members(ssps):
    from flexobs.ssp.simulation import simulate_ssp

    r = simulate_ssp(ssps["fmi3"], variant="6L", excitation="slow", stop_time=0.04)
    assert len(r.signals["time"]) == 100


def _binding_ssp(tmp_path, data, stored=False):
    """A one-component SSP (Gain) whose binding reads resources/a.ssv = ``data``."""
    import zipfile

    from cosim_fixtures.support import Comp, session_fmus, ssd

    fmus = session_fmus(tmp_path / "fmus")
    text = ssd(
        [
            Comp(
                "A",
                "resources/Gain.fmu",
                bindings='<ssd:ParameterBinding source="resources/a.ssv"/>',
            )
        ]
    )
    p = tmp_path / "t.ssp"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", text)
        zf.write(fmus.gain, "resources/Gain.fmu")
        kind = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
        zf.writestr("resources/a.ssv", data, compress_type=kind, compresslevel=1)
    return p


def test_zip_bomb_refused(tmp_path):
    from flexobs.cosim import load_ssp

    p = _binding_ssp(tmp_path, bytes(20 << 20))
    with pytest.raises(
        SSPError, match=r"member 'resources/a.ssv' unpacks .* refused as a zip bomb"
    ):
        load_ssp(p)


def test_total_unpacked_size_is_capped(tmp_path, monkeypatch):
    from flexobs.cosim import archive, load_ssp

    p = _binding_ssp(tmp_path, b"<not even xml>")
    monkeypatch.setattr(archive, "MAX_UNPACKED_BYTES", 10_000)
    with pytest.raises(SSPError, match=r"unpacking needs \d+ bytes, more than the limit"):
        load_ssp(p)


def test_flipped_byte_is_an_ssp_error_naming_the_member(tmp_path):
    from cosim_fixtures.support import ssv

    from flexobs.cosim import load_ssp

    data = ssv({"k": 2.0}).encode()
    p = _binding_ssp(tmp_path, data, stored=True)
    raw = bytearray(p.read_bytes())
    i = raw.index(b'name="k"') + 6  # inside the stored member's bytes
    raw[i] ^= 0x01
    p.write_bytes(bytes(raw))
    with pytest.raises(SSPError, match=r"member 'resources/a.ssv' is corrupt: Bad CRC"):
        load_ssp(p)


def test_fmu_unpacking_has_the_same_limits(built_fmus, tmp_path):
    from flexobs.cosim.description import read_fmu_description
    from flexobs.cosim.fmu import open_fmu

    src = built_fmus["Plant"][3]
    d = read_fmu_description(src, "Plant.fmu")
    bomb = _copy_zip(src, tmp_path / "Plant.fmu", [("resources/zeros.bin", bytes(20 << 20))])
    with pytest.raises(FMUError, match=r"cannot unpack: .*'resources/zeros.bin'.*zip bomb"):
        open_fmu("Plant", d, bomb)
    evil = _copy_zip(src, tmp_path / "Evil.fmu", [("../evil.txt", b"x")])
    with pytest.raises(FMUError, match=r"cannot unpack: .*points outside"):
        open_fmu("Plant", d, evil)
    assert not (tmp_path.parent / "evil.txt").exists()
    open_fmu("Plant", d, src).free()  # a sound FMU still loads


def test_model_description_read_from_the_archive_is_bounded(built_fmus, tmp_path, monkeypatch):
    """fmpy reads modelDescription.xml straight out of the FMU archive, outside the unpacking
    limits: a bomb there (or one beyond the size cap) is refused before fmpy reads it."""
    import zipfile

    from flexobs.cosim import archive
    from flexobs.cosim.description import read_fmu_description

    src = built_fmus["Plant"][3]
    bomb = tmp_path / "Plant.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":  # the XML, then 30 MB of blanks
                data = data + b" " * (30 << 20)
            zout.writestr(info.filename, data)
    with pytest.raises(SSPError, match=r"modelDescription.xml.*zip bomb"):
        read_fmu_description(bomb, "Plant.fmu")
    monkeypatch.setattr(archive, "MAX_DESCRIPTION_BYTES", 1000)
    monkeypatch.setattr("flexobs.cosim.description.MAX_DESCRIPTION_BYTES", 1000)
    with pytest.raises(SSPError, match=r"declares \d+ bytes, more than the limit of 1000"):
        read_fmu_description(src, "Plant.fmu")
    monkeypatch.undo()
    assert read_fmu_description(src, "Plant.fmu").model_name == "Plant"


# ------------------------------------------------------------------ stop times beyond memory


@pytest.fixture
def no_fmu_calls(monkeypatch):
    """Any FMU being opened fails the test: refusals must come first."""
    from flexobs.cosim import fmu as cosim_fmu

    def no_fmu(*a, **k):
        raise AssertionError("an FMU was opened")

    monkeypatch.setattr(cosim_fmu.Fmi3Instance, "__init__", no_fmu)
    monkeypatch.setattr(cosim_fmu.Fmi2Instance, "__init__", no_fmu)


@pytest.fixture
def sixteen_gib(monkeypatch):
    """available memory fixed at 16 GiB, so that the 1e5 s case does not depend on the host."""
    from flexobs import memory

    monkeypatch.setattr(memory, "available_memory", lambda: 16 << 30)


@pytest.mark.parametrize("stop", [1e9, 1e5])
def test_simulate_ssp_refuses_a_run_beyond_memory(ssps, stop, no_fmu_calls, sixteen_gib):
    import time

    from flexobs.errors import ResourceError
    from flexobs.ssp.simulation import simulate_ssp

    t0 = time.perf_counter()
    with pytest.raises(
        ResourceError, match=r"needs about [\d.]+ [GTP]iB of memory, but only 16 GiB"
    ):
        simulate_ssp(ssps["fmi3"], stop_time=stop, progress=False)
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize("flavour", ["fmi3", "fmi2"])
@pytest.mark.parametrize("engine", ["python", "native"])
def test_master_bounds_its_recording_buffers(ssps, flavour, engine, no_fmu_calls, sixteen_gib):
    from flexobs.cosim import Master
    from flexobs.errors import ResourceError
    from flexobs.ssp.simulation import SIGNALS

    with Master(ssps[flavour], record=list(SIGNALS.values()), progress=False) as m:
        for stop in (1e9, 1e5):  # 1e5 s: 2.5e8 ticks x 10 columns x 8 B = 18.6 GiB
            with pytest.raises(ResourceError, match=r"9 recorded signals\) needs about"):
                m.run(stop, engine=engine)
    with Master(ssps[flavour], record=["Plant.q2m"], progress=False) as m:
        with pytest.raises(ResourceError, match=r"1e\+09 s .*1 recorded signals\) needs about"):
            m.run(1e9, engine=engine)


def test_available_memory_is_read_from_proc_meminfo():
    from pathlib import Path

    from flexobs.memory import available_memory

    have = available_memory()
    assert have > 0
    meminfo = Path("/proc/meminfo")
    if meminfo.exists():
        kb = next(int(x.split()[1]) for x in meminfo.read_text().splitlines() if "MemAvail" in x)
        assert abs(have - kb * 1024) < 1 << 30  # it moves while we look


@pytest.mark.parametrize("stop", [float("inf"), float("nan"), 0.0, -4.0, 4.00001, 1e5 + 1e-4])
def test_stop_time_not_a_positive_whole_number_of_ticks(ssps, stop, no_fmu_calls):
    from flexobs.reference import n_ticks
    from flexobs.ssp.simulation import simulate_ssp

    with pytest.raises(SSPError, match="not a positive multiple of the tick"):
        simulate_ssp(ssps["fmi3"], stop_time=stop)
    with pytest.raises(ParameterError, match="must be a positive multiple of Ts"):
        n_ticks(stop)


@pytest.mark.parametrize("stop", [1e9, 1e5])
def test_reference_refuses_a_run_beyond_memory(stop, sixteen_gib):
    from flexobs.errors import ResourceError
    from flexobs.reference import Excitation, Plant, run_plant
    from flexobs.reference.table import fit_table

    with pytest.raises(ResourceError, match="a reference run of .* needs about"):
        run_plant(Plant(), stop_time=stop)

    def design(variant):
        raise AssertionError("designed before the plant run was refused")

    with pytest.raises(ResourceError, match="needs about"):
        fit_table(Plant(), Excitation(), stop, design)


def test_cli_table_beyond_memory_is_one_line(capsys, sixteen_gib):
    from flexobs.cli.app import main

    assert main(["table", "--stop-time", "1e9"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flexobs: error: a reference run of 1e+09 s") and err.count("\n") == 1


def test_long_runs_that_fit_still_count_their_ticks(monkeypatch):
    from flexobs import memory
    from flexobs.reference import n_ticks

    monkeypatch.setattr(memory, "available_memory", lambda: 1 << 50)
    assert n_ticks(1e5) == 250_000_000  # a whole number of ticks, however long
    assert n_ticks(4.0) == 10_000


def test_reference_multisine_components_within_the_fmus_range():
    from flexobs.reference.excitation import ExcitationConfig

    for bad in (0, 257, 2**32 + 40):
        with pytest.raises(ParameterError, match=r"1\.\.256 components"):
            ExcitationConfig(n_components=bad)
    ExcitationConfig(n_components=256)


# ------------------------------------------------------------- issue 26: sweep specs refused


@pytest.mark.parametrize("name", ["../../x", "/tmp/x", "a/b", "a\\b", ".hidden", "..", " "])
def test_an_experiment_name_is_a_plain_file_name(name):
    from flexobs.batch.spec import parse_spec
    from flexobs.errors import InputError

    data = {"experiment": {"name": name}, "defaults": {"variant": "4L"}}
    with pytest.raises(InputError, match="must be a plain file name"):
        parse_spec(data)
    assert parse_spec({**data, "experiment": {"name": "ok-1.v2"}}).name == "ok-1.v2"


@pytest.mark.parametrize(
    "trajectory, message",
    [
        ({"accel": 1e-300}, r"swings the link 9e\+298 rad"),
        ({"hold": 1e6}, r"swings the link"),
        ({"bandwidth_hz": 5000.0}, r"bandwidth_hz = 5000 Hz is above the tick's 1250 Hz"),
        ({"dither_rms": 0.1, "dither_f_min": 60.0}, r"dither_f_min must be below"),
    ],
)
def test_trajectory_values_that_would_overflow_are_refused(trajectory, message):
    from flexobs.batch.spec import parse_spec
    from flexobs.errors import InputError

    data = {
        "defaults": {"variant": "4L", "trajectory": "t"},
        "trajectories": {"t": trajectory},
    }
    with pytest.raises(InputError, match=message):
        parse_spec(data)


# ------------------------------------- issue 26: a sweep's machinery failing is not a run's row


def _dask(args, folder, log):
    """A ``dask scheduler``/``dask worker`` process (dask's CLI, through this interpreter) in
    its own session (killed as a group) and its own cache folder."""
    import os
    import subprocess
    import sys

    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "FLEXOBS_CACHE_DIR": str(folder / "cache")}
    cmd = [sys.executable, "-m", f"distributed.cli.dask_{args[0]}", *args[1:]]
    out = open(folder / log, "wb")  # noqa: SIM115 -- kept by the process
    return subprocess.Popen(
        cmd, cwd=folder, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
    )


def _cluster(folder):
    """A scheduler and one single-threaded worker on the loopback address: (address, procs)."""
    import json
    import time

    info = folder / "scheduler.json"
    s = _dask(
        ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(info)],
        folder, "scheduler.log",
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not info.is_file() and time.monotonic() < deadline:
        time.sleep(0.1)
    address = json.loads(info.read_text())["address"]
    w = _dask(["worker", address, "--nthreads", "1", "--no-dashboard"], folder / "w", "w.log")
    from dask.distributed import Client

    with Client(address, timeout=30) as c:
        c.wait_for_workers(1, timeout=60)
    return address, {"scheduler": s, "worker": w}


def _kill(procs):
    import os
    import signal

    for p in procs.values():
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)


def _sweep_spec(ssp, n):
    from flexobs.batch.spec import parse_spec

    return parse_spec(
        {
            "experiment": {"name": "lost", "ssp": str(ssp)},
            "defaults": {"stop_time": 0.4, "variant": "4L"},
            "grid": {"seed": list(range(n))},
        }
    )


@pytest.mark.parametrize("victim", ["scheduler", "worker"])
def test_losing_the_cluster_mid_sweep_stores_no_row_and_a_rerun_resumes(
    victim, ssps, tmp_path, monkeypatch
):
    """Issue 26 items 5 and "also seen": the scheduler lost mid-sweep stored the runs that never
    ran as failed rows (and a rerun skipped them); every worker lost made the sweep wait forever
    and silently. Now both stop the sweep with an InfrastructureError, the table holds the
    finished runs only, and a rerun on a fresh cluster runs the rest."""
    import os
    import re
    import signal

    from flexobs.batch import runner
    from flexobs.batch.runner import ResultsTable, run_sweep
    from flexobs.errors import InfrastructureError

    monkeypatch.setattr(runner, "WORKERLESS_NOTE", 1.0)
    spec = _sweep_spec(ssps["fmi3"], 40)
    out = tmp_path / "lost.parquet"
    address, procs = _cluster(tmp_path / "c1")
    notes: list[str] = []
    seen: list[dict] = []

    def on_row(row):
        seen.append(row)
        if len(seen) == 3:
            os.killpg(procs[victim].pid, signal.SIGKILL)

    try:
        reason = {"scheduler": "connection to the dask scheduler was lost", "worker": "no worker"}
        with pytest.raises(InfrastructureError, match=reason[victim]):
            run_sweep(
                spec, out, scheduler=address, engine="python", on_row=on_row, worker_timeout=3.0,
                on_note=notes.append,
            )  # fmt: skip
    finally:
        _kill(procs)
    if victim == "worker":  # said after WORKERLESS_NOTE, once
        (note,) = notes
        assert re.fullmatch(r"the dask cluster has had no worker for \d s; the sweep waits up to "
                            r"3 s for one", note), note  # fmt: skip
    rows = ResultsTable(out).rows
    assert 3 <= len(rows) < 40 and {r["status"] for r in rows.values()} == {"ok"}
    address, procs = _cluster(tmp_path / "c2")
    try:
        again = run_sweep(spec, out, scheduler=address, engine="python")
    finally:
        _kill(procs)
    assert again.skipped == len(rows) and again.executed == 40 - len(rows)
    assert {r["status"] for r in again.rows} == {"ok"}


def test_a_worker_that_cannot_write_its_cache_stops_the_sweep(ssps, tmp_path, monkeypatch):
    """Issue 26 item 10 on a worker of another machine: its unwritable cache is the worker's
    failure (InfrastructureError), not a failed row of each run."""
    from flexobs.batch import worker
    from flexobs.errors import InfrastructureError

    monkeypatch.setenv("FLEXOBS_CACHE_DIR", str(tmp_path / "file" / "cache"))
    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setattr(worker, "_local", type(worker._local)())
    blob = worker.SspBlob("x.ssp", "0" * 64, b"PK")
    run = _sweep_spec(ssps["fmi3"], 1).runs[0]
    with pytest.raises(InfrastructureError, match=r"cannot run the sweep: .*cache folder"):
        worker.execute_runs([run], blob)


def test_available_memory_is_the_least_of_machine_limit_and_cgroup(tmp_path, monkeypatch):
    """Issue 26 item 9: the room under RLIMIT_AS and a cgroup limit count, not only the
    machine's MemAvailable."""
    import resource

    from flexobs import memory

    monkeypatch.setattr(memory, "machine_memory", lambda: 64 << 30)
    monkeypatch.setattr(memory, "_cgroup_room", lambda: None)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    assert memory.available_memory() == (64 << 30 if soft == resource.RLIM_INFINITY else
                                         min(64 << 30, memory._address_space_room()))  # fmt: skip
    monkeypatch.setattr(memory, "_address_space_room", lambda: 3 << 30)
    assert memory.available_memory() == 3 << 30
    # a cgroup v2 limit of 2 GiB with 0.5 GiB in use
    group = tmp_path / "user.slice" / "run"
    group.mkdir(parents=True)
    (group / "memory.max").write_text(str(2 << 30))
    (group / "memory.current").write_text(str(1 << 29))
    proc = tmp_path / "cgroup"
    proc.write_text("0::/user.slice/run\n")
    monkeypatch.undo()
    monkeypatch.setattr(memory, "CGROUP_ROOT", str(tmp_path))
    real_open = open

    def fake_open(path, *a, **k):
        return real_open(proc if path == "/proc/self/cgroup" else path, *a, **k)

    monkeypatch.setattr("builtins.open", fake_open)
    assert memory._cgroup_room() == (2 << 30) - (1 << 29)
    (group / "memory.max").write_text("max\n")
    assert memory._cgroup_room() is None


def test_a_diverged_run_is_an_error_not_a_fit_of_minus_inf(ssps):
    """Issue 26 also-seen: the LPV Observer with Ntr3 = 1e-300 ran to "fit -inf %", exit 0."""
    from flexobs.ssp.simulation import simulate_ssp

    kw = {"params": "two-axis", "variant": "6L+coulomb+do+lpv", "excitation": "two-axis"}
    with pytest.raises(FMUError, match=r"the run diverged: the Observer's dq2_hat reaches"):
        simulate_ssp(ssps["two-axis-fmi3"], stop_time=1.0, observer_overrides={"Ntr3": 1e-300},
                     progress=False, **kw)  # fmt: skip
    assert simulate_ssp(ssps["two-axis-fmi3"], stop_time=1.0, progress=False, **kw).fit > 90


@pytest.mark.parametrize("ticks", [1e9, 1e16])
def test_a_fixed_flavour_step_runs_a_bounded_number_of_ticks(fmu, ticks):
    """Issue 26 also-seen: fmi3DoStep of 1e9 ticks (fmi3-fixed, no stop time) ran 23 minutes
    uninterruptibly, and 1e16 was refused as "not a whole multiple of Ts". Both are refused
    at once, with the real reason."""
    import time

    from fmpy.fmi1 import FMICallException
    from fmu_driver import Driver

    from flexobs.constants import TS
    from flexobs.fmu.build import FMI3_FIXED

    d = Driver(fmu("Plant", FMI3_FIXED))
    d.initialize()
    t0 = time.perf_counter()
    with pytest.raises(FMICallException):
        d.fmu.doStep(0.0, ticks * TS)
    assert time.perf_counter() - t0 < 1.0
    assert any("more than the 10000000 one step may run" in m for m in d.messages), d.messages
    d.free()
