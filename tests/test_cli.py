import json
import subprocess
import sys

import pytest

from flexobs.cli import main


def test_design_json(capsys):
    assert (
        main(["design", "--model", "6", "--observer", "kalman", "--disturbance-observer", "--json"])
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    for key in (
        "params",
        "A",
        "B",
        "C",
        "Phi",
        "Gamma1",
        "Gamma2",
        "Gamma_d",
        "Gamma_p",
        "L",
        "observer_poles",
        "rest_radius",
        "do",
    ):
        assert key in out
    assert set(out["params"]) >= {"M22", "Kt2", "beta_c22", "g_sin22"}
    assert len(out["Phi"]) == 6 and len(out["observer_poles"]) == 6
    assert all(abs(complex(*p)) < 1 for p in out["do"]["poles"])


def test_design_explicit_poles_and_kalman_g(tmp_path, capsys):
    assert (
        main(
            [
                "design",
                "--model",
                "7",
                "--observer",
                "luenberger",
                "--poles-hz",
                "100",
                "150",
                "200",
                "300",
                "--json",
            ]
        )
        == 0
    )
    assert len(json.loads(capsys.readouterr().out)["L"]) == 7
    g = tmp_path / "g.json"
    g.write_text(json.dumps([[1, 0, 0, 0], [0, 10, 0, 0], [0, 0, 0.01, 0], [0, 0, 0, 1]]))
    assert (
        main(["design", "--model", "4", "--observer", "kalman", "--kalman-g", str(g), "--json"])
        == 0
    )


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--model", "5", "--observer", "luenberger", "--disturbance-observer"], "zero at z = 1"),
        (["--model", "7", "--observer", "kalman", "--disturbance-observer"], "infeasible"),
        (["--model", "7", "--observer", "luenberger"], "no 7-state Luenberger"),
        (["--model", "4", "--observer", "kalman"], "no 4-state Kalman"),
        (["--model", "6", "--observer", "kalman", "--encoder-bits", "0"], "R"),
        (["--model", "4", "--observer", "luenberger", "--params", "nope"], "unknown parameter"),
    ],
)
def test_design_refusals_exit_2_with_one_line(argv, needle):
    r = subprocess.run(
        [sys.executable, "-m", "flexobs.cli", "design", *argv, "--json"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_design_writes_ssv(tmp_path, capsys):
    from flexobs.ssp.ssv import read_ssv

    assert (
        main(
            [
                "design",
                "--model",
                "6",
                "--observer",
                "luenberger",
                "--coulomb",
                "--disturbance-observer",
                "--ssv",
                str(tmp_path),
            ]
        )
        == 0
    )
    obs = read_ssv(tmp_path / "6L+coulomb+do.Observer.ssv")
    do = read_ssv(tmp_path / "6L+coulomb+do.DisturbanceObserver.ssv")
    assert obs["n"] == 6 and obs["coulomb"] is True and obs["comp_index"] == 3
    assert obs["Phi[7,7]"] == 0.0 and obs["Phi[1,1]"] != 0.0
    assert do["n_do"] == 7 and "A_do[9,9]" in do
    assert obs["coulomb_velocity"] == 0


def test_design_coulomb_enc_writes_the_encoder_switch(tmp_path, capsys):
    """--coulomb-enc (issue 17): the +coulomb-enc variant, its .ssv says coulomb_velocity = 1,
    its JSON says where the compensation is evaluated and a rest radius below 1; with --coulomb
    as well it is a usage error."""
    from flexobs.ssp.ssv import read_ssv

    argv = ["design", "--model", "7", "--observer", "kalman", "--coulomb-enc"]
    assert main([*argv, "--json", "--ssv", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["variant"] == "7K+coulomb-enc" and out["coulomb_velocity"] == "encoder"
    assert out["coulomb"] is True and out["rest_radius"] < 1
    obs = read_ssv(tmp_path / "7K+coulomb-enc.Observer.ssv")
    assert obs["coulomb"] is True and obs["coulomb_velocity"] == 1
    with pytest.raises(SystemExit) as e:
        main([*argv, "--coulomb"])
    assert e.value.code == 2
    assert "not allowed with argument --coulomb-enc" in capsys.readouterr().err


def test_table_json(capsys):
    assert main(["table", "--stop-time", "1.0", "--json"]) == 0
    t = json.loads(capsys.readouterr().out)
    assert list(t) == ["4L", "5L", "6L", "5K", "6K", "7K"]
    assert t["5L"]["do"] is None and t["7K"]["coulomb+do"] is None
    assert t["6L"]["coulomb"] > t["6L"]["none"]


def test_demo_builds_runs_the_ssp_and_writes(tmp_path, capsys):
    assert (
        main(
            [
                "demo",
                "--stop-time",
                "0.8",
                "--out-dir",
                str(tmp_path / "out"),
                "--build-dir",
                str(tmp_path / "build"),
            ]
        )
        == 0
    )
    assert (tmp_path / "out" / "demo_dq2.png").stat().st_size > 10_000
    # only what it runs (issue 28): the FMI 3 system, no other flavour
    assert sorted(p.name for p in (tmp_path / "build").iterdir()) == ["flexobs-fmi3.ssp", "fmi3"]
    out = capsys.readouterr().out
    assert "through our master" in out and "6L" in out


@pytest.mark.parametrize(
    "sub", [[], ["design"], ["table"], ["demo"], ["identify"], ["experiment"], ["tune"]]
)
def test_help_texts_render(sub):
    """Regression: a bare '%' in a help string made 'flexobs --help' crash."""
    r = subprocess.run(
        [sys.executable, "-m", "flexobs.cli", *sub, "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "usage:" in r.stdout and "Traceback" not in r.stderr


HEAVY = ("numpy", "scipy", "fmpy", "dask", "matplotlib", "lxml", "pyarrow")


@pytest.mark.parametrize("sub", [[], ["simulate"], ["sweep"], ["identify"], ["build"], ["tune"]])
def test_help_imports_no_heavy_library(sub):
    """`flexobs [cmd] --help` parses arguments only: numpy, scipy, fmpy, dask and matplotlib
    are imported where they are used (their import is most of a second of start-up)."""
    code = (
        "import sys\n"
        "from flexobs.cli import main\n"
        "try:\n"
        f"    main({[*sub, '--help']!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        f"print('imported:', ','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[-1] == "imported: ", r.stdout


@pytest.mark.parametrize("pythonfmu_ran", [False, True])
def test_the_executable_exits_with_the_commands_status(pythonfmu_ran):
    """flexobs.cli.run (the console script): the command's status and its one error line reach
    the caller, also where a pythonfmu FMU ran in the process and the interpreter's shutdown is
    skipped (pythonfmu crashes there now and then, after the results are written)."""
    code = (
        "import sys\n"
        + ("sys.modules['pythonfmu'] = type(sys)('pythonfmu')\n" if pythonfmu_ran else "")
        + "sys.argv = ['flexobs', 'design', '--model', '5', '--observer', 'luenberger', "
        "'--disturbance-observer']\n"
        "from flexobs.cli import run\n"
        "run()\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "infeasible" in r.stderr


def test_the_executable_runs_the_exit_handlers_before_it_ends(tmp_path):
    """Issue 16: the console script skips the interpreter's teardown (0.1-0.25 s), not the
    exit handlers: a weakref finalizer (how an SSP removes its unpacked folder) still runs."""
    flag = tmp_path / "cleaned"
    code = (
        "import sys, weakref\n"
        "class Box: pass\n"
        "box = Box()\n"
        f"weakref.finalize(box, open({str(flag)!r}, 'w').close)\n"
        "sys.argv = ['flexobs', 'design', '--model', '6', '--observer', 'luenberger']\n"
        "from flexobs.cli import run\n"
        "run()\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "L" in r.stdout and flag.is_file()
