"""The cost of an exported observer per step (issue 29 item 4): multiply-adds read off the
generated C and nanoseconds of ``NAME_step`` timed one by one in the export runner
(``runner.time_steps``), for benchmarks/export_c.py and the report's Table 1.

The exports are compiled by the machine's C compiler with the strict flags into one runner
binary and stepped over the default scenario's inputs (``BENCH_SECONDS`` of it, cycled; two
axes moving for +lpv), so that every variant sees the same realistic signals.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexobs.constants import TS
from flexobs.errors import DesignError
from flexobs.export import ExportDesign, ExportedC, default_prefix, design_export, export_c
from flexobs.export.runner import MAX_ITERS, StepTimes, build, time_steps
from flexobs.export.vectors import scenario
from flexobs.model.params import PlantParams

__all__ = ["BENCH_SECONDS", "ExportCost", "export_macs", "time_exports", "export_step_costs"]

#: seconds of the default scenario the timed steps cycle over (5000 ticks)
BENCH_SECONDS = 2.0


@dataclass(frozen=True)
class ExportCost:
    """One export's multiply-adds and timed steps (``real``: "double" or "float")."""

    variant: str
    real: str
    mac: float
    iterations: int
    times: StepTimes

    @property
    def share_of_ts(self) -> float:
        """The largest step's fraction of the tick Ts (the worst case the run saw)."""
        return self.times.max * 1e-9 / TS


def export_macs(d: ExportDesign) -> float:
    """Multiply-adds per step of export ``d``: observer + DO as ``flexobs.fmu.step_cost``
    counts them; +lpv: the tick's plus 1/SCHEDULE_TICKS of a schedule update (linear)."""
    from flexobs.fmu.step_cost import lpv_mac_count, mac_count
    from flexobs.reference.lpv_observer import SCHEDULE_TICKS

    if d.lpv is None:
        return float(sum(mac_count(d.source)))
    do = d.n_do * d.n_do + 2 * d.n_do
    lpv, _ = d.source
    schedule, tick = lpv_mac_count(lpv.designs[0])
    return tick + schedule / SCHEDULE_TICKS + do


def time_exports(
    exports: Sequence[ExportedC], params: PlantParams, iterations: int, cc: str
) -> list[ExportCost]:
    """Build ``exports`` into one runner with ``cc`` and time ``iterations`` steps of each, in
    order, over the default scenario on ``params`` (module docstring)."""
    if not 1 <= iterations <= MAX_ITERS:  # the runner's times[] holds MAX_ITERS; 0 streams
        raise ValueError(f"iterations must be 1..{MAX_ITERS}, not {iterations}")
    inputs: dict[bool, np.ndarray] = {}
    out = []
    with tempfile.TemporaryDirectory(prefix="flexobs-exportcost-") as tmp:
        binary = build(exports, Path(tmp), cc)
        for e in exports:
            lpv = e.design.lpv is not None
            if lpv not in inputs:
                inputs[lpv] = scenario(params, lpv, BENCH_SECONDS).inputs()
            t = time_steps(binary, e.prefix, inputs[lpv], iterations)
            out.append(
                ExportCost(str(e.design.variant), e.real, export_macs(e.design), iterations, t)
            )
    return out


def export_step_costs(
    variants: Sequence[str],
    params: PlantParams,
    iterations: int,
    cc: str,
    real: str = "double",
) -> list[ExportCost]:
    """The cost of each variant's export designed on ``params`` (the variants a design refuses,
    the 5/7-state DO ones, are left out), ``iterations`` timed steps each."""
    exports = []
    for v in variants:
        try:
            d = design_export(v, params)
        except DesignError:
            continue
        suffix = "_f32" if real == "float" else ""
        exports.append(
            export_c(d, default_prefix(d.variant) + suffix, [], params, real, test=False)
        )
    return time_exports(exports, params, iterations, cc)
