"""Why a robot row (paper Tables 10-13) differs: numbers, not words.

* ``unmodelled_reason``: the row's robot has effects that no observer model holds (a Stribeck
  bump, link-side Coulomb friction, an encoder's quantisation and noise; experiments/robot.toml).
  Each is removed in turn -- the row's recorded current replayed on a robot without it -- and
  the row re-run on the numpy reference, which gives the FMUs' result bit for bit; the effect
  whose removal raises the fit most is the row's reason.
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

__all__ = ["Reason", "row_fit", "unmodelled_reason", "design_contrast", "motor_sensitivity"]

#: (what, plant changes): the robot's effects that no observer model holds
UNMODELLED: tuple[tuple[str, dict[str, float | int]], ...] = (
    ("the Stribeck bump (beta_s22 = {beta_s22:g} N m)", {"beta_s22": 0.0}),
    ("the link Coulomb friction (beta_lc22 = {beta_lc22:g} N m)", {"beta_lc22": 0.0}),
    ("the encoder's quantisation and noise", {"encoder_bits": 0, "noise_std": 0.0}),
)


@dataclass(frozen=True)
class Reason:
    """The fit of a row on the reference, and without its largest unmodelled effect."""

    what: str
    fit: float
    fit_without: float

    def sentence(self, label: str) -> str:
        return (
            f"{label}: {self.what} is in no observer model; without it the fit is "
            f"{self.fit_without:.1f} % instead of {self.fit:.1f} %"
        )


def _design(run: Run):
    from flexobs.design import design_observer
    from flexobs.ssp.parameters import get_params

    i = run.inputs
    on = get_params(i["design"] if i["design"] is not None else i["params"])
    overrides = {k: float(v) for k, v in i["observer"].items() if k in ("g_sin22", "g_cos22")}
    return design_observer(
        run.variant, on.replace(**overrides) if overrides else on, **run.design_options()
    )


def row_fit(run: Run, changes: Mapping[str, float | int] | None = None) -> float:
    """The run's fit on the numpy reference, its robot's plant options changed by ``changes``
    (the recorded current of the run's trajectory replayed on the changed robot, as the SSP
    replays it on the robot)."""
    from flexobs.model.metrics import fit_percent
    from flexobs.reference import run_observer

    plant = _plant(run, tuple(sorted((changes or {}).items())))
    obs = run_observer(_design(run), plant.Iref2, plant.q2m)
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
        _PLANTS[key] = run_plant(Plant(run.plant_params(), **opts), _TRAJECTORIES[tk])
    return _PLANTS[key]


def unmodelled_reason(run: Run) -> Reason:
    """The unmodelled effect whose removal raises the run's fit most (module docstring)."""
    po = run.plant_overrides()
    fit = row_fit(run)
    best: tuple[float, str] | None = None
    for what, changes in UNMODELLED:
        if all(po.get(k, 0) == v for k, v in changes.items()):
            continue  # the robot has no such effect
        f = row_fit(run, changes)
        if best is None or f > best[0]:
            best = (f, what.format(**{k: po.get(k, 0.0) for k in ("beta_s22", "beta_lc22")}))
    if best is None:
        return Reason("no unmodelled effect", fit, fit)
    return Reason(best[1], fit, best[0])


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
    return f"dq2_hat's sensitivity to a motor-side disturbance {sn:.2g} -> {si:.2g} rad/s per A"
