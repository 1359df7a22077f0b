"""Criteria evaluated on hand-made signals with known values (flexobs.check.criteria), and the
golden files they compare with (flexobs.check.golden)."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest

from flexobs.check.criteria import evaluate, parse_criterion
from flexobs.check.golden import FORMAT, machine, read_golden, write_golden
from flexobs.errors import InputError

T = np.arange(5000) * 4e-4


def signals() -> dict[str, np.ndarray]:
    ref = np.sin(2 * np.pi * T)
    return {
        "time": T,
        "A.ref": ref,
        "A.est": ref + 0.1 * np.exp(-T / 0.1),  # an error decaying from 0.1 with tau 0.1 s
        "A.e": 0.1 * np.exp(-T / 0.1),
    }


def outcome(text: str, base=None, start: float = 0.0, golden=None):
    c = parse_criterion(text, "f:1", base=base or __import__("pathlib").Path("."))
    return evaluate(c, signals(), start, golden)


def test_fit_is_the_papers_fit_on_the_window():
    s = signals()
    k = T >= 0.2
    ref, est = s["A.ref"][k], s["A.est"][k]
    want = 100 * (1 - np.linalg.norm(ref - est) / np.linalg.norm(ref - ref.mean()))
    o = outcome("fit(A.ref, A.est, after=0.2) >= 99.99")
    assert o.value == pytest.approx(want, rel=1e-12)
    assert not o.passed and want < 99.99
    assert o.worst_time == pytest.approx(0.2)  # the largest error is the window's first
    assert not outcome(f"fit(A.ref, A.est, after=0.2) >= {want + 1e-9}").passed
    assert outcome(f"fit(A.ref, A.est, after=0.2) >= {want - 1e-9}").passed


def test_max_abs_and_rms_of_a_difference_over_a_window():
    o = outcome("max_abs(A.est - A.ref, window=[0.5, 2]) <= 1e-3")
    assert o.value == pytest.approx(0.1 * math.exp(-5), rel=1e-9)  # at t = 0.5
    assert o.passed and o.worst_time == pytest.approx(0.5)
    o = outcome("max_abs(A.est - A.ref) < 0.1")  # 0.1 at t = 0: not < 0.1
    assert not o.passed and o.value == pytest.approx(0.1) and o.worst_time == 0.0
    e = signals()["A.e"]
    assert outcome("rms(A.e) <= 1").value == pytest.approx(np.sqrt(np.mean(e * e)))
    # the scenario's start_time is where a window without after/window begins
    assert outcome("max_abs(A.e) <= 1", start=0.5).value == pytest.approx(0.1 * math.exp(-5))


def test_settles_is_the_time_to_stay_in_the_band():
    # |e| <= 1e-3 from t = 0.1 ln(100) = 0.4605 s on
    o = outcome("settles(A.e, to=0, band=1e-3, within=0.5)")
    assert o.passed and o.value == pytest.approx(0.1 * math.log(100), abs=4e-4)
    o = outcome("settles(A.e, to=0, band=1e-3, within=0.4)")
    assert not o.passed and "last outside" in o.message
    # the sine leaves |x| <= 0.5 last at t = 23/12 s (sin = -0.5 going up)
    o = outcome("settles(A.ref, to=0, band=0.5, within=1.95)")
    assert o.passed and o.value == pytest.approx(23 / 12, abs=4e-4)
    assert not outcome("settles(A.ref, to=0, band=0.5, within=1.9)").passed
    o = outcome("settles(A.ref, to=5, band=0.1, within=2)")
    assert not o.passed and o.value == math.inf and "never settles" in o.message


def test_goldens_round_trip_to_the_bit_with_their_header(tmp_path):
    s = signals()
    s["A.est"][7] = 1 / 3  # a value that needs all 17 digits
    path = write_golden(
        tmp_path / "g.csv.gz", s, system=tmp_path / "sys.ssp", system_sha256="ab" * 32, scenario="x"
    )
    g = read_golden(path)
    assert list(g.signals) == list(s)
    for n in s:
        assert np.array_equal(g.signals[n].view(np.uint64), s[n].view(np.uint64))
    assert g.meta["format"] == FORMAT and g.meta["machine"] == machine()
    assert g.meta["system_sha256"] == "ab" * 32 and g.meta["scenario"] == "x"
    assert g.meta["flexobs"] and g.meta["system"] == "sys.ssp"
    again = write_golden(
        tmp_path / "h.csv.gz", s, system=tmp_path / "sys.ssp", system_sha256="ab" * 32, scenario="x"
    )
    assert again.read_bytes() == path.read_bytes()  # no time stamp in the gzip header

    o = outcome("bit_equal('g.csv.gz')", base=tmp_path, golden=g)
    assert not o.passed and o.value == 1.0 and o.worst_time == pytest.approx(7 * 4e-4)
    # the golden's sample 7 is a spike the run lacks: with x_tol 0 the tube's floor there is
    # the spike - y_tol (with x_tol >= a tick the floor would be a neighbour's and hold the run)
    o = outcome("tube('g.csv.gz', [A.est], x_tol=0, y_tol=1e-6)", base=tmp_path, golden=g)
    assert not o.passed and o.worst_time == pytest.approx(7 * 4e-4)
    # (pyfunnel keeps an x tolerance of ~1e-10 s at x_tol = 0: on the spike's flank, whose
    # slope is ~550 /s, the floor sits 5.5e-8 lower than the spike itself)
    assert o.value == pytest.approx(1 / 3 - signals()["A.est"][7] - 1e-6, abs=1e-7)
    assert "1 of 5000 samples outside the tube" in o.message
    o = outcome("tube('g.csv.gz', [A.est], x_tol=4e-4, y_tol=1e-6)", base=tmp_path, golden=g)
    assert o.passed


def test_bit_equal_is_for_the_machine_that_wrote_the_golden(tmp_path):
    s = signals()
    path = write_golden(tmp_path / "g.csv.gz", s, system=tmp_path, system_sha256="", scenario="")
    g = read_golden(path)
    other = type(g)(g.path, g.signals, {**g.meta, "machine": "Plan9 vax"})
    o = outcome("bit_equal('g.csv.gz')", base=tmp_path, golden=other)
    assert not o.passed and "Plan9 vax" in o.message and "use tube()" in o.message
    assert outcome("bit_equal('g.csv.gz')", base=tmp_path, golden=g).passed


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"not gzip", "not readable as gzip"),
        (gzip.compress(b"time,a\n0,1\n"), "not a flexobs golden file"),
        (gzip.compress(f"# format: {FORMAT}\ntime,a\n0,1,2\n".encode()), "3 cells, not 2"),
        (gzip.compress(f"# format: {FORMAT}\ntime,a\n0,x\n".encode()), "not a number"),
        (gzip.compress(f"# format: {FORMAT}\ntime,a\n1,1\n0,1\n".encode()), "not finite and"),
        (gzip.compress(f"# format: {FORMAT}\n".encode()), "no 'time' header"),
    ],
)
def test_a_broken_golden_file_is_one_line(tmp_path, content, message):
    p = tmp_path / "g.csv.gz"
    p.write_bytes(content)
    with pytest.raises(InputError, match=message):
        read_golden(p)
    with pytest.raises(InputError, match="does not exist .write it with --update-golden"):
        read_golden(tmp_path / "none.csv.gz")
