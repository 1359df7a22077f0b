"""``flexobs check`` on our system (the session's FMI 2.0 .ssp): golden files, exit statuses,
the table, JUnit XML, artefacts, workers, and the one-line errors before any run."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from cli_session import cli, nothing_left

from flexobs.check.golden import read_golden
from flexobs.cli import main
from flexobs.errors import InputError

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
    files = sorted(p.name for p in (art / "test_ours" / "other-seed").iterdir())
    assert [Path(f).suffix for f in files] == [".csv", ".png"]
    csv = (art / "test_ours" / "other-seed" / files[0]).read_text().splitlines()
    assert csv[0].split(",") == [
        "time",
        "Observer.dq2_hat",
        "Observer.dq2_hat lower",
        "Observer.dq2_hat upper",
        "Observer.dq2_hat outside",
    ]
    outside = np.array([float(r.split(",")[-1]) for r in csv[1:]])
    assert outside.max() == pytest.approx(props["value"]) and np.count_nonzero(outside) > 0
    assert (art / "test_ours" / "other-seed" / files[1]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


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
        (
            "seed = 1",
            "seed = 1\nstep_sizes = {Plant = 4e-4, Observer = 8e-4}",
            "differs from the fixed communication step",
        ),
    ],
)
def test_a_bad_name_or_a_run_that_cannot_run_is_exit_2(project, capsys, old, new, message):
    project.write_text(project.read_text().replace(old, new, 1))
    junit = project.with_name("j.xml")
    argv = ["check", str(project), "--update-golden", "--only", "nominal", "--junit", str(junit)]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert message in captured.err, captured.err
    assert all(ln.startswith(("flexobs", "nominal")) for ln in captured.err.splitlines())
    if captured.err.startswith("nominal: error"):  # it ran: each criterion is an <error>
        root = ET.parse(junit).getroot()
        assert (root.get("tests"), root.get("errors"), root.get("failures")) == ("4", "4", "0")
        assert "0 of 4 criteria passed, 1 scenario(s) could not run" in captured.out
    else:  # refused before any run: no report
        assert not junit.exists()


@pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")
def test_a_single_fmu_is_a_scenario_of_its_own(tmp_path, capsys):
    """A vendor's .fmu alone: wrapped as the one-component system ``Rate`` (its
    DefaultExperiment step of 2 ms), judged on its outputs, equal to fmpy.simulate_fmu."""
    import fmpy
    from cosim_fixtures.rate import build_rate_fmu

    from flexobs.check.scenario import load_scenarios
    from flexobs.check.system import run_scenario_system

    fmu = build_rate_fmu(tmp_path / "Rate.fmu", 0.002, stop_time=0.1)
    f = tmp_path / "fmu.cosim.toml"
    f.write_text(
        f'[[scenario]]\nsystem = "{fmu}"\nstop_time = 0.1\nset = {{"Rate.a" = 0.5}}\n'
        'criteria = ["max_abs(Rate.y) <= 1e6", "max_abs(Rate.n) <= 49"]\n'
    )
    got = run_scenario_system(load_scenarios(f)[0])
    theirs = fmpy.simulate_fmu(str(fmu), start_values={"a": 0.5}, step_size=0.002,
                               stop_time=0.1, output=["y", "n"])  # fmt: skip
    assert got["time"].size == 50
    np.testing.assert_array_equal(got["Rate.y"], theirs["y"][:50])
    np.testing.assert_array_equal(got["Rate.n"], theirs["n"][:50])
    # n counts the steps: 0 .. 49 before the stop time, so a bound of 48 fails
    assert main(["check", str(f)]) == 0
    f.write_text(f.read_text().replace("<= 49", "<= 48"))
    assert main(["check", str(f)]) == 1
    capsys.readouterr()


def _one(tmp_path: Path, ssp: Path, body: str, name: str = "x") -> Path:
    f = tmp_path / f"{name}.cosim.toml"
    f.write_text(f'[[scenario]]\nname = "{name}"\nsystem = "{ssp}"\nstop_time = 0.2\n{body}')
    return f


def test_input_parameters_step_sizes_and_start_time_do_what_they_say(tmp_path, ssps, capsys):
    from flexobs.check.scenario import load_scenarios
    from flexobs.check.system import run_scenario_system
    from flexobs.cosim import Master
    from flexobs.cosim.csvlog import write_csv_columns

    ssp = ssps["fmi2"]
    # a logged current of 0 A replaces the Excitation: the arm stays at rest, to the bit
    t = np.arange(500) * 4e-4
    write_csv_columns(tmp_path / "log.csv", {"time": t, "Excitation.Iref2": np.zeros_like(t)})
    f = _one(tmp_path, ssp, 'input = "log.csv"\ncriteria = ["max_abs(Plant.dq2) <= 0"]\n')
    assert main(["check", str(f)]) == 0
    # a column that names no endpoint is one line before any run
    write_csv_columns(tmp_path / "log.csv", {"time": t, "Excitation.Iref": np.zeros_like(t)})
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "input column of log.csv 'Excitation.Iref': unknown variable of Excitation" in err
    # a parameter file inside the .ssp is the same as our option that names it
    a = run_scenario_system(
        load_scenarios(
            _one(
                tmp_path,
                ssp,
                'excitation = "slow"\nrecord = ["Plant.q2m"]\n'
                'criteria = ["max_abs(Plant.q2m) <= 100"]\n',
                "a",
            )
        )[0]
    )
    b = run_scenario_system(
        load_scenarios(
            _one(
                tmp_path,
                ssp,
                'parameters = {Excitation = "resources/slow.'
                'Excitation.ssv"}\ncriteria = ["max_abs(Plant.q2m) <= 100"]\n',
                "b",
            )
        )[0]
    )
    c = run_scenario_system(
        load_scenarios(_one(tmp_path, ssp, 'criteria = ["max_abs(Plant.q2m) <= 100"]\n', "c"))[0]
    )
    assert np.array_equal(a["Plant.q2m"], b["Plant.q2m"])
    assert not np.array_equal(a["Plant.q2m"], c["Plant.q2m"])  # the multisine bound by default
    # equal step sizes are the one tick; start_time drops what comes before it
    d = run_scenario_system(
        load_scenarios(
            _one(
                tmp_path,
                ssp,
                "step_sizes = {Plant = 4e-4, Observer = 4e-4}\n"
                'start_time = 0.1\ncriteria = ["max_abs(Plant.q2m) <= 100"]\n',
                "d",
            )
        )[0]
    )
    # the run starts at start_time (the master's t0), not at 0 with the first rows dropped
    assert d["time"][0] == pytest.approx(0.1) and d["time"].size == 250
    with Master(ssp, record=["Plant.q2m"], start_time=0.1) as m:
        want = m.run(0.2)
    assert np.array_equal(d["time"], want["time"])
    assert np.array_equal(d["Plant.q2m"], want["Plant.q2m"])
    # an input CSV counts its rows from t = 0: with a later start it is refused, before any run
    f = _one(
        tmp_path,
        ssp,
        'input = "log.csv"\nstart_time = 0.1\ncriteria = ["max_abs(Plant.q2m) <= 1"]\n',
    )
    assert main(["check", str(f)]) == 2
    assert "rows are the ticks from t = 0" in capsys.readouterr().err
    # a step size that is no whole number of base steps is refused before the run
    f = _one(
        tmp_path,
        ssp,
        'step_size = 4e-4\nstep_sizes = {Plant = 1e-3}\ncriteria = ["max_abs(Plant.q2m) <= 1"]\n',
    )
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "Plant" in err and len(err.strip().splitlines()) == 1, err


def test_a_platform_without_pyfunnel_s_binary_makes_a_tube_one_line(monkeypatch):
    import pyfunnel.core

    from flexobs.check.tube import funnel

    monkeypatch.setattr(pyfunnel.core, "_get_lib_path", lambda name: "/nonexistent/libfunnel.so")
    t = np.arange(10.0)
    with pytest.raises(InputError, match="tube: pyfunnel cannot run here: No funnel library"):
        funnel(t, t, t, t, y_tol=1.0)


VENDOR = """\
[defaults]
system = "{fmu}"
stop_time = 0.1

[[scenario]]
name = "crashes"
isolate = true
set = {{ "Rate.fail_mode" = 1, "Rate.fail_at" = 0.05 }}
criteria = ["max_abs(Rate.n) <= 49"]

[[scenario]]
name = "hangs"
set = {{ "Rate.fail_mode" = 2, "Rate.fail_at" = 0.05 }}
criteria = ["max_abs(Rate.n) <= 49"]
{hang_timeout}
[[scenario]]
name = "fine"
engine = "native"
criteria = ["max_abs(Rate.n) <= 49"]
"""


@pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")
@pytest.mark.parametrize("hang_timeout, limit, workers", [("", 2, "1"), ("timeout = 1\n", 1, "2")])
def test_a_crashing_or_hanging_vendor_fmu_is_its_scenario_s_error(
    tmp_path, hang_timeout, limit, workers
):
    """Each a one-line error naming the component, the FMI call and the simulated time (as
    ``flexobs simulate --isolate``), exit 2; the other scenarios still run and report, the
    JUnit XML has the errors; nothing is left running.  The scenario's own ``timeout`` wins
    over ``--timeout``; so with ``--workers 2`` (children forked from a process with threads)."""
    import time

    from cosim_fixtures.rate import build_rate_fmu

    fmu = build_rate_fmu(tmp_path / "Rate.fmu", 0.002, stop_time=0.1)
    f = tmp_path / "vendor.cosim.toml"
    f.write_text(VENDOR.format(fmu=fmu, hang_timeout=hang_timeout))
    junit = tmp_path / "r.xml"
    t0 = time.monotonic()
    code, out, err, pgid = cli("check", f, "--timeout", "2" if not hang_timeout else "30",
                                          "--junit", junit, "--workers", workers)  # fmt: skip
    assert time.monotonic() - t0 < 30
    assert code == 2, (out, err)
    assert err == [
        "crashes: error: Rate: fmi2DoStep at t = 0.05 s crashed (SIGSEGV); the results up to "
        "t = 0.05 s kept",
        f"hangs: error: Rate: fmi2DoStep at t = 0.05 s had not returned when the --timeout of "
        f"{limit} s ran out (stopped); the results up to t = 0.05 s kept",
    ]
    rows = {ln.split()[0]: ln.split()[1] for ln in out[1:4]}
    assert rows == {"crashes": "ERROR", "hangs": "ERROR", "fine": "pass"}, out
    assert "1 of 3 criteria passed, 2 scenario(s) could not run" in out
    root = ET.parse(junit).getroot()
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("3", "0", "2")
    assert nothing_left(pgid)


@pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")
def test_the_scenario_s_isolate_and_timeout_keys_win_over_the_defaults(tmp_path, monkeypatch):
    """The scenario's ``isolate = false`` wins over ``isolate=True`` (the run stays in this
    process), ``isolate = true`` over ``isolate=False``; without any, no child."""
    from cosim_fixtures.rate import build_rate_fmu

    import flexobs.cosim.isolation as isolation
    from flexobs.check.scenario import load_scenarios
    from flexobs.check.system import run_scenario_system

    fmu = build_rate_fmu(tmp_path / "Rate.fmu", 0.002, stop_time=0.1)
    calls: list[float | None] = []
    real = isolation.run_isolated

    def spy(master, stop_time, *, timeout, engine="python"):
        calls.append(timeout)
        return real(master, stop_time, timeout=timeout, engine=engine)

    monkeypatch.setattr(isolation, "run_isolated", spy)
    body = 'criteria = ["max_abs(Rate.n) <= 49"]\n'
    plain = load_scenarios(_one(tmp_path, fmu, body, "plain"))[0]
    off = load_scenarios(_one(tmp_path, fmu, "isolate = false\n" + body, "off"))[0]
    on = load_scenarios(_one(tmp_path, fmu, "isolate = true\ntimeout = 5\n" + body, "on"))[0]
    run_scenario_system(plain)
    run_scenario_system(off, isolate=True, timeout=None)
    assert calls == []
    run_scenario_system(on, isolate=False, timeout=9.0)
    run_scenario_system(plain, timeout=7.0)
    assert calls == [5.0, 7.0]


@pytest.mark.parametrize("engine", ["python", "native"])
def test_an_isolated_run_equals_the_pooled_run_bit_for_bit(tmp_path, ssps, engine):
    """Our system through the thread's instance pool (twice: the second run on reset
    instances) and in a child process: the same bits."""
    from flexobs.check.scenario import load_scenarios
    from flexobs.check.system import run_scenario_system

    body = (
        f'engine = "{engine}"\nvariant = "6L+coulomb+do"\nseed = 3\nrecord = ["Plant.dq2"]\n'
        'criteria = ["max_abs(Observer.e) <= 1"]\n'
    )
    s = load_scenarios(_one(tmp_path, ssps["fmi2"], body))[0]
    first = run_scenario_system(s)
    pooled = run_scenario_system(s)
    isolated = run_scenario_system(s, isolate=True, timeout=60)
    assert set(isolated) == set(pooled) == {"time", "Plant.dq2", "Observer.e"}
    for name in pooled:
        assert pooled[name].size == 500, name
        assert first[name].tobytes() == pooled[name].tobytes(), name
        assert isolated[name].dtype == pooled[name].dtype, name
        assert isolated[name].tobytes() == pooled[name].tobytes(), name


@pytest.mark.parametrize(
    "line, message",
    [
        ("timeout = 0", "timeout must be the run's wall-clock bound in seconds (> 0"),
        ("timeout = -1.5", "timeout must be"),
        ("timeout = true", "timeout must be"),
        ("timeout = nan", "timeout must be"),
        ('isolate = "yes"', "isolate must be true or false"),
        ("isolate = 1", "isolate must be true or false"),
    ],
)
def test_bad_timeout_or_isolate_keys_are_one_line_at_their_line(tmp_path, ssps, line, message):
    from flexobs.check.scenario import load_scenarios

    f = _one(tmp_path, ssps["fmi2"], f'{line}\ncriteria = ["max_abs(Observer.e) <= 1"]\n')
    with pytest.raises(InputError, match=r"x\.cosim\.toml:5: ") as e:
        load_scenarios(f)
    assert message in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("value", ["0", "-1", "inf", "soon"])
def test_a_bad_timeout_option_is_one_line_exit_2(project, capsys, value):
    with pytest.raises(SystemExit) as e:
        main(["check", str(project), "--timeout", value])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--timeout" in err[0], err


@pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")
def test_an_fmu_error_in_an_isolated_scenario_is_the_in_process_message(tmp_path):
    from cosim_fixtures.rate import build_rate_fmu

    from flexobs.check.scenario import load_scenarios
    from flexobs.check.session import run_one

    fmu = build_rate_fmu(tmp_path / "Rate.fmu", 0.002, stop_time=0.1)
    body = (
        'set = { "Rate.fail_mode" = 4, "Rate.fail_at" = 0.05 }\n'
        'criteria = ["max_abs(Rate.n) <= 49"]\n'
    )
    s = load_scenarios(_one(tmp_path, fmu, body))[0]
    here, there = run_one(s), run_one(s, isolate=True)
    assert here.error is not None and "fail_mode 4: refused" in here.error
    assert there.error == here.error and there.outcomes == []
