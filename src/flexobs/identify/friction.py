"""Motor friction and gravity identification by least squares (paper Sec. 5, 5.3, App. B).

The motor-side torque balance of an axis moving alone, with the rigid-machine approximation the
paper uses below the first resonance (Sec. 5: gravity acts below 10 Hz, vibrations above), is

    Kt Iref = J a + beta_m v + f_c(v) + (g_sin sin q + g_cos cos q) / Ntr + offset

with v, a the motor velocity and acceleration, q = q_m / Ntr the link angle "as if the machine
were ideally rigid" (Sec. 5), f_c the Coulomb part: either a level times sign(v) (the paper's
identification, Sec. 5.3) or beta_c atan(v) (the model the plant and the observer use,
Sec. 5.1, Eq. (26)). The two are not interchangeable: the atan saturates at beta_c pi/2.

Terms (``TERMS``) and the names of what they estimate:

=============  ==================  ===================================================
term           regressor column    estimate (units)
=============  ==================  ===================================================
inertia        a                   ``inertia`` [kg m^2, motor side]
viscous        v                   ``beta_m22`` [N m s/rad]
coulomb        sign(v)             ``coulomb_level`` [N m]
coulomb_atan   atan(v)             ``beta_c22`` [N m]
gravity        sin q, cos q        ``g_sin22``, ``g_cos22`` [N m, link side = Ntr x fit]
offset         1                   ``offset`` [N m, motor side]
=============  ==================  ===================================================

Two methods (Sec. 5.3):

* ``regression`` (method 1): one least-squares fit of all the chosen terms over the samples.
* ``constant-velocity`` (method 2): gravity detrending, the constant non-zero velocity
  segments found automatically, one least-squares value per segment (a regression matrix of
  ones), the friction curve averaged over both directions, then the friction terms by a final
  least-squares fit on that curve (Figures 10-12).

Velocity and acceleration come from the position by a zero-phase Butterworth low-pass
(``scipy.signal.sosfiltfilt``, 4th order, default 5 Hz) and central differences
(``numpy.gradient``). The torque goes through the same filter, and so does every nonlinear
regressor column, computed from the unfiltered signals first ("parallel filtering"): the
relation above then holds on the filtered data exactly as on the raw data, while the
vibrations the rigid model cannot explain are removed from both sides.

Samples: the filter's start-up (one period 1/f_c) at both ends and the samples slower than
``MIN_SPEED_FRACTION`` of the peak speed are left out (sign(v) is undefined there, real axes
stick). What the fit cannot separate, and is therefore inside its estimates: the link-side
viscous friction seen at the motor, beta_l22/Ntr^2, is part of the viscous estimate (+0.43 %
on the nominal set); the 650 us current-to-motor delay is not compensated (it matters to the
inertia estimate only; the others come from slow or constant-velocity motion).

Pure numerics (DESIGN Sec. 7): no files, no printing; bad data raise ``IdentificationError``
(an ``InputError``), bad settings ``ParameterError``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, sosfiltfilt

from flexobs.errors import InputError, ParameterError

__all__ = [
    "TERMS",
    "METHODS",
    "DEFAULT_TERMS",
    "DEFAULT_CUTOFF_HZ",
    "MIN_SPEED_FRACTION",
    "MAX_CONDITION",
    "MIN_GRAVITY_SWEEP",
    "SEGMENT_TOLERANCE",
    "IdentificationError",
    "Estimate",
    "Kinematics",
    "LeastSquaresFit",
    "Segment",
    "FrictionIdentification",
    "friction_torque",
    "parse_terms",
    "filtered_kinematics",
    "least_squares",
    "detect_segments",
    "identify",
]

TERMS: tuple[str, ...] = ("inertia", "viscous", "coulomb", "coulomb_atan", "gravity", "offset")
METHODS: tuple[str, ...] = ("regression", "constant-velocity")
FRICTION_TERMS: tuple[str, ...] = ("viscous", "coulomb", "coulomb_atan")

#: Default terms per method: the plant's and the observer's friction model (atan, Sec. 5.1) so
#: that beta_m22, beta_c22 feed the observer directly, plus gravity; inertia only where the
#: data hold accelerations (method 2 uses constant-velocity samples only).
DEFAULT_TERMS: dict[str, tuple[str, ...]] = {
    "regression": ("inertia", "viscous", "coulomb_atan", "gravity"),
    "constant-velocity": ("viscous", "coulomb_atan", "gravity"),
}

#: Low-pass cut-off [Hz]. Well below the first resonance of the axis (the current -> motor
#: speed response has its first zero at 17.8 Hz, Fig. 2: -44 dB there for the 4th-order
#: zero-phase filter), so the rigid model above holds on the filtered data, in the band where
#: the paper puts gravity ("below 10 Hz"); high enough that the smearing of each transition
#: (about 1/f_c = 0.2 s) leaves most of a 1 s constant-speed stroke. Measured on the default
#: ``flexobs experiment`` log, method 1's gravity error grows with f_c as vibrations enter
#: (0.1-0.3 % at 2-5 Hz, 1.4 % at 10 Hz, 3 % at 20 Hz); at 2 Hz method 2 finds no segment.
DEFAULT_CUTOFF_HZ = 5.0
FILTER_ORDER = 4

#: Samples with |v| below this fraction of the log's peak speed are left out of the fits:
#: there sign(v) is undefined, and real axes stick and show a Stribeck effect that neither
#: friction model has (Sec. 5.1); with the default log that is |v| < 1.9 rad/s (motor).
MIN_SPEED_FRACTION = 0.02

#: Largest accepted condition number of the column-normalised regression matrix. Above it the
#: columns are nearly dependent and the estimates are noise: offset beside gravity on the
#: 0.6 rad strokes of ``flexobs experiment`` gives 105 and g_cos22 = 41 +- 28 N m for 5; the
#: default terms give 2.8 there.
MAX_CONDITION = 100.0

#: Gravity needs the link angle to sweep: below this range [rad] (~3 degrees) sin and cos are a
#: constant and a tiny slope, whatever their condition number says.
MIN_GRAVITY_SWEEP = 0.05

#: A constant-velocity segment: the speed changes by less than this fraction over one filter
#: period 1/f_c, and stays within this fraction of the segment's mean speed.
SEGMENT_TOLERANCE = 0.05

#: Speeds of the segments within this relative distance are one speed level (one point of
#: the averaged curve, the two directions of one stroke).
SPEED_GROUP_TOLERANCE = 0.05


class IdentificationError(InputError):
    """The log cannot determine the requested parameters (too short, no constant-velocity
    segment, a singular regressor, ...)."""


# --------------------------------------------------------------------------------- models


def friction_torque(v: np.ndarray | float, beta_m: float, beta_c: float) -> np.ndarray:
    """F = beta_c atan(v) + beta_m v [N m] at motor speed v [rad/s] (Sec. 5.1, Eq. (26))."""
    v = np.asarray(v, dtype=float)
    return beta_c * np.arctan(v) + beta_m * v


def parse_terms(spec: str | Sequence[str] | None, method: str = "regression") -> tuple[str, ...]:
    """Terms from a comma-separated string or a sequence; ``None`` means the method's default.

    Unknown names, duplicates and an empty list are a ``ParameterError``.
    """
    if method not in METHODS:
        raise ParameterError(f"unknown method {method!r}: use {' or '.join(METHODS)}")
    if spec is None:
        return DEFAULT_TERMS[method]
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    terms = [str(t).strip() for t in items if str(t).strip()]
    if not terms:
        raise ParameterError(f"no terms given: choose from {', '.join(TERMS)}")
    unknown = [t for t in terms if t not in TERMS]
    if unknown:
        raise ParameterError(
            f"unknown term(s) {', '.join(unknown)}: choose from {', '.join(TERMS)}"
        )
    dup = sorted({t for t in terms if terms.count(t) > 1})
    if dup:
        raise ParameterError(
            f"term(s) {', '.join(dup)} listed twice: the regressor would be singular"
        )
    if method == "constant-velocity":
        if "inertia" in terms:
            raise ParameterError(
                "the constant-velocity method cannot estimate inertia (the acceleration is "
                "zero on its segments): drop 'inertia' or use --method regression"
            )
        if not any(t in FRICTION_TERMS for t in terms):
            raise ParameterError(
                "the constant-velocity method needs at least one friction term "
                f"({', '.join(FRICTION_TERMS)}) for its final fit"
            )
    return tuple(terms)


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


def _speed_groups(segs: Sequence[Segment]) -> list[list[int]]:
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


# ---------------------------------------------------------------------------------- result


@dataclass(frozen=True)
class Estimate:
    value: float
    stderr: float  # NaN when the fit has no degrees of freedom left


_UNITS = {
    "inertia": "kg m^2 (motor side)",
    "beta_m22": "N m s/rad",
    "coulomb_level": "N m",
    "beta_c22": "N m",
    "g_sin22": "N m (link side)",
    "g_cos22": "N m (link side)",
    "offset": "N m (motor side)",
}


@dataclass
class FrictionIdentification:
    """What ``identify`` found. Torques are motor side [N m] except the link-side gravity.

    ``estimates`` maps the names of the module docstring to (value, standard error).
    ``condition_number`` and ``residual_rms`` belong to the friction fit: method 1's single
    regression, method 2's final fit on the averaged curve (whose gravity regression has its
    own ``gravity_condition_number`` and ``gravity_residual_rms``). ``segments`` are the
    constant-velocity segments (method 1 finds them for the plot only), ``curve_speed`` and
    ``curve_friction`` the friction curve averaged over both directions, ``sample_speed`` and
    ``sample_friction`` the friction part of the used samples (torque minus the fitted
    non-friction terms), decimated for plotting. ``n_samples``: the rows of the friction fit
    (method 1: samples; method 2: points of the averaged curve).
    """

    method: str
    terms: tuple[str, ...]
    estimates: dict[str, Estimate]
    condition_number: float
    residual_rms: float
    n_samples: int
    gear_ratio: float
    cutoff_hz: float
    min_speed: float
    segments: list[Segment] = field(default_factory=list)
    curve_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    curve_friction: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sample_speed: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sample_friction: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gravity_condition_number: float | None = None
    gravity_residual_rms: float | None = None

    def value(self, name: str) -> float:
        return self.estimates[name].value

    def friction(self, v: np.ndarray | float) -> np.ndarray:
        """The fitted friction torque [N m] at motor speeds v [rad/s] (friction terms only)."""
        v = np.asarray(v, dtype=float)
        f = np.zeros_like(v)
        e = self.estimates
        if "beta_m22" in e:
            f = f + e["beta_m22"].value * v
        if "coulomb_level" in e:
            f = f + e["coulomb_level"].value * np.sign(v)
        if "beta_c22" in e:
            f = f + e["beta_c22"].value * np.arctan(v)
        return f

    def to_dict(self) -> dict:
        """A JSON-ready summary (NaN standard errors become None)."""

        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "method": self.method,
            "terms": list(self.terms),
            "parameters": {
                k: {"value": num(e.value), "stderr": num(e.stderr), "unit": _UNITS[k]}
                for k, e in self.estimates.items()
            },
            "condition_number": num(self.condition_number),
            "residual_rms": num(self.residual_rms),
            "n_samples": self.n_samples,
            "gear_ratio": self.gear_ratio,
            "cutoff_hz": self.cutoff_hz,
            "min_speed": self.min_speed,
            "gravity_condition_number": num(self.gravity_condition_number),
            "gravity_residual_rms": num(self.gravity_residual_rms),
            "segments": [
                {
                    "t_start": s.t_start,
                    "t_end": s.t_end,
                    "speed": s.speed,
                    "friction": num(s.friction),
                    "stderr": num(s.stderr),
                    "n": s.n,
                }
                for s in self.segments
            ],
            "curve": [
                {"speed": float(v), "friction": float(f)}
                for v, f in zip(self.curve_speed, self.curve_friction, strict=True)
            ],
        }


# ----------------------------------------------------------------------------- identify


def _friction_columns(terms: Sequence[str], v: np.ndarray) -> tuple[list[np.ndarray], list[str]]:
    cols: list[np.ndarray] = []
    names: list[str] = []
    for t in terms:
        if t == "viscous":
            cols.append(v)
            names.append("beta_m22")
        elif t == "coulomb":
            cols.append(np.sign(v))
            names.append("coulomb_level")
        elif t == "coulomb_atan":
            cols.append(np.arctan(v))
            names.append("beta_c22")
    return cols, names


def _regressors(
    kin: Kinematics, terms: Sequence[str], gear_ratio: float
) -> tuple[np.ndarray, list[str]]:
    """The regression matrix over the whole log (motor-side torque), column names.

    Parallel filtering: each column is what the low-pass makes of its term, as the regressand
    is the low-passed torque. For the linear terms that is the term of the low-passed position
    (a, v); the nonlinear ones (sign, atan, sin, cos) are computed from the unfiltered signals
    and then filtered, because f(low-passed v) differs from the low-passed f(v) wherever the
    speed changes within a filter period (a trapezoid's ramps): a 5 Hz filter biased beta_m22
    by 6 % and g_sin22 by 20 % the other way. The link angle is the motor position over the
    gear ratio, "as if the machine were ideally rigid" (Sec. 5).
    """
    cols: list[np.ndarray] = []
    names: list[str] = []
    ql = kin.q / gear_ratio
    for t in terms:
        if t == "inertia":
            cols.append(kin.a)
            names.append("inertia")
        elif t == "viscous":
            cols.append(kin.v)
            names.append("beta_m22")
        elif t in ("coulomb", "coulomb_atan"):
            c, n = _friction_columns([t], kin.v_raw)
            cols.append(kin.lowpass(c[0]))
            names += n
        elif t == "gravity":
            cols += [kin.lowpass(np.sin(ql)), kin.lowpass(np.cos(ql))]
            names += ["g_sin22", "g_cos22"]
        elif t == "offset":
            cols.append(np.ones_like(kin.t))
            names.append("offset")
    return np.column_stack(cols), names


def _estimates(fit: LeastSquaresFit, gear_ratio: float) -> dict[str, Estimate]:
    """Estimates by name; gravity goes link side (times the gear ratio), as the plant has it."""
    out: dict[str, Estimate] = {}
    for name, th, se in zip(fit.names, fit.theta, fit.stderr, strict=True):
        k = gear_ratio if name in ("g_sin22", "g_cos22") else 1.0
        out[name] = Estimate(float(th) * k, float(se) * k)
    return out


def _decimate(idx: np.ndarray, max_points: int = 4000) -> np.ndarray:
    step = max(1, len(idx) // max_points)
    return idx[::step]


def identify(
    time: np.ndarray | Sequence[float],
    position: np.ndarray | Sequence[float],
    torque: np.ndarray | Sequence[float],
    *,
    gear_ratio: float = 1.0,
    terms: str | Sequence[str] | None = None,
    method: str = "regression",
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    min_speed: float | None = None,
    max_condition: float = MAX_CONDITION,
) -> FrictionIdentification:
    """Identify motor friction (and gravity, inertia, offset) from a log (Sec. 5.3).

    ``time`` [s], ``position`` [rad] on the motor side (the link angle is position/gear_ratio;
    with ``gear_ratio`` 1 the position is used as it is), ``torque`` [N m] the motor-side
    driving torque Kt Iref. ``terms``: see ``TERMS`` (default ``DEFAULT_TERMS[method]``).
    ``min_speed`` [rad/s]: samples slower than this are not used (default
    ``MIN_SPEED_FRACTION`` of the peak speed). ``method``:

    * ``regression`` (method 1): one least-squares fit of the terms over the samples.
    * ``constant-velocity`` (method 2): gravity (and offset) from the constant-velocity
      segments, detrending, one value per segment, the curve averaged over both directions,
      the friction terms fitted on it (details in ``_constant_velocity``).

    Gravity is returned link side (``g_sin22``, ``g_cos22`` = gear ratio x the motor-side fit),
    ready for the observer's predictor (Sec. 5). Raises ``IdentificationError`` when the log
    cannot determine the terms, ``ParameterError`` for bad settings.
    """
    if method not in METHODS:
        raise ParameterError(f"unknown method {method!r}: use {' or '.join(METHODS)}")
    terms_t = parse_terms(terms, method)
    if not (math.isfinite(gear_ratio) and gear_ratio > 0):
        raise ParameterError(f"gear ratio {gear_ratio} must be > 0")
    if not (math.isfinite(max_condition) and max_condition >= 1):
        raise ParameterError(f"max_condition {max_condition} must be >= 1")
    kin = filtered_kinematics(time, position, torque, cutoff_hz)
    interior = np.zeros(kin.t.size, dtype=bool)
    interior[kin.edge : kin.t.size - kin.edge] = True
    vmax = float(np.max(np.abs(kin.v[interior])))
    if min_speed is None:
        min_speed = MIN_SPEED_FRACTION * vmax
    elif not (math.isfinite(min_speed) and min_speed >= 0):
        raise ParameterError(f"min_speed {min_speed} must be >= 0")
    span = float(np.ptp(kin.q))
    if not span > 1e-12 * max(1.0, float(np.max(np.abs(kin.q)))):
        raise IdentificationError("the axis does not move (constant position): nothing to fit")
    if vmax < min_speed:
        raise IdentificationError(
            f"no sample reaches the minimum speed {min_speed:.3g} rad/s (peak {vmax:.3g} rad/s)"
        )
    used = interior & (np.abs(kin.v) >= min_speed)
    if "gravity" in terms_t and used.any():
        ql = kin.q[used] / gear_ratio
        sweep = float(np.max(ql) - np.min(ql))
        if sweep < MIN_GRAVITY_SWEEP:
            raise IdentificationError(
                f"gravity cannot be identified: the link angle (position / gear ratio "
                f"{gear_ratio:g}) sweeps only {sweep:.3g} rad on the used samples, less than "
                f"{MIN_GRAVITY_SWEEP:g} rad; drop 'gravity' from the terms or log longer strokes"
            )
    if method == "regression":
        return _regression(kin, terms_t, used, gear_ratio, min_speed, max_condition)
    return _constant_velocity(kin, terms_t, gear_ratio, min_speed, max_condition)


def _regression(
    kin: Kinematics,
    terms: tuple[str, ...],
    used: np.ndarray,
    gear_ratio: float,
    min_speed: float,
    max_condition: float,
) -> FrictionIdentification:
    """Method 1 (Sec. 5.3): Kt Iref regressed on all the terms at once (App. B)."""
    idx = np.flatnonzero(used)
    Phi_all, names = _regressors(kin, terms, gear_ratio)
    Phi = Phi_all[idx]
    # neighbouring samples of a signal low-passed at f_c are not independent: about
    # fs/(2 f_c) samples carry one sample's information, which the standard errors account for
    corr = kin.fs / (2.0 * kin.cutoff_hz)
    fit = least_squares(Phi, kin.torque[idx], names, correlation=corr, max_condition=max_condition)
    est = _estimates(fit, gear_ratio)
    # the friction part of the samples: torque minus the fitted non-friction terms
    fr_cols = [i for i, n in enumerate(names) if n in ("beta_m22", "coulomb_level", "beta_c22")]
    other = [i for i in range(len(names)) if i not in fr_cols]
    fpart = kin.torque[idx] - Phi[:, other] @ fit.theta[other]
    segs = detect_segments(kin, min_speed=min_speed)
    pos = {int(i): j for j, i in enumerate(idx)}
    seg_out = []
    for s in segs:
        js = [pos[i] for i in range(s.start, s.stop) if i in pos]
        if js:
            seg_out.append(_with_value(s, fpart[js], corr))
    dec = _decimate(np.arange(len(idx)))
    return FrictionIdentification(
        "regression",
        terms,
        est,
        fit.condition_number,
        fit.residual_rms,
        fit.n,
        gear_ratio,
        kin.cutoff_hz,
        min_speed,
        segments=seg_out,
        sample_speed=kin.v[idx][dec],
        sample_friction=fpart[dec],
    )


def _with_value(s: Segment, y: np.ndarray, corr: float) -> Segment:
    """The segment with its LS value: the regression matrix is a column of ones (Sec. 5.3),
    so the estimate is the mean; its standard error counts correlated samples once."""
    n = len(y)
    m = float(np.mean(y))
    se = float(np.std(y, ddof=1) * math.sqrt(corr / n)) if n > 1 else math.nan
    return Segment(s.start, s.stop, s.t_start, s.t_end, s.speed, m, se)


def _constant_velocity(
    kin: Kinematics,
    terms: tuple[str, ...],
    gear_ratio: float,
    min_speed: float,
    max_condition: float,
) -> FrictionIdentification:
    """Method 2 (Sec. 5.3, Figures 10-12).

    1. Constant non-zero velocity segments (``detect_segments``).
    2. Gravity (and offset) from the samples of those segments, by one regression whose other
       columns are one friction level per speed level, odd in the direction (s_i 1[i in level]):
       friction is taken constant at constant speed and odd, nothing else is assumed about
       it. This is the "mean of the two directions at the same position" (the friction
       cancels, gravity remains) without needing the two strokes to be sampled at the same
       angles; a model error in the friction terms cannot leak into gravity.
    3. Gravity detrending: the estimate is subtracted from Kt Iref (Fig. 10).
    4. One least-squares value per segment, regression matrix of ones (the red dots).
    5. The curve averaged over the two directions at each speed level (the dashed curve).
    6. The friction terms by a final least-squares fit on that curve (the green curve).
    """
    segs = detect_segments(kin, min_speed=min_speed)
    if not segs:
        raise IdentificationError(
            "no constant-velocity segment found: the constant-velocity method needs strokes "
            f"at constant speed |v| >= {min_speed:.3g} rad/s (within "
            f"{SEGMENT_TOLERANCE:.0%}) lasting at least 1.5 filter periods "
            f"({1.5 / kin.cutoff_hz:.3g} s at {kin.cutoff_hz:g} Hz)"
        )
    groups = _speed_groups(segs)
    corr = kin.fs / (2.0 * kin.cutoff_hz)
    idx = np.concatenate([np.arange(s.start, s.stop) for s in segs])
    tau = kin.torque.copy()
    gravity_terms = tuple(t for t in terms if t in ("gravity", "offset"))
    est: dict[str, Estimate] = {}
    gcond = grms = None
    if gravity_terms:
        level = np.zeros((len(idx), len(groups)))
        row = 0
        seg_rows = {}
        for i, s in enumerate(segs):
            seg_rows[i] = slice(row, row + s.n)
            row += s.n
        names = []
        for g, members in enumerate(groups):
            for i in members:
                level[seg_rows[i], g] = segs[i].direction
            names.append(f"friction at {abs(segs[members[0]].speed):.3g} rad/s")
        Pall, gn = _regressors(kin, gravity_terms, gear_ratio)
        Pg = Pall[idx]
        # the small accelerations left at a segment's ends (J a, of opposite sign at the two
        # ends of a stroke) correlate with the angle: a nuisance column keeps them out of
        # gravity (without it g_sin22 moved by 1 % at 5 Hz)
        nuis = kin.a[idx][:, None]
        fit = least_squares(
            np.column_stack([level, nuis, Pg]),
            tau[idx],
            [*names, "inertia (nuisance)", *gn],
            correlation=corr,
            max_condition=max_condition,
            what="gravity regression",
        )
        k0 = len(groups) + 1
        th = fit.theta[k0:]
        tau = tau - Pall @ th  # gravity detrending (Fig. 10)
        sub = LeastSquaresFit(tuple(gn), th, fit.stderr[k0:], fit.condition_number, 0.0, fit.n)
        est.update(_estimates(sub, gear_ratio))
        gcond, grms = fit.condition_number, fit.residual_rms
    segs = [_with_value(s, tau[s.start : s.stop], corr) for s in segs]
    # the average over both directions at each speed level: f(-v) = -f(v) is the simplification
    # the paper's dashed curve makes
    cv, cf = [], []
    for members in groups:
        dirs = {}
        for i in members:
            dirs.setdefault(segs[i].direction, []).append(i)
        cv.append(np.mean([np.mean([abs(segs[i].speed) for i in m]) for m in dirs.values()]))
        cf.append(np.mean([np.mean([d * segs[i].friction for i in m]) for d, m in dirs.items()]))
    cv_a, cf_a = np.array(cv), np.array(cf)
    fterms = [t for t in terms if t in FRICTION_TERMS]
    cols, names = _friction_columns(fterms, cv_a)
    Phi = np.column_stack(cols)
    if cv_a.size < len(names):
        raise IdentificationError(
            f"the constant-velocity method found {cv_a.size} speed level(s) for "
            f"{len(names)} friction term(s) ({', '.join(fterms)}): it needs strokes at more "
            "speeds"
        )
    fit = least_squares(
        Phi, cf_a, names, max_condition=max_condition, what="final fit on the friction curve"
    )
    est.update(_estimates(fit, gear_ratio))
    ordered = {k: est[k] for k in _UNITS if k in est}
    sample = _decimate(idx)
    return FrictionIdentification(
        "constant-velocity",
        terms,
        ordered,
        fit.condition_number,
        fit.residual_rms,
        fit.n,
        gear_ratio,
        kin.cutoff_hz,
        min_speed,
        segments=segs,
        curve_speed=cv_a,
        curve_friction=cf_a,
        sample_speed=kin.v[sample],
        sample_friction=tau[sample],
        gravity_condition_number=gcond,
        gravity_residual_rms=grms,
    )
