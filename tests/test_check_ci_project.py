"""The CI templates (docs/ci/) run on the example project (examples/ci-project/): our system
plus a Filter FMU built from its C sources, two scenario files that pass, one that must fail,
goldens written here with --cosim-update-golden into a temporary copy."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ci-project"


def github_commands() -> list[str]:
    wf = yaml.safe_load((ROOT / "docs/ci/github-actions.yml").read_text())
    steps = wf["jobs"]["cosim"]["steps"]
    return [ln for s in steps if "run" in s for ln in s["run"].splitlines() if ln.strip()]


def test_the_gitlab_job_runs_the_same_commands_as_the_github_workflow():
    job = yaml.safe_load((ROOT / "docs/ci/gitlab-ci.yml").read_text())["cosim"]
    assert job["script"] == github_commands()
    assert job["artifacts"]["reports"]["junit"] == "reports/cosim.xml"
    assert job["artifacts"]["when"] == "always"


def run(cmd: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    # the venv's python and flexobs first on PATH, as after the template's pip install
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("PYTEST_ADDOPTS", None)
    env.pop("PYTEST_XDIST_WORKER", None)
    return subprocess.run(
        cmd, shell=True, cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


def test_the_template_commands_on_the_example_project(tmp_path, ssps):
    project = tmp_path / "project"
    shutil.copytree(EXAMPLE, project, ignore=shutil.ignore_patterns("build", "reports", "golden"))
    commands = github_commands()
    assert commands[0].startswith("python -m pip install")
    assert commands[1].startswith("flexobs build")
    # what the test does instead of those two: flexobs is installed in this venv already
    # (.ci/run tests the wheel's install), and the session's FMI 2.0 .ssp is what
    # `flexobs build --host-only` makes, built once per test session
    (project / "build").mkdir()
    shutil.copy(ssps["fmi2"], project / "build" / "flexobs-fmi2.ssp")
    build, check = commands[2], commands[3]
    r = run(build, project)
    assert r.returncode == 0, r.stderr
    assert (project / "build/system.ssp").is_file() and (project / "build/Filter.fmu").is_file()

    # the goldens, written once from the scenarios that pass (a project commits them)
    passing = "scenarios/test_observer.cosim.toml scenarios/test_filter.cosim.toml"
    r = run(f"python -m pytest -p no:cacheprovider {passing} --cosim-update-golden", project)
    assert r.returncode == 0, r.stdout[-2000:]
    assert sorted(p.name for p in (project / "golden").iterdir()) == [
        "filter.csv.gz",
        "nominal.csv.gz",
    ]

    r = run(check.replace("pytest", "pytest -p no:cacheprovider", 1), project)
    assert r.returncode == 1, r.stdout[-2000:]  # the scenario that must fail does
    assert "2 failed, 7 passed" in r.stdout
    root = ET.parse(project / "reports/cosim.xml").getroot()
    failed = {
        c.get("name"): c
        for c in root.iter("testcase")
        if c.find("failure") is not None or c.find("error") is not None
    }
    assert set(failed) == {
        "rms(Filter.y - Observer.dq2_hat, after=0.2) <= 0.5",
        "tube('../golden/filter.csv.gz', (Filter.y), x_tol=1e-3, y_tol=0.02)",
    }
    for case in failed.values():
        assert case.get("classname").endswith("test_must_fail.cosim.toml.slow-filter")
        props = {p.get("name"): float(p.get("value")) for p in case.iter("property")}
        assert props["value"] > props["bound"]
    art = project / "reports/artifacts/test_must_fail/slow-filter"
    names = sorted(p.name for p in art.iterdir())
    assert len(names) == 4 and sum(n.endswith(".png") for n in names) == 2
    tube_csv = next(art.glob("tube_*.csv")).read_text().splitlines()
    assert tube_csv[0] == "time,Filter.y,Filter.y lower,Filter.y upper,Filter.y outside"
    assert len(tube_csv) == 5001  # the run's own 5000 ticks, not resampled


def test_the_example_filter_is_the_exact_discretisation_of_its_equation(tmp_path, ssps):
    """The user's FMU in the example does what its source says: y(k+1) = y(k) + a (u(k) -
    y(k)), a = 1 - exp(-Ts/tau), fed by Observer.dq2_hat (so a check of it means something)."""
    pytest.importorskip("fmpy")
    import numpy as np

    from flexobs.cosim import Master

    (tmp_path / "build").mkdir()
    shutil.copy(ssps["fmi2"], tmp_path / "build/flexobs-fmi2.ssp")
    cmd = f"python {EXAMPLE / 'make_system.py'} --flexobs-ssp build/flexobs-fmi2.ssp "
    r = run(cmd + "--out build/system.ssp", tmp_path)
    assert r.returncode == 0, r.stderr
    with Master(tmp_path / "build/system.ssp", record=["Observer.dq2_hat", "Filter.y"]) as m:
        s = m.run(0.2)
    u, y = s["Observer.dq2_hat"], s["Filter.y"]
    a = 1 - np.exp(-4e-4 / 0.01)
    assert y[0] == 0.0
    assert np.allclose(y[1:], y[:-1] + a * (u[:-1] - y[:-1]), rtol=0, atol=1e-12)
