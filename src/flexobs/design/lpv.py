"""LPV observer design over a grid of link-3 angles (issue 18; paper Sec. 2 and future work 1).

At each grid angle q3 the one-axis parameter set is frozen at M22(q3), M23(q3) of the two-link
arm (``flexobs.model.two_link.params_at_q3``) and the variant is designed exactly as today:
Luenberger by the same pole rule, Kalman by the DARE with the same G and R. The designs are packed
as one table row per grid point (``flexobs.reference.lpv_observer.pack_order``), the parameter
tables an Observer FMU interpolates; ``interpolation_error`` measures the interpolated matrices
against an exact re-design between the grid points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.design import ObserverDesign, design_observer
from flexobs.errors import DesignError
from flexobs.model.params import PlantParams
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3, Axis3Motor, TwoLinkArm, params_at_q3
from flexobs.model.variants import Variant
from flexobs.reference.lpv_observer import ScheduleGrid

__all__ = [
    "LPVDesign",
    "design_lpv",
    "pack",
    "interpolation_error",
    "DEFAULT_SPAN",
    "DEFAULT_STEP",
]

#: the grid of the two-axis scenario: the sweep's +-60 deg and its tracking error, in 5-deg
#: steps (the step chosen by the measured interpolation error, docs/ARCHITECTURE.md Sec. 3)
DEFAULT_SPAN = math.radians(70.0)
DEFAULT_STEP = math.radians(5.0)


def pack(design: ObserverDesign) -> np.ndarray:
    """One table row: Phi row by row, Gamma1, Gamma2, Gamma_d, Gamma_p, L (``pack_order``)."""
    dm = design.dm
    return np.concatenate(
        [dm.Phi.ravel(), dm.Gamma1, dm.Gamma2, dm.Gamma_d, dm.Gamma_p, np.asarray(design.L)]
    )


@dataclass(frozen=True)
class LPVDesign:
    """Per-grid-point designs of one variant and their packed table (rows = grid points)."""

    variant: Variant
    params: PlantParams
    arm: TwoLinkArm
    Ntr3: float
    grid: ScheduleGrid
    designs: tuple[ObserverDesign, ...]
    table: np.ndarray
    options: dict[str, Any]

    @property
    def n(self) -> int:
        return self.designs[0].n

    def exact(self, q3: float) -> ObserverDesign:
        """The variant re-designed exactly at q3 (the reference of the interpolation error)."""
        return design_observer(
            self.variant, params_at_q3(self.params, self.arm, q3), **self.options
        )


def design_lpv(
    variant: Variant | str,
    params: PlantParams,
    arm: TwoLinkArm = NOMINAL_ARM,
    motor3: Axis3Motor = NOMINAL_MOTOR3,
    *,
    span: float = DEFAULT_SPAN,
    step: float = DEFAULT_STEP,
    **options: Any,
) -> LPVDesign:
    """Design ``variant`` at every grid angle -span..+span [rad] (``options`` as for
    ``design_observer``: poles_hz, preset, kalman_G, encoder_bits, ...)."""
    v = Variant.parse(variant) if isinstance(variant, str) else variant
    if v.do:
        raise DesignError(
            f"{v}: the disturbance observer is not scheduled yet (issue 18): design the LPV "
            "observer without +do"
        )
    arm.check_matches(params)
    grid = ScheduleGrid.symmetric(span, step)
    designs = tuple(
        design_observer(v, params_at_q3(params, arm, q3), **options) for q3 in grid.points
    )
    table = np.vstack([pack(d) for d in designs])
    return LPVDesign(v, params, arm, motor3.Ntr3, grid, designs, table, dict(options))


def interpolation_error(
    lpv: LPVDesign, q3_points: Sequence[float], method: str = "linear"
) -> dict[str, float]:
    """Worst error over ``q3_points`` of the interpolated design against the exact re-design:
    per matrix ||X_interp - X_exact|| / ||X_exact|| (2-norm over all entries), and the largest
    distance |z| of the interpolated observer's poles eig(Phi - L C) from the exact ones."""
    names = ("Phi", "Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "L")
    n = lpv.n
    sizes = [n * n, n, n, n, n, n]
    worst = dict.fromkeys((*names, "poles"), 0.0)
    C = lpv.designs[0].dm.C
    for q3 in q3_points:
        got = np.array(lpv.grid.interpolate(lpv.table.tolist(), float(q3), method))
        want = pack(lpv.exact(float(q3)))
        o = 0
        for name, m in zip(names, sizes, strict=True):
            a, b = got[o : o + m], want[o : o + m]
            worst[name] = max(worst[name], float(np.linalg.norm(a - b) / np.linalg.norm(b)))
            o += m
        p_got = _poles(got, C, n)
        p_want = _poles(want, C, n)
        worst["poles"] = max(worst["poles"], _pole_distance(p_got, p_want))
    return worst


def _poles(entries: np.ndarray, C: np.ndarray, n: int) -> np.ndarray:
    Phi = entries[: n * n].reshape(n, n)
    L = entries[n * n + 4 * n : n * n + 5 * n]
    return np.linalg.eigvals(Phi - np.outer(L, C))


def _pole_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance of a pole of a from its nearest pole of b (both sets of size n)."""
    return float(max(np.min(np.abs(b - z)) for z in a))
