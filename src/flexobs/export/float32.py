"""The single-precision export (``--float32``, issue 29 item 3) measured against the double one,
and the table of `flexobs export-c --report`.

Both builds run the same scenario (``vectors.scenario``: 4 s, the Table 7 analogue's default;
two axes for +lpv) compiled by the machine's C compiler with the strict flags: the double build
must equal the numpy reference bit for bit (checked again here), the float32 build's fit of dq2
is compared with it. A float32 build that loses more than ``MAX_FIT_LOSS`` points of fit is
refused: on a controller without double-precision hardware that variant needs another design.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexobs.errors import DesignError, FlexobsError
from flexobs.export import ExportDesign, ExportedC, default_prefix, export_c
from flexobs.export.vectors import Scenario, fit, reference_outputs, scenario
from flexobs.model.params import PlantParams
from flexobs.model.variants import COMPENSATIONS, TABLE_VARIANTS, Variant

__all__ = [
    "MAX_FIT_LOSS",
    "FIT_SECONDS",
    "Float32Check",
    "grid_variants",
    "float32_checks",
    "check_float32",
    "format_report",
]

#: fit points a float32 build may lose against the double one (issue 29)
MAX_FIT_LOSS = 0.5
#: the scenario's length: the Table 7 analogue's default stop time
FIT_SECONDS = 4.0
#: the scheduled observers of the report (issue 18's LPV variants)
LPV_VARIANTS = ("6L+lpv", "6K+lpv", "6K+coulomb+lpv", "6K+coulomb-enc+lpv", "6L+do+lpv")


def grid_variants() -> list[str]:
    """The Table 7 grid (every base and compensation), each base with +coulomb-enc (and
    +coulomb-enc+do), and LPV_VARIANTS; the caller skips what a design refuses."""
    out = [
        str(Variant.parse(b).with_compensation(c)) for b in TABLE_VARIANTS for c in COMPENSATIONS
    ]
    out += [f"{b}+coulomb-enc{do}" for b in TABLE_VARIANTS for do in ("", "+do")]
    return out + list(LPV_VARIANTS)


@dataclass(frozen=True)
class Float32Check:
    """One variant's double and float32 builds on the scenario."""

    variant: str
    scenario: str
    fit_double: float
    fit_float32: float
    max_dq2_deviation: float  # max |dq2_hat float32 - dq2_hat double| [rad/s]
    bit_exact: bool  # the double build equals the numpy reference bit for bit

    @property
    def fit_loss(self) -> float:
        return self.fit_double - self.fit_float32

    @property
    def refused(self) -> bool:
        return not self.fit_loss <= MAX_FIT_LOSS  # a NaN fit is refused too


def float32_checks(
    designs: Sequence[ExportDesign],
    params: PlantParams,
    cc: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[Float32Check]:
    """Build the double and float32 exports of ``designs`` into one binary with ``cc`` (default:
    the machine's compiler), run them on the scenario and compare (module docstring)."""
    from flexobs.export.runner import build, run_outputs
    from flexobs.toolchain import find_compiler

    exports: list[tuple[ExportedC, ExportedC]] = []
    for d in designs:
        p = default_prefix(d.variant)
        exports.append(
            (
                export_c(d, p, [], params, "double", test=False),
                export_c(d, p + "_f32", [], params, "float", test=False),
            )
        )
    scenarios: dict[bool, Scenario] = {}
    out = []
    with tempfile.TemporaryDirectory(prefix="flexobs-export-") as tmp:
        binary = build([e for pair in exports for e in pair], Path(tmp), cc or find_compiler().path)
        for double, single in exports:
            d = double.design
            lpv = d.lpv is not None
            if lpv not in scenarios:
                scenarios[lpv] = scenario(params, lpv, FIT_SECONDS)
            sc = scenarios[lpv]
            a = run_outputs(binary, double.prefix, d.n, sc.inputs())
            b = run_outputs(binary, single.prefix, d.n, sc.inputs())
            ref = reference_outputs(d, sc)
            exact = bool(np.array_equal(a.view(np.uint64), ref.view(np.uint64)))
            deviation = float(np.max(np.abs(b[:, 0] - a[:, 0])))
            check = Float32Check(
                str(d.variant), sc.name, fit(sc, a[:, 0]), fit(sc, b[:, 0]), deviation, exact
            )
            out.append(check)
            if progress is not None:
                progress(format_row(check))
    return out


def check_float32(c: Float32Check) -> None:
    """DesignError when the float32 build of ``c`` loses more than MAX_FIT_LOSS points."""
    if not c.bit_exact:
        raise FlexobsError(f"{c.variant}: the double build differs from the numpy reference")
    if c.refused:
        raise DesignError(
            f"{c.variant}: refused for --float32: its fit falls by {c.fit_loss:.3f} points "
            f"({c.fit_double:.3f} % in double, {c.fit_float32:.3f} % in float32; {c.scenario}), "
            f"more than {MAX_FIT_LOSS} (export it in double)"
        )


HEADER = (
    f"{'variant':<22}{'fit double %':>13}{'fit float32 %':>15}{'loss':>8}"
    f"{'max|d dq2_hat|':>16}{'bits':>7}  float32"
)


def format_row(c: Float32Check) -> str:
    verdict = "refused" if c.refused else "ok"
    return (
        f"{c.variant:<22}{c.fit_double:>13.3f}{c.fit_float32:>15.3f}{c.fit_loss:>8.3f}"
        f"{c.max_dq2_deviation:>16.3g}{'equal' if c.bit_exact else 'DIFF':>7}  {verdict}"
    )


def format_report(checks: Sequence[Float32Check], skipped: dict[str, str]) -> str:
    """The table of ``--report``: one row per variant, then the variants a design refused."""
    lines = [HEADER, *(format_row(c) for c in checks)]
    lines += [f"{v:<22}not designed: {why.split(':')[0]}" for v, why in skipped.items()]
    return "\n".join(lines)
