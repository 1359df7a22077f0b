"""The two-axis Plant (issue 18): both motors driven, the rigid-body terms of the two-link arm.

``axis3_moving=False`` is today's Plant (the axis-3 motor braked, M = M(q0)) bit for bit: the very
same code runs. ``axis3_moving=True`` adds the axis-3 motor (its own current Iref3 through the same
delay, friction of Table 4, encoder q3m) and replaces the constant M(q0) by the arm's M(q3),
Coriolis/centrifugal terms and gravity on both links (Eqs. (1)-(3) with n = 2 motors):

    x = [dq2, dq3, dq2m, q2, q3, q2m, dq3m, q3m]
    tau_l3 = K33 (q3m/Ntr3 - q3) + beta_ml33 (dq3m/Ntr3 - dq3)
    M(q3) ddq = tau_l - beta_l dq - C(q, dq) dq - G(q)     (link Coulomb on link 2 as today)
    Jm3 ddq3m = Kt3 Iref3(t - delay) - F3(dq3m) - tau_l3/Ntr3

The order of operations below is the one a C twin (fmus/plant/model.c) must follow to give the
same bits: fxmath's sin/cos/atan, the arm's constants computed once (``TwoLinkArm.alpha`` ...),
products by precomputed reciprocals of Ntr2, Ntr3, Jm2, Jm3 and one division by det M per
derivative. With gravity off (g = 0) sin/cos of theta2 are skipped, as the one-axis plant does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flexobs.constants import SUBSTEPS
from flexobs.errors import ParameterError
from flexobs.model.params import NOMINAL, PlantParams
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3, Axis3Motor, TwoLinkArm
from flexobs.reference import fxmath
from flexobs.reference.plant import Plant, PlantState

__all__ = ["TwoAxisPlant", "TwoAxisState"]


@dataclass
class TwoAxisState(PlantState):
    """PlantState (x of length 8 when axis 3 moves) plus the Iref3 history, newest first."""

    history3: list[float] = field(default_factory=list)


class TwoAxisPlant(Plant):
    """Plant with the axis-3 motor braked (``axis3_moving=False``: the one-axis Plant) or driven
    by Iref3 (``True``); the other options are the Plant's (its Stribeck and link-Coulomb terms
    act on axis 2 in both modes)."""

    def __init__(
        self,
        params: PlantParams = NOMINAL,
        *,
        arm: TwoLinkArm = NOMINAL_ARM,
        motor3: Axis3Motor = NOMINAL_MOTOR3,
        axis3_moving: bool = False,
        **options: float,
    ) -> None:
        super().__init__(params, **options)
        self.arm, self.motor3, self.axis3_moving = arm, motor3, bool(axis3_moving)
        if not self.axis3_moving:
            return
        if self.torque_noise_std > 0.0:
            raise ParameterError(
                "torque_noise_std: the motor-torque noise exists for the braked axis 3 only "
                "(the one-axis Plant), not with axis 3 moving"
            )
        arm.check_matches(params)
        if params.g_sin22 != 0.0 or params.g_cos22 != 0.0:
            raise ParameterError(
                "with axis 3 moving, gravity comes from the arm (TwoLinkArm.g and its masses); "
                "g_sin22 and g_cos22 must be 0"
            )
        self._alpha, self._beta, self._delta = arm.alpha, arm.beta, arm.delta
        self._two_beta = 2.0 * arm.beta
        self._g2, self._g3 = arm.g_link2, arm.g_link3
        self._inv_N3, self._inv_Jm3 = 1.0 / motor3.Ntr3, 1.0 / motor3.Jm3
        # the one-axis Plant's RK4 (Plant._rk4 calls self.derivative) integrates this model
        self.derivative = self.derivative2  # type: ignore[assignment,method-assign]

    def initial_state(self) -> TwoAxisState:
        n = 8 if self.axis3_moving else 6
        return TwoAxisState(np.zeros(n), 0, [0.0] * self._hist_len, [0.0] * self._hist_len)

    def motor3_friction(self, dq3m: float) -> float:
        """F3 = beta_c33 atan(dq3m) + beta_m33 dq3m [N m] (Table 4)."""
        m = self.motor3
        return m.beta_c33 * fxmath.atan(dq3m) + m.beta_m33 * dq3m

    def derivative2(self, x: Sequence[float], currents: tuple[float, float]) -> tuple[float, ...]:
        """dx/dt of the two-axis model for the (already delayed) currents (Iref2, Iref3) [A]."""
        p, m3 = self.params, self.motor3
        dq2, dq3, dq2m, q2, q3, q2m, dq3m, q3m = x
        i2, i3 = currents
        iN, iN3 = self._inv_N, self._inv_N3
        tau_l2 = p.K22 * (q2m * iN - q2) + p.beta_ml22 * (dq2m * iN - dq2)
        tau_l3 = p.K33 * (q3m * iN3 - q3) + p.beta_ml33 * (dq3m * iN3 - dq3)
        th3 = self.arm.q3_0 + q3
        c3, s3 = fxmath.cos(th3), fxmath.sin(th3)
        m22 = self._alpha + self._two_beta * c3
        m23 = self._delta + self._beta * c3
        m33 = self._delta
        hs = self._beta * s3
        cor2 = -(hs * (dq3 * (2.0 * dq2 + dq3)))
        cor3 = hs * (dq2 * dq2)
        if self._g2 != 0.0 or self._g3 != 0.0:
            th2 = self.arm.q2_0 + q2
            g3 = self._g3 * fxmath.cos(th2 + th3)
            g2 = self._g2 * fxmath.cos(th2) + g3
        else:
            g2 = g3 = 0.0
        r2 = tau_l2 - p.beta_l22 * dq2 - cor2 - g2
        if self.beta_lc22 != 0.0:
            r2 = r2 - self.beta_lc22 * fxmath.atan(p.Ntr2 * dq2)
        r3 = tau_l3 - p.beta_l33 * dq3 - cor3 - g3
        inv_det = 1.0 / (m22 * m33 - m23 * m23)
        ddq2 = (m33 * r2 - m23 * r3) * inv_det
        ddq3 = (m22 * r3 - m23 * r2) * inv_det
        ddq2m = (p.Kt2 * i2 - self.motor_friction(dq2m) - tau_l2 * iN) * self._inv_Jm2
        ddq3m = (m3.Kt3 * i3 - self.motor3_friction(dq3m) - tau_l3 * iN3) * self._inv_Jm3
        return (ddq2, ddq3, ddq2m, dq2, dq3, dq2m, ddq3m, dq3m)

    # ---- ports ----------------------------------------------------------------------
    def encoder3(self, state: PlantState) -> float:
        """q3m as its encoder reports it at the tick [rad]: quantised like q2m, no noise; 0
        while the motor is braked (its position at q0)."""
        if not self.axis3_moving:
            return 0.0
        v = float(state.x[7])
        if self.quantum > 0:
            v = math.floor(v / self.quantum + 0.5) * self.quantum
        return v

    def update(self, state: PlantState, current: float, current3: float = 0.0) -> None:
        """Advance from t_k to t_k+1 with Iref2(k) = ``current`` and Iref3(k) = ``current3``
        set at t_k (Iref3 is held by the brake, i.e. ignored, unless axis 3 moves)."""
        if not self.axis3_moving:
            super().update(state, current)
            return
        if not (math.isfinite(current) and math.isfinite(current3)):
            raise ParameterError(
                f"Iref2 = {current}, Iref3 = {current3} at tick {state.k}: not finite"
            )
        assert isinstance(state, TwoAxisState)
        hist = [current] + state.history
        hist3 = [current3] + state.history3
        x = [float(v) for v in state.x]
        D = self.delay_substeps
        for s in range(SUBSTEPS):
            j = (D - s + SUBSTEPS - 1) // SUBSTEPS  # the same command index for both axes
            u = (hist[j], hist3[j]) if j < len(hist) else (0.0, 0.0)
            x = self._rk4(x, u, self.h)  # type: ignore[arg-type]  # RK4 over derivative2
        state.x = np.array(x)
        state.history = hist[: self._hist_len]
        state.history3 = hist3[: self._hist_len]
        state.k += 1
