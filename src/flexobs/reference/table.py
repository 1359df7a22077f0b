"""The Table 7 analogue: the fit of every observer variant on one plant run (paper Sec. 6).

The observers do not act on the plant, so one plant run serves them all.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from flexobs.errors import DesignError
from flexobs.model.variants import COMPENSATIONS, TABLE_VARIANTS, Variant
from flexobs.reference.excitation import Excitation
from flexobs.reference.plant import Plant
from flexobs.reference.runs import run_observer, run_plant

if TYPE_CHECKING:
    from flexobs.design import ObserverDesign

__all__ = ["fit_table"]


def fit_table(
    plant: Plant,
    excitation: Excitation,
    stop_time: float,
    design: Callable[[str], ObserverDesign],
) -> dict[str, dict[str, float | None]]:
    """fit % of dq2 per base variant (rows, TABLE_VARIANTS) and compensation (COMPENSATIONS);
    None where ``design(variant)`` refuses the variant (an infeasible disturbance observer)."""
    pr = run_plant(plant, stop_time=stop_time, excitation=excitation)
    table: dict[str, dict[str, float | None]] = {}
    for base in TABLE_VARIANTS:
        row: dict[str, float | None] = {}
        for comp in COMPENSATIONS:
            v = Variant.parse(base).with_compensation(comp)
            try:
                d = design(str(v))
            except DesignError:
                row[comp] = None
                continue
            row[comp] = run_observer(d, pr.Iref2, pr.q2m).fit(pr)
        table[base] = row
    return table
