"""Sweeps on a real cluster: a scheduler and workers started by dask's own CLI, as separate
processes, each worker in its own empty folder with its own cache (no access to the client's
build folder or compiled loop), and one of the two killed in the middle of a sweep (issue 16).

Bounded for CI: runs of 0.4 s, about 20 s in all with the cluster's start."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from flexobs.batch.runner import ResultsTable, run_sweep
from flexobs.batch.spec import parse_spec

STOP = 0.4
#: the columns a run's result is made of (not where, when or how fast it ran)
RESULT_COLUMNS = ("key", "status", "fit", "err_rms", "ref_rms", "error_type", "error")

DASK = Path(sys.executable).with_name("dask")


def _start(args: list[str], folder: Path, log: str) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "FLEXOBS_CACHE_DIR": str(folder / "cache")}
    out = open(folder.parent / log, "wb")  # noqa: SIM115 -- kept by the process
    # own session: its process group (nanny and worker) can be killed as a whole
    return subprocess.Popen(
        [str(DASK), *args], cwd=folder, env=env, stdout=out, stderr=subprocess.STDOUT,
        start_new_session=True,
    )  # fmt: skip


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker ... --nthreads 1`` on the loopback address."""
    if not DASK.is_file():
        pytest.skip("no dask CLI beside this interpreter")
    base = tmp_path_factory.mktemp("cluster")
    info = base / "scheduler.json"
    procs = [
        _start(
            ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)],
            base / "scheduler", "scheduler.log",
        )
    ]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not info.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        workers = {}
        for name in ("w1", "w2"):
            folder = base / name
            workers[name] = (
                _start(
                    ["worker", address, "--nthreads", "1", "--name", name, "--no-dashboard",
                     "--local-directory", str(folder / "dask")],
                    folder, f"{name}.log",
                ),
                folder,
            )  # fmt: skip
        from dask.distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in [*procs, *(w for w, _ in locals().get("workers", {}).values())]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def spec_of(ssp, cases, seeds=(0,), name="cluster") -> object:
    return parse_spec(
        {
            "experiment": {"name": name, "ssp": str(ssp)},
            "defaults": {"stop_time": STOP},
            "grid": {"seed": list(seeds)},
            "cases": cases,
        }
    )


def results(rows) -> list[tuple]:
    return [tuple(r[c] for c in RESULT_COLUMNS) for r in rows]


def test_a_sweep_on_dask_cli_workers_returns_the_in_process_rows(cluster, ssps, tmp_path):
    address, workers = cluster
    cases = [
        {"variant": "6L+coulomb+do"},
        {"variant": "6K", "params": "identified"},
        {"variant": "5L+do"},  # refused by design: a row with its reason
        {"variant": "4L", "plant": {"K22": -1.0}},  # fails in the FMU: a row with its error
    ]
    spec = spec_of(ssps["fmi3"], cases, seeds=(0, 1))
    here = run_sweep(spec, tmp_path / "here.parquet", workers=0)
    there = run_sweep(spec, tmp_path / "there.parquet", scheduler=address)
    assert there.executed == 8 and there.workers == 2
    assert results(there.rows) == results(here.rows)
    by_variant = {r["variant"]: r for r in there.rows}
    assert by_variant["5L+do"]["error_type"] == "DesignError"
    bad = by_variant["4L"]
    assert bad["status"] == "failed" and bad["error_type"] == "FMUError"
    assert "K22" in bad["error"] and "below its minimum" in bad["error"]
    # the runs ran in the CLI's worker processes, from the shipped bytes in their own caches
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in there.rows}
    assert os.getpid() not in pids and pids
    for _, folder in workers.values():
        assert not (folder / "build").exists()
        assert any((folder / "cache" / "sweep").glob("*-flexobs-fmi3.ssp"))


def test_a_worker_that_cannot_load_the_fmus_is_one_clear_line_per_run(cluster, ssps, tmp_path):
    """An .ssp whose FMUs have no binary for the workers' platform (as if built elsewhere)."""
    address, _ = cluster
    from fmpy import platform_tuple

    foreign = tmp_path / "foreign.ssp"
    with zipfile.ZipFile(ssps["fmi3"]) as src, zipfile.ZipFile(foreign, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename.endswith(".fmu"):
                data = _moved_binaries(data, platform_tuple, "aarch64-darwin", tmp_path)
            dst.writestr(info, data)
    spec = spec_of(foreign, [{"variant": "4L"}, {"variant": "6L"}], seeds=(0, 1, 2))
    o = run_sweep(spec, tmp_path / "foreign.parquet", scheduler=address)
    assert o.executed == 6 and len(o.errored) == 6
    for r in o.rows:
        assert r["error_type"] == "FMUError" and "\n" not in r["error"]
        assert r["error"].endswith(f"has no binary for {platform_tuple}")


def _moved_binaries(fmu: bytes, here: str, there: str, tmp: Path) -> bytes:
    src_path, dst_path = tmp / "in.fmu", tmp / "out.fmu"
    src_path.write_bytes(fmu)
    with zipfile.ZipFile(src_path) as src, zipfile.ZipFile(dst_path, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            info.filename = info.filename.replace(f"binaries/{here}/", f"binaries/{there}/")
            dst.writestr(info, data)
    return dst_path.read_bytes()


def test_killing_one_of_two_workers_mid_sweep_loses_and_duplicates_no_row(cluster, ssps, tmp_path):
    """SIGKILL to one worker's process group (nanny included) while the sweep runs: the other
    finishes it, every run is recorded once, the results are those of an undisturbed sweep.
    (Last in this module: it leaves one worker.)"""
    address, workers = cluster
    cases = [{"variant": v} for v in ("4L", "6L+coulomb", "6K+do", "7K+coulomb")]
    spec = spec_of(ssps["fmi2"], cases, seeds=range(6))  # 24 runs
    # the python loop: ~0.1 s a run, so the kill surely meets runs in flight
    calm = run_sweep(spec, tmp_path / "calm.parquet", scheduler=address, engine="python")
    assert calm.executed == 24 and not calm.failed
    from dask.distributed import Client

    with Client(address, timeout=30) as c:
        names = {a: w["name"] for a, w in c.scheduler_info(n_workers=-1)["workers"].items()}
        pids = {names[a]: pid for a, pid in c.run(os.getpid).items()}
    assert len({r["worker"] for r in calm.rows}) == 2  # both took part
    victim, survivor = "w2", "w1"
    seen: list[dict] = []
    killed_at: list[int] = []

    def on_row(row: dict) -> None:
        seen.append(row)
        if len(seen) == 4:
            os.killpg(workers[victim][0].pid, signal.SIGKILL)
            killed_at.append(len(seen))

    out = tmp_path / "killed.parquet"
    hit = run_sweep(spec, out, scheduler=address, engine="python", on_row=on_row)
    assert killed_at == [4] and workers[victim][0].wait(timeout=10) == -signal.SIGKILL
    assert hit.executed == 24 and len(seen) == 24  # every run recorded once
    assert sorted(r["key"] for r in seen) == sorted(r.key for r in spec.runs)
    table = ResultsTable(out)
    assert sorted(table.rows) == sorted(r.key for r in spec.runs)
    assert results(hit.rows) == results(calm.rows)
    # the sweep went on after the kill, on the survivor alone
    after = [int(r["worker"].rsplit(":", 1)[1]) for r in seen[4:]]
    # (the rows of one chunk the victim had sent before it died may still arrive)
    assert after[-1] == pids[survivor] and after.count(pids[victim]) <= 2, (after, pids)
