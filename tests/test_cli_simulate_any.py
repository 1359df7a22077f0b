"""``flexobs simulate`` on systems flexobs did not write (issue 24 parts 1, 5 and 6): a single
FMU wrapped in memory, an .ssp of "vendor" FMUs (C, compiled by the tests; pythonfmu at 2 ms),
--record/--set/--params/--step-size/--start-time/--out, the options of flexobs's own system
refused for another one and vice versa, an FMU that asks to terminate, and --isolate/--timeout
on a C FMU that segfaults or hangs in its doStep: one line, the results so far, nothing left
running."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_session import cli, nothing_left
from cosim_fixtures.rate import build_rate_fmu
from cosim_fixtures.support import Comp, FmuSet, patch_fmu, session_fmus, ssd, ssv, write_ssp

from flexobs.cosim import Master, read_csv_columns

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> FmuSet:
    return session_fmus(tmp_path_factory.mktemp("cosim"))


@pytest.fixture(scope="module")
def rate(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_rate_fmu(tmp_path_factory.mktemp("rate") / "Rate.fmu", 0.002, stop_time=0.1)


@pytest.fixture(scope="module")
def vendor_ssp(tmp_path_factory: pytest.TempPathFactory, fmus: FmuSet) -> Path:
    """Fast (0.4 ms, C) -> Gain (2 ms, pythonfmu) -> Slow (10 ms, C), DefaultExperiment 0.1 s."""
    d = tmp_path_factory.mktemp("vendor")
    files = {
        "resources/Fast.fmu": build_rate_fmu(d / "Fast.fmu", 0.0004),
        "resources/Slow.fmu": build_rate_fmu(d / "Slow.fmu", 0.01),
        "resources/Gain.fmu": patch_fmu(fmus.gain, d / "Gain.fmu", step_size=0.002),
    }
    rate = [("u", "input"), ("y", "output"), ("n", "output")]
    comps = [
        Comp("Fast", "resources/Fast.fmu", rate),
        Comp("Gain", "resources/Gain.fmu", [("u", "input"), ("y", "output")]),
        Comp("Slow", "resources/Slow.fmu", rate),
    ]
    text = ssd(comps, [("Fast.y", "Gain.u"), ("Gain.y", "Slow.u")], stop_time=0.1)
    return write_ssp(d / "vendor.ssp", text, files)


def test_one_fmu_alone_equals_the_master_on_its_wrapper(rate: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.csv"
    code, stdout, err, _ = cli("simulate", rate, "--set", "Rate.u=2", "--set", "a=0.25",
                               "--out", out)  # fmt: skip
    assert code == 0, err
    assert stdout[0].startswith("Rate.fmu: 1 component(s), base step 0.002 s")
    got = read_csv_columns(out, ["Rate.y", "Rate.n"])
    assert list(got) == ["time", "Rate.y", "Rate.n"]
    assert len(got["time"]) == 50  # the FMU's DefaultExperiment: 0.1 s at 2 ms
    from flexobs.cosim.system import single_fmu_ssp

    with (
        single_fmu_ssp(rate) as s,
        Master(
            s, record=["Rate.y", "Rate.n"], extra_parameters={"Rate": {"u": 2.0, "a": 0.25}}
        ) as m,
    ):
        want = m.run(0.1)
    np.testing.assert_array_equal(got["time"], want["time"])
    np.testing.assert_array_equal(got["Rate.y"], want["Rate.y"])
    np.testing.assert_array_equal(got["Rate.n"], want["Rate.n"])


def test_start_time_and_step_size_of_a_single_fmu(tmp_path: Path) -> None:
    fmu = build_rate_fmu(tmp_path / "Late.fmu", 0.002, start_time=1.0, stop_time=1.02)
    out = tmp_path / "late.parquet"
    # the FMU refuses a step that does not start where the last ended (t0 from setupExperiment)
    code, _, err, _ = cli("simulate", fmu, "--step-size", "0.001", "--out", out)
    assert code == 0, err
    import pyarrow.parquet as pq

    t = pq.read_table(out).column("time").to_numpy()
    np.testing.assert_array_equal(t, 1.0 + np.arange(20) * 0.001)
    code, _, err, _ = cli("simulate", fmu, "--start-time", "0.5", "--stop-time", "0.51")
    assert code == 0, err


def test_vendor_system_record_set_params_and_step_sizes(vendor_ssp: Path, tmp_path: Path):
    out = tmp_path / "v.csv"
    params = tmp_path / "p.ssv"
    params.write_text(ssv({"Fast.a": 0.75, "Gain.k": 3.0}))
    code, stdout, err, _ = cli("simulate", vendor_ssp, "--record", "*.y", "Slow.n",
                               "--params", params, "--set", "Gain.c=0.5",
                               "--step-size", "Slow=0.004", "--out", out)  # fmt: skip
    assert code == 0, err
    assert "base step 0.0004 s (Fast 0.0004 s, Gain 0.002 s, Slow 0.004 s)" in stdout[0]
    got = read_csv_columns(out, ["Fast.y", "Gain.y", "Slow.y", "Slow.n"])
    with Master(
        vendor_ssp,
        record=["Fast.y", "Gain.y", "Slow.y", "Slow.n"],
        extra_parameters={"Fast": {"a": 0.75}, "Gain": [{"k": 3.0}, {"c": 0.5}]},
        component_steps={"Slow": 0.004},
    ) as m:
        want = m.run(0.1)
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    assert got["Slow.n"][-1] == 24  # a doStep every 10 base steps, the last one by 0.1 s


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--variant", "6L"], "--variant: only for flexobs's own system"),
        (["--excitation", "slow"], "--excitation: only for flexobs's own system"),
        (["--record", "Nope.*"], "--record 'Nope.*' matches no variable"),
        (["--set", "Fast.nope=1"], "--set 'Fast.nope': component Fast has no such variable"),
        (["--set", "Fast.a=x"], "--set 'Fast.a=x': 'x' is not a Real value"),
        (["--step-size", "Fast=-1"], "--step-size 'Fast=-1': need a positive step"),
        (["--step-size", "0.0008"], "the requested step size = 0.0008 s; Fast"),
        (["--out", "x.txt"], "the suffix must be one of .csv, .parquet"),
    ],
)
def test_bad_options_are_one_line(vendor_ssp: Path, args: list[str], needle: str) -> None:
    code, _, err, _ = cli("simulate", vendor_ssp, *args)
    assert code == 2 and len(err) == 1 and needle in err[0], err


def test_generic_and_own_options_on_flexobs_own_system(tmp_path: Path, rate: Path):
    names = ("Excitation", "Plant", "Observer", "DisturbanceObserver")
    text = ssd([Comp(n, "resources/Rate.fmu", [("u", "input")]) for n in names])
    ours = write_ssp(tmp_path / "ours.ssp", text, {"resources/Rate.fmu": rate})
    code, _, err, _ = cli("simulate", ours, "--record", "Plant.*", "--variant", "6L")
    assert code == 2 and len(err) == 1, err
    assert "--variant runs flexobs's own system with its designs, --record runs any" in err[0]
    # the generic options alone run it as any system, as its SSD binds it (Plant.*: its 7
    # variables, parameters too)
    code, stdout, err, _ = cli("simulate", ours, "--record", "Plant.*", "--stop-time", "0.01")
    assert code == 0 and "4 component(s)" in stdout[0] and "7 signals recorded" in stdout[0], err


def test_an_fmu_that_terminates_ends_the_run_with_exit_0(rate: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.csv"
    code, stdout, err, _ = cli("simulate", rate, "--set", "fail_mode=3", "--set",
                               "fail_at=0.05", "--out", out)  # fmt: skip
    assert code == 0, err
    assert "Rate ended the simulation (fmi2DoStep at t = 0.05 s)" in stdout
    t = read_csv_columns(out, [])["time"]
    assert len(t) == 26 and t[-1] == pytest.approx(0.05)


@pytest.mark.parametrize(
    "mode, options, what",
    [
        (1, ["--isolate", "--engine", "python"], "crashed (SIGSEGV)"),
        (1, ["--isolate", "--engine", "native"], "crashed (SIGSEGV)"),
        (2, ["--timeout", "2", "--engine", "python"], "had not returned when the --timeout"),
        (2, ["--isolate", "--timeout", "2", "--engine", "native"], "had not returned"),
    ],
)
def test_a_crashing_or_hanging_vendor_fmu_is_one_line_with_the_results_so_far(
    vendor_ssp: Path, tmp_path: Path, mode: int, options: list[str], what: str
) -> None:
    out, tmp = tmp_path / "c.csv", tmp_path / "tmp"
    tmp.mkdir()
    t0 = time.monotonic()
    code, stdout, err, pgid = cli("simulate", vendor_ssp, "--set", f"Slow.fail_mode={mode}",
                                  "--set", "Slow.fail_at=0.05", *options, "--out", out,
                                  tmp=tmp)  # fmt: skip
    assert time.monotonic() - t0 < 60
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"flexobs: error: Slow: fmi2DoStep at t = 0.05 s {what}"), err
    assert err[0].endswith("the results up to t = 0.05 s kept")
    assert f"wrote {out}" in stdout
    got = read_csv_columns(out, ["Fast.y", "Slow.y"])
    assert len(got["time"]) == 126  # ticks 0..125: the crash was in the step from tick 125
    # the rows are those of a run that did not crash
    with Master(vendor_ssp, record=["Fast.y", "Slow.y"]) as m:
        want = m.run(0.06)
    for name in ("Fast.y", "Slow.y"):
        np.testing.assert_array_equal(got[name], want[name][:126], err_msg=name)
    assert nothing_left(pgid)
    assert not list(tmp.iterdir())  # the child's unpacked FMUs and the SSP's folder removed


def test_isolated_run_equals_the_in_process_run(vendor_ssp: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert cli("simulate", vendor_ssp, "--out", a)[0] == 0
    for engine in ("python", "native"):
        code, stdout, err, _ = cli("simulate", vendor_ssp, "--isolate", "--timeout", "60",
                                   "--engine", engine, "--out", b)  # fmt: skip
        assert code == 0, err
        assert a.read_bytes() == b.read_bytes()


def test_interrupting_the_parent_leaves_no_child(vendor_ssp: Path, tmp_path: Path) -> None:
    p = subprocess.Popen(
        [sys.executable, "-m", "flexobs.cli", "simulate", str(vendor_ssp), "--set",
         "Slow.fail_mode=2", "--set", "Slow.fail_at=0.0", "--isolate"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    time.sleep(3)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    time.sleep(0.2)
    assert nothing_left(p.pid)


def test_system_and_lenient_are_passed_to_the_loader(vendor_ssp: Path) -> None:
    code, _, err, _ = cli("simulate", vendor_ssp, "--system", "Test", "--lenient")
    assert code == 0, err


def test_an_unknown_system_is_one_line(vendor_ssp: Path) -> None:
    code, _, err, _ = cli("simulate", vendor_ssp, "--system", "NoSuchSystem")
    assert code == 2 and len(err) == 1 and "NoSuchSystem" in err[0], err


def test_an_fmu_error_in_an_isolated_run_is_the_in_process_message(vendor_ssp: Path) -> None:
    args = ("simulate", vendor_ssp, "--set", "Slow.fail_mode=4", "--set", "Slow.fail_at=0.05")
    code, _, err, pgid = cli(*args, "--isolate")
    code_in, _, err_in, _ = cli(*args)
    assert code == code_in == 2
    assert err == err_in and err[0].startswith("flexobs: error: FMU Slow (resources/Slow.fmu): "
                                               "fmi2DoStep returned Error at tick 125")  # fmt: skip
    assert any("fail_mode 4: refused" in line for line in err)
    assert nothing_left(pgid)


def test_run_isolated_equals_run_with_an_input_override(vendor_ssp: Path) -> None:
    from flexobs.cosim.isolation import run_isolated

    u = np.cos(0.1 * np.arange(250))
    record = ["Fast.u", "Fast.y", "Slow.n"]
    with Master(vendor_ssp, record=record, input_override={"Fast.u": u}) as m:
        want = m.run(0.1)
        for engine in ("python", "native"):
            got = run_isolated(m, 0.1, timeout=60, engine=engine)
            assert got.failure is None and got.terminated is None
            for name in ("time", *record):
                np.testing.assert_array_equal(got.results[name], want[name], err_msg=name)


def test_one_fmu_alone_equals_fmpy_simulate_fmu(rate: Path, tmp_path: Path) -> None:
    """The same FMU, the same step: flexobs simulate's CSV equals fmpy.simulate_fmu's samples
    bit for bit (fmpy adds a last row at the stop time; the input u stays 0, so fmpy's step
    (n+1)h - nh, which may differ from h by an ulp, does not enter y = a x + h u + t)."""
    import fmpy

    out = tmp_path / "alone.csv"
    code, _, err, _ = cli("simulate", rate, "--set", "a=0.5", "--out", out)
    assert code == 0, err
    got = read_csv_columns(out, ["Rate.y", "Rate.n"])
    theirs = fmpy.simulate_fmu(str(rate), start_values={"a": 0.5}, step_size=0.002,
                               stop_time=0.1, output=["y", "n"])  # fmt: skip
    assert len(theirs) == len(got["time"]) + 1
    for ours, name in (("time", "time"), ("Rate.y", "y"), ("Rate.n", "n")):
        np.testing.assert_array_equal(got[ours], theirs[name][:-1], err_msg=name)
