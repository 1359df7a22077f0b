"""CSV logs of signals: reading them to drive a run (``Master(input_override=...)``), writing.

The format is the plain one every logger writes: a header line of column names, then one row
per sample, comma separated (surrounding blanks ignored).  Everything that would silently
corrupt a run is an :class:`InputError` naming the file, the row and the column: a missing
column, a non-numeric cell, NaN/inf, ragged rows, and -- when the tick is given -- a time column
that is not the tick grid 0, Ts, 2 Ts, ... (sample k drives tick k).

:func:`write_csv_columns` writes that format so that it reads back exactly (every float64 as
the shortest text that parses to it) and atomically (a reader never sees half a file).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from flexobs.errors import InputError
from flexobs.outputs import write_atomic

__all__ = ["GRID_TOLERANCE", "read_csv_columns", "write_csv_columns"]

#: a time stamp is "on the grid" when within this fraction of Ts of k * Ts (logs printed with
#: 6 significant digits are off by up to ~1e-2 Ts at 4 s; half a tick off is clearly wrong)
GRID_TOLERANCE = 0.05


def read_csv_columns(
    path: str | os.PathLike[str],
    columns: Sequence[str],
    *,
    time_column: str | None = "time",
    tick: float | None = None,
) -> dict[str, np.ndarray]:
    """Read ``columns`` (and ``time_column``) of a CSV file as float arrays.

    With ``tick`` given, the time column must be ``k * tick`` for k = 0, 1, 2, ... (within
    :data:`GRID_TOLERANCE` of a tick); pass ``time_column=None`` for a file without one.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path} is not a UTF-8 text file") from None
    # (line number as an editor shows it, cells) of the non-blank lines
    lines = [(i + 1, r) for i, r in enumerate(rows) if any(cell.strip() for cell in r)]
    if not lines:
        raise InputError(f"{path} is empty")
    header = [h.strip() for h in lines[0][1]]
    twice = sorted({h for h in header if header.count(h) > 1})
    if twice:
        raise InputError(f"{path}: column(s) {', '.join(map(repr, twice))} appear twice")
    wanted = list(columns)
    if time_column is not None and time_column not in wanted:
        wanted.insert(0, time_column)
    missing = [c for c in wanted if c not in header]
    if missing:
        raise InputError(
            f"{path}: missing column(s) {', '.join(map(repr, missing))} (columns: "
            f"{', '.join(header)})"
        )
    if len(lines) < 2:
        raise InputError(f"{path} has a header but no data")
    index = {c: header.index(c) for c in wanted}
    data = {c: np.empty(len(lines) - 1) for c in wanted}
    for i, (r, row) in enumerate(lines[1:]):
        if len(row) != len(header):
            raise InputError(f"{path}, line {r}: {len(row)} cells, the header has {len(header)}")
        for c, j in index.items():
            cell = row[j].strip()
            try:
                x = float(cell)
            except ValueError:
                raise InputError(
                    f"{path}, line {r}, column {c!r}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(x):
                raise InputError(
                    f"{path}, line {r}, column {c!r}: {cell} is not finite (NaN/inf not allowed)"
                )
            data[c][i] = x
    if tick is not None and time_column is not None:
        _check_grid(path, data[time_column], tick, time_column, [r for r, _ in lines[1:]])
    return data


def _check_grid(path: Path, t: np.ndarray, tick: float, name: str, line: list[int]) -> None:
    if not (math.isfinite(tick) and tick > 0):
        raise InputError(f"tick {tick!r} must be positive")
    k = np.arange(t.size)
    off = np.abs(t - k * tick) / tick
    bad = np.flatnonzero(off > GRID_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{path}, line {line[i]}: {name} = {float(t[i])!r} s is not on the tick grid "
            f"(expected {i} * {tick} = {i * tick!r} s; the log must start at 0 with one row "
            f"per tick)"
        )


def write_csv_columns(path: str | os.PathLike[str], columns: Mapping[str, Sequence[float]]) -> Path:
    """Write equal-length columns as a CSV log: a header row of the names, then one row per
    sample, each value as ``repr(float(v))`` (17 significant digits at most, so a float64
    round-trips exactly).

    The rows go to a temporary file in the same folder, which then replaces ``path`` in one
    rename: a concurrent reader sees the old file or the new one, and an interrupted write
    leaves no half-written log behind.
    """
    names = list(columns)
    arrays = [np.asarray(columns[n], dtype=float) for n in names]
    if not arrays or any(a.shape != arrays[0].shape or a.ndim != 1 for a in arrays):
        raise InputError("CSV columns must be 1-D arrays of equal length")

    def write(tmp: Path) -> None:
        with tmp.open("x", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for row in zip(*arrays, strict=True):
                w.writerow([repr(float(v)) for v in row])

    return write_atomic(path, write)
