"""The trapezoidal back-and-forth speed profile, one definition for its three users.

The slow excitation (its current feed-forward), the friction experiment of Sec. 5.3 and the
robot trajectories of the batch runs all move a link back and forth: per speed, ramp up, hold,
ramp down, dwell, then the same stroke backwards. The arithmetic here is the one the
Excitation FMU's C code does (pieces' start times accumulated in order, v = v0 + a (t - t0)),
so that the reference and the FMU give the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, overload

import numpy as np

from flexobs.reference import fxmath

__all__ = ["FeedForward", "Piece", "feed_forward_current", "stroke_pieces", "sample_profile"]

#: (duration [s], start speed [rad/s], acceleration [rad/s^2]) of one constant-acceleration piece.
Piece = tuple[float, float, float]


def stroke_pieces(
    speeds: Sequence[float],
    accel: float,
    hold: float,
    dwell: float,
    stroke: float | None = None,
) -> list[Piece]:
    """One back-and-forth stroke pair per speed: ramp, hold, ramp, dwell, in both directions.

    With ``stroke`` [rad], each hold lasts min(hold, stroke / speed), so that slow speeds do not
    make the program long.
    """
    pieces: list[Piece] = []
    for v in speeds:
        ramp = v / accel
        held = hold if stroke is None else min(hold, stroke / v)
        for sign in (1.0, -1.0):
            pieces += [
                (ramp, 0.0, sign * accel),
                (held, sign * v, 0.0),
                (ramp, sign * v, -sign * accel),
                (dwell, 0.0, 0.0),
            ]
    return pieces


def sample_profile(
    pieces: Sequence[Piece], t: np.ndarray, *, periodic: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, speed and acceleration of the pieces at times ``t`` (the profile starts at 0).

    ``periodic``: the pieces repeat (every period ends where it starts, since the strokes
    cancel) and the profile is at rest before t = 0; otherwise it holds its final position
    after the last piece.
    """
    t = np.asarray(t, dtype=float)
    q = np.zeros_like(t)
    v = np.zeros_like(t)
    a = np.zeros_like(t)
    if periodic:
        active = t >= 0
        tau_all = np.mod(np.where(active, t, 0.0), sum(d for d, _, _ in pieces))
    else:
        active = np.ones(t.shape, dtype=bool)
        tau_all = t
    t0 = q0 = 0.0
    for dur, v0, acc in pieces:
        m = active & (tau_all >= t0) & (tau_all < t0 + dur)
        tau = tau_all[m] - t0
        q[m] = q0 + v0 * tau + 0.5 * acc * tau**2
        v[m] = v0 + acc * tau
        a[m] = acc
        q0 += v0 * dur + 0.5 * acc * dur**2
        t0 += dur
    if not periodic:
        q[t >= t0] = q0  # at rest after the program
    return q, v, a


class FeedForward(Protocol):
    """The rigid-body feed-forward's model: inertia J_ff [kg m^2] and friction beta_m_ff
    [N m s/rad], beta_c_ff [N m] on the motor side, gear ratio Ntr_ff, torque constant Kt_ff
    [N m/A] (ExcitationConfig for axis 2, Axis3SweepConfig for axis 3)."""

    @property
    def J_ff(self) -> float: ...
    @property
    def Ntr_ff(self) -> float: ...
    @property
    def Kt_ff(self) -> float: ...
    @property
    def beta_m_ff(self) -> float: ...
    @property
    def beta_c_ff(self) -> float: ...


@overload
def feed_forward_current(ff: FeedForward, v: float, a: float) -> float: ...
@overload
def feed_forward_current(ff: FeedForward, v: np.ndarray, a: np.ndarray) -> np.ndarray: ...
def feed_forward_current(ff: FeedForward, v: float | np.ndarray, a: float | np.ndarray):
    """The current [A] that moves a link at speed ``v`` [rad/s] and acceleration ``a``
    [rad/s^2]: I = (J_ff a_m + beta_m_ff v_m + beta_c_ff atan(v_m)) / Kt_ff, v_m = Ntr_ff v,
    a_m = Ntr_ff a (motor-side Eq. (2) with the friction of Sec. 5.1). The Excitation FMU's C
    twin (fmus/excitation/model.c, feed_forward) does the same operations in the same order."""
    vm, am = ff.Ntr_ff * v, ff.Ntr_ff * a
    friction = fxmath.atan_v(vm) if isinstance(vm, np.ndarray) else fxmath.atan(vm)
    return (ff.J_ff * am + ff.beta_m_ff * vm + ff.beta_c_ff * friction) / ff.Kt_ff
