"""The Observer, x(k+1) = Phi x + G1 u(k-1) + G2 u(k-2) + Gd (d_hat - comp Cw atan(x_i))
+ Gp tau_pred + L e (Eqs. (19), (27)), and the strictly proper DisturbanceObserver of Sec. 5.2."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flexobs.reference import fxmath

if TYPE_CHECKING:  # scipy-free at run time: the pythonfmu FMUs import this module
    from flexobs.design import ObserverDesign


@dataclass
class ObserverState:
    x_hat: list[float]
    u1: float = 0.0  # u(k-1)
    u2: float = 0.0  # u(k-2)


class Observer:
    """The discrete observer of DESIGN Sec. 3 with ports Iref2, q2m, tau_pred, d_hat.

    The arithmetic runs in plain floats in the Observer FMU's order of operations (sequential
    row sums), so that reference and FMU agree to the bit and the observer's gain cannot
    amplify a mere difference in summation order.
    """

    def __init__(self, design: ObserverDesign, coulomb: bool | None = None) -> None:
        dm = design.dm
        self.design = design
        self.n = n = design.n
        self.Phi = [[float(v) for v in row] for row in dm.Phi]
        self.G1, self.G2, self.Gd, self.Gp, self.C, self.L = (
            [float(v) for v in vec]
            for vec in (dm.Gamma1, dm.Gamma2, dm.Gamma_d, dm.Gamma_p, dm.C, design.L)
        )
        self.coulomb = design.variant.coulomb if coulomb is None else coulomb
        self.Cw = design.Cw
        self.i = design.comp_index
        p = design.params
        self.g_sin, self.g_cos, self.Ntr = p.g_sin22, p.g_cos22, p.Ntr2
        self.dq2_index = dm.model.dq2_index
        self._rows = range(n)

    def initial_state(self) -> ObserverState:
        return ObserverState([0.0] * self.n)

    def output_estimate(self, state: ObserverState) -> float:
        """y_hat(k) = C x_hat(k)."""
        y = 0.0
        for c, x in zip(self.C, state.x_hat, strict=True):
            y += c * x
        return y

    def output_error(self, state: ObserverState, q2m: float) -> float:
        """e(k) = q2m(k) - C x_hat(k) (depends on q2m only)."""
        return q2m - self.output_estimate(state)

    def tau_pred(self, q2m: float, tau_pred_in: float) -> float:
        """Predictable torque: the gravity model at the link angle q2m/Ntr2 plus the input."""
        t = tau_pred_in
        if self.g_sin != 0.0 or self.g_cos != 0.0:
            q2 = q2m / self.Ntr
            t = t + self.g_sin * fxmath.sin(q2) + self.g_cos * fxmath.cos(q2)
        return t

    def update(
        self, state: ObserverState, iref2: float, q2m: float, tau_pred: float, d_hat: float
    ) -> float:
        """Advance x_hat to k+1 and shift the input buffer; returns e(k)."""
        e = self.output_error(state, q2m)
        x = state.x_hat
        d = d_hat
        if self.coulomb:
            d = d - self.Cw * fxmath.atan(x[self.i])
        tp = self.tau_pred(q2m, tau_pred)
        u1, u2 = state.u1, state.u2
        new = []
        for i in self._rows:
            s = 0.0
            for a, xj in zip(self.Phi[i], x, strict=False):
                s += a * xj
            new.append(
                s
                + self.G1[i] * u1
                + self.G2[i] * u2
                + self.Gd[i] * d
                + self.Gp[i] * tp
                + self.L[i] * e
            )
        state.x_hat = new
        state.u2, state.u1 = u1, iref2
        return e


class DisturbanceObserver:
    """z(k+1) = A z + B e(k), d_hat(k) = C z(k): strictly proper (no feed-through).

    Plain floats in the DisturbanceObserver FMU's order of operations (see Observer).
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
        self.A = [[float(v) for v in row] for row in np.atleast_2d(A)]
        self.B = [float(v) for v in np.ravel(B)]
        self.C = [float(v) for v in np.ravel(C)]
        self.n = len(self.B)

    def initial_state(self) -> list[float]:
        return [0.0] * self.n

    def output(self, z: list[float]) -> float:
        s = 0.0
        for c, zi in zip(self.C, z, strict=True):
            s += c * zi
        return s

    def update(self, z: list[float], e: float) -> list[float]:
        out = []
        for row, b in zip(self.A, self.B, strict=True):
            s = 0.0
            for a, zj in zip(row, z, strict=True):
                s += a * zj
            out.append(s + b * e)
        return out
