"""Golden results: a run's recorded signals kept as the reference of later runs.

A golden file is a gzip-compressed CSV (``.csv.gz``): ``#`` header lines with the format, the
flexobs version, the system's file name and SHA-256, the machine and the scenario, then the
plain CSV of :mod:`flexobs.cosim.csvlog` (every float64 as its shortest exact text, so that
``bit_equal`` can compare to the bit).  Written atomically by ``--update-golden``; a file that
is not one (no header, a wrong format line, a malformed row) is a one-line error.  The gzip
header carries no time stamp, so the same run writes the same bytes.
"""

from __future__ import annotations

import csv
import gzip
import io
import platform
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from flexobs.errors import InputError
from flexobs.outputs import write_atomic

__all__ = ["FORMAT", "Golden", "machine", "read_golden", "write_golden"]

FORMAT = "flexobs-golden 1"


@dataclass(frozen=True)
class Golden:
    """A golden file's signals (``time`` first) and its header (``flexobs``, ``system``,
    ``system_sha256``, ``machine``, ``scenario``)."""

    path: Path
    signals: Mapping[str, np.ndarray]
    meta: Mapping[str, str]


@lru_cache(maxsize=1)
def machine() -> str:
    """What decides a run's last bits: OS, architecture and CPU model."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{platform.system()} {platform.machine()} {cpu}".strip()


def write_golden(
    path: str | Path,
    signals: Mapping[str, np.ndarray],
    *,
    system: Path,
    system_sha256: str,
    scenario: str,
) -> Path:
    """Write ``signals`` (``time`` and the recorded names) as the golden file ``path``."""
    from flexobs import __version__

    names = ["time", *(n for n in signals if n != "time")]
    arrays = [np.asarray(signals[n], dtype=float) for n in names]
    text = io.StringIO()
    for key, value in (
        ("format", FORMAT),
        ("flexobs", __version__),
        ("system", system.name),
        ("system_sha256", system_sha256),
        ("machine", machine()),
        ("scenario", scenario),
    ):
        text.write(f"# {key}: {value}\n")
    w = csv.writer(text, lineterminator="\n")
    w.writerow(names)
    for row in zip(*arrays, strict=True):
        w.writerow([repr(float(v)) for v in row])
    data = gzip.compress(text.getvalue().encode("utf-8"), mtime=0)
    return write_atomic(Path(path), data, "the golden file")


def read_golden(path: str | Path) -> Golden:
    """Read and check a golden file."""
    path = Path(path)
    try:
        raw = gzip.decompress(path.read_bytes()).decode("utf-8")
    except FileNotFoundError:
        msg = f"golden file {path} does not exist (write it with --update-golden)"
        raise InputError(msg) from None
    except OSError as exc:  # gzip.BadGzipFile is an OSError
        raise InputError(f"golden file {path}: not readable as gzip: {exc}") from None
    except (UnicodeDecodeError, EOFError):
        raise InputError(f"golden file {path}: not a gzip-compressed text file") from None
    lines = raw.splitlines()
    meta: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].startswith("#"):
        key, _, value = lines[i][1:].partition(":")
        meta[key.strip()] = value.strip()
        i += 1
    if meta.get("format") != FORMAT:
        raise InputError(f"golden file {path}: not a flexobs golden file (no '# format: {FORMAT}')")
    rows = list(csv.reader(lines[i:]))
    if len(rows) < 2 or not rows[0] or rows[0][0] != "time":
        raise InputError(f"golden file {path}: no 'time' header and data rows")
    names = rows[0]
    data = np.empty((len(rows) - 1, len(names)))
    for r, row in enumerate(rows[1:]):
        if len(row) != len(names):
            raise InputError(f"golden file {path}, row {r + 1}: {len(row)} cells, not {len(names)}")
        try:
            data[r] = [float(x) for x in row]
        except ValueError:
            raise InputError(f"golden file {path}, row {r + 1}: a cell is not a number") from None
    t = data[:, 0]
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise InputError(f"golden file {path}: time is not finite and increasing")
    if len(set(names)) != len(names):
        raise InputError(f"golden file {path}: a column appears twice")
    return Golden(path, {n: data[:, j].copy() for j, n in enumerate(names)}, meta)
