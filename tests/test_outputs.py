"""flexobs.outputs: output paths checked before a run, files written atomically, one writer per
results table; and the writers that use them (issue 14)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from flexobs.errors import InputError


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_an_interrupted_signals_csv_keeps_the_old_file(tmp_path, monkeypatch):
    from flexobs.ssp import simulation

    out = tmp_path / "run.csv"
    out.write_text("time,dq2\n0.0,1.0\n")

    import csv

    real_writer = csv.writer

    def half_then_interrupt(fh, *a, **k):  # the header, half a row, then Ctrl-C
        inner = real_writer(fh, *a, **k)

        class Writer:
            rows = 0

            def writerow(self, row):
                Writer.rows += 1
                if Writer.rows == 2:
                    fh.write("0.0,")
                    raise KeyboardInterrupt
                inner.writerow(row)

        return Writer()

    monkeypatch.setattr(csv, "writer", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        simulation.write_signals_csv(out, {"time": np.zeros(3), "dq2": np.ones(3)})
    assert out.read_text() == "time,dq2\n0.0,1.0\n" and _leftovers(tmp_path) == []


def test_write_ssv_is_atomic(tmp_path, monkeypatch):
    from flexobs.ssp.ssv import read_ssv, write_ssv

    path = write_ssv(tmp_path / "a.ssv", {"x": 1.5}, "a")
    before = path.read_bytes()
    monkeypatch.setattr("os.replace", lambda *a: (_ for _ in ()).throw(OSError(28, "No space")))
    with pytest.raises(InputError, match="cannot write .*a.ssv: No space"):
        write_ssv(path, {"x": 2.5}, "a")
    assert path.read_bytes() == before and read_ssv(path) == {"x": 1.5}
    assert _leftovers(tmp_path) == []


def test_results_table_flush_is_atomic(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    from flexobs.batch.runner import ResultsTable

    t = ResultsTable(tmp_path / "r.parquet")
    t.add({"key": "a", "status": "ok"})
    t.flush()

    def broken(table, where, *a, **k):
        with open(where, "wb") as fh:
            fh.write(b"PAR1")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pq, "write_table", broken)
    t.add({"key": "b", "status": "ok"})
    with pytest.raises(InputError, match="No space"):
        t.flush()
    assert list(ResultsTable(tmp_path / "r.parquet").rows) == ["a"]
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    "target, kw, message",
    [
        ("{tmp}", {}, "is a folder"),
        ("{tmp}/file.txt/x.csv", {}, "is not a folder"),
        ("/proc/x", {}, "cannot write"),
        ("/dev/full", {}, "not a regular file"),
        ("{tmp}/x.xyz", {"plot": True}, "unknown image format 'xyz'"),
        ("{tmp}/x", {"plot": True}, "no image format"),
        ("{tmp}/file.txt", {"folder": True}, "is a file, not a folder"),
        ("/proc/x/y", {"folder": True}, "cannot create"),
    ],
)
def test_check_output_refuses(tmp_path, target, kw, message):
    from flexobs.outputs import check_output

    (tmp_path / "file.txt").write_text("keep")
    with pytest.raises(InputError, match=message):
        check_output(target.format(tmp=tmp_path), "--out", **kw)


def test_check_output_accepts_and_creates_the_parent(tmp_path):
    from flexobs.outputs import check_output

    assert check_output(tmp_path / "a" / "b.png", plot=True) == tmp_path / "a" / "b.png"
    assert (tmp_path / "a").is_dir() and not (tmp_path / "a" / "b.png").exists()
    assert check_output(tmp_path / "c", folder=True).is_dir()


def test_a_second_sweep_into_the_same_table_is_refused_not_merged_away(tmp_path):
    """Two processes: the first holds the table's lock; the second sweep refuses (one line)
    instead of replacing the first's rows with its own."""
    from flexobs.batch.runner import run_sweep
    from flexobs.batch.spec import parse_spec

    table = tmp_path / "t.parquet"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(
                f"""
                import sys, time
                from flexobs.outputs import exclusive_lock
                with exclusive_lock({str(table)!r}):
                    print("locked", flush=True)
                    sys.stdin.readline()
                """
            ),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        fake = tmp_path / "fake.ssp"
        fake.write_bytes(b"")
        spec = parse_spec(
            {"experiment": {"name": "t", "ssp": str(fake)}, "defaults": {"variant": "4L"}},
            origin="t",
        )
        with pytest.raises(
            InputError, match=rf"being written by another writer \(pid {holder.pid}"
        ):
            run_sweep(spec, table, workers=0)
        assert not table.exists()
    finally:
        holder.communicate("\n", timeout=30)
    assert holder.returncode == 0 and not (tmp_path / "t.parquet.lock").exists()
    # released: the next writer gets the lock
    from flexobs.outputs import exclusive_lock

    with exclusive_lock(table) as lock:
        assert lock.read_text().strip().isdigit()


def test_lock_threads_in_one_process(tmp_path):
    import threading

    from flexobs.outputs import exclusive_lock

    errors = []
    inside = threading.Event()
    release = threading.Event()

    def first():
        with exclusive_lock(tmp_path / "x"):
            inside.set()
            release.wait(10)

    t = threading.Thread(target=first)
    t.start()
    inside.wait(10)
    try:
        with exclusive_lock(tmp_path / "x"):
            pass
    except InputError as exc:
        errors.append(str(exc))
    release.set()
    t.join()
    assert len(errors) == 1 and "another writer" in errors[0]


def test_a_failed_ssp_packaging_keeps_the_old_archive(tmp_path):
    from flexobs.ssp.system import COMPONENT_NAMES, package_ssp

    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for n in COMPONENT_NAMES:
        (fmus / f"{n}.fmu").write_bytes(b"fmu")
    folder = tmp_path / "ssp"
    folder.mkdir()  # no SystemStructure.ssd: the zip fails after it was opened
    out = tmp_path / "out"
    out.mkdir()
    (out / "x.ssp").write_bytes(b"old")
    with pytest.raises(InputError, match="SystemStructure.ssd"):
        package_ssp(out / "x.ssp", fmus, folder)
    assert (out / "x.ssp").read_bytes() == b"old" and _leftovers(out) == []
    assert sorted(p.name for p in out.iterdir()) == ["x.ssp"]


def test_windows_lock_branch_refuses_a_second_holder(tmp_path, monkeypatch):
    """On Windows the lock is msvcrt.locking(fd, LK_NBLCK, 1), which raises OSError when another
    handle holds the byte (Python docs, msvcrt); emulated here by a fake msvcrt that keeps the
    locked files: the second holder must get the one-line refusal, and the file stays (Windows
    cannot remove an open file)."""
    import sys
    import types

    from flexobs import outputs

    held: set[tuple[int, int]] = set()

    def locking(fd: int, mode: int, nbytes: int) -> None:
        assert mode == fake.LK_NBLCK and nbytes == 1
        st = os.fstat(fd)
        if (st.st_dev, st.st_ino) in held:
            raise OSError(36, "Resource deadlock avoided")
        held.add((st.st_dev, st.st_ino))

    fake = types.SimpleNamespace(LK_NBLCK=2, locking=locking)
    monkeypatch.setitem(sys.modules, "msvcrt", fake)
    monkeypatch.setattr(outputs, "_WINDOWS", True)
    table = tmp_path / "t.parquet"
    with outputs.exclusive_lock(table, "results table") as lock:
        with pytest.raises(InputError, match=r"results table .* is being written by another"):
            with outputs.exclusive_lock(table, "results table"):
                pass
    monkeypatch.undo()
    assert lock.exists()  # not unlinked on Windows
