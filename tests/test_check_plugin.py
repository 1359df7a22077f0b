"""The flexobs pytest plugin (flexobs.check.pytest_plugin), run by pytester on our system."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET

import pytest

# pytester's in-process runs drop the modules they imported when they end; imported here first,
# the modules a run uses stay one generation (else flexobs.cosim's cached Master of one run
# meets the SSP class of the next: isinstance fails)
import flexobs.batch.worker  # noqa: F401
import flexobs.check.artifacts  # noqa: F401
import flexobs.check.session  # noqa: F401
import flexobs.cosim.master  # noqa: F401
import flexobs.cosim.native  # noqa: F401
import flexobs.ssp.simulation  # noqa: F401

pytest_plugins = ["pytester"]

SCENARIO = """\
[[scenario]]
name = "nominal"
system = "{ssp}"
stop_time = 0.4
engine = "native"
variant = "6L+coulomb+do"
criteria = [
  "fit(Plant.dq2, Observer.dq2_hat, after=0.2) >= 80",
  "max_abs(Observer.e) <= 1e-6",
  "tube('golden/nominal.csv.gz', [Observer.dq2_hat], x_tol=4e-4, y_tol=1e-3)",
]
"""

PYTHON_TEST = """\
def test_fit_and_tube(cosim):
    s = cosim.run("{ssp}", stop_time=0.4, record=["Plant.dq2", "Observer.dq2_hat"], seed=1,
                  engine="native")
    assert cosim.assert_fit(s, "Plant.dq2", "Observer.dq2_hat", 80, after=0.2) > 80
    cosim.assert_tube(s, "golden/py.csv.gz", ["Observer.dq2_hat"], x_tol=4e-4, y_tol=1e-3)

def test_fit_failure_says_value_bound_and_where(cosim):
    s = cosim.run("{ssp}", stop_time=0.4, record=["Plant.dq2", "Observer.dq2_hat"],
                  engine="native")
    cosim.assert_fit(s, "Plant.dq2", "Observer.dq2_hat", 99.99, after=0.2)
"""


@pytest.fixture
def project(pytester, ssps):
    pytester.makefile(".cosim.toml", test_ours=SCENARIO.format(ssp=ssps["fmi2"]))
    return pytester


def test_scenario_files_are_collected_one_item_per_criterion(project):
    r = project.runpytest("--collect-only", "-q", "--cosim-update-golden")
    r.stdout.fnmatch_lines(
        [
            "test_ours.cosim.toml::nominal::fit(Plant.dq2, Observer.dq2_hat, after=0.2) >= 80",
            "test_ours.cosim.toml::nominal::max_abs(Observer.e) <= 1e-6",
            "test_ours.cosim.toml::nominal::tube(*",
        ]
    )
    # without the golden the file is one collection error, before any run
    r = project.runpytest("-q")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines(["*nominal.csv.gz does not exist (write it with --update-golden)*"])


def test_failures_say_value_bound_and_where_and_junit_has_the_values(project):
    project.runpytest("--cosim-update-golden").assert_outcomes(passed=2, failed=1)
    xml = project.path / "report.xml"
    r = project.runpytest("--junitxml", str(xml), "--cosim-artifacts", "art")
    r.assert_outcomes(passed=2, failed=1)
    r.stdout.fnmatch_lines(
        [
            "*test_ours.cosim.toml:9: max_abs(Observer.e) <= 1e-6: max_abs = *, "
            "bound <= 1e-06 (at t = * s)"
        ]
    )
    cases = {c.get("name"): c for c in ET.parse(xml).getroot().iter("testcase")}
    failed = cases["max_abs(Observer.e) <= 1e-6"]
    props = {p.get("name"): p.get("value") for p in failed.iter("property")}
    assert float(props["value"]) > 1e-6 and float(props["bound"]) == 1e-6
    assert failed.find("failure") is not None
    art = sorted(p.name for p in (project.path / "art" / "test_ours" / "nominal").iterdir())
    assert art == ["max_abs_Observer.e_1e-6.csv", "max_abs_Observer.e_1e-6.png"]


def test_a_wrong_file_is_one_collection_error_naming_file_and_line(project):
    f = project.path / "test_ours.cosim.toml"
    f.write_text(f.read_text().replace("max_abs(Observer.e)", "max_abs(Observer.eh)"))
    r = project.runpytest("-q", "--cosim-update-golden")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines(["*test_ours.cosim.toml:9: signal 'Observer.eh': unknown variable*"])
    assert "Traceback" not in r.stdout.str()


def test_the_cosim_fixture_runs_and_asserts(pytester, ssps):
    pytester.makepyfile(test_py=PYTHON_TEST.format(ssp=ssps["fmi2"]))
    pytester.runpytest("--cosim-update-golden", "-k", "tube").assert_outcomes(passed=1)
    r = pytester.runpytest()
    r.assert_outcomes(passed=1, failed=1)
    r.stdout.fnmatch_lines(
        ["*CosimFailure: fit(*) >= 99.99: fit = *%, bound >= 99.99% (largest |error| * at t = *"]
    )
    # a golden that does not hold the run: the tube fails and says where
    import gzip

    g = pytester.path / "golden" / "py.csv.gz"
    text = gzip.decompress(g.read_bytes()).decode().splitlines()
    header = next(i for i, ln in enumerate(text) if ln.startswith("time"))
    for k in range(700, 711):  # 1 rad/s higher over t = 0.28 .. 0.284 s
        t, y = text[header + 1 + k].split(",")
        text[header + 1 + k] = f"{t},{float(y) + 1.0!r}"
    g.write_bytes(gzip.compress("\n".join(text).encode()))
    r = pytester.runpytest("-k", "tube")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*samples outside the tube*(Observer.dq2_hat at t = 0.28* s)*"])


def test_under_xdist_each_worker_runs_what_it_gets(project):
    pytest.importorskip("xdist")
    project.runpytest("--cosim-update-golden").assert_outcomes(passed=2, failed=1)
    r = project.runpytest_subprocess("-n", "2", "--dist", "loadfile", "-p", "no:cacheprovider")
    r.assert_outcomes(passed=2, failed=1)
    r = project.runpytest_subprocess("-n", "2", "-p", "no:cacheprovider")  # items split
    r.assert_outcomes(passed=2, failed=1)


VENDOR = """\
[defaults]
system = "{fmu}"
stop_time = 0.1
criteria = ["max_abs(Rate.n) <= 49"]

[[scenario]]
name = "crashes"
set = {{ "Rate.fail_mode" = 1, "Rate.fail_at" = 0.05 }}

[[scenario]]
name = "hangs"
timeout = 1
set = {{ "Rate.fail_mode" = 2, "Rate.fail_at" = 0.05 }}

[[scenario]]
name = "fine"
"""


@pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")
def test_a_crashing_or_hanging_vendor_fmu_is_an_error_item_and_the_others_run(pytester):
    """--cosim-isolate (the crash) and the scenario's own timeout (the hang): each an error
    item with the one line of ``flexobs simulate --isolate``; the fine scenario passes."""
    from cosim_fixtures.rate import build_rate_fmu

    fmu = build_rate_fmu(pytester.path / "Rate.fmu", 0.002, stop_time=0.1)
    pytester.makefile(".cosim.toml", test_vendor=VENDOR.format(fmu=fmu))
    r = pytester.runpytest_subprocess("-q", "--cosim-isolate", "-p", "no:cacheprovider")
    r.assert_outcomes(passed=1, errors=2)
    r.stdout.fnmatch_lines(
        [
            "*test_vendor.cosim.toml:6: scenario 'crashes' could not run: Rate: fmi2DoStep at "
            "t = 0.05 s crashed (SIGSEGV); the results up to t = 0.05 s kept",
            "*test_vendor.cosim.toml:10: scenario 'hangs' could not run: Rate: fmi2DoStep at "
            "t = 0.05 s had not returned when the --timeout of 1 s ran out (stopped)*",
        ]
    )
    assert "Traceback" not in r.stdout.str()
    assert "Fatal Python error" not in r.stderr.str()  # no faulthandler dump from the child
    # --cosim-timeout bounds the hang as well; a bad value is pytest's usage error
    f = pytester.path / "test_vendor.cosim.toml"
    f.write_text(f.read_text().replace("timeout = 1\n", ""))
    r = pytester.runpytest_subprocess("-q", "--cosim-timeout", "1", "-k", "hangs")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines(["*had not returned when the --timeout of 1 s ran out*"])
    r = pytester.runpytest_subprocess("-q", "--cosim-timeout", "0")
    assert r.ret == pytest.ExitCode.USAGE_ERROR
    r.stderr.fnmatch_lines(["*--cosim-timeout*must be a finite number of seconds > 0*"])


@pytest.mark.skipif(sys.platform != "linux", reason="rate.c is built for linux64")
def test_the_cosim_fixture_honours_cosim_isolate_and_the_timeout_keyword(pytester):
    from cosim_fixtures.rate import build_rate_fmu

    fmu = build_rate_fmu(pytester.path / "Rate.fmu", 0.002, stop_time=0.1)
    crash = '{"Rate.fail_mode": 1, "Rate.fail_at": 0.05}'
    hang = '{"Rate.fail_mode": 2, "Rate.fail_at": 0.05}'
    pytester.makepyfile(
        test_py=f"""
def test_crash(cosim):
    cosim.run("{fmu}", stop_time=0.1, record=["Rate.n"], set={crash})

def test_hang(cosim):
    cosim.run("{fmu}", stop_time=0.1, record=["Rate.n"], set={hang}, timeout=1)

def test_fine(cosim):
    s = cosim.run("{fmu}", stop_time=0.1, record=["Rate.n"])
    assert s["Rate.n"].tolist() == list(range(50))
"""
    )
    r = pytester.runpytest_subprocess("-q", "--cosim-isolate", "-p", "no:cacheprovider")
    r.assert_outcomes(passed=1, failed=2)
    r.stdout.fnmatch_lines(
        [
            "*FlexobsError: Rate: fmi2DoStep at t = 0.05 s crashed (SIGSEGV)*",
            "*FlexobsError: Rate: fmi2DoStep at t = 0.05 s had not returned when the --timeout "
            "of 1 s ran out*",
        ],
    )
