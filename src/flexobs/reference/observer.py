"""The Observer, x(k+1) = Phi x + G1 u(k-1) + G2 u(k-2) + Gd (d_hat - comp Cw atan(v))
+ Gp tau_pred + L e (Eqs. (19), (27)), and the strictly proper DisturbanceObserver of Sec. 5.2.

v is Eq. (27)'s estimate x_hat_i of dq2m, or with ``coulomb_velocity`` = 1 (``+coulomb-enc``)
the encoder's backward difference (q2m(k) - q2m(k-1))/Ts, 0 at the first tick."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from flexobs.constants import TS
from flexobs.errors import ParameterError
from flexobs.reference import fxmath

if TYPE_CHECKING:  # scipy-free at run time: the pythonfmu FMUs import this module
    from flexobs.design import ObserverDesign


@dataclass
class ObserverState:
    x_hat: list[float]
    u1: float = 0.0  # u(k-1)
    u2: float = 0.0  # u(k-2)
    q2m1: float = 0.0  # q2m(k-1), for the encoder's velocity
    q2m1_set: bool = False  # False before the first tick: that velocity is then 0


class Observer:
    """The discrete observer of ARCHITECTURE Sec. 3 with ports Iref2, q2m, tau_pred, d_hat.

    The arithmetic runs in plain floats in the Observer FMU's order of operations (sequential
    row sums), so that reference and FMU agree to the bit and the observer's gain cannot
    amplify a mere difference in summation order.
    """

    def __init__(self, design: ObserverDesign, coulomb: bool | None = None) -> None:
        dm = design.dm
        self.design: ObserverDesign | None = design  # None: from_parameters
        self.n = n = design.n
        self.Phi = [[float(v) for v in row] for row in dm.Phi]
        self.G1, self.G2, self.Gd, self.Gp, self.C, self.L = (
            [float(v) for v in vec]
            for vec in (dm.Gamma1, dm.Gamma2, dm.Gamma_d, dm.Gamma_p, dm.C, design.L)
        )
        self.coulomb = design.variant.coulomb if coulomb is None else coulomb
        self.coulomb_velocity = int(design.variant.coulomb_encoder)
        self.Cw = design.Cw
        self.i = design.comp_index
        p = design.params
        self.g_sin, self.g_cos, self.Ntr = p.g_sin22, p.g_cos22, p.Ntr2
        self.dq2_index = dm.model.dq2_index
        self._rows = range(n)

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> Observer:
        """The observer an Observer FMU runs with parameter values ``v`` (its variable names,
        e.g. an .ssv's): a test of an FMU fed stored numbers must run those very numbers, since
        a fresh design may differ in its last digits on another CPU or BLAS."""
        n = int(v["n"])
        if n not in (4, 5, 6, 7):
            raise ParameterError(f"n = {n} must be 4, 5, 6 or 7")
        if not 1 <= int(v["comp_index"]) <= n:
            raise ParameterError(f"comp_index = {v['comp_index']} must lie in 1..n = {n}")
        size = 7  # flexobs.design.fmu_parameters.N_MAX (not imported: it needs scipy)
        full = [[float(v[f"Phi[{i + 1},{j + 1}]"]) for j in range(size)] for i in range(size)]
        for i in range(size):
            for j in range(size):
                if (i >= n or j >= n) and full[i][j] != 0.0:
                    raise ParameterError(f"Phi[{i + 1},{j + 1}] lies beyond n = {n} and must be 0")
        obs = cls.__new__(cls)
        obs.design = None
        obs.n = n
        obs.Phi = [row[:n] for row in full[:n]]
        obs.G1, obs.G2, obs.Gd, obs.Gp, obs.C, obs.L = (
            [float(v[f"{b}[{i + 1}]"]) for i in range(n)]
            for b in ("Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "C", "L")
        )
        obs.coulomb = bool(v["coulomb"])
        obs.coulomb_velocity = int(v["coulomb_velocity"])
        if obs.coulomb_velocity not in (0, 1):
            raise ParameterError(
                f"coulomb_velocity = {obs.coulomb_velocity} must be 0 (the estimate) or 1 "
                "(the encoder)"
            )
        obs.Cw = float(v["Cw"])
        obs.i = int(v["comp_index"]) - 1
        obs.g_sin, obs.g_cos, obs.Ntr = float(v["g_sin22"]), float(v["g_cos22"]), float(v["Ntr2"])
        obs.dq2_index = 0  # dq2 is state 1 in every model (observer_parameters)
        obs._rows = range(n)
        return obs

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
            if self.coulomb_velocity == 1:
                v = (q2m - state.q2m1) / TS if state.q2m1_set else 0.0
            else:
                v = x[self.i]
            d = d - self.Cw * fxmath.atan(v)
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
        state.q2m1, state.q2m1_set = q2m, True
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

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> DisturbanceObserver:
        """The DO a DisturbanceObserver FMU runs with parameter values ``v`` (``n_do``,
        ``A_do[i,j]``, ``B_do[i]``, ``C_do[i]``; see Observer.from_parameters for why)."""
        n = int(v["n_do"])
        if not 0 <= n <= 9:  # 9: flexobs.design.fmu_parameters.N_DO_MAX
            raise ParameterError(f"n_do = {n} must lie in 0..9")
        A = [[float(v[f"A_do[{i + 1},{j + 1}]"]) for j in range(n)] for i in range(n)]
        B = [float(v[f"B_do[{i + 1}]"]) for i in range(n)]
        C = [float(v[f"C_do[{i + 1}]"]) for i in range(n)]
        return cls(np.array(A).reshape(n, n), np.array(B), np.array(C))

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
