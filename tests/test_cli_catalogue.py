"""The CLI's contract, case by case (issue 14): invalid input is exit status 2 and at most one
line on stderr (``flexobs: error: ...``), never a traceback, and no partial output file; a
sweep whose runs errored is exit status 1; an interrupt is exit status 130. In process through
``flexobs.cli.main`` where a crash cannot happen, in a subprocess where it is the point."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from flexobs.cli import main

STOP = "0.4"


@pytest.fixture(scope="module")
def files(tmp_path_factory, ssps):
    d = tmp_path_factory.mktemp("catalogue")
    (d / "file.txt").write_text("a file\n")
    (d / "log.csv").write_text("time,Iref2\n" + "".join(f"{k * 4e-4!r},0.1\n" for k in range(2000)))
    (d / "text.csv").write_text("time,Iref2\n0.0,abc\n")
    rows = "".join(f"{k * 4e-4!r},0.1,{k * 1e-6!r},0.0\n" for k in range(2500))
    (d / "tune.csv").write_text("time,Iref2,q2m,dq2\n" + rows)
    (d / "tune_short.csv").write_text("time,Iref2,q2m,dq2\n" + "".join(rows.splitlines(True)[:100]))
    (d / "tune_nan.csv").write_text("time,Iref2,q2m\n0.0,0.1,0.0\n0.0004,0.1,nan\n")
    (d / "nocol.csv").write_text("time,x\n0.0,1.0\n")
    (d / "offgrid.csv").write_text("time,Iref2\n0.0,1.0\n0.5,1.0\n")
    (d / "bad.ssv").write_text("<ParameterSet")
    (d / "bad.toml").write_text("[experiment\n")
    (d / "latin1.toml").write_bytes(b"# \xe9t\xe9\n[experiment]\n")
    (d / "g.json").write_text("[1, 2")
    spec = f'[experiment]\nname = "cat"\nssp = "{ssps["fmi3"]}"\n[defaults]\n'
    (d / "nan.toml").write_text(spec + 'stop_time = nan\nvariant = "4L"\n')
    (d / "ok.toml").write_text(spec + f'stop_time = {STOP}\nvariant = "4L"\n')
    (d / "unknown.toml").write_text(spec + 'stop_time = 0.4\nvariant = "4L"\nbogus = 1\n')
    (d / "refused.toml").write_text(spec + 'stop_time = 0.4\nvariant = "5L+do"\n')
    (d / "fake.ssp").write_bytes(b"not a zip")
    (d / "errors.toml").write_text(
        f'[experiment]\nname = "err"\nssp = "{d / "fake.ssp"}"\n[defaults]\nstop_time = 0.4\n'
        'variant = "4L"\n'
    )
    (d / "dir").mkdir()
    # issue 26 item 1: a stray quote opens a field that runs past the csv module's 128 KiB limit
    filler = "".join(f"{k * 4e-4!r},0.1,0.0,0.0\n" for k in range(1, 8000))
    (d / "quote.csv").write_text('time,Iref2,q2m,dq2\n0.0,"0.1,0.0,0.0\n' + filler)
    # issue 26 item 2: a log in other units (x 1e300 or x 1e-200), a gyro that varies
    for name, scale in (("huge", 1e300), ("tiny", 1e-200)):
        lines = (
            (k * 4e-4, 0.5 * math.sin(0.0075 * k), 1e-4 * k, math.cos(0.0075 * k))
            for k in range(2500)
        )
        text = "".join(f"{t!r},{i * scale!r},{q * scale!r},{g * scale!r}\n" for t, i, q, g in lines)
        (d / f"tune_{name}.csv").write_text("time,Iref2,q2m,dq2\n" + text)
    # issue 26 items 6-8 and the [quick] typo: invalid specs, exit 2 before any run
    traj = "[trajectories.slow]\nspeeds = [0.3]\naccel = 1e-300\n"
    (d / "accel.toml").write_text(spec + 'variant = "4L"\ntrajectory = "slow"\n' + traj)
    (d / "abs-name.toml").write_text(
        f'[experiment]\nname = "{d}/abs"\nssp = "{d / "fake.ssp"}"\n[defaults]\nvariant = "4L"\n'
    )
    (d / "quick-typo.toml").write_text(
        spec + f'stop_time = {STOP}\nvariant = "4L"\n[quick]\ndefaults = {{ stop_tme = 0.2 }}\n'
    )
    axis = "[" + ", ".join(str(k) for k in range(1000)) + "]"
    (d / "huge-grid.toml").write_text(
        spec + f'variant = "4L"\n[grid]\nseed = {axis}\nkalman_bits = {axis}\ndo_order = {axis}\n'
    )
    (d / "rest.csv").write_text(
        "time,Iref2\n" + "".join(f"{k * 4e-4!r},0.0\n" for k in range(2000))
    )
    # issue 26 item 12: an SSD with a DOCTYPE declaring an external entity
    _doctype_ssp(ssps["fmi3"], d / "doctype.ssp")
    return d


def _doctype_ssp(src, dst):
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "SystemStructure.ssd":
                head, rest = data.split(b"?>", 1)
                body = rest.replace(b"<ssd:Elements>", b"<ssd:Elements>&e;", 1)
                doctype = b'<!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/hostname">]>'
                data = head + b"?>" + doctype + body
            zout.writestr(info.filename, data)


def _fill(argv, d, ssps):
    return [a.format(d=d, ssp=ssps["fmi3"]) for a in argv]


SIM = ["simulate", "{ssp}", "--stop-time", STOP]


def TUNE(log: str, model: str = "6") -> list[str]:  # noqa: N802 (reads like SIM)
    return ["tune", "{d}/" + log, "--model", model, "--observer", "kalman"]


# (id, argv, exit status, a word stderr must hold, output path that must not exist afterwards)
CASES = [
    # output paths, checked before the run
    ("out-is-dir", [*SIM, "--out", "{d}/dir"], 2, "is a folder", None),
    ("out-under-file", [*SIM, "--out", "{d}/file.txt/x.csv"], 2, "not a folder", None),
    ("out-proc", [*SIM, "--out", "/proc/x"], 2, "cannot write", "/proc/x"),
    ("out-dev-full", [*SIM, "--out", "/dev/full"], 2, "not a regular file", None),
    ("plot-unknown-format", [*SIM, "--plot", "{d}/x.xyz"], 2, "image format", "{d}/x.xyz"),
    ("plot-is-dir", [*SIM, "--plot", "{d}/dir"], 2, "is a folder", None),
    (
        "ssv-is-file",
        ["design", "--model", "4", "--observer", "luenberger", "--ssv", "{d}/file.txt"],
        2,
        "not a folder",
        None,
    ),
    ("build-out-file", ["build", "--out", "{d}/file.txt"], 2, "not a folder", None),
    ("demo-out-dir-file", ["demo", "--out-dir", "{d}/file.txt"], 2, "not a folder", None),
    (
        "sweep-out-dir",
        ["sweep", "{d}/ok.toml", "--workers", "0", "--out", "{d}/dir"],
        2,
        "is a folder",
        None,
    ),
    ("report-out-file", ["report", "--out", "{d}/file.txt"], 2, "not a folder", None),
    ("experiment-out-dir", ["experiment", "friction", "--out", "{d}/dir"], 2, "is a folder", None),
    (
        "identify-plot-format",
        [
            "identify",
            "{d}/log.csv",
            "--time",
            "time",
            "--position",
            "Iref2",
            "--torque",
            "Iref2",
            "--plot",
            "{d}/f.xyz",
        ],
        2,
        "image format",
        "{d}/f.xyz",
    ),
    # tracebacks before
    (
        "input-stop-nan",
        [*SIM[:2], "--input", "{d}/log.csv", "--stop-time", "nan"],
        2,
        "finite",
        None,
    ),
    (
        "input-stop-inf",
        [*SIM[:2], "--input", "{d}/log.csv", "--stop-time", "inf"],
        2,
        "finite",
        None,
    ),
    (
        "spec-stop-nan",
        ["sweep", "{d}/nan.toml", "--workers", "0", "--out", "{d}/nan.parquet"],
        2,
        "finite",
        "{d}/nan.parquet",
    ),
    ("spec-not-utf8", ["sweep", "{d}/latin1.toml", "--workers", "0"], 2, "UTF-8", None),
    (
        "scheduler-bad",
        ["sweep", "{d}/ok.toml", "--scheduler", "notanaddress", "--out", "{d}/s.parquet"],
        2,
        "scheduler",
        "{d}/s.parquet",
    ),
    # contract details
    (
        "input-and-excitation",
        [*SIM, "--input", "{d}/log.csv", "--excitation", "slow"],
        2,
        "not allowed",
        None,
    ),
    (
        "input-below-one-tick",
        [*SIM[:2], "--input", "{d}/log.csv", "--stop-time", "0.0001"],
        2,
        "multiple of the tick",
        None,
    ),
    ("kalman-4K-advice", [*SIM, "--variant", "4K"], 2, "flexobs design", None),
    ("input-and-seed", [*SIM, "--input", "{d}/log.csv", "--seed", "3"], 2, "--seed", None),
    ("seed-negative-simulate", [*SIM, "--seed", "-1"], 2, "0..2147483647", None),
    ("seed-negative-table", ["table", "--seed", "-1"], 2, "0..2147483647", None),
    (
        "seed-negative-experiment",
        ["experiment", "friction", "--seed", "-1", "--out", "{d}/e.csv"],
        2,
        "0..2147483647",
        "{d}/e.csv",
    ),
    ("seed-too-big", ["demo", "--seed", str(2**31)], 2, "0..2147483647", None),
    (
        "encoder-bits-design",
        ["design", "--model", "6", "--observer", "kalman", "--encoder-bits", "1000"],
        2,
        "0..40",
        None,
    ),
    ("encoder-bits-plant", ["table", "--plant-encoder-bits", "41"], 2, "0..40", None),
    (
        "encoder-bits-experiment",
        ["experiment", "friction", "--encoder-bits", "1000", "--out", "{d}/e.csv"],
        2,
        "0..40",
        "{d}/e.csv",
    ),
    (
        "sweep-errors-exit-1",
        ["sweep", "{d}/errors.toml", "--workers", "0", "--out", "{d}/err.parquet"],
        1,
        "1 of 1 runs failed",
        None,
    ),
    (
        "sweep-refusals-exit-0",
        ["sweep", "{d}/refused.toml", "--workers", "0", "--out", "{d}/ref.parquet"],
        0,
        "",
        None,
    ),
    # already worked
    ("bad-variant", [*SIM, "--variant", "9Z"], 2, "variant", None),
    ("missing-ssp", ["simulate", "{d}/missing.ssp"], 2, "missing.ssp", None),
    ("not-an-ssp", ["simulate", "{d}/fake.ssp", "--out", "{d}/o.csv"], 2, "zip", "{d}/o.csv"),
    ("missing-plant-ssv", [*SIM, "--params", "{d}/missing.ssv"], 2, "missing.ssv", None),
    (
        "malformed-ssv",
        [*SIM, "--params", "{d}/bad.ssv", "--out", "{d}/o.csv"],
        2,
        "bad.ssv",
        "{d}/o.csv",
    ),
    ("missing-input", [*SIM, "--input", "{d}/missing.csv"], 2, "missing.csv", None),
    ("input-not-numeric", [*SIM, "--input", "{d}/text.csv"], 2, "not a number", None),
    ("input-no-column", [*SIM, "--input", "{d}/nocol.csv"], 2, "missing column", None),
    ("input-off-grid", [*SIM, "--input", "{d}/offgrid.csv"], 2, "tick grid", None),
    ("missing-spec", ["sweep", "{d}/missing.toml"], 2, "cannot read", None),
    ("malformed-toml", ["sweep", "{d}/bad.toml"], 2, "TOML", None),
    ("spec-unknown-key", ["sweep", "{d}/unknown.toml", "--workers", "0"], 2, "bogus", None),
    ("unknown-option", [*SIM, "--bogus"], 2, "unrecognized", None),
    ("unknown-command", ["bogus"], 2, "invalid choice", None),
    ("no-command", [], 2, "required", None),
    ("design-bad-model", ["design", "--model", "9", "--observer", "kalman"], 2, "invalid", None),
    (
        "design-bad-g",
        ["design", "--model", "4", "--observer", "kalman", "--kalman-g", "{d}/g.json"],
        2,
        "g.json",
        None,
    ),
    (
        "design-infeasible",
        [
            "design",
            "--model",
            "5",
            "--observer",
            "luenberger",
            "--disturbance-observer",
            "--ssv",
            "{d}/ssv",
        ],
        2,
        "zero",
        None,
    ),
    (
        "missing-log",
        ["identify", "{d}/missing.csv", "--time", "t", "--position", "p", "--torque", "x"],
        2,
        "missing.csv",
        None,
    ),
    ("workers-negative", ["sweep", "{d}/ok.toml", "--workers", "-1"], 2, "--workers", None),
    ("bad-engine", [*SIM, "--engine", "bogus"], 2, "invalid choice", None),
    # flexobs tune (issue 17 item 3): bad logs and requests, before any tuning
    ("tune-missing-column", [*TUNE("log.csv"), "--out", "{d}/g1.json"], 2, "q2m", "{d}/g1.json"),
    (
        "tune-missing-gyro",
        [*TUNE("tune.csv"), "--gyro", "gyro", "--out", "{d}/g2.json"],
        2,
        "gyro",
        "{d}/g2.json",
    ),
    ("tune-short-log", [*TUNE("tune_short.csv"), "--out", "{d}/g3.json"], 2, "ticks", None),
    ("tune-nan", [*TUNE("tune_nan.csv"), "--out", "{d}/g4.json"], 2, "NaN", "{d}/g4.json"),
    (
        "tune-luenberger",
        ["tune", "{d}/tune.csv", "--model", "6", "--observer", "luenberger", "--out", "{d}/g.j"],
        2,
        "invalid choice",
        None,
    ),
    ("tune-4K-no-start", [*TUNE("tune.csv", "4"), "--out", "{d}/g5.json"], 2, "start G", None),
    ("tune-out-dir", [*TUNE("tune.csv"), "--out", "{d}/dir"], 2, "is a folder", None),
    (
        "tune-train-fraction",
        [*TUNE("tune.csv"), "--gyro", "dq2", "--train-fraction", "0.95", "--out", "{d}/g6.json"],
        2,
        "0.1..0.9",
        "{d}/g6.json",
    ),
    (
        "experiment-multisine-speeds",
        ["experiment", "multisine", "--speeds", "0.1", "--out", "{d}/m1.csv"],
        2,
        "friction experiment options",
        "{d}/m1.csv",
    ),
    (
        "experiment-friction-torque-noise",
        ["experiment", "friction", "--torque-noise-std", "0.1", "--out", "{d}/m2.csv"],
        2,
        "multisine and slow",
        "{d}/m2.csv",
    ),
    (
        "experiment-torque-noise-negative",
        ["experiment", "multisine", "--torque-noise-std", "-1", "--out", "{d}/m3.csv"],
        2,
        "torque_noise_std",
        "{d}/m3.csv",
    ),
    ("tune-lags", [*TUNE("tune.csv"), "--lags", "0", "--out", "{d}/g7.json"], 2, "positive", None),
    # issue 14 item 10 / issue 17: a DO above the noise-gain bound is refused when requested,
    # and chosen within it by default (it used to run silently to a fit of -4802 %)
    (
        "design-do-noise-gain",
        [
            "design",
            "--model",
            "6",
            "--observer",
            "luenberger",
            "--params",
            "identified",
            "--disturbance-observer",
            "--do-order",
            "1",
            "--do-pole-hz",
            "10",
            "--ssv",
            "{d}/ssv-noise",
        ],
        2,
        "noise gain",
        "{d}/ssv-noise/6L+do.Observer.ssv",
    ),
    (
        "simulate-identified-do",
        [*SIM, "--params", "identified", "--variant", "6L+do", "--out", "{d}/ident.csv"],
        0,
        "",
        None,
    ),
    # issue 26: hostile inputs found by the second probe
    ("input-stray-quote", [*SIM, "--input", "{d}/quote.csv"], 2, "stray quote", None),
    ("tune-stray-quote", [*TUNE("quote.csv"), "--out", "{d}/g8.json"], 2, "stray quote", None),
    (
        "identify-stray-quote",
        ["identify", "{d}/quote.csv", "--time", "time", "--position", "q2m", "--torque", "Iref2"],
        2,
        "stray quote",
        None,
    ),
    (
        "tune-gyro-constant",
        [*TUNE("tune.csv"), "--gyro", "dq2", "--out", "{d}/g10.json"],
        2,
        "does not vary",
        None,
    ),
    (
        "tune-gyro-tiny",
        [*TUNE("tune_tiny.csv"), "--gyro", "dq2", "--out", "{d}/g11.json"],
        2,
        "does not vary",
        None,
    ),
    (
        "tune-gyro-huge",
        [*TUNE("tune_huge.csv"), "--gyro", "dq2", "--out", "{d}/g12.json"],
        2,
        "SI units",
        None,
    ),
    ("tune-huge", [*TUNE("tune_huge.csv"), "--out", "{d}/g9.json"], 2, "SI units", "{d}/g9.json"),
    (
        "spec-accel-overflow",
        ["sweep", "{d}/accel.toml", "--workers", "0", "--out", "{d}/acc.parquet"],
        2,
        "swings the link",
        "{d}/acc.parquet",
    ),
    (
        "spec-name-is-a-path",
        ["sweep", "{d}/abs-name.toml", "--workers", "0"],
        2,
        "plain",
        "{d}/abs.parquet",
    ),
    (
        "spec-quick-typo",
        ["sweep", "{d}/quick-typo.toml", "--workers", "0", "--out", "{d}/qt.parquet"],
        2,
        "stop_tme",
        "{d}/qt.parquet",
    ),
    ("sweep-worker-timeout", ["sweep", "{d}/ok.toml", "--worker-timeout", "0"], 2, "> 0", None),
    ("ssd-doctype", ["simulate", "{d}/doctype.ssp", "--stop-time", STOP], 2, "DOCTYPE", None),
    ("valid-design", ["design", "--model", "6", "--observer", "kalman", "--json"], 0, "", None),
    ("valid-simulate", [*SIM, "--variant", "4L", "--out", "{d}/ok.csv"], 0, "", None),
]


@pytest.mark.parametrize(
    "argv, status, needle, absent", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_cli_case(argv, status, needle, absent, files, ssps, capsys):
    argv = _fill(argv, files, ssps)
    before = {p.name for p in files.iterdir()}
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert code == status, err
    assert len(lines) <= 1 and "Traceback" not in err, err
    assert needle in err
    if status == 2:
        assert lines and lines[0].startswith("flexobs: error: ")
    if absent is not None:
        assert not os.path.exists(absent.format(d=files))
    # no temporary or half-written file left beside the inputs
    new = {p.name for p in files.iterdir()} - before
    assert not [n for n in new if n.startswith(".") or n.endswith(".tmp")], new
    assert (files / "file.txt").read_text() == "a file\n"


def test_an_fmu_error_is_one_line(monkeypatch, capsys, ssps):
    from flexobs.errors import FMUError
    from flexobs.ssp import simulation

    def fail(*a, **k):
        raise FMUError(
            "FMU Plant (flexobs): fmi3DoStep returned Error at tick 3 (t = 0.0012 s)\n"
            "  FMU log:\n    Plant: state not finite\n    Plant: giving up"
        )

    monkeypatch.setattr(simulation, "simulate_ssp", fail)
    assert main(["simulate", str(ssps["fmi3"])]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("flexobs: error: FMU Plant (flexobs): fmi3DoStep returned Error")
    assert "giving up" in line


def test_a_sweep_stopped_by_its_machinery_is_exit_1_and_one_line(monkeypatch, capsys, files):
    from flexobs.batch import runner
    from flexobs.errors import InfrastructureError

    def lost(*a, **k):
        raise InfrastructureError(
            "sweep cat stopped: the connection to the dask scheduler was lost"
        )

    monkeypatch.setattr(runner, "run_sweep", lost)
    assert main(["sweep", str(files / "ok.toml")]) == 1
    assert capsys.readouterr().err == (
        "flexobs: error: sweep cat stopped: the connection to the dask scheduler was lost\n"
    )


def test_a_diverged_run_is_an_error_row_and_its_warnings_are_held_back(files, ssps, tmp_path):
    """Issue 26 also-seen: the LPV Observer with Ntr3 = 1e-300 gave "fit %: min -inf" with
    exit 0, and numpy's RuntimeWarnings (overflow in dot) on stderr. Now the run is a failed
    row (it diverged), exit 1, and stderr holds the one line."""
    spec = (
        f'[experiment]\nname = "ntr3"\nssp = "{ssps["two-axis-fmi3"]}"\n[defaults]\n'
        'stop_time = 1.0\nvariant = "6L+coulomb+do+lpv"\nparams = "two-axis"\n'
        'excitation = "two-axis"\nobserver = { Ntr3 = 1e-300 }\n'
    )
    (tmp_path / "ntr3.toml").write_text(spec)
    argv = ["sweep", str(tmp_path / "ntr3.toml"), "--workers", "0", "--out", "ntr3.parquet"]
    p = subprocess.run(
        [sys.executable, "-m", "flexobs.cli", *argv], capture_output=True, text=True, cwd=tmp_path
    )
    assert p.returncode == 1, p.stderr
    (line,) = p.stderr.splitlines()
    assert line.startswith("flexobs: error: ntr3: 1 of 1 runs failed")
    assert "FMUError: the run diverged" in p.stdout


def test_a_sweep_with_port_8787_busy_prints_nothing_on_stderr(files, tmp_path):
    """Issue 26 also-seen: the local cluster's scheduler took dask's dashboard port 8787 for
    its HTTP server and warned ("Port 8787 is already in use") when another dask had it."""
    import socket

    busy = socket.socket()
    busy.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        busy.bind(("", 8787))
        busy.listen()
    except OSError:  # already taken: busy all the same
        pass
    try:
        argv = ["sweep", str(files / "ok.toml"), "--workers", "1", "--out", "p.parquet"]
        p = subprocess.run(
            [sys.executable, "-m", "flexobs.cli", *argv], capture_output=True, text=True,
            cwd=tmp_path, timeout=120,
        )  # fmt: skip
    finally:
        busy.close()
    assert p.returncode == 0 and p.stderr == "", p.stderr


def test_experiment_multisine_says_the_simulated_time(files, capsys):
    """Issue 26 also-seen: it printed the wall time where the user reads the simulated time."""
    assert (
        main(["experiment", "multisine", "--stop-time", "0.5", "--out", str(files / "ms.csv")]) == 0
    )
    out = capsys.readouterr().out
    assert "1250 ticks (0.5 s simulated in " in out


def test_interrupt_in_process_is_130_and_one_line(monkeypatch, capsys, ssps):
    from flexobs.ssp import simulation

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulation, "simulate_ssp", interrupted)
    assert main(["simulate", str(ssps["fmi3"])]) == 130
    assert capsys.readouterr().err == "flexobs: error: interrupted\n"


def test_ctrl_c_during_a_run_is_130_one_line_and_no_output(tmp_path, ssps):
    out = tmp_path / "run.csv"
    out.write_text("old\n")
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flexobs.cli",
            "simulate",
            str(ssps["fmi3"]),
            "--stop-time",
            "600",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert err == "flexobs: error: interrupted\n"
    assert out.read_text() == "old\n" and [f.name for f in tmp_path.iterdir()] == ["run.csv"]


def test_a_robot_at_rest_has_no_fit_and_writes_its_outputs(files, ssps, capsys):
    """Issue 26 item 3: Iref2 = 0 keeps dq2 = 0, so the fit is undefined; the run still counts."""
    out = files / "rest-out.csv"
    argv = [*_fill(SIM, files, ssps), "--input", str(files / "rest.csv"), "--out", str(out)]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert cap.err == ""
    assert "fit of dq2 (after 0.2 s): n/a (constant reference)" in cap.out
    assert len(out.read_text().splitlines()) == 1 + 1000


@pytest.mark.parametrize("where", [["--workers", "0", "--engine", "native"], ["--workers", "1"]])
def test_an_unwritable_cache_is_one_line_before_any_run(where, files, monkeypatch, capsys):
    """Issue 26 item 10: every run became a failed row ("cannot create the cache folder") and
    a rerun after the fix skipped them all. Now: exit 2 before any run, no table; fixed, the
    same command runs."""
    out = files / f"cache{len(where)}.parquet"
    argv = ["sweep", str(files / "ok.toml"), *where, "--out", str(out)]
    monkeypatch.setenv("FLEXOBS_CACHE_DIR", str(files / "file.txt" / "cache"))
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("flexobs: error: ") and "cannot create the cache folder" in line
    assert not out.exists()
    monkeypatch.setenv("FLEXOBS_CACHE_DIR", str(files / "cache"))
    assert main(argv) == 0
    from flexobs.batch.runner import ResultsTable

    assert [r["status"] for r in ResultsTable(out).rows.values()] == ["ok"]


def test_ctrl_c_on_a_sweep_is_130_and_one_line(files, tmp_path):
    """Issue 26 item 4: SIGINT to the process group (a terminal's Ctrl-C) reached the local
    cluster's workers too, and each printed a KeyboardInterrupt traceback (~70 lines)."""
    import signal as sig

    spec = (files / "ok.toml").read_text().replace(f"stop_time = {STOP}", "stop_time = 2.0")
    (tmp_path / "long.toml").write_text(
        spec + "[grid]\nseed = [" + ", ".join(map(str, range(200))) + "]\n"
    )
    out = tmp_path / "long.parquet"
    p = subprocess.Popen(
        [sys.executable, "-m", "flexobs.cli", "sweep", str(tmp_path / "long.toml"), "--workers",
         "2", "--engine", "python", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline:  # the first rows are written
        time.sleep(0.2)
    os.killpg(p.pid, sig.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert err == "flexobs: error: interrupted\n"
    from flexobs.batch.runner import ResultsTable

    rows = ResultsTable(out).rows.values()
    assert 0 < len(rows) < 200 and {r["status"] for r in rows} == {"ok"}


def test_sweep_refusals_are_recorded_and_not_errors(files, ssps):
    from flexobs.batch.runner import ResultsTable

    rows = list(ResultsTable(files / "ref.parquet").rows.values())
    assert [r["error_type"] for r in rows] == ["DesignError"]
    assert json.dumps(rows[0]["status"]) == '"failed"'


# ------------------------------------------- bounded cases: a child with a memory limit (issue 26)


def _limited(argv, mb, timeout=60, cwd=None):
    """``python argv`` under an address-space limit of ``mb`` MiB (RLIMIT_AS): what a run would
    hold beyond it fails inside the child in seconds, not on the machine."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (mb << 20, mb << 20))

    return subprocess.run(
        [sys.executable, *argv],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=timeout,
        cwd=cwd,
    )


#: a flexobs process (numpy, lxml, fmpy, a short run) maps ~200 MiB; 300 leave ~100 for data
LIMIT_MB = 300


@pytest.fixture(scope="module")
def big_log(tmp_path_factory):
    """A valid 32 MB log of 1.5e6 ticks (600 s): read whole, its text alone is ~250 MiB of
    Python strings."""
    import numpy as np

    p = tmp_path_factory.mktemp("big") / "big.csv"
    k = np.arange(1_500_000)
    with p.open("w") as f:
        f.write("time,Iref2,q2m\n")
        np.savetxt(f, np.column_stack([k * 4e-4, np.full(k.size, 0.1), k * 1e-6]), "%.9g", ",")
    return p


def test_a_huge_grid_is_refused_before_it_is_expanded(files):
    """Issue 26 item 6: 1e9 runs (1e6 took 106 s and 850 MB to expand) are refused at once."""
    p = _limited(["-m", "flexobs.cli", "sweep", str(files / "huge-grid.toml")], LIMIT_MB, 30)
    assert p.returncode == 2, p.stderr
    assert p.stderr.startswith("flexobs: error: ") and len(p.stderr.splitlines()) == 1
    assert "expands to 1e+09 runs (1000 seed x 1000 kalman_bits x 1000 do_order)" in p.stderr


@pytest.mark.parametrize(
    "extra, mb, needle",
    [([], 1000, "shorten the stop time"), (["--plot", "x.png"], 3000, "drop --plot")],
    ids=["address-space", "plot"],
)
def test_the_memory_check_sees_the_limit_and_the_plot(extra, mb, needle, ssps, tmp_path):
    """Issue 26 item 9: under a 3 GB limit, a 6000 s run with --plot ran 35 s and died in
    numpy (the check compared the recording alone with the machine's MemAvailable)."""
    argv = ["-m", "flexobs.cli", "simulate", str(ssps["fmi3"]), "--stop-time", "6000", *extra]
    p = _limited(argv, mb, timeout=30, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    (line,) = p.stderr.splitlines()
    assert line.startswith("flexobs: error: a run of 6000 s") and needle in line
    assert not (tmp_path / "x.png").exists()


def test_a_short_run_reads_only_its_ticks_of_a_big_log(big_log, ssps, tmp_path):
    """Issue 26 item 11: ``simulate --input`` reads the ticks the run needs, not the file."""
    out = tmp_path / "o.csv"
    argv = ["-m", "flexobs.cli", "simulate", str(ssps["fmi3"]), "--input", str(big_log)]
    t0 = time.perf_counter()
    p = _limited([*argv, "--stop-time", STOP, "--out", str(out)], LIMIT_MB)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert time.perf_counter() - t0 < 20
    assert len(out.read_text().splitlines()) == 1 + 1000


def test_a_big_log_read_whole_is_held_as_floats(big_log):
    """What ``identify`` and ``tune`` read (the whole log, through the one reader) costs the
    wanted columns as float64 (1.5e6 x 3 x 8 B = 36 MB), not the file's text."""
    code = (
        "from flexobs.cosim.csvlog import read_csv_columns as r; "
        f"d = r({str(big_log)!r}, ['Iref2', 'q2m'], tick=4e-4); print(d['time'].size)"
    )
    p = _limited(["-c", code], LIMIT_MB)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["1500000"]
