"""`flexobs export-c` (issue 29): an observer design as a standalone C99 library for a
controller's real-time task -- NAME.h, NAME.c and NAME_test.c with vectors from the numpy
reference (docs/export-c.md).

``design_export`` designs the variant as `flexobs design` does (``flexobs.design``,
``flexobs.design.lpv``), ``export_c`` generates the three files (``c_code``, ``vectors``),
``write_files`` writes them atomically; ``toolchain`` compiles and runs exported code (the
tests, the float32 check, ``--report`` and the benchmark).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexobs.errors import InputError
from flexobs.export.c_code import c_header, c_source
from flexobs.export.design import ExportDesign, from_design, from_lpv
from flexobs.export.vectors import TEST_SECONDS, reference_outputs, scenario, test_source
from flexobs.model.params import PlantParams
from flexobs.model.variants import Variant

__all__ = [
    "ExportedC",
    "ExportDesign",
    "design_export",
    "export_c",
    "write_files",
    "check_prefix",
    "default_prefix",
]

_PREFIX = re.compile(r"[a-z_][a-z0-9_]{0,30}")


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a lower-case C identifier of at most 31 characters, else InputError."""
    if not _PREFIX.fullmatch(prefix):
        raise InputError(
            f"--prefix {prefix!r} must be a lower-case C identifier (a-z, 0-9, _; at most 31)"
        )
    return prefix


def default_prefix(variant: Variant) -> str:
    """e.g. ``obs_6k_coulomb_do`` for 6K+coulomb+do."""
    return "obs_" + re.sub(r"[^a-z0-9]+", "_", str(variant).lower()).strip("_")


def design_export(variant: Variant | str, params: PlantParams, **options: Any) -> ExportDesign:
    """Design ``variant`` on ``params`` (``options`` as for ``design_observer``) for export;
    ``+lpv`` over the default q3 grid, ``+do+lpv`` with the DO designed at q0."""
    from flexobs.design import design_observer

    v = Variant.parse(variant) if isinstance(variant, str) else variant
    if not v.lpv:
        return from_design(design_observer(v, params, **options))
    from flexobs.design.lpv import design_lpv

    lpv = design_lpv(v.without_do(), params, **options)
    do = design_observer(v.without_lpv(), params, **options).disturbance if v.do else None
    return from_lpv(lpv, do)


@dataclass(frozen=True)
class ExportedC:
    """The generated files' texts."""

    prefix: str
    real: str
    header: str
    source: str
    test: str
    design: ExportDesign

    def files(self) -> dict[str, str]:
        p = self.prefix
        return {f"{p}.h": self.header, f"{p}.c": self.source, f"{p}_test.c": self.test}


def export_c(
    d: ExportDesign,
    prefix: str,
    provenance: Sequence[str],
    params: PlantParams,
    real: str = "double",
    test: bool = True,
    tolerance: float | None = None,
) -> ExportedC:
    """The files of ``d`` with names ``prefix`` (``test``: NAME_test.c's vectors: 1 s of the
    default scenario on ``params`` through the numpy reference, checked to the bit; a float32
    build's dq2_hat within ``tolerance`` [rad/s], which ``real="float"`` needs)."""
    if real == "float" and test and tolerance is None:
        raise ValueError("a float32 export's test needs a tolerance (float32.float32_checks)")
    check_prefix(prefix)
    header = c_header(d, prefix, provenance, real)
    source = c_source(d, prefix, provenance, real)
    text = ""
    if test:
        sc = scenario(params, d.lpv is not None, TEST_SECONDS)
        tol = tolerance if real == "float" else None
        text = test_source(d, prefix, provenance, sc, reference_outputs(d, sc), tol)
    return ExportedC(prefix, real, header, source, text, d)


def write_files(exported: ExportedC, out: Path) -> list[Path]:
    """Write the files into ``out`` (each atomically); their paths."""
    from flexobs.outputs import write_atomic

    written = []
    for name, text in exported.files().items():
        if text:
            written.append(write_atomic(Path(out) / name, text.encode(), "export-c"))
    return written
