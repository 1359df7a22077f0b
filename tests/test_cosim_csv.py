"""flexobs.cosim.read_csv_columns: recorded logs as inputs, and every way they can be wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexobs.cosim import read_csv_columns
from flexobs.errors import InputError

TS = 0.0004


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "log.csv"
    p.write_text(text, encoding="utf-8")
    return p


def test_reads_columns_on_the_tick_grid(tmp_path: Path) -> None:
    # a BOM, blanks around cells, a trailing empty line, times printed with 6 digits
    p = write(tmp_path, "\ufefftime, Iref2 ,q2m\n0,1.5,7\n0.0004, -2e-3 ,8\n0.000800001,3,9\n\n")
    got = read_csv_columns(p, ["Iref2"], tick=TS)
    assert list(got) == ["time", "Iref2"]
    np.testing.assert_array_equal(got["Iref2"], [1.5, -2e-3, 3.0])
    assert list(read_csv_columns(p, ["q2m"], time_column=None)) == ["q2m"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("time,a\n0,1\n", r"missing column\(s\) 'Iref2' \(columns: time, a\)"),
        ("Iref2\n1\n", r"missing column\(s\) 'time'"),
        ("time,Iref2\n0,1\n0.0004,abc\n", r"line 3, column 'Iref2': 'abc' is not a number"),
        ("time,Iref2\n0,1\n0.0004,nan\n", r"line 3, column 'Iref2': nan is not finite \(NaN/inf"),
        ("time,Iref2\n0,1\n0.0004\n", r"line 3: 1 cells, the header has 2"),
        ("time,Iref2\n0,1\n0.0006,2\n", r"line 3: time = 0.0006 s is not on the tick grid"),
        ("time,Iref2\n0.0004,1\n", r"line 2: time = 0.0004 s is not on the tick grid"),
        ("time,Iref2\n", r"has a header but no data"),
        ("", r"is empty"),
        # issue 14: a duplicate column was silently taken (its first copy)
        ("time,Iref2,Iref2\n0,1,2\n", r"column\(s\) 'Iref2' appear twice"),
        # line numbers as an editor shows them, blank lines counted
        ("time,Iref2\n\n0,1\n\n0.0004,x\n", r"line 5, column 'Iref2': 'x' is not a number"),
    ],
)
def test_refuses_bad_logs(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        read_csv_columns(write(tmp_path, text), ["Iref2"], tick=TS)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read"):
        read_csv_columns(tmp_path / "nope.csv", ["x"])


def test_a_stray_quote_is_an_input_error_naming_the_line(tmp_path: Path) -> None:
    """Issue 26 item 1: csv.Error (a field over the module's 128 KiB limit) was let through."""
    rows = "".join(f"{k * TS!r},1\n" for k in range(1, 20000))
    p = write(tmp_path, 'time,Iref2\n0,"1\n' + rows)
    with pytest.raises(InputError, match=r"log.csv, line \d+: not a CSV row .*stray quote"):
        read_csv_columns(p, ["Iref2"], tick=TS)


def test_max_rows_reads_and_checks_only_the_first_rows(tmp_path: Path) -> None:
    """Issue 26 item 11: a run reads the ticks it needs; what follows is not parsed."""
    p = write(tmp_path, "time,Iref2\n0,1\n0.0004,2\n0.0008,3\nnot,even numbers\n")
    got = read_csv_columns(p, ["Iref2"], tick=TS, max_rows=3)
    np.testing.assert_array_equal(got["Iref2"], [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="line 5"):
        read_csv_columns(p, ["Iref2"], tick=TS, max_rows=4)
    with pytest.raises(InputError, match="max_rows"):
        read_csv_columns(p, ["Iref2"], max_rows=0)


def test_many_rows_span_blocks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from flexobs.cosim import csvlog

    monkeypatch.setattr(csvlog, "_BLOCK_ROWS", 4)
    p = write(tmp_path, "time,Iref2\n" + "".join(f"{k * TS!r},{k}\n" for k in range(10)))
    got = read_csv_columns(p, ["Iref2"], tick=TS)
    np.testing.assert_array_equal(got["Iref2"], np.arange(10.0))
    np.testing.assert_array_equal(got["time"], np.arange(10) * TS)
    bad = write(tmp_path, "time,Iref2\n" + "".join(f"{k * TS!r},{k}\n" for k in range(9)) + "9,9\n")
    with pytest.raises(InputError, match=r"line 11: time = 9.0 s is not on the tick grid"):
        read_csv_columns(bad, ["Iref2"], tick=TS)
