"""Zero-order-hold discretisation with the fractional transport delay (paper Sec. 2,
ARCHITECTURE Sec. 3).

The command u(k) issued at t_k reaches the motor at t_k + delay. With Ts <= delay < 2 Ts, write
delay = Ts + tau (650 us = 400 us + 250 us): inside [t_k, t_k+1] the first tau still sees u(k-2),
the last Ts - tau sees u(k-1), so

    x(k+1) = Phi x(k) + Gamma1 u(k-1) + Gamma2 u(k-2) + Gamma_d d(k) + Gamma_p tau_pred(k)

with Gamma1 = int_0^(Ts-tau) e^(As) ds B, Gamma2 = e^(A (Ts-tau)) int_0^tau e^(As) ds B. Friction
(d, in current units) and the load torque act without delay: Gamma_d = int_0^Ts e^(As) ds B,
Gamma_p = int_0^Ts e^(As) ds B1. The integrals come from the exponential of an augmented matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexobs.constants import DELAY, TS
from flexobs.errors import DesignError
from flexobs.model.models import StateSpaceModel

__all__ = ["DiscreteModel", "discretize", "zoh_integrals", "TS", "DELAY"]


def zoh_integrals(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^(A h), int_0^h e^(A s) ds B) from one matrix exponential (Van Loan)."""
    from scipy.linalg import expm  # lazily: scipy costs start-up where no design runs

    A = np.asarray(A, dtype=float)
    B = np.atleast_2d(np.asarray(B, dtype=float).T).T if np.ndim(B) == 1 else np.asarray(B)
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A * h
    aug[:n, n:] = B * h
    E = expm(aug)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class DiscreteModel:
    """The delayed-ZOH model of one observer order; vectors are 1-D arrays of length n."""

    model: StateSpaceModel
    Ts: float
    delay: float
    Phi: np.ndarray
    Gamma1: np.ndarray
    Gamma2: np.ndarray
    Gamma_d: np.ndarray
    Gamma_p: np.ndarray

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def C(self) -> np.ndarray:
        return self.model.C


def discretize(model: StateSpaceModel, Ts: float = TS, delay: float = DELAY) -> DiscreteModel:
    """Delayed ZOH discretisation of ``model`` (requires Ts <= delay < 2 Ts)."""
    if not (Ts > 0 and np.isfinite(Ts)):
        raise DesignError(f"sampling period Ts={Ts} must be positive")
    tau = delay - Ts
    if not (-1e-15 <= tau < Ts):
        raise DesignError(
            f"transport delay {delay * 1e6:.1f} us is outside [Ts, 2 Ts) = "
            f"[{Ts * 1e6:.0f}, {2 * Ts * 1e6:.0f}) us: the observer keeps u(k-1), u(k-2) only"
        )
    tau = max(tau, 0.0)
    A, B, B1 = model.A, model.B, model.B1
    BB = np.column_stack([B, B1])
    Phi, GT = zoh_integrals(A, BB, Ts)
    Gamma_d, Gamma_p = GT[:, 0], GT[:, 1]
    E_late, G_late = zoh_integrals(A, B, Ts - tau)
    _, G_early = zoh_integrals(A, B, tau) if tau > 0 else (None, np.zeros((model.n, 1)))
    Gamma1 = G_late[:, 0]
    Gamma2 = (E_late @ G_early)[:, 0]
    return DiscreteModel(model, Ts, delay, Phi, Gamma1, Gamma2, Gamma_d, Gamma_p)
