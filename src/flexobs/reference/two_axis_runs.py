"""Runs of the two-axis scenario (issue 18): the two-axis plant under the excitation (multisine
on axis 2, the seeded sweep on axis 3), then any observer over the recorded signals, the LPV
observer on its 10 ms schedule from the encoder q3m."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flexobs.constants import TS
from flexobs.errors import ParameterError
from flexobs.reference.excitation import Excitation
from flexobs.reference.lpv_observer import LPVObserver
from flexobs.reference.observer import DisturbanceObserver
from flexobs.reference.runs import ObserverRun, PlantRun, n_ticks
from flexobs.reference.two_axis_plant import TwoAxisPlant

if TYPE_CHECKING:  # scipy-free at run time
    from flexobs.design.disturbance import DisturbanceObserverDesign

__all__ = ["TwoAxisRun", "run_two_axis_plant", "run_lpv_observer"]


@dataclass
class TwoAxisRun(PlantRun):
    """PlantRun plus the axis-3 drive's signals at the ticks."""

    Iref3: np.ndarray
    q3m: np.ndarray
    dq3m: np.ndarray


def run_two_axis_plant(
    plant: TwoAxisPlant, *, stop_time: float = 4.0, excitation: Excitation | None = None
) -> TwoAxisRun:
    """Run ``plant`` over ``stop_time`` with Iref2 and Iref3 of ``excitation``."""
    K = n_ticks(stop_time)
    ex = excitation or Excitation()
    ks = np.arange(K)
    iref2, iref3 = ex.current(ks), ex.current3(ks)
    X = np.zeros((K, 8))
    y, y3, tau_f = np.zeros(K), np.zeros(K), np.zeros(K)
    s = plant.initial_state()
    m = len(s.x)
    for k in range(K):
        X[k, :m] = s.x
        y[k] = plant.encoder(s)
        y3[k] = plant.encoder3(s)
        tau_f[k] = plant.motor_friction(float(s.x[2]))
        plant.update(s, float(iref2[k]), float(iref3[k]))
    t = ks * TS
    cols = [X[:, i] for i in (0, 1, 2, 3, 4, 5)]
    return TwoAxisRun(t, iref2, y, *cols, tau_f, iref3, y3, X[:, 6])


def run_lpv_observer(
    observer: LPVObserver,
    Iref2: np.ndarray,
    q2m: np.ndarray,
    q3m: np.ndarray,
    disturbance: DisturbanceObserverDesign | None = None,
    tau_pred: np.ndarray | None = None,
) -> ObserverRun:
    """Run an LPV observer over recorded Iref2, q2m and q3m; with ``disturbance`` (a DO
    designed at q0, not scheduled) its d_hat closes the outer loop as in ``run_observer``:
    d_hat(k) from the DO's state, then the observer's tick, then the DO's update with e(k).
    ``tau_pred``: the Observer's predictable-torque input per tick (default 0)."""
    K = len(Iref2)
    if not (len(q2m) == K and len(q3m) == K and (tau_pred is None or len(tau_pred) == K)):
        raise ParameterError("Iref2, q2m, q3m (and tau_pred) must have the same length")
    s = observer.initial_state()
    do = None
    if disturbance is not None:
        do = DisturbanceObserver(disturbance.A, disturbance.B, disturbance.C)
        z = do.initial_state()
    Xh = np.zeros((K, observer.n))
    yh, e, dh = np.zeros(K), np.zeros(K), np.zeros(K)
    for k in range(K):
        Xh[k] = s.x_hat
        yh[k] = observer.output_estimate(s)
        d = do.output(z) if do is not None else 0.0
        dh[k] = d
        tp = 0.0 if tau_pred is None else float(tau_pred[k])
        e[k] = observer.step(s, k, float(Iref2[k]), float(q2m[k]), float(q3m[k]), d, tp)
        if do is not None:
            z = do.update(z, e[k])
    return ObserverRun(Xh[:, observer.dq2_index], yh, e, dh, Xh)
