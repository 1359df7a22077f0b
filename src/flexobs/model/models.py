"""Continuous-time observer models of the paper's Appendix A, rebuilt from Eqs. (1)-(4).

The appendix's flattened text lost every minus sign, so the matrices are derived here from the
physics (axis 2 moving, the axis-3 motor braked, q3m = 0):

* links (Eq. (1)/(4)):  M(q0) [ddq2, ddq3] + beta_l [dq2, dq3] + [tau_ext, 0] = [tau_l2, tau_l3]
* motor 2 (Eq. (2)):    Jm2 ddq2m + beta_m22 dq2m + tau_l2/Ntr2 = Kt2 Iref2
* Hooke (Eq. (3)):      tau_l2 = K22 (q2m/Ntr2 - q2) + beta_ml22 (dq2m/Ntr2 - dq2),
                        tau_l3 = -K33 q3 - beta_ml33 dq3

Only the viscous part of the motor friction is in the models (Sec. 5); tau_ext, the torque on link
2 not otherwise modelled, enters through B1 = -M^-1 e1. The input is u = Iref2 [A], the output
y = q2m [rad]. Magnitudes agree with the appendix except its B1 = 1/M(2,2) for the 6-state model,
which contradicts its own A (ARCHITECTURE Sec. 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexobs.errors import DesignError
from flexobs.model.params import PlantParams

__all__ = ["StateSpaceModel", "build_model", "check_observable", "MODEL_ORDERS"]

MODEL_ORDERS = (4, 5, 6, 7)

#: 7-state resonant filter (Sec. 4.4): natural frequency and bandwidth [Hz].
FILTER_FN_HZ = 50.0
FILTER_BW_HZ = 90.0


@dataclass(frozen=True)
class StateSpaceModel:
    """dx/dt = A x + B u + B1 tau_pred,  y = C x  (paper Eq. (19), continuous time)."""

    n: int
    A: np.ndarray
    B: np.ndarray
    B1: np.ndarray
    C: np.ndarray
    state_names: tuple[str, ...]

    @property
    def dq2_index(self) -> int:
        """0-based index of the link-2 velocity (the reconstructed "gyroscope" signal)."""
        return self.state_names.index("dq2")

    @property
    def dq2m_index(self) -> int:
        """0-based index of the motor-2 velocity (Coulomb compensation, Eq. (27))."""
        return self.state_names.index("dq2m")

    @property
    def q2m_index(self) -> int:
        return self.state_names.index("q2m")


def _axis2_rows(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ddq2 and ddq2m of the isolated axis 2 over [dq2, dq2m, q2, q2m]."""
    N, M, Jm = p.Ntr2, p.M22, p.Jm2
    link = np.array(
        [-(p.beta_l22 + p.beta_ml22) / M, p.beta_ml22 / (N * M), -p.K22 / M, p.K22 / (N * M)]
    )
    motor = np.array(
        [
            p.beta_ml22 / (N * Jm),
            -(p.beta_m22 + p.beta_ml22 / N**2) / Jm,
            p.K22 / (N * Jm),
            -p.K22 / (N**2 * Jm),
        ]
    )
    return link, motor


def _six_state(p: PlantParams) -> StateSpaceModel:
    # x = [dq2, dq3, dq2m, q2, q3, q2m]  (Eq. (20))
    N, Jm = p.Ntr2, p.Jm2
    Minv = np.linalg.inv(p.M)
    # generalised link torques as rows over x (without tau_ext)
    t2 = np.array([-(p.beta_l22 + p.beta_ml22), 0.0, p.beta_ml22 / N, -p.K22, 0.0, p.K22 / N])
    t3 = np.array([0.0, -(p.beta_l33 + p.beta_ml33), 0.0, 0.0, -p.K33, 0.0])
    A = np.zeros((6, 6))
    A[0] = Minv[0, 0] * t2 + Minv[0, 1] * t3
    A[1] = Minv[1, 0] * t2 + Minv[1, 1] * t3
    # motor: Jm ddq2m = Kt u - beta_m dq2m - tau_l2/N, tau_l2 = K22(q2m/N-q2)+bml(dq2m/N-dq2)
    A[2] = np.array(
        [
            p.beta_ml22 / (N * Jm),
            0.0,
            -(p.beta_m22 + p.beta_ml22 / N**2) / Jm,
            p.K22 / (N * Jm),
            0.0,
            -p.K22 / (N**2 * Jm),
        ]
    )
    A[3, 0] = A[4, 1] = A[5, 2] = 1.0
    B = np.array([0.0, 0.0, p.Kt2 / Jm, 0.0, 0.0, 0.0])
    B1 = np.array([-Minv[0, 0], -Minv[1, 0], 0.0, 0.0, 0.0, 0.0])
    C = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    return StateSpaceModel(6, A, B, B1, C, ("dq2", "dq3", "dq2m", "q2", "q3", "q2m"))


def _four_state(p: PlantParams, extra: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = 4 + extra
    link, motor = _axis2_rows(p)
    A = np.zeros((n, n))
    A[0, :4] = link
    A[1, :4] = motor
    A[2, 0] = A[3, 1] = 1.0
    B = np.zeros(n)
    B[1] = p.Kt2 / p.Jm2
    B1 = np.zeros(n)
    B1[0] = -1.0 / p.M22
    return A, B, B1


def build_model(
    n: int,
    params: PlantParams,
    filter_fn_hz: float = FILTER_FN_HZ,
    filter_bw_hz: float = FILTER_BW_HZ,
) -> StateSpaceModel:
    """The n-state observer model of Sec. 4 / Appendix A (n = 4, 5, 6 or 7).

    * 6: x = [dq2, dq3, dq2m, q2, q3, q2m], the full axes 2-3 model with motor 3 braked (A.1).
    * 5: x = [dq2, dq2m, q2, q2m, tau_ext], tau_ext a constant (integrator) disturbance (A.2).
    * 4: x = [dq2, dq2m, q2, q2m], axis 2 isolated (A.3).
    * 7: x = [dq2, dq2m, q2, q2m, tau_ext, dtau_ext, x7]: tau_ext is the output of the resonant
      low-pass filter H(s) = wn^2/(s^2 + 2 zeta wn s + wn^2) driven by the constant x7 (A.4,
      Eq. (24)). Q = wn/bw is read with both in the same unit (fn/bw = 50/90 in Hz), so
      zeta = 1/(2Q) = bw/(2 fn) = 0.9: the pass band reaches the 40-50 Hz interaction modes.
    """
    if n not in MODEL_ORDERS:
        raise DesignError(f"model order n={n} is not one of {MODEL_ORDERS}")
    if n == 6:
        return _six_state(params)
    if n == 4:
        A, B, B1 = _four_state(params, 0)
        C = np.array([0.0, 0.0, 0.0, 1.0])
        return StateSpaceModel(4, A, B, B1, C, ("dq2", "dq2m", "q2", "q2m"))
    if n == 5:
        A, B, B1 = _four_state(params, 1)
        A[0, 4] = -1.0 / params.M22  # tau_ext loads link 2
        C = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
        return StateSpaceModel(5, A, B, B1, C, ("dq2", "dq2m", "q2", "q2m", "tau_ext"))
    if filter_fn_hz <= 0 or filter_bw_hz <= 0:
        raise DesignError("the 7-state filter needs fn > 0 and bw > 0")
    wn = 2.0 * math.pi * filter_fn_hz
    zeta = filter_bw_hz / (2.0 * filter_fn_hz)
    A, B, B1 = _four_state(params, 3)
    A[0, 4] = -1.0 / params.M22
    A[4, 5] = 1.0
    A[5, 4:7] = [-(wn**2), -2.0 * zeta * wn, wn**2]
    C = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    names = ("dq2", "dq2m", "q2", "q2m", "tau_ext", "dtau_ext", "x7")
    return StateSpaceModel(7, A, B, B1, C, names)


def check_observable(A: np.ndarray, C: np.ndarray, rtol: float = 1e-9) -> None:
    """PBH test: (A, C) is observable iff rank [lambda I - A; C] = n for every eigenvalue.

    Raises DesignError naming the unobservable eigenvalue. The rank is judged by the smallest
    singular value relative to the largest, on a diagonally balanced pair.
    """
    A = np.asarray(A, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = A.shape[0]
    # balance so that states in rad and rad/s (motor vs link scales) do not fool the rank test
    from scipy.linalg import matrix_balance

    Ab, T = matrix_balance(A, permute=False)
    Cb = C @ T
    scale = max(np.linalg.norm(Ab, 2), np.linalg.norm(Cb, 2), 1.0)
    for lam in np.linalg.eigvals(Ab):
        M = np.vstack([lam * np.eye(n) - Ab, Cb])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= rtol * scale:
            raise DesignError(
                f"the model is not observable from q2m: the mode at s = {lam:.6g} "
                f"is invisible in the output (PBH rank test, sigma_min/scale = {s[-1] / scale:.2e})"
            )
