"""Signal processing of the identification: zero-phase filtered kinematics, the
column-normalised least-squares fit, and the constant-velocity segments (Sec. 5.3, App. B)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from flexobs.errors import InputError, ParameterError
from flexobs.identify.terms import (
    DEFAULT_CUTOFF_HZ,
    FILTER_ORDER,
    MAX_CONDITION,
    SEGMENT_TOLERANCE,
    SPEED_GROUP_TOLERANCE,
    IdentificationError,
)

__all__ = [
    "Kinematics",
    "LeastSquaresFit",
    "Segment",
    "filtered_kinematics",
    "least_squares",
    "detect_segments",
    "speed_groups",
]


# ----------------------------------------------------------------------------- kinematics


@dataclass(frozen=True)
class Kinematics:
    """The log's signals at its samples, raw and low-passed.

    ``q`` is the position as given (motor side), ``v_raw`` its central differences; ``v``,
    ``a`` the velocity and acceleration of the low-passed position, ``torque`` the low-passed
    torque. ``lowpass`` applies the same zero-phase filter to any signal.
    """

    t: np.ndarray
    q: np.ndarray
    v_raw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    torque: np.ndarray
    fs: float
    cutoff_hz: float
    sos: np.ndarray

    @property
    def edge(self) -> int:
        """Samples at each end left out: the zero-phase filter's start-up (one period 1/f_c)."""
        return int(math.ceil(self.fs / self.cutoff_hz))

    def lowpass(self, x: np.ndarray) -> np.ndarray:
        return sosfiltfilt(self.sos, x)


def _as_signal(name: str, x: np.ndarray | Sequence[float], n: int | None) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} is not numeric") from None
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D signal, got shape {a.shape}")
    if n is not None and a.size != n:
        raise InputError(f"{name} has {a.size} samples, the time column {n}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InputError(
            f"{name} is not finite (NaN or inf) at {bad.size} sample(s), the first at index "
            f"{bad[0]}"
        )
    return a


def filtered_kinematics(
    t: np.ndarray | Sequence[float],
    position: np.ndarray | Sequence[float],
    torque: np.ndarray | Sequence[float],
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
) -> Kinematics:
    """Zero-phase low-pass position and torque; velocity, acceleration by central differences.

    The time must be strictly increasing and uniformly sampled (within 2 %); the log must span
    at least three filter periods 3/f_c and 100 samples.
    """
    t = _as_signal("time", t, None)
    n = t.size
    q = _as_signal("position", position, n)
    tau = _as_signal("torque", torque, n)
    if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise ParameterError(f"low-pass cut-off {cutoff_hz} Hz must be > 0")
    if n < 3:
        raise IdentificationError(f"log too short: {n} sample(s)")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise IdentificationError(
            f"time is not strictly increasing (sample {i + 1}: {t[i + 1]} after {t[i]})"
        )
    h = float(np.median(dt))
    if np.max(np.abs(dt - h)) > 0.02 * h:
        raise IdentificationError(
            f"time is not uniformly sampled (steps from {dt.min():.6g} to {dt.max():.6g} s, "
            f"median {h:.6g} s): resample the log"
        )
    fs = 1.0 / h
    if cutoff_hz >= 0.45 * fs:
        raise ParameterError(
            f"low-pass cut-off {cutoff_hz} Hz must be below 0.45 x the sampling rate ({fs:.6g} Hz)"
        )
    need = max(100, int(math.ceil(3.0 * fs / cutoff_hz)))
    if n < need:
        raise IdentificationError(
            f"log too short: {n} samples ({n * h:.3g} s); at least {need} are needed "
            f"(three periods of the {cutoff_hz:g} Hz cut-off, and 100 samples)"
        )
    sos = butter(FILTER_ORDER, cutoff_hz, fs=fs, output="sos")
    v = np.gradient(sosfiltfilt(sos, q), t)
    a = np.gradient(v, t)
    return Kinematics(
        t, q, np.gradient(q, t), v, a, sosfiltfilt(sos, tau), fs, float(cutoff_hz), sos
    )


# ---------------------------------------------------------------------------- least squares


@dataclass(frozen=True)
class LeastSquaresFit:
    """theta = argmin ||y - Phi theta||^2 (App. B, Eq. (A12)), with its diagnostics.

    ``condition_number`` is that of Phi with its columns scaled to unit norm (scale-free: it
    measures how nearly dependent the terms are). ``stderr`` from the residual variance
    RSS/(N - p) times (Phi^T Phi)^-1, times ``correlation`` (the number of samples per
    independent one); NaN when N = p.
    """

    names: tuple[str, ...]
    theta: np.ndarray
    stderr: np.ndarray
    condition_number: float
    residual_rms: float
    n: int

    def value(self, name: str) -> float:
        return float(self.theta[self.names.index(name)])

    def error(self, name: str) -> float:
        return float(self.stderr[self.names.index(name)])


def least_squares(
    Phi: np.ndarray,
    y: np.ndarray,
    names: Sequence[str],
    *,
    correlation: float = 1.0,
    max_condition: float = MAX_CONDITION,
    what: str = "regressor",
) -> LeastSquaresFit:
    """Solve the normal equations Phi^T Phi theta = Phi^T y (App. B) through ``lstsq``.

    Raises ``IdentificationError`` when there are fewer samples than unknowns, a column is
    zero on the samples, or the scaled condition number exceeds ``max_condition`` (naming the
    terms that are nearly dependent).
    """
    Phi = np.asarray(Phi, dtype=float)
    y = np.asarray(y, dtype=float)
    names = tuple(names)
    n, p = Phi.shape
    if n < p:
        raise IdentificationError(
            f"{what}: {n} usable sample(s) for {p} unknown(s) ({', '.join(names)})"
        )
    norms = np.linalg.norm(Phi, axis=0)
    zero = [nm for nm, s in zip(names, norms, strict=True) if not s > 0]
    if zero:
        raise IdentificationError(
            f"{what} is singular: {', '.join(zero)} is zero on every usable sample"
        )
    S = Phi / norms
    U, sv, Vt = np.linalg.svd(S, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if not cond <= max_condition:
        # the right singular vector of the smallest singular value says which columns combine
        # to (nearly) zero: name those
        w = np.abs(Vt[-1])
        culprits = [nm for nm, wi in zip(names, w, strict=True) if wi > 0.2 * w.max()]
        raise IdentificationError(
            f"{what} is singular or nearly so (condition number {cond:.3g} > "
            f"{max_condition:.3g}): {', '.join(culprits)} cannot be told apart on these data"
            " (does the angle move enough? are two terms the same?)"
        )
    ts = Vt.T @ ((U.T @ y) / sv)
    theta = ts / norms
    r = y - Phi @ theta
    dof = n - p
    if dof > 0:
        s2 = float(r @ r) / dof * correlation
        cov_s = (Vt.T / sv**2) @ Vt  # (S^T S)^-1
        stderr = np.sqrt(s2 * np.diag(cov_s)) / norms
    else:
        stderr = np.full(p, math.nan)
    return LeastSquaresFit(
        names, theta, stderr, cond, float(np.sqrt(np.mean(r * r))) if n else 0.0, n
    )


# ------------------------------------------------------------------------------- segments


@dataclass(frozen=True)
class Segment:
    """A section at constant non-zero velocity: samples [start, stop) of the log."""

    start: int
    stop: int
    t_start: float
    t_end: float
    speed: float  # mean motor speed [rad/s]
    friction: float = math.nan  # LS value of the friction torque on it [N m] (method 2)
    stderr: float = math.nan

    @property
    def n(self) -> int:
        return self.stop - self.start

    @property
    def direction(self) -> int:
        return 1 if self.speed > 0 else -1


def detect_segments(
    kin: Kinematics,
    *,
    min_speed: float,
    tolerance: float = SEGMENT_TOLERANCE,
) -> list[Segment]:
    """Constant non-zero velocity segments of the log (Sec. 5.3: the accelerations and
    decelerations at the stroke ends "are cut because we consider only the sections of
    constant non-zero velocity").

    A sample qualifies when |v| >= ``min_speed`` and |a| <= tolerance |v| f_c (the speed changes
    by less than ``tolerance`` over one filter period). Runs of qualifying samples of one sign
    lose a quarter period at each end (the acceleration test has cut the transitions already;
    the margin keeps the tail of the filtered ramp, J a in the torque, out); a run is kept if
    at least one period 1/f_c (and 20 samples) remain and its speed stays within ``tolerance``
    of its mean.
    """
    v, a = kin.v, kin.a
    ok = (np.abs(v) >= min_speed) & (np.abs(a) <= tolerance * np.abs(v) * kin.cutoff_hz)
    e = kin.edge
    ok[:e] = False
    ok[len(ok) - e :] = False
    sgn = np.sign(v) * ok
    trim = int(math.ceil(0.25 * kin.fs / kin.cutoff_hz))
    # run boundaries: where the (sign x ok) label changes
    change = np.flatnonzero(np.diff(sgn) != 0) + 1
    bounds = np.concatenate(([0], change, [len(v)]))
    need = max(20, int(math.ceil(kin.fs / kin.cutoff_hz)))
    segs: list[Segment] = []
    for i0, i1 in zip(bounds[:-1], bounds[1:], strict=True):
        if sgn[i0] == 0:
            continue
        s0, s1 = i0 + trim, i1 - trim
        if s1 - s0 < need:
            continue
        vs = v[s0:s1]
        m = float(np.mean(vs))
        if np.max(np.abs(vs - m)) > tolerance * abs(m):
            continue
        segs.append(Segment(int(s0), int(s1), float(kin.t[s0]), float(kin.t[s1 - 1]), m))
    return segs


def speed_groups(segs: Sequence[Segment]) -> list[list[int]]:
    """Indices of segments grouped by |speed| (within ``SPEED_GROUP_TOLERANCE``), slow first."""
    order = sorted(range(len(segs)), key=lambda i: abs(segs[i].speed))
    groups: list[list[int]] = []
    for i in order:
        s = abs(segs[i].speed)
        if groups and s <= abs(segs[groups[-1][0]].speed) * (1 + SPEED_GROUP_TOLERANCE):
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups
