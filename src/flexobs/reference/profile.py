"""The trapezoidal back-and-forth speed profile, one definition for its three users.

The slow excitation (its current feed-forward), the friction experiment of Sec. 5.3 and the
robot trajectories of the batch runs all move a link back and forth: per speed, ramp up, hold,
ramp down, dwell, then the same stroke backwards. The arithmetic here is the one the
Excitation FMU's C code does (pieces' start times accumulated in order, v = v0 + a (t - t0)),
so that the reference and the FMU give the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["Piece", "stroke_pieces", "sample_profile"]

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
