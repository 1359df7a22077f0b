"""Why a robot row (paper Tables 10-13) differs: numbers, not words.

* ``unmodelled_reason``: the row's robot has effects that no observer model holds (a Stribeck
  bump, link-side Coulomb friction, an encoder's quantisation and noise; experiments/robot.toml)
  and one that the paper's observers hold only partly or not at all: the motor's nonlinear
  friction as a whole (Sec. 5: F = f_m(dq2m) + beta_m dq2m, of which every model has only the
  viscous part; Eq. (27)'s atan compensation or the DO of Sec. 5.2 must supply f_m). Each is
  removed in turn -- the row's recorded current replayed on a robot without it -- and the row
  re-run on the numpy reference, which gives the FMUs' result bit for bit; the effect whose
  removal raises the fit most is the row's reason, stated with how the observer handles the
  motor friction (its DO's order, bandwidth and noise gain, and the fit without the DO; or,
  without a DO, the fit with Eq. (27)'s compensation added and, where it is unstable, the
  spectral radius of that compensation's linearisation at rest, ``ObserverDesign.rest_radius``)
  and the largest single unmodelled effect beside it.
* ``design_contrast``: the designs of the "nominal data" and "identified data" columns, by the
  two numbers that decide them (issue 17): the DC sensitivity of dq2_hat to a motor-side
  disturbance, e1 (I - F)^-1 Gamma_d [rad/s per A], and the DO's choice and noise gain
  (``flexobs.design.disturbance``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.batch.spec import PLANT_OPTIONS, Run
from flexobs.constants import FIT_START, TS
from flexobs.model.params import PARAM_NAMES

__all__ = [
    "Reason",
    "row_fit",
    "unmodelled_reason",
    "friction_handling",
    "design_contrast",
    "motor_sensitivity",
    "slowest_pole_hz",
]

#: (what, plant changes): the robot's effects that no observer model holds
UNMODELLED: tuple[tuple[str, dict[str, float | int]], ...] = (
    ("the Stribeck bump (beta_s22 = {beta_s22:g} N m)", {"beta_s22": 0.0}),
    ("the link Coulomb friction (beta_lc22 = {beta_lc22:g} N m)", {"beta_lc22": 0.0}),
    ("the encoder's quantisation and noise", {"encoder_bits": 0, "noise_std": 0.0}),
)

#: the motor's nonlinear friction f_m as a whole (Coulomb atan and the Stribeck bump): the
#: observers' models hold only beta_m dq2m (Sec. 5), Eq. (27) or the DO must supply the rest
MOTOR_FRICTION: tuple[str, dict[str, float | int]] = (
    "the motor's nonlinear friction (Coulomb beta_c22 = {beta_c22:g} N m, Stribeck bump "
    "beta_s22 = {beta_s22:g} N m)",
    {"beta_c22": 0.0, "beta_s22": 0.0},
)


@dataclass(frozen=True)
class Reason:
    """The fit of a row on the reference, and without its largest unmodelled effect (``what``;
    ``handling``: how the observer meets the motor friction, with numbers; ``also``: the
    largest single unmodelled effect when ``what`` is the motor friction as a whole)."""

    what: str
    fit: float
    fit_without: float
    handling: str = ""
    also: tuple[str, float] | None = None

    def sentence(self, label: str) -> str:
        if self.handling:  # the motor friction: partly in some models, wholly in none
            text = f"{label}: {self.what} is not in this observer's model ({self.handling})"
        else:
            text = f"{label}: {self.what} is in no observer model"
        text += f"; without it the fit is {self.fit_without:.1f} % instead of {self.fit:.1f} %"
        if self.also is not None:
            text += f" (without {self.also[0]} alone {self.also[1]:.1f} %)"
        return text


def _design(run: Run, variant: str | None = None):
    from flexobs.design import design_observer
    from flexobs.ssp.parameters import get_params

    i = run.inputs
    on = get_params(i["design"] if i["design"] is not None else i["params"])
    overrides = {k: float(v) for k, v in i["observer"].items() if k in ("g_sin22", "g_cos22")}
    return design_observer(
        variant or run.variant,
        on.replace(**overrides) if overrides else on,
        **run.design_options(),
    )


def row_fit(
    run: Run, changes: Mapping[str, float | int] | None = None, *, variant: str | None = None
) -> float:
    """The run's fit on the numpy reference, its robot changed by ``changes`` (plant options
    such as ``beta_s22`` or physical parameters such as ``beta_c22``; the recorded current of
    the run's trajectory replayed on the changed robot, as the SSP replays it on the robot),
    with the run's observer or ``variant`` designed the same way."""
    from flexobs.model.metrics import fit_percent
    from flexobs.reference import run_observer

    plant = _plant(run, tuple(sorted((changes or {}).items())))
    obs = run_observer(_design(run, variant), plant.Iref2, plant.q2m)
    k0 = int(round(FIT_START / TS))
    return fit_percent(plant.dq2[k0:], obs.dq2_hat[k0:])


#: plant runs by (trajectory key, changes): the rows of one trajectory share them
_PLANTS: dict[tuple[Any, ...], Any] = {}
_TRAJECTORIES: dict[str, np.ndarray] = {}


def _plant(run: Run, changes: tuple[tuple[str, float | int], ...]) -> Any:
    from flexobs.batch.trajectory import trajectory_iref2
    from flexobs.reference import Plant, run_plant

    key = (run.trajectory_key, changes)
    if key not in _PLANTS:
        tk = str(run.trajectory_key)
        if tk not in _TRAJECTORIES:
            _TRAJECTORIES[tk] = trajectory_iref2(run)
        po = dict(run.plant_overrides())
        po.update(changes)
        opts = {k: po[k] for k in PLANT_OPTIONS if k in po}
        physical = {k: float(v) for k, v in changes if k in PARAM_NAMES}
        params = run.plant_params()
        if physical:
            params = params.replace(**physical)
        _PLANTS[key] = run_plant(Plant(params, **opts), _TRAJECTORIES[tk])
    return _PLANTS[key]


def _robot_values(run: Run) -> dict[str, float]:
    """The robot's values that the effects' descriptions name."""
    po = run.plant_overrides()
    values = {k: float(po.get(k, 0.0)) for k in ("beta_s22", "beta_lc22")}
    values["beta_c22"] = run.plant_params().beta_c22
    return values


def _present(run: Run, changes: Mapping[str, float | int]) -> bool:
    """Whether the run's robot has the effect that ``changes`` removes."""
    values = {**run.plant_overrides(), **_robot_values(run)}
    return any(values.get(k, 0) != v for k, v in changes.items())


def friction_handling(run: Run) -> str:
    """How the run's observer meets the motor's nonlinear friction, with the number that
    decides it: its DO's order and bandwidth (held there by the noise-gain bound,
    ``flexobs.design.disturbance``), or, where it has neither DO nor Eq. (27)'s compensation,
    the fit with that compensation added (Sec. 5.1)."""
    from flexobs.model.variants import Variant

    v = Variant.parse(run.variant)
    if v.do:
        do = _design(run).disturbance
        text = f"its DO, m={do.m} at {do.pole_hz:g} Hz (noise gain {do.noise_gain:.2f}), "
        text += f"estimates it only below {do.pole_hz:g} Hz"
        if do.rejected:
            m, f, g = do.rejected[0]
            text += f"; m={m} at {f:g} Hz is refused with noise gain {g:.3g}"
        inner = str(v.without_do())
        return text + f"; without a DO the fit is {row_fit(run, variant=inner):.1f} %"
    if v.coulomb:
        at = "the encoder's velocity" if v.coulomb_encoder else "the estimate"
        return f"Eq. (27) at {at} compensates its atan part only"
    comp = str(v.with_compensation("coulomb"))
    fit = row_fit(run, variant=comp)
    radius = _design(run, comp).rest_radius
    text = f"it has no friction model; with Eq. (27)'s Coulomb compensation the fit is {fit:.1f} %"
    if radius >= 1:
        text += f", its linearisation at rest being unstable (|eig| {radius:.4f})"
    return text


def unmodelled_reason(run: Run) -> Reason:
    """The unmodelled effect whose removal raises the run's fit most (module docstring)."""
    values = _robot_values(run)
    fit = row_fit(run)
    singles = [
        (row_fit(run, changes), what.format(**values))
        for what, changes in UNMODELLED
        if _present(run, changes)
    ]
    single = max(singles, default=None)
    what, changes = MOTOR_FRICTION
    if not _present(run, changes):
        if single is None:
            return Reason("no unmodelled effect", fit, fit)
        return Reason(single[1], fit, single[0])
    whole = row_fit(run, changes)
    if single is not None and single[0] >= whole:
        return Reason(single[1], fit, single[0])
    return Reason(
        what.format(**values),
        fit,
        whole,
        friction_handling(run),
        None if single is None else (single[1].split(" (")[0], single[0]),
    )


def motor_sensitivity(design: Any) -> float:
    """DC gain from a motor-side disturbance [A] to the dq2_hat error [rad/s] of the inner
    observer, e1 (I - F)^-1 Gamma_d with F = Phi - L C (the DO removes it only as fast as it
    tracks)."""
    dm = design.dm
    F = dm.Phi - np.outer(design.L, dm.C)
    return float(np.linalg.solve(np.eye(dm.n) - F, dm.Gamma_d)[dm.model.dq2_index])


def design_contrast(nominal: Run, identified: Run) -> str:
    """One clause on how the two columns' designs differ (module docstring): the DO's choice
    where the noise-gain bound changed it, else dq2_hat's sensitivity to a motor-side
    disturbance, else (the preset has no gains of its own for the model) the set alone."""
    from dataclasses import replace

    dn, di = _design(nominal), _design(identified)
    a, b = dn.disturbance, di.disturbance
    if a is not None and b is not None and (a.m, a.pole_hz) != (b.m, b.pole_hz):
        text = f"the DO is m={b.m} at {b.pole_hz:g} Hz instead of m={a.m} at {a.pole_hz:g} Hz"
        if b.rejected:
            m, f, g = b.rejected[0]
            text += f" (m={m}, {f:g} Hz refused: noise gain {g:.3g})"
        return text
    same_set = replace(identified, inputs={**identified.inputs, "preset": nominal.inputs["preset"]})
    if np.array_equal(_design(same_set).L, di.L):
        return "the identified preset has no gains of its own for this model: the set alone"
    sn, si = motor_sensitivity(dn), motor_sensitivity(di)
    if max(abs(sn), abs(si)) < 1e-9:  # rounding: a model state (5-state tau_ext) integrates it
        fa, fb = slowest_pole_hz(dn), slowest_pole_hz(di)
        return (
            "both designs reject a constant motor-side disturbance (a model state integrates "
            f"it); their slowest observer pole {fa:.3g} -> {fb:.3g} Hz"
        )
    return f"dq2_hat's sensitivity to a motor-side disturbance {sn:.2g} -> {si:.2g} rad/s per A"


def slowest_pole_hz(design: Any) -> float:
    """The slowest pole of the inner observer, |ln z| / (2 pi Ts) [Hz]."""
    return float(np.min(np.abs(np.log(design.poles.astype(complex)))) / (2 * np.pi * TS))
