"""The results file of a run: one column per recorded signal, time first, as CSV (every
float64 exactly, :func:`flexobs.cosim.csvlog.write_csv_columns`) or Parquet (pyarrow), chosen
by the suffix and written atomically (:func:`flexobs.outputs.write_atomic`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from flexobs.errors import InputError
from flexobs.outputs import write_atomic

__all__ = ["SUFFIXES", "check_results_path", "write_results"]

#: the formats, by the output file's suffix
SUFFIXES = (".csv", ".parquet")


def check_results_path(path: str | os.PathLike[str]) -> Path:
    """``path``, if its suffix names a format (checked before a run)."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise InputError(f"--out {path}: the suffix must be one of {', '.join(SUFFIXES)}")
    return path


def write_results(path: str | os.PathLike[str], results: Mapping[str, np.ndarray]) -> Path:
    """Write ``results`` (``{"time": ..., "Comp.var": ...}``) to ``path``; the path."""
    path = check_results_path(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.table({k: np.asarray(v) for k, v in results.items()})
        return write_atomic(path, lambda tmp: pq.write_table(table, tmp), "the results")
    from flexobs.cosim.csvlog import write_csv_columns

    return write_csv_columns(path, results)
