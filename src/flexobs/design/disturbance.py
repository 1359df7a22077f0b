"""Disturbance observer: pole placement with cancellation of the inner observer's poles (Sec. 5.2).

The DO's output d_hat [A] enters the observer's input through Gamma_d, so the loop it closes is
d_hat -> e = -Pv(z) d_hat with Pv(z) = C (zI - F)^-1 Gamma_d, F = Phi - L C
(ARCHITECTURE Sec. 3). With Pv = N/D (D = det(zI - F), the inner observer's poles) the
Diophantine equation

    (z - 1) R'(z) + N(z) S'(z) = Am(z),  Am = (z - p)^m D(z),  p = exp(-2 pi f_do Ts)

(all poles of Pv cancelled, integral action, Eq. (41) with D+ = D, N+ = 1, l2 = 1) has the
minimal solution S' = (1 - p)^m / Pv(1) (a constant) and deg R' = n + m - 1, so
Do = D S' / ((z - 1) R') is strictly proper: d_hat(k) depends on e up to k - 1 only.

It is realised without high-degree polynomials (their roots near z = 1 make Sylvester matrices
ill-conditioned): r = e + C xi, d_hat = LP_m(r) / Pv(1) with LP_m = ((1 - p)/(z - p))^m, and
xi(k+1) = F xi(k) + Gamma_d d_hat(k) — an internal copy of the inner observer's response to d_hat.
Substituting C xi = Pv d_hat gives exactly Do above. Where Pv(1) = 0 (the 5-state tau_ext and the
7-state x7 integrators absorb a constant input) the design is infeasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexobs.errors import DesignError
from flexobs.model.discretize import DiscreteModel

__all__ = ["DisturbanceObserverDesign", "design_disturbance_observer", "loop_gain_pv"]

#: Dominant closed-loop pole of the DO [Hz] (Sec. 5.2: "chosen at 10 Hz").
DO_POLE_HZ = 10.0


@dataclass(frozen=True)
class DisturbanceObserverDesign:
    """Strictly proper state space z(k+1) = A z + B e, d_hat = C z (n_do = n + m states)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    m: int
    p: float
    Pv1: float
    poles: np.ndarray  # closed loop (inner observer + DO), z-plane

    @property
    def n_do(self) -> int:
        return self.A.shape[0]


def loop_gain_pv(dm: DiscreteModel, L: np.ndarray, z: complex | np.ndarray) -> np.ndarray:
    """Pv(z) = C (zI - F)^-1 Gamma_d, F = Phi - L C, at the points z."""
    F = dm.Phi - np.outer(L, dm.C)
    zs = np.atleast_1d(np.asarray(z, dtype=complex))
    n = dm.n
    return np.array([dm.C @ np.linalg.solve(zz * np.eye(n) - F, dm.Gamma_d) for zz in zs])


def design_disturbance_observer(
    dm: DiscreteModel, L: np.ndarray, m: int = 1, pole_hz: float = DO_POLE_HZ
) -> DisturbanceObserverDesign:
    """The DO of Sec. 5.2 for the inner observer (dm, L); m = 1 (paper) or 2 (option)."""
    if m not in (1, 2):
        raise DesignError(f"disturbance-observer order m={m} must be 1 or 2")
    if not (math.isfinite(pole_hz) and 0 < pole_hz < 0.5 / dm.Ts):
        raise DesignError(f"DO pole frequency {pole_hz} Hz must lie in (0, Nyquist)")
    n = dm.n
    F = dm.Phi - np.outer(L, dm.C)
    if np.max(np.abs(np.linalg.eigvals(F))) >= 1:
        raise DesignError("the inner observer is not stable: its poles cannot be cancelled")
    Pv1 = float(np.real(loop_gain_pv(dm, L, 1.0)[0]))
    # how large Pv is elsewhere: a zero at z = 1 makes Pv(1) vanish relative to it
    freqs = np.logspace(-1, math.log10(0.45 / dm.Ts), 200)
    scale = float(np.max(np.abs(loop_gain_pv(dm, L, np.exp(2j * np.pi * freqs * dm.Ts)))))
    if not abs(Pv1) > 1e-8 * scale:
        raise DesignError(
            f"the disturbance observer is infeasible for the {n}-state model: the loop "
            f"d_hat -> e has a zero at z = 1 (Pv(1) = {Pv1:.3g}, peak |Pv| = {scale:.3g}); the "
            "model's own integrator state absorbs a constant input, so friction cannot be told "
            "apart from it (paper Sec. 5.2)"
        )
    p = math.exp(-2 * math.pi * pole_hz * dm.Ts)
    # m-fold low-pass chain w(k+1) = p w + (1-p) input; d_hat = w_m / Pv(1)
    nd = n + m
    A = np.zeros((nd, nd))
    B = np.zeros(nd)
    Cd = np.zeros(nd)
    Cd[n + m - 1] = 1.0 / Pv1
    A[:n, :n] = F
    A[:n, :] += np.outer(dm.Gamma_d, Cd)  # xi+ = F xi + Gamma_d d_hat
    A[n, :n] = (1 - p) * dm.C  # w1+ = p w1 + (1-p)(e + C xi)
    A[n, n] = p
    B[n] = 1 - p
    if m == 2:
        A[n + 1, n] = 1 - p
        A[n + 1, n + 1] = p
    poles = _closed_loop_poles(dm, L, A, B, Cd)
    if np.max(np.abs(poles)) >= 1:
        raise DesignError("the disturbance-observer loop is not stable")
    return DisturbanceObserverDesign(A, B, Cd, m, p, Pv1, poles)


def _closed_loop_poles(
    dm: DiscreteModel, L: np.ndarray, A: np.ndarray, B: np.ndarray, Cd: np.ndarray
) -> np.ndarray:
    """Poles of inner observer + DO with the plant equal to the model (e = C(x - x_hat))."""
    # error dynamics: eps = x - x_hat, eps+ = F eps - Gamma_d d_hat, e = C eps
    n = dm.n
    F = dm.Phi - np.outer(L, dm.C)
    nd = A.shape[0]
    Acl = np.zeros((n + nd, n + nd))
    Acl[:n, :n] = F
    Acl[:n, n:] = -np.outer(dm.Gamma_d, Cd)
    Acl[n:, :n] = np.outer(B, dm.C)
    Acl[n:, n:] = A
    return np.linalg.eigvals(Acl)
