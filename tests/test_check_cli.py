"""``flexobs check`` on our system (the session's FMI 2.0 .ssp): golden files, exit statuses,
the table, JUnit XML, artefacts, workers, and the one-line errors before any run."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from flexobs.check.golden import read_golden
from flexobs.cli import main

SCENARIOS = """\
[defaults]
system = "{ssp}"
stop_time = 0.5
engine = "native"
variant = "6L+coulomb+do"

[[scenario]]
name = "nominal"
seed = 1
record = ["Plant.dq2"]
criteria = [
  "fit(Plant.dq2, Observer.dq2_hat, after=0.2) >= 90",
  "max_abs(Observer.e) <= 1e-3",
  "tube('golden/nominal.csv.gz', [Observer.dq2_hat], x_tol=8e-4, y_tol=1e-3)",
  "bit_equal('golden/nominal.csv.gz')",
]

[[scenario]]
name = "other-seed"
seed = 2
criteria = [
  "rms(Plant.dq2 - Observer.dq2_hat, after=0.2) <= 0.05",
  "tube('golden/other.csv.gz', [Observer.dq2_hat], x_tol=8e-4, y_tol=1e-3)",
]
"""


@pytest.fixture
def project(tmp_path, ssps):
    f = tmp_path / "test_ours.cosim.toml"
    f.write_text(SCENARIOS.format(ssp=ssps["fmi2"]))
    return f


def test_goldens_written_then_passed_then_a_drift_fails_with_junit_and_artefacts(
    project, tmp_path, capsys
):
    assert main(["check", str(project), "--update-golden"]) == 0
    out = capsys.readouterr().out
    assert "wrote golden" in out and "6 of 6 criteria passed" in out
    g = read_golden(tmp_path / "golden/nominal.csv.gz")
    assert {"time", "Plant.dq2", "Observer.dq2_hat", "Observer.e"} <= set(g.signals)
    assert g.signals["time"].size == 1250 and g.meta["system"] == "flexobs-fmi2.ssp"

    junit, art = tmp_path / "report.xml", tmp_path / "art"
    argv = ["check", str(project), "--junit", str(junit), "--artifacts", str(art), "--workers", "2"]
    assert main(argv) == 0
    assert not art.exists() or not any(art.iterdir())  # nothing failed: no artefacts
    # another seed's run is not in the tube of nominal's golden
    golden = tmp_path / "golden"
    (golden / "other.csv.gz").write_bytes((golden / "nominal.csv.gz").read_bytes())
    capsys.readouterr()
    assert main(argv) == 1
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if ln.startswith("other-seed") and "tube(" in ln)
    assert " FAIL " in row
    assert "5 of 6 criteria passed" in out
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("6", "1", "0")
    case = next(c for c in root.iter("testcase") if c.find("failure") is not None)
    assert case.get("classname") == "test_ours.other-seed" and case.get("name").startswith("tube(")
    props = {p.get("name"): float(p.get("value")) for p in case.iter("property")}
    assert props["value"] > 1e-3 and props["bound"] == 0.0 and 0 <= props["worst_time"] < 0.5
    msg = case.find("failure").get("message")
    assert "samples outside the tube" in msg and f"t = {props['worst_time']:.6g} s" in msg
    files = sorted(p.name for p in (art / "other-seed").iterdir())
    assert [Path(f).suffix for f in files] == [".csv", ".png"]
    csv = (art / "other-seed" / files[0]).read_text().splitlines()
    assert csv[0].split(",") == [
        "time",
        "Observer.dq2_hat",
        "Observer.dq2_hat lower",
        "Observer.dq2_hat upper",
        "Observer.dq2_hat outside",
    ]
    outside = np.array([float(r.split(",")[-1]) for r in csv[1:]])
    assert outside.max() == pytest.approx(props["value"]) and np.count_nonzero(outside) > 0
    assert (art / "other-seed" / files[1]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_update_golden_only_for_the_scenarios_asked_for(project, tmp_path, capsys):
    assert main(["check", str(project), "--update-golden", "--only", "other-seed"]) == 0
    assert (tmp_path / "golden/other.csv.gz").is_file()
    assert not (tmp_path / "golden/nominal.csv.gz").exists()
    # nominal's golden is missing: one line, exit 2, before any run
    assert main(["check", str(project)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "nominal.csv.gz does not exist" in err
    assert main(["check", str(project), "--only", "nope"]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("Observer.e)", "Observer.ee)", ":13: signal 'Observer.ee': unknown variable of Observer"),
        ('["Plant.dq2"]', '["Plan.dq2"]', "recorded signal 'Plan.dq2': unknown component 'Plan'"),
        (
            "seed = 1",
            'seed = 1\nset = {"Plant.Jm2" = -1.0}',
            "nominal: error: FMU Plant (resources/Plant.fmu): fmi2SetReal",
        ),
        ("seed = 1", "seed = 1\nstep_sizes = {Plant = 4e-4, Observer = 8e-4}", "multi-rate"),
    ],
)
def test_a_bad_name_or_a_run_that_cannot_run_is_exit_2(project, capsys, old, new, message):
    project.write_text(project.read_text().replace(old, new, 1))
    assert main(["check", str(project), "--update-golden", "--only", "nominal"]) == 2
    captured = capsys.readouterr()
    assert message in captured.err, captured.err
    assert all(ln.startswith(("flexobs", "nominal")) for ln in captured.err.splitlines())


def test_a_single_fmu_is_refused_until_the_wrapper_of_issue_24(tmp_path, built_fmus, capsys):
    f = tmp_path / "fmu.cosim.toml"
    f.write_text(
        f'[[scenario]]\nsystem = "{built_fmus["Plant"][2]}"\nstop_time = 0.1\n'
        'criteria = ["max_abs(q2m) <= 1"]\n'
    )
    assert main(["check", str(f)]) == 2
    assert "running a single FMU needs the one-component wrapper" in capsys.readouterr().err
