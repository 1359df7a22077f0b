"""The identification's vocabulary and settings: terms, methods, thresholds (Sec. 5.3).

Plain Python, so that the command line can offer them without importing numpy or scipy.
"""

from __future__ import annotations

from collections.abc import Sequence

from flexobs.errors import InputError, ParameterError

__all__ = [
    "TERMS",
    "METHODS",
    "FRICTION_TERMS",
    "DEFAULT_TERMS",
    "DEFAULT_CUTOFF_HZ",
    "FILTER_ORDER",
    "MIN_SPEED_FRACTION",
    "MAX_CONDITION",
    "MIN_GRAVITY_SWEEP",
    "SEGMENT_TOLERANCE",
    "SPEED_GROUP_TOLERANCE",
    "IdentificationError",
    "parse_terms",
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
