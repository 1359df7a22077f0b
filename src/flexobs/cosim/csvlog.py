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
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from flexobs.errors import InputError, ResourceError
from flexobs.outputs import write_atomic

__all__ = ["GRID_TOLERANCE", "read_csv_columns", "write_csv_columns"]

#: a time stamp is "on the grid" when within this fraction of Ts of k * Ts (logs printed with
#: 6 significant digits are off by up to ~1e-2 Ts at 4 s; half a tick off is clearly wrong)
GRID_TOLERANCE = 0.05


#: rows parsed into one block of the float arrays (the file is read as a stream: memory holds
#: the wanted columns as float64, never the file's text; issue 26 item 11)
_BLOCK_ROWS = 1 << 16


def read_csv_columns(
    path: str | os.PathLike[str],
    columns: Sequence[str],
    *,
    time_column: str | None = "time",
    tick: float | None = None,
    max_rows: int | None = None,
) -> dict[str, np.ndarray]:
    """Read ``columns`` (and ``time_column``) of a CSV file as float arrays.

    With ``tick`` given, the time column must be ``k * tick`` for k = 0, 1, 2, ... (within
    :data:`GRID_TOLERANCE` of a tick); pass ``time_column=None`` for a file without one.
    ``max_rows``: read (and check) only the first that many data rows, all a run of that many
    ticks needs, however long the file. The file is parsed as a stream into float64 blocks, so
    memory grows with the rows read times the wanted columns, not with the file's text.
    """
    path = Path(path)
    if max_rows is not None and max_rows < 1:
        raise InputError(f"max_rows={max_rows} must be >= 1")
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            return _read_stream(path, csv.reader(f), columns, time_column, tick, max_rows)
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path} is not a UTF-8 text file") from None
    except MemoryError:
        raise ResourceError(
            f"reading {path} needs more memory than this process may use; give a shorter "
            "log (or a shorter stop time)"
        ) from None


def _read_stream(
    path: Path,
    reader: Iterator[list[str]],
    columns: Sequence[str],
    time_column: str | None,
    tick: float | None,
    max_rows: int | None,
) -> dict[str, np.ndarray]:
    def rows() -> Iterator[tuple[int, list[str]]]:
        """(line number as an editor shows it, cells) of the non-blank lines."""
        while True:
            try:
                row = next(reader)
            except StopIteration:
                return
            except csv.Error as exc:
                # e.g. a stray quote that makes the rest of the file one field over the limit
                raise InputError(
                    f"{path}, line {reader.line_num}: not a CSV row ({exc}; a stray quote?)"
                ) from None
            if any(cell.strip() for cell in row):
                yield reader.line_num, row

    lines = rows()
    first = next(lines, None)
    if first is None:
        raise InputError(f"{path} is empty")
    header = [h.strip() for h in first[1]]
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
    index = [header.index(c) for c in wanted]
    size = _BLOCK_ROWS if max_rows is None else min(_BLOCK_ROWS, max_rows)
    # one row per wanted column, and a last one of line numbers (for the grid check's message;
    # exact in float64): column c of the file is then a contiguous row of the table
    blocks: list[np.ndarray] = []
    block = np.empty((len(wanted) + 1, size))
    i = n = 0
    for r, row in lines:
        if len(row) != len(header):
            raise InputError(f"{path}, line {r}: {len(row)} cells, the header has {len(header)}")
        for j, (c, col) in enumerate(zip(wanted, index, strict=True)):
            cell = row[col].strip()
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
            block[j, i] = x
        block[-1, i] = r
        i, n = i + 1, n + 1
        if n == max_rows:
            break
        if i == size:
            blocks.append(block)
            block, i = np.empty((len(wanted) + 1, size)), 0
    if n == 0:
        raise InputError(f"{path} has a header but no data")
    blocks.append(block[:, :i])
    table = np.concatenate(blocks, axis=1) if len(blocks) > 1 else block[:, :i].copy()
    del blocks, block
    data = {c: table[j] for j, c in enumerate(wanted)}
    if tick is not None and time_column is not None:
        _check_grid(path, data[time_column], tick, time_column, table[-1])
    return data


def _check_grid(path: Path, t: np.ndarray, tick: float, name: str, line: np.ndarray) -> None:
    if not (math.isfinite(tick) and tick > 0):
        raise InputError(f"tick {tick!r} must be positive")
    k = np.arange(t.size)
    off = np.abs(t - k * tick) / tick
    bad = np.flatnonzero(off > GRID_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{path}, line {int(line[i])}: {name} = {float(t[i])!r} s is not on the tick grid "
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
