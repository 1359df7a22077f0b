"""The rigid-body two-link arm of axes 2 and 3 in a vertical plane (paper Eq. (1): M(q), the
Coriolis/centrifugal terms C(q, dq) dq and gravity G(q)), and the axis-3 drive (Eq. (2), friction
from the paper's Table 4), for the two-axis plant and the LPV observer (issue 18).

Joint angles: q2 is the link-2 angle and q3 the link-3 angle relative to link 2, both counted
from the pose q0 of the one-axis study (the plant's states start at 0); the absolute angles are
theta2 = q2_0 + q2 (from the horizontal) and theta3 = q3_0 + q3. The planar two-link model gives

    M22(q3) = alpha + 2 beta cos(theta3),  M23(q3) = delta + beta cos(theta3),  M33 = delta
    alpha = I2 + m2 lc2^2 + I3 + m3 (l2^2 + lc3^2),  beta = m3 l2 lc3,  delta = I3 + m3 lc3^2

with masses m [kg], link-2 length l2 [m], centre-of-mass distances lc [m] from each link's own
joint and inertias I [kg m^2] about the centres of mass. With q3_0 = 90 deg (the paper's pose,
"a 90 deg angle between axis 2 and 3") cos(theta3) = 0, so M(q0) = [[alpha, delta], [delta,
delta]], today's nominal M when M23 = M33 (``NOMINAL``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexobs.errors import ParameterError
from flexobs.model.params import PlantParams, check_bounds, coerce_finite_fields

__all__ = [
    "TwoLinkArm",
    "Axis3Motor",
    "NOMINAL_ARM",
    "NOMINAL_MOTOR3",
    "params_at_q3",
]


@dataclass(frozen=True)
class TwoLinkArm:
    """Masses [kg], lengths [m], inertias about the centres of mass [kg m^2], the pose q0 [rad]
    and the gravity acceleration g [m/s^2] (0: gravity off, the paper's simulation scenario)."""

    m2: float
    l2: float
    lc2: float
    I2: float
    m3: float
    lc3: float
    I3: float
    q2_0: float = 0.5 * math.pi
    q3_0: float = 0.5 * math.pi
    g: float = 0.0

    def __post_init__(self) -> None:
        coerce_finite_fields(self)
        check_bounds(self, "arm", ("lc2", "I2", "lc3", "I3", "g"), ("m2", "l2", "m3"))
        # det M(q3) = alpha delta - delta^2 - beta^2 cos^2: positive for every q3 iff at cos = 1
        det_min = self.alpha * self.delta - self.delta**2 - self.beta**2
        if not det_min > 1e-9 * self.alpha * self.delta:  # relative: rounding is not inertia
            raise ParameterError(
                "the arm's inertia matrix M(q3) is singular for some q3 "
                "(I2 + m2 lc2^2 and I3 must not both be 0)"
            )

    # the constants of M(q3), computed once; a C twin computes them in the same order
    @property
    def alpha(self) -> float:
        """M22 at cos(theta3) = 0 [kg m^2]."""
        return self.I2 + self.m2 * self.lc2 * self.lc2 + self.m3 * self.l2 * self.l2 + self.delta

    @property
    def beta(self) -> float:
        """m3 l2 lc3 [kg m^2], the configuration-dependent part of M22 and M23."""
        return self.m3 * self.l2 * self.lc3

    @property
    def delta(self) -> float:
        """M33 = I3 + m3 lc3^2 [kg m^2]."""
        return self.I3 + self.m3 * self.lc3 * self.lc3

    @property
    def g_link2(self) -> float:
        """g (m2 lc2 + m3 l2) [N m]: link 2's own gravity torque amplitude."""
        return self.g * (self.m2 * self.lc2 + self.m3 * self.l2)

    @property
    def g_link3(self) -> float:
        """g m3 lc3 [N m]: link 3's gravity torque amplitude."""
        return self.g * (self.m3 * self.lc3)

    def inertia(self, q3: float) -> np.ndarray:
        """M(q3) of Eq. (1) [kg m^2]."""
        c = math.cos(self.q3_0 + q3)
        m23 = self.delta + self.beta * c
        return np.array([[self.alpha + 2.0 * self.beta * c, m23], [m23, self.delta]])

    def coriolis(self, q3: float, dq2: float, dq3: float) -> np.ndarray:
        """C(q, dq) dq [N m]: -beta sin(theta3) (2 dq2 dq3 + dq3^2) on link 2 and
        beta sin(theta3) dq2^2 on link 3."""
        hs = self.beta * math.sin(self.q3_0 + q3)
        return np.array([-hs * (dq3 * (2.0 * dq2 + dq3)), hs * (dq2 * dq2)])

    def gravity(self, q2: float, q3: float) -> np.ndarray:
        """G(q) = dV/dq [N m], link 3's term depending on theta2 + theta3."""
        t2 = self.q2_0 + q2
        g3 = self.g_link3 * math.cos(t2 + self.q3_0 + q3)
        return np.array([self.g_link2 * math.cos(t2) + g3, g3])

    def potential(self, q2: float, q3: float) -> float:
        """Potential energy V(q) [J] (zero height at joint 2)."""
        t2 = self.q2_0 + q2
        t23 = t2 + self.q3_0 + q3
        return self.g * (
            self.m2 * self.lc2 * math.sin(t2)
            + self.m3 * (self.l2 * math.sin(t2) + self.lc3 * math.sin(t23))
        )

    def link2_gravity_at_q0(self) -> tuple[float, float]:
        """(g_sin22, g_cos22) of the one-axis plant's g_sin22 sin q2 + g_cos22 cos q2: link 2's
        gravity torque G2(q2, q3 = 0) with axis 3 held at q0."""
        a = self.g_link2
        b = self.g_link3
        t3 = self.q2_0 + self.q3_0
        return (
            -(a * math.sin(self.q2_0) + b * math.sin(t3)),
            a * math.cos(self.q2_0) + b * math.cos(t3),
        )

    def check_matches(self, params: PlantParams, rtol: float = 1e-9) -> None:
        """ParameterError unless M(q3 = 0) equals the parameter set's M(q0)."""
        M0 = self.inertia(0.0)
        if not np.allclose(M0, params.M, rtol=rtol, atol=0.0):
            raise ParameterError(
                f"the arm's M(q0) = {M0.round(6).tolist()} differs from the parameter set's "
                f"M22, M23, M33 = {params.M22}, {params.M23}, {params.M33}"
            )


@dataclass(frozen=True)
class Axis3Motor:
    """The axis-3 drive of Eq. (2): motor inertia Jm3 [kg m^2], gear ratio Ntr3, torque
    constant Kt3 [N m/A], friction F3 = beta_c33 atan(dq3m) + beta_m33 dq3m [N m]."""

    Jm3: float
    Ntr3: float
    Kt3: float
    beta_m33: float
    beta_c33: float

    def __post_init__(self) -> None:
        coerce_finite_fields(self)
        check_bounds(self, "axis-3 motor", ("beta_m33", "beta_c33"), ("Jm3", "Ntr3", "Kt3"))


#: Illustrative arm (not Comau's data) reproducing ``NOMINAL``'s M(q0) = [[3.9675, 0.875],
#: [0.875, 0.875]]: link 2 of 0.5 m and 10 kg, a counter-balanced forearm of 8 kg with its centre
#: of mass 0.15 m beyond joint 3 (radius of gyration 0.29 m). Over q3 = +-60 deg M22 spans
#: 2.93..5.01 kg m^2 (-26 %..+26 %) and M23 0.355..1.395 kg m^2.
NOMINAL_ARM = TwoLinkArm(m2=10.0, l2=0.5, lc2=0.25, I2=0.4675, m3=8.0, lc3=0.15, I3=0.695)

#: The axis-3 drive: friction from the paper's Table 4 (averages); a smaller motor and gearbox
#: than axis 2's (illustrative).
NOMINAL_MOTOR3 = Axis3Motor(Jm3=1.0e-4, Ntr3=100.0, Kt3=0.45, beta_m33=0.0065956, beta_c33=0.22492)


def params_at_q3(params: PlantParams, arm: TwoLinkArm, q3: float) -> PlantParams:
    """The one-axis parameter set frozen at link-3 angle q3: M22(q3), M23(q3) of the arm; the
    observer models of Appendix A built on it are the LPV family of Sec. 2."""
    M = arm.inertia(q3)
    return params.replace(M22=float(M[0, 0]), M23=float(M[0, 1]), M33=float(M[1, 1]))
