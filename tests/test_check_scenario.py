"""Scenario files (flexobs.check.scenario) and criterion strings (flexobs.check.criteria):
what they accept, and one-line errors naming the file and the line."""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import pytest

from flexobs.check.criteria import parse_criterion
from flexobs.check.scenario import load_scenarios
from flexobs.errors import InputError

GOOD = """\
[defaults]
system = "sys.ssp"
stop_time = 2.0

[[scenario]]
name = "nominal"
variant = "6L+coulomb+do"
seed = 3
set = { "Plant.noise_std" = 1e-6 }
step_sizes = { Plant = 4e-4, Observer = 4e-4 }
record = ["Plant.q2m"]
criteria = [
  "fit(Plant.dq2, Observer.dq2_hat, after=0.2) >= 90",
  "max_abs(Observer.e, window=[0.5, 2]) <= 1e-3",
  "rms(Plant.dq2 - Observer.dq2_hat) <= 0.05",
  "settles(Observer.e, to=0, band=1e-3, within=0.5)",
  "tube('golden/a.csv.gz', [Observer.dq2_hat], x_tol=2e-3, y_tol=1e-2)",
  "bit_equal('golden/a.csv.gz')",
]

[[scenario]]
name = "short"
stop_time = 0.5
start_time = 0.1
criteria = ["max_abs('Plant.q2m') <= 10"]
"""


def write(tmp_path: Path, text: str, name: str = "s.cosim.toml") -> Path:
    (tmp_path / "sys.ssp").write_bytes(b"")
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_a_good_file_gives_its_scenarios_with_defaults_and_paths_resolved(tmp_path):
    a, b = load_scenarios(write(tmp_path, GOOD))
    assert (a.name, a.stop_time, a.seed, a.variant) == ("nominal", 2.0, 3, "6L+coulomb+do")
    assert a.system == (tmp_path / "sys.ssp").resolve()
    assert a.step_sizes == {"Plant": 4e-4, "Observer": 4e-4}
    assert [c.kind for c in a.criteria] == [
        "fit",
        "max_abs",
        "rms",
        "settles",
        "tube",
        "bit_equal",
    ]
    assert a.criteria[0].where.endswith(":13") and a.criteria[5].where.endswith(":18")
    assert a.goldens() == ((tmp_path / "golden/a.csv.gz").resolve(),)
    # recorded: record first, then the criteria's signals, once each
    assert a.signals() == ("Plant.q2m", "Plant.dq2", "Observer.dq2_hat", "Observer.e")
    assert a.criteria[2].signals == (((1, "Plant.dq2"), (-1, "Observer.dq2_hat")),)
    assert (b.stop_time, b.start_time, b.our_system) == (0.5, 0.1, False)
    assert b.criteria[0].window(b.start_time) == (0.1, math.inf)


@pytest.mark.parametrize(
    ("old", "new", "line", "message"),
    [
        ("seed = 3", "sede = 3", 8, "unknown key 'sede' (did you mean 'seed'?)"),
        ("stop_time = 2.0", "stop_tim = 2.0", 3, "unknown key 'stop_tim'"),
        ("seed = 3", "seed = -1", 8, "seed must be"),
        ("seed = 3", "seed = 3.5", 8, "seed must be"),
        ('name = "nominal"', 'name = "short"', 5, "'short' appears twice"),
        ('"rms(', '"rmss(', 15, "unknown criterion 'rmss' (did you mean 'rms'?)"),
        ("<= 0.05", ">= 0.05", 15, "bounded from above"),
        ("after=0.2) >= 90", "after=0.2)", 13, "needs a bound"),
        ("within=0.5", "within=0.5, beyond=1", 16, "unknown argument of settles 'beyond'"),
        ("band=1e-3, ", "", 16, "settles needs band="),
        ("x_tol=2e-3, y_tol=1e-2", "", 17, "tube needs a tolerance"),
        ("window=[0.5, 2]", "window=[2, 0.5]", 14, "t0 must be < t1"),
        ("Plant.dq2 - Observer", "Plant.dq2 * Observer", 15, "a signal is Component.variable"),
        ("<= 1e-3", "<= nan", 14, "the bound must be a finite number"),
        ('"Plant.q2m"]', '"Plant.q2m", 3]', 11, "record must be"),
        ("stop_time = 0.5", "stop_time = 0", 23, "stop_time must be"),
        ("start_time = 0.1", "start_time = 0.6", 24, "start_time 0.6 s >= stop_time"),
        ('system = "sys.ssp"', 'system = "nope.ssp"', 2, "no such file"),
        ('system = "sys.ssp"', 'system = "sys.txt"', 2, "neither an .ssp nor an .fmu"),
        ("[defaults]", "[defaultz]", 1, "unknown top-level key 'defaultz'"),
        ('"Plant.noise_std"', '"noise_std"', 9, "not of the form Component.variable"),
        ("Observer = 4e-4 }", "Observer = 0 }", 10, "step size of 'Observer': 0 is not > 0"),
        ("stop_time = 2.0", "stop_time = 2.0\nengine = 'turbo'", 4, "unknown engine 'turbo'"),
        ("seed = 3", "seed = 3 3", 8, "not TOML"),
    ],
)
def test_each_mistake_is_one_line_naming_the_file_and_line(tmp_path, old, new, line, message):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(InputError) as err:
        load_scenarios(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}:{line}: "), text
    assert message in text, text


def test_a_file_without_scenarios_or_criteria_checks_nothing_and_says_so(tmp_path):
    with pytest.raises(InputError, match="no \\[\\[scenario\\]\\] table"):
        load_scenarios(write(tmp_path, "x = 1\n".replace("x = 1", "[defaults]\nstop_time = 1")))
    text = '[[scenario]]\nsystem = "sys.ssp"\nstop_time = 1\n'
    with pytest.raises(InputError, match=re.escape(":1: scenario 'scenario1' has no criteria")):
        load_scenarios(write(tmp_path, text))


def test_unreadable_files_are_one_line(tmp_path):
    with pytest.raises(InputError, match="cannot read the scenario file"):
        load_scenarios(tmp_path / "missing.toml")
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="not a UTF-8 text file"):
        load_scenarios(bad)


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os').system('true')",  # parsed, never evaluated: not a criterion
        "fit(Plant.dq2, Observer.dq2_hat) >= 90 >= 80",
        "max_abs(Plant.q2m) == 1",
        "max_abs(Plant.q2m, Plant.q2m) <= 1",
        "fit(Plant.dq2) >= 1",
        "tube(3, [Plant.q2m], y_tol=1)",
        "max_abs(Plant.q2m, after=1, window=[0, 1]) <= 1",
        "max_abs(Plant.q2m, after=-1) <= 1",
        "settles(Plant.q2m, to=0, band=1, within=1) <= 2",
        "max_abs(Plant.q2m <= 1",
    ],
)
def test_malformed_criteria_are_errors_not_code(text, tmp_path):
    with pytest.raises(InputError) as err:
        parse_criterion(text, "f.toml:7", base=tmp_path)
    assert str(err.value).startswith("f.toml:7: criterion ")


def test_a_criterion_is_named_as_written_with_blanks_normalised(tmp_path):
    c = parse_criterion("max_abs( Plant.q2m ,\n  after = 1 )   <=  2", "f:1", base=tmp_path)
    assert c.name == "max_abs( Plant.q2m , after = 1 ) <= 2"
    assert (c.op, c.bound, c.options) == ("<=", 2.0, {"after": 1.0})
    c = parse_criterion('settles("A.b", to=-1, band=0.1, within=2)', "f:1", base=tmp_path)
    assert c.options["to"] == -1.0 and c.signal_names() == ("A.b",)


def test_criteria_in_defaults_are_every_scenario_s_and_name_their_own_line(tmp_path):
    text = """\
    [defaults]
    system = "sys.ssp"
    stop_time = 1
    criteria = [
      "max_abs(A.x) <= 1",
    ]

    [[scenario]]
    name = "a"

    [[scenario]]
    name = "b"
    """
    a, b = load_scenarios(write(tmp_path, text))
    assert a.criteria[0].where.endswith(":5") and b.criteria[0].where.endswith(":5")
