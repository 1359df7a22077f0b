"""LPV observer design over a grid of link-3 angles (issue 18; paper Sec. 2 and future work 1).

At each grid angle q3 the one-axis parameter set is frozen at M22(q3), M23(q3) of the two-link
arm (``flexobs.model.two_link.params_at_q3``) and the variant is designed exactly as today:
Luenberger by the same pole rule, Kalman by the DARE with the same G and R. The designs are packed
as one table row per grid point (``flexobs.reference.schedule.pack_order``), the parameter
tables an Observer FMU interpolates; ``interpolation_error`` measures the interpolated matrices
against an exact re-design between the grid points.

With axis 3 moving, the 6-state model's link-3 spring is no longer anchored at a braked motor:
tau_l3 = K33 (theta3m - q3) + beta_ml33 (dtheta3m - dq3), theta3m = q3m/Ntr3 measured. The
anchor enters the link accelerations through M(q3)^-1 [0, 1]^T and is discretised undelayed
(a measured position acts now): Gamma_w = int_0^Ts e^(As) ds M^-1 [0, K33]^T, Gamma_v likewise
with beta_ml33 (``anchor_inputs``; zero for the 4/5/7-state models, which have no link 3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.design import ObserverDesign, design_observer
from flexobs.errors import DesignError
from flexobs.model.discretize import DiscreteModel, zoh_integrals
from flexobs.model.params import PlantParams
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3, Axis3Motor, TwoLinkArm, params_at_q3
from flexobs.model.variants import Variant
from flexobs.reference.schedule import ScheduleGrid

__all__ = [
    "LPVDesign",
    "design_lpv",
    "pack",
    "anchor_inputs",
    "interpolation_error",
    "DEFAULT_SPAN",
    "DEFAULT_STEP",
]

#: the grid of the two-axis scenario: the sweep's +-60 deg and its tracking error, in 5-deg
#: steps (the step chosen by the measured interpolation error, docs/ARCHITECTURE.md Sec. 3)
DEFAULT_SPAN = math.radians(70.0)
DEFAULT_STEP = math.radians(5.0)


def anchor_inputs(dm: DiscreteModel, params: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """(Gamma_w, Gamma_v): the measured motor-3 end theta3m, dtheta3m of the link-3 spring as
    undelayed inputs of the 6-state model; zeros for a model without link 3."""
    model = dm.model
    n = model.n
    if "q3" not in model.state_names:
        return np.zeros(n), np.zeros(n)
    col = np.linalg.inv(params.M)[:, 1]  # the link accelerations per unit link-3 torque
    Bw, Bv = np.zeros(n), np.zeros(n)
    for row, c in zip((model.dq2_index, model.state_names.index("dq3")), col, strict=True):
        Bw[row], Bv[row] = c * params.K33, c * params.beta_ml33
    _, G = zoh_integrals(model.A, np.column_stack([Bw, Bv]), dm.Ts)
    return G[:, 0], G[:, 1]


def pack(design: ObserverDesign, anchor: bool = True) -> np.ndarray:
    """One table row: Phi row by row, Gamma1, Gamma2, Gamma_d, Gamma_p, L, Gamma_w, Gamma_v
    (``pack_order``); ``anchor=False`` leaves the last two zero (the braked-motor model)."""
    dm = design.dm
    Gw, Gv = anchor_inputs(dm, design.params) if anchor else (np.zeros(dm.n), np.zeros(dm.n))
    return np.concatenate(
        [dm.Phi.ravel(), dm.Gamma1, dm.Gamma2, dm.Gamma_d, dm.Gamma_p, np.asarray(design.L), Gw, Gv]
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
    anchor: bool
    scheduled: bool
    options: dict[str, Any]

    @property
    def n(self) -> int:
        return self.designs[0].n

    def exact(self, q3: float) -> ObserverDesign:
        """The variant re-designed exactly at q3 (the reference of the interpolation error)."""
        p = params_at_q3(self.params, self.arm, q3 if self.scheduled else 0.0)
        return design_observer(self.variant, p, **self.options)


def design_lpv(
    variant: Variant | str,
    params: PlantParams,
    arm: TwoLinkArm = NOMINAL_ARM,
    motor3: Axis3Motor = NOMINAL_MOTOR3,
    *,
    span: float = DEFAULT_SPAN,
    step: float = DEFAULT_STEP,
    anchor: bool = True,
    scheduled: bool = True,
    **options: Any,
) -> LPVDesign:
    """Design ``variant`` at every grid angle -span..+span [rad] (``options`` as for
    ``design_observer``: poles_hz, preset, kalman_G, encoder_bits, ...). ``anchor``: the 6-state
    model's link-3 spring hangs on the measured motor 3 (else on a braked one);
    ``scheduled=False``: every row is the design at q0 (the fixed design in table form)."""
    v = Variant.parse(variant) if isinstance(variant, str) else variant
    if v.do:
        raise DesignError(
            f"{v}: the disturbance observer is not scheduled yet (issue 18): design the LPV "
            "observer without +do"
        )
    arm.check_matches(params)
    grid = ScheduleGrid.symmetric(span, step)
    if scheduled:
        designs = tuple(
            design_observer(v, params_at_q3(params, arm, q3), **options) for q3 in grid.points
        )
    else:
        designs = (design_observer(v, params_at_q3(params, arm, 0.0), **options),) * grid.count
    table = np.vstack([pack(d, anchor) for d in designs])
    return LPVDesign(
        v, params, arm, motor3.Ntr3, grid, designs, table, anchor, scheduled, dict(options)
    )


def interpolation_error(
    lpv: LPVDesign, q3_points: Sequence[float], method: str = "linear"
) -> dict[str, float]:
    """Worst error over ``q3_points`` of the interpolated design against the exact re-design:
    per matrix ||X_interp - X_exact|| / ||X_exact|| (2-norm over all entries), and the largest
    distance |z| of the interpolated observer's poles eig(Phi - L C) from the exact ones."""
    names = ("Phi", "Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "L", "Gamma_w", "Gamma_v")
    n = lpv.n
    sizes = [n * n] + [n] * 7
    worst = dict.fromkeys((*names, "poles"), 0.0)
    C = lpv.designs[0].dm.C
    for q3 in q3_points:
        got = np.array(lpv.grid.interpolate(lpv.table.tolist(), float(q3), method))
        want = pack(lpv.exact(float(q3)), lpv.anchor)
        o = 0
        for name, m in zip(names, sizes, strict=True):
            a, b = got[o : o + m], want[o : o + m]
            norm = float(np.linalg.norm(b))
            if norm > 0.0:  # Gamma_w, Gamma_v of a model without link 3 are 0
                worst[name] = max(worst[name], float(np.linalg.norm(a - b)) / norm)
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
