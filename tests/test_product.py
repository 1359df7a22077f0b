"""``flexobs build`` and ``flexobs demo``'s build (flexobs.ssp.product, issue 28): the pool
changes the wall time, never a byte; the demo builds only the FMI 3 system it runs."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest

from flexobs.errors import FMUError
from flexobs.fmu.build import cross_available, cs_plans, execute_plans
from flexobs.ssp.product import build_all, build_demo

COUNTER = Path(__file__).parent / "fixtures" / "counter"


def _files(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` by its relative path: the SHA-256 of its bytes."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    """The host-only product built with one compilation at a time."""
    out = tmp_path_factory.mktemp("serial")
    build_all(out, pythonfmu=False, cross=False, jobs=1)
    return out


def test_pool_and_serial_build_write_the_same_bytes(serial, tmp_path):
    """Every output file (40: FMUs, their hashes, the ME system's folder, every .ssp) of a build
    in a pool of 3 equals the serial build's, byte for byte; built seconds apart, so the
    archives' dates cannot be the build's time. (The pythonfmu flavour is left out: pythonfmu
    writes a time-based guid and the build's date into each modelDescription.xml.)"""
    build_all(tmp_path, pythonfmu=False, cross=False, jobs=3)
    want, got = _files(serial), _files(tmp_path)
    assert len(want) == 40 and any(n.endswith(".ssp") for n in want)
    assert sorted(got) == sorted(want)
    assert [n for n in want if got[n] != want[n]] == []


def test_demo_builds_only_the_fmi3_system(serial, tmp_path):
    """Four FMI 3 FMUs and flexobs-fmi3.ssp, nothing else; the same bytes as the full
    (host-only) build's; a second call rebuilds nothing."""
    ssp = build_demo(tmp_path)
    assert ssp == tmp_path / "flexobs-fmi3.ssp"
    files = _files(tmp_path)
    names = ("DisturbanceObserver", "Excitation", "Observer", "Plant")
    fmus = [f"fmi3/{n}.fmu{ext}" for n in names for ext in ("", ".sha256")]
    assert sorted(files) == sorted(["flexobs-fmi3.ssp", *fmus])
    assert {n: files[n] for n in files} == {n: _files(serial)[n] for n in files}
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    build_demo(tmp_path)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


@pytest.mark.skipif(not cross_available(), reason="needs ziglang for the portable build")
def test_demo_keeps_an_up_to_date_portable_fmu(tmp_path, monkeypatch):
    """After a portable build, the host-only build of the demo keeps the portable FMU (it runs
    here too) instead of replacing it; without ``keep_portable`` it is replaced."""
    monkeypatch.setenv("FLEXOBS_BUILD_CACHE", str(tmp_path / "cache"))
    plans = cs_plans([COUNTER], (3,))
    portable = execute_plans(tmp_path / "out", plans, cross=True)["Counter"][3]
    before = portable.read_bytes()
    kept = execute_plans(tmp_path / "out", plans, cross=False, keep_portable=True)
    assert kept["Counter"][3] == portable and portable.read_bytes() == before
    execute_plans(tmp_path / "out", plans, cross=False)
    assert portable.read_bytes() != before


@pytest.mark.parametrize("jobs", [0, -1, 2.5, 5000])
def test_jobs_out_of_range_is_refused(jobs, tmp_path):
    with pytest.raises(FMUError, match="jobs"):
        execute_plans(tmp_path, cs_plans([COUNTER], (3,)), cross=False, jobs=jobs)


def test_one_fmu_planned_twice_is_refused(tmp_path):
    plans = cs_plans([COUNTER], (3,))
    with pytest.raises(FMUError, match="planned twice"):
        execute_plans(tmp_path, plans * 2, cross=False)


def test_the_pool_is_sized_by_the_cpu_count(monkeypatch, tmp_path):
    """No ``jobs``: one worker per CPU (at most one per compilation)."""
    import flexobs.fmu.build as build

    seen = []

    class Recording(build.ThreadPoolExecutor):
        def __init__(self, max_workers: int) -> None:
            seen.append(max_workers)
            super().__init__(max_workers=max_workers)

    monkeypatch.setattr(build, "ThreadPoolExecutor", Recording)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    execute_plans(tmp_path, cs_plans([COUNTER], (3, 2)), cross=False)
    assert seen == [2]


def test_pythonfmu_builds_beside_the_compilations(serial, tmp_path):
    """With the pool, the pythonfmu flavour is built while the compilers run (here: none, the
    native FMUs being up to date): its four FMUs and two SSPs appear, the rest stays as it was."""
    out = tmp_path / "build"
    shutil.copytree(serial, out)  # copy2: the dates too, so that nothing is stale
    before = _files(out)
    ssps = build_all(out, pythonfmu=True, cross=False)
    after = _files(out)
    assert {n: after[n] for n in before} == before
    new = sorted(set(after) - set(before))
    assert [n for n in new if n.endswith(".fmu")] == [
        f"pythonfmu/{c}.fmu" for c in ("DisturbanceObserver", "Excitation", "Observer", "Plant")
    ]
    assert ssps["pythonfmu"].is_file() and ssps["two-axis-pythonfmu"].is_file()
