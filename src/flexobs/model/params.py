"""Physical parameter sets of the two-axis (axes 2 and 3) elastic-joint robot, in SI units.

The names are those of the plant FMU's parameters (paper Eqs. (1)-(4), axis-3 motor braked):
inertia matrix ``M22 M23 M33`` [kg m^2] of links 2-3 at the pose q0, motor inertia ``Jm2``
[kg m^2], gear ratio ``Ntr2`` [-], torque constant ``Kt2`` [N m/A], joint stiffnesses ``K22 K33``
[N m/rad], link viscous friction ``beta_l22 beta_l33`` and joint damping ``beta_ml22 beta_ml33``
[N m s/rad], motor viscous friction ``beta_m22`` [N m s/rad] and Coulomb coefficient ``beta_c22``
[N m] of F = beta_c22*atan(dq2m) + beta_m22*dq2m (Sec. 5.1), and the link-2 gravity torque
g_sin22*sin(q2) + g_cos22*cos(q2) [N m].

The values are illustrative, not Comau's data: the paper publishes only the friction (Table 2).
``NOMINAL`` is the default set (docs/ARCHITECTURE.md Sec. 3); ``IDENTIFIED`` differs from it
by realistic identification errors (a few percent on inertias, 5-9 % on stiffness, 10-25 % on
damping, friction from the paper's Table 2 "method 1/2" spread; each value's reason is beside
it) and plays the real robot in the robot experiment (experiments/robot.toml).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from flexobs.errors import ParameterError

__all__ = [
    "PlantParams",
    "NOMINAL",
    "IDENTIFIED",
    "NAMED",
    "PARAM_NAMES",
    "coerce_finite_fields",
    "check_bounds",
    "check_seed",
    "check_speeds",
    "SEED_MAX",
]

#: seeds are the FMUs' Int32 parameter ``seed``: integers in 0..2**31-1 everywhere
SEED_MAX = 2**31 - 1


def coerce_finite_fields(obj: object) -> None:
    """Turn every field of the frozen dataclass ``obj`` into a float; ParameterError unless
    each is a finite number."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"parameter {f.name}={v!r} is not a number") from None
        if not math.isfinite(v):
            raise ParameterError(f"parameter {f.name}={v} is not finite")
        object.__setattr__(obj, f.name, v)


def check_bounds(
    obj: object, what: str, nonneg: Iterable[str] = (), positive: Iterable[str] = ()
) -> None:
    """ParameterError naming ``what`` unless the named fields are finite and >= 0 / > 0."""
    for name in nonneg:
        v = getattr(obj, name)
        if not (math.isfinite(v) and v >= 0):
            raise ParameterError(f"{what} parameter {name}={v} must be >= 0")
    for name in positive:
        v = getattr(obj, name)
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{what} parameter {name}={v} must be > 0")


def check_seed(seed: object, what: str) -> None:
    """ParameterError naming ``what`` unless ``seed`` is an integer in 0..SEED_MAX."""
    ok = isinstance(seed, (int, float)) and math.isfinite(seed) and int(seed) == seed
    if not (ok and 0 <= seed <= SEED_MAX):  # type: ignore[operator]
        raise ParameterError(f"{what} seed={seed} must be an integer in 0..{SEED_MAX} (Int32)")


def check_speeds(speeds: Iterable[float], what: str) -> tuple[float, ...]:
    """The speeds [rad/s] of a back-and-forth profile as floats; ParameterError naming
    ``what`` unless there is at least one and each is finite and > 0."""
    try:
        out = tuple(float(s) for s in speeds)
    except (TypeError, ValueError):
        out = ()
    if not out or any(not (math.isfinite(s) and s > 0) for s in out):
        raise ParameterError(f"{what} speeds must be positive rad/s, got {speeds}")
    return out


@dataclass(frozen=True)
class PlantParams:
    """One physical parameter set (SI units); validated on construction."""

    M22: float
    M23: float
    M33: float
    Jm2: float
    Ntr2: float
    Kt2: float
    K22: float
    K33: float
    beta_l22: float
    beta_l33: float
    beta_ml22: float
    beta_ml33: float
    beta_m22: float
    beta_c22: float
    g_sin22: float = 0.0
    g_cos22: float = 0.0

    def __post_init__(self) -> None:
        coerce_finite_fields(self)
        for name in ("M22", "M33", "Jm2", "Ntr2", "Kt2", "K22", "K33"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(
                    f"parameter {name}={getattr(self, name)} must be positive "
                    "(inertia, gear ratio, torque constant and stiffness are > 0)"
                )
        for name in ("beta_l22", "beta_l33", "beta_ml22", "beta_ml33", "beta_m22", "beta_c22"):
            if getattr(self, name) < 0.0:
                raise ParameterError(
                    f"parameter {name}={getattr(self, name)} must not be negative "
                    "(damping and friction dissipate energy)"
                )
        det = self.M22 * self.M33 - self.M23 * self.M23
        if det <= 0.0:
            raise ParameterError(
                f"inertia matrix M(q0)=[[{self.M22}, {self.M23}], [{self.M23}, {self.M33}]] "
                f"is not positive definite (det M = {det:.6g})"
            )

    @property
    def M(self) -> np.ndarray:
        """Link inertia matrix M(q0) of Eq. (4), symmetric by construction."""
        return np.array([[self.M22, self.M23], [self.M23, self.M33]])

    @property
    def Cw(self) -> float:
        """Coulomb coefficient in current units, Cw = beta_c(2,2)/Kt(2,2) (Eq. (27))."""
        return self.beta_c22 / self.Kt2

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def replace(self, **changes: float) -> PlantParams:
        unknown = sorted(set(changes) - set(PARAM_NAMES))
        if unknown:
            raise ParameterError(f"unknown parameter name(s): {', '.join(unknown)}")
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, values: Mapping[str, float], base: PlantParams | None = None) -> PlantParams:
        """Build a set from ``values``; names missing there come from ``base`` (if given)."""
        unknown = sorted(set(values) - set(PARAM_NAMES))
        if unknown:
            raise ParameterError(
                f"unknown parameter name(s): {', '.join(unknown)}; known: {', '.join(PARAM_NAMES)}"
            )
        merged = base.to_dict() if base is not None else {}
        merged.update(values)
        missing = [n for n in PARAM_NAMES if n not in merged and n not in ("g_sin22", "g_cos22")]
        if missing:
            raise ParameterError(f"missing parameter(s): {', '.join(missing)}")
        return cls(**merged)


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(PlantParams))

#: The default set; friction from the paper's Table 2 (averages); gravity off as in the
#: paper's simulation scenario (Sec. 6).
NOMINAL = PlantParams(
    M22=3.9675,
    M23=0.875,
    M33=0.875,
    Jm2=1.5e-4,
    Ntr2=120.0,
    Kt2=0.6,
    K22=8.0e4,
    K33=1.5e4,
    beta_l22=0.5,
    beta_l33=0.5,
    beta_ml22=10.0,
    beta_ml33=2.0,
    beta_m22=0.0080129,
    beta_c22=0.34342,
)

#: "Identified" set: plays the real robot, i.e. what an identification of the same arm would
#: give. It is an invention of this project (the paper publishes only friction, Table 2): each
#: value is NOMINAL changed by an error typical of how that parameter is identified, with the
#: source of the typical size beside it; the gear ratio is exact by construction and stays.
#: What the set does to the designs (issue 17, measured): the 6-state model's poles move from
#: 22.0/40.6 Hz to 22.2/38.0 Hz, and the DO loop's Pv(1) with Table 5/6 gains changes by
#: +1.3 % (6K) to -12 % (4L, 6L) -- the identified-data rows' differences come from the gains
#: of Tables 8/9, not from the set (the robot experiment's "identified set, Tab. 5/6 gains"
#: column).
IDENTIFIED = NOMINAL.replace(
    # link inertias from CAD/mass estimates, refined by a base-parameter regression: a few
    # percent (M22 +3.8 %, M33 +4.0 %); the coupling M23 is the least excited regressor (-5.1 %)
    M22=4.12,
    M23=0.83,
    M33=0.91,
    Jm2=1.56e-4,  # +4.0 %: motor + gearbox input inertia, datasheet spread of +-5 %
    Kt2=0.615,  # +2.5 %: a servo motor's torque-constant tolerance (datasheets: +-5 %)
    # joint stiffness from the identified resonances: the frequencies are good to ~3 %, the
    # inertias they divide by to ~4 %, so the stiffness to 5-10 % (K22 -6.9 %, K33 +8.7 %)
    K22=7.45e4,
    K33=1.63e4,
    # damping is identified worst, from the resonance peaks' widths: 10-25 %
    beta_l22=0.6,  # +20 %
    beta_l33=0.45,  # -10 %
    beta_ml22=8.5,  # -15 %
    beta_ml33=2.5,  # +25 %
    beta_m22=0.0081085,  # the paper's Table 2, method 1 (NOMINAL has the two methods' average)
    # Table 2 gives 0.27149 (method 1) and 0.41535 (method 2) N m: a value between the two
    beta_c22=0.37,
)

#: The parameter sets by name (``--params nominal``).
NAMED = {"nominal": NOMINAL, "identified": IDENTIFIED}
