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

Pure numerics (ARCHITECTURE Sec. 7): no files, no printing; bad data raise ``IdentificationError``
(an ``InputError``), bad settings ``ParameterError``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexobs.errors import ParameterError
from flexobs.identify.signals import (
    Kinematics,
    LeastSquaresFit,
    Segment,
    detect_segments,
    filtered_kinematics,
    least_squares,
    speed_groups,
)
from flexobs.identify.terms import (
    DEFAULT_CUTOFF_HZ,
    FRICTION_TERMS,
    MAX_CONDITION,
    METHODS,
    MIN_GRAVITY_SWEEP,
    MIN_SPEED_FRACTION,
    SEGMENT_TOLERANCE,
    IdentificationError,
    parse_terms,
)

__all__ = [
    "Estimate",
    "FrictionIdentification",
    "friction_torque",
    "identify",
]

# --------------------------------------------------------------------------------- models


def friction_torque(v: np.ndarray | float, beta_m: float, beta_c: float) -> np.ndarray:
    """F = beta_c atan(v) + beta_m v [N m] at motor speed v [rad/s] (Sec. 5.1, Eq. (26))."""
    v = np.asarray(v, dtype=float)
    return beta_c * np.arctan(v) + beta_m * v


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


def _result(
    method: str,
    terms: Sequence[str],
    estimates: dict[str, Estimate],
    fit: LeastSquaresFit,
    gear_ratio: float,
    kin: Kinematics,
    min_speed: float,
    **extra: Any,
) -> FrictionIdentification:
    """The result of either method from its final fit (``extra``: the method's own data)."""
    return FrictionIdentification(
        method,
        tuple(terms),
        estimates,
        fit.condition_number,
        fit.residual_rms,
        fit.n,
        gear_ratio,
        kin.cutoff_hz,
        min_speed,
        **extra,
    )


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
    return _result(
        "regression",
        terms,
        est,
        fit,
        gear_ratio,
        kin,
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
    groups = speed_groups(segs)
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
    return _result(
        "constant-velocity",
        terms,
        ordered,
        fit,
        gear_ratio,
        kin,
        min_speed,
        segments=segs,
        curve_speed=cv_a,
        curve_friction=cf_a,
        sample_speed=kin.v[sample],
        sample_friction=tau[sample],
        gravity_condition_number=gcond,
        gravity_residual_rms=grms,
    )
