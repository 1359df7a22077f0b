"""``flexobs identify`` and ``flexobs experiment`` (flexobs.cli.identify)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexobs.cli import identify as cli_identify
from flexobs.identify.experiment import write_csv
from flexobs.model.discretize import TS
from flexobs.model.params import NOMINAL

IDENTIFY = ["--time", "time", "--position", "q2m", "--current", "Iref2", "--kt", "0.6"]
TRUTH = {
    "beta_m22": NOMINAL.beta_m22,
    "beta_c22": NOMINAL.beta_c22,
    "g_sin22": 25.0,
    "g_cos22": 5.0,
}


@pytest.fixture(scope="session")
def log_csv(friction_log_csv: Path) -> Path:
    """The default 5-speed experiment's CSV log (conftest.py, shared with test_friction)."""
    return friction_log_csv


def run(argv, capsys) -> tuple[int, str, str]:
    status = cli_identify.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def assert_one_line_error(status: int, out: str, err: str, match: str) -> None:
    assert status == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flexobs: error: ")
    assert match in lines[0], lines[0]
    assert "Traceback" not in err


# ------------------------------------------------------------------------------- identify


@pytest.mark.parametrize("method", ["regression", "constant-velocity"])
def test_identify_json_recovers_the_plant(log_csv, method, capsys):
    status, out, err = run(
        ["identify", log_csv, *IDENTIFY, "--gear-ratio", "120", "--method", method, "--json"],
        capsys,
    )
    assert status == 0, err
    d = json.loads(out)  # one JSON object
    assert d["method"] == method and "coulomb_atan" in d["terms"]
    for name, value in TRUTH.items():
        p = d["parameters"][name]
        assert abs(p["value"] / value - 1) < 0.03, (name, p)
        assert p["stderr"] > 0
    assert 1 <= d["condition_number"] < 10
    assert d["residual_rms"] > 0
    assert len(d["segments"]) == 10
    if method == "constant-velocity":
        assert len(d["curve"]) == 5
        assert d["gravity_condition_number"] >= 1


def test_identify_text_and_plot(log_csv, tmp_path, capsys):
    png = tmp_path / "friction.png"
    status, out, err = run(
        ["identify", log_csv, *IDENTIFY, "--gear-ratio", "120", "--method", "constant-velocity"]
        + ["--terms", "viscous,coulomb,gravity", "--plot", png],
        capsys,
    )
    assert status == 0, err
    for word in ("beta_m22", "coulomb_level", "g_sin22", "g_cos22", "condition number", "rms"):
        assert word in out
    assert "beta_c22*pi/2" in out  # the note: a sign level is not the atan coefficient
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_identify_with_a_torque_column(tmp_path, capsys):
    t = np.arange(12000) * TS
    q = 50.0 * np.sin(2 * np.pi * 0.4 * t)
    v = 2 * np.pi * 0.4 * 50.0 * np.cos(2 * np.pi * 0.4 * t)
    path = tmp_path / "torque.csv"
    write_csv(path, {"t": t, "pos": q, "tau": 0.01 * v + 0.2 * np.arctan(v)})
    status, out, err = run(
        ["identify", path, "--time", "t", "--position", "pos", "--torque", "tau", "--json"]
        + ["--terms", "viscous,coulomb_atan", "--plot", tmp_path / "p.png"],
        capsys,
    )
    assert status == 0, err
    d = json.loads(out)
    assert abs(d["parameters"]["beta_c22"]["value"] / 0.2 - 1) < 0.01
    assert d["plot"].endswith("p.png")


# -------------------------------------------------------------------------------- errors


def _csv(tmp_path, name, columns) -> Path:
    path = tmp_path / name
    write_csv(path, columns)
    return path


def _trapezoid_log(speeds, stroke):
    from flexobs.identify.experiment import (
        FrictionExperimentConfig,
        profile_pieces,
        reference_profile,
    )

    cfg = FrictionExperimentConfig(speeds=speeds, stroke=stroke)
    t = np.arange(int((sum(p[0] for p in profile_pieces(cfg)) + cfg.dwell) / TS)) * TS
    ql, vl, al = reference_profile(cfg, t)
    v = 120 * vl
    tau = 4.4e-4 * 120 * al + 0.008 * v + 0.34 * np.arctan(v) + 25 * np.sin(ql) / 120
    return {"time": t, "q2m": 120 * ql, "Iref2": tau / 0.6}


def test_error_log_too_short(tmp_path, capsys):
    t = np.arange(40) * TS
    path = _csv(tmp_path, "short.csv", {"time": t, "q2m": t, "Iref2": t})
    assert_one_line_error(*run(["identify", path, *IDENTIFY], capsys), "log too short")


def test_error_no_constant_velocity_segment(tmp_path, capsys):
    t = np.arange(10000) * TS
    q = 36.0 * np.sin(2 * np.pi * 0.5 * t)
    path = _csv(tmp_path, "sine.csv", {"time": t, "q2m": q, "Iref2": np.gradient(q, t)})
    argv = ["identify", path, *IDENTIFY, "--method", "constant-velocity", "--terms", "viscous"]
    assert_one_line_error(*run(argv, capsys), "no constant-velocity segment")


def test_error_gravity_when_the_angle_hardly_moves(tmp_path, capsys):
    path = _csv(tmp_path, "small.csv", _trapezoid_log((0.01, 0.02), 0.01))
    argv = ["identify", path, *IDENTIFY, "--gear-ratio", "120"]
    assert_one_line_error(*run(argv, capsys), "gravity cannot be identified")


def test_error_singular_regressor(tmp_path, capsys):
    cols = _trapezoid_log((0.05, 0.2, 0.8), 0.1)
    cols["q2m"] = cols["q2m"] + 120.0  # strokes of 0.1 rad around 1 rad (link side)
    path = _csv(tmp_path, "offset.csv", cols)
    argv = ["identify", path, *IDENTIFY, "--gear-ratio", "120"]
    argv += ["--terms", "inertia,viscous,coulomb_atan,gravity,offset"]
    assert_one_line_error(*run(argv, capsys), "singular or nearly so")


def test_error_duplicate_terms(log_csv, capsys):
    argv = ["identify", log_csv, *IDENTIFY, "--terms", "viscous,coulomb_atan,viscous"]
    assert_one_line_error(*run(argv, capsys), "listed twice")


def test_error_unknown_term(log_csv, capsys):
    argv = ["identify", log_csv, *IDENTIFY, "--terms", "viscous,stribeck"]
    assert_one_line_error(*run(argv, capsys), "unknown term(s) stribeck")


def test_error_missing_column(log_csv, capsys):
    argv = ["identify", log_csv, "--time", "time", "--position", "q2", "--torque", "tau_f"]
    assert_one_line_error(*run(argv, capsys), "missing column(s) 'q2'")


def test_error_non_numeric_column(tmp_path, capsys):
    path = tmp_path / "text.csv"
    path.write_text("time,q2m,Iref2\n0,0,0\n0.0004,0,zero\n")
    assert_one_line_error(*run(["identify", path, *IDENTIFY], capsys), "'zero' is not a number")


def test_error_nan(tmp_path, capsys):
    cols = _trapezoid_log((0.05, 0.2, 0.8), 0.6)
    cols["Iref2"][1234] = np.nan
    path = _csv(tmp_path, "nan.csv", cols)
    assert_one_line_error(*run(["identify", path, *IDENTIFY], capsys), "is not finite")


def test_error_missing_file(tmp_path, capsys):
    argv = ["identify", tmp_path / "none.csv", *IDENTIFY]
    assert_one_line_error(*run(argv, capsys), "cannot read")


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--current", "Iref2"], "--current needs --kt"),
        (["--current", "Iref2", "--torque", "tau_f"], "either --torque"),
        ([], "either --torque"),
        (["--torque", "tau_f", "--kt", "0.6"], "--kt applies to --current only"),
        (["--current", "Iref2", "--kt", "-1"], "--kt -1.0 must be > 0"),
        (["--torque", "tau_f", "--lowpass-hz", "5000"], "cut-off"),
        (["--torque", "tau_f", "--gear-ratio", "0"], "gear ratio"),
        (["--torque", "tau_f", "--method", "constant-velocity", "--terms", "inertia,viscous"],
         "cannot estimate inertia"),
    ],
)  # fmt: skip
def test_error_bad_options(log_csv, capsys, extra, match):
    argv = ["identify", log_csv, "--time", "time", "--position", "q2m", *extra]
    assert_one_line_error(*run(argv, capsys), match)


# ----------------------------------------------------------------------------- experiment


def test_experiment_writes_the_documented_csv(tmp_path, capsys):
    out = tmp_path / "exp.csv"
    argv = ["experiment", "friction", "--axis", "2", "--speeds", "0.2", "0.8", "--hold", "0.3"]
    argv += ["--params", "identified", "--g-sin22", "10", "--seed", "3", "--json", "--out", out]
    status, stdout, err = run(argv, capsys)
    assert status == 0, err
    summary = json.loads(stdout)
    assert summary["truth"]["g_sin22"] == 10.0 and summary["truth"]["g_cos22"] == 5.0
    assert summary["truth"]["beta_c22"] == 0.37  # the identified set
    assert summary["seed"] == 3 and summary["speeds_motor"] == [24.0, 96.0]
    assert "--kt 0.615 --gear-ratio 120" in summary["identify"]
    lines = out.read_text().splitlines()
    assert lines[0] == "time,q2m,Iref2,dq2m,tau_f,q2m_ref"
    assert len(lines) - 1 == summary["samples"]


def test_experiment_axis_3_is_a_clear_error(tmp_path, capsys):
    argv = ["experiment", "friction", "--axis", "3", "--out", tmp_path / "x.csv"]
    assert_one_line_error(*run(argv, capsys), "only --axis 2")
    assert not (tmp_path / "x.csv").exists()


def test_experiment_bad_speeds(tmp_path, capsys):
    argv = ["experiment", "friction", "--speeds", "0.2", "-1", "--out", tmp_path / "x.csv"]
    assert_one_line_error(*run(argv, capsys), "speeds must be positive")


def test_experiment_text_summary(tmp_path, capsys):
    argv = ["experiment", "friction", "--speeds", "0.5", "--hold", "0.2", "--out"]
    status, out, err = run([*argv, tmp_path / "e.csv"], capsys)
    assert status == 0, err
    assert "g_sin22=25 N m, g_cos22=5 N m (link side)" in out
    assert "flexobs identify" in out and "--kt 0.6 --gear-ratio 120" in out


# ---------------------------------------------------------------- the real command line


def test_main_cli_registers_both_commands(log_csv, capsys):
    from flexobs import cli

    status = cli.main(["identify", str(log_csv), *IDENTIFY, "--gear-ratio", "120", "--json"])
    out, err = capsys.readouterr()
    assert status == 0, err
    assert json.loads(out)["method"] == "regression"
    status = cli.main(["experiment", "friction", "--axis", "3", "--out", "x.csv"])
    out, err = capsys.readouterr()
    assert_one_line_error(status, out, err, "only --axis 2")


def test_subprocess_error_is_one_line_without_traceback(tmp_path):
    path = tmp_path / "text.csv"
    path.write_text("time,q2m,Iref2\n0,0,0\n0.0004,0,nan\n")
    proc = subprocess.run(
        [sys.executable, "-m", "flexobs.cli.identify", "identify", str(path), *IDENTIFY],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, "is not finite")


@pytest.mark.parametrize(
    "argv, match",
    [
        (["identify", "x.csv", "--time", "t"], "required: --position"),
        (["identify", "x.csv", "--time", "t", "--position", "p", "--method", "lsq"], "lsq"),
        (["experiment", "friction", "--axis", "two", "--out", "x.csv"], "invalid int"),
        (["experiment", "wear", "--out", "x.csv"], "invalid choice"),
    ],
)
def test_usage_errors_are_one_line(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_identify.main(argv)
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and match in err
    assert err.startswith("flexobs: error: ") and f"(see flexobs {argv[0]} --help)" in err
