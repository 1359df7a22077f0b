"""The axis-3 sweep of the two-axis scenario (issue 18): a slow seeded link-3 trajectory and the
open-loop current Iref3 that drives it.

Strokes of ``segment`` seconds each join seeded waypoints of alternating sign, |w_j| =
``amplitude`` (0.75 + 0.25 u_j) with u_j uniform in [0, 1) from (seed, STREAM_AXIS3, j), w_0 = 0,
by the minimum-jerk polynomial s(tau) = tau^3 (10 - 15 tau + 6 tau^2): q3 starts at rest at q0
and sweeps about +-amplitude around it. The current is the rigid-body feed-forward of the
Excitation's slow profile for axis 3 (profile.feed_forward_current: I3 = (J_ff a_m + beta_m_ff v_m
+ beta_c_ff atan(v_m)) / Kt_ff with v_m = Ntr_ff dq3, a_m = Ntr_ff ddq3, J_ff = Jm3 + M33/Ntr3^2):
the arm follows it only approximately (the inertial coupling to axis 2 is not fed forward), which
is what an open-loop excitation does. Only exactly rounded arithmetic and fxmath.atan: a C twin
gives the same bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexobs.constants import TS
from flexobs.errors import ParameterError
from flexobs.model.params import check_bounds, check_seed
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3
from flexobs.reference import rng
from flexobs.reference.profile import feed_forward_current

__all__ = ["Axis3SweepConfig", "Axis3Sweep", "STREAM_AXIS3"]

#: rng stream of the waypoints (fx_rng.h FX_STREAM_AXIS3; tests/test_rng.py checks they agree)
STREAM_AXIS3 = rng.STREAM_AXIS3


@dataclass(frozen=True)
class Axis3SweepConfig:
    """Sweep amplitude [rad], stroke duration [s], seed, and the feed-forward's model."""

    amplitude: float = math.radians(60.0)
    segment: float = 1.0
    seed: int = 0
    J_ff: float = NOMINAL_MOTOR3.Jm3 + NOMINAL_ARM.delta / NOMINAL_MOTOR3.Ntr3**2
    Ntr_ff: float = NOMINAL_MOTOR3.Ntr3
    Kt_ff: float = NOMINAL_MOTOR3.Kt3
    beta_m_ff: float = NOMINAL_MOTOR3.beta_m33
    beta_c_ff: float = NOMINAL_MOTOR3.beta_c33

    def __post_init__(self) -> None:
        nonneg = ("amplitude", "J_ff", "beta_m_ff", "beta_c_ff")
        check_bounds(self, "axis-3 sweep", nonneg, ("segment", "Ntr_ff", "Kt_ff"))
        if self.segment < TS:  # else the stroke index floor(t / segment) outgrows any integer
            raise ParameterError(
                f"axis-3 sweep segment={self.segment} s must last at least one tick ({TS} s)"
            )
        if self.amplitude >= math.pi / 2:
            raise ParameterError(
                f"axis-3 sweep amplitude {self.amplitude} rad must stay below 90 deg"
            )
        check_seed(self.seed, "axis-3 sweep")


class Axis3Sweep:
    """q3 reference, its derivatives and Iref3 as pure functions of the tick."""

    def __init__(self, config: Axis3SweepConfig | None = None) -> None:
        self.config = config or Axis3SweepConfig()

    def waypoint(self, j: int) -> float:
        """w_j [rad]: 0 for j = 0, then alternating sign, magnitude in [0.75, 1) amplitude."""
        if j <= 0:
            return 0.0
        c = self.config
        u = rng.uniform(c.seed, STREAM_AXIS3, j)
        w = c.amplitude * (0.75 + 0.25 * u)
        return w if j % 2 else -w

    def trajectory(self, k: int) -> tuple[float, float, float]:
        """(q3, dq3, ddq3) of the reference at tick k [rad, rad/s, rad/s^2]."""
        c = self.config
        t = float(k) * TS
        j = int(math.floor(t / c.segment))
        tau = t / c.segment - float(j)
        w0, w1 = self.waypoint(j), self.waypoint(j + 1)
        d = w1 - w0
        one_m = 1.0 - tau
        s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        ds = 30.0 * (tau * tau) * (one_m * one_m) / c.segment
        dds = 60.0 * tau * one_m * (1.0 - 2.0 * tau) / (c.segment * c.segment)
        return w0 + d * s, d * ds, d * dds

    def current_at(self, k: int) -> float:
        """Iref3 at tick k [A] (rigid-body feed-forward of the reference)."""
        _, v, a = self.trajectory(k)
        return feed_forward_current(self.config, v, a)

    def current(self, k: np.ndarray | int) -> np.ndarray:
        """Iref3 at ticks ``k`` [A]."""
        ks = np.atleast_1d(np.asarray(k, dtype=np.int64))
        return np.array([self.current_at(int(i)) for i in ks])

    def reference(self, k: np.ndarray | int) -> np.ndarray:
        """The q3 reference [rad] at ticks ``k``."""
        ks = np.atleast_1d(np.asarray(k, dtype=np.int64))
        return np.array([self.trajectory(int(i))[0] for i in ks])
