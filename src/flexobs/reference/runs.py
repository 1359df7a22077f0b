"""Closed-loop runs of the reference: one plant run serves every observer (``run_plant`` then
``run_observer``), since the observers do not act on the plant; ``simulate`` wires all four."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flexobs.constants import FIT_START, TS
from flexobs.errors import ParameterError
from flexobs.memory import check_fits
from flexobs.model.metrics import fit_percent
from flexobs.model.params import PlantParams
from flexobs.reference.excitation import Excitation, ExcitationConfig
from flexobs.reference.observer import DisturbanceObserver, Observer
from flexobs.reference.plant import Plant

if TYPE_CHECKING:
    from flexobs.design import ObserverDesign


@dataclass
class PlantRun:
    """Signals at the ticks k = 0..K-1 (truth at t_k, encoder reading q2m at t_k)."""

    t: np.ndarray
    Iref2: np.ndarray
    q2m: np.ndarray
    dq2: np.ndarray
    dq3: np.ndarray
    dq2m: np.ndarray
    q2: np.ndarray
    q3: np.ndarray
    q2m_true: np.ndarray
    tau_f: np.ndarray


@dataclass
class ObserverRun:
    dq2_hat: np.ndarray
    q2m_hat: np.ndarray
    e: np.ndarray
    d_hat: np.ndarray
    x_hat: np.ndarray  # (K, n)

    def fit(self, plant: PlantRun, start: float = FIT_START) -> float:
        k0 = int(round(start / TS))
        return fit_percent(plant.dq2[k0:], self.dq2_hat[k0:])


#: float64 values per tick a reference run holds at its peak: the plant run (state 6, encoder,
#: friction, current, time), one observer run (x_hat, n <= 12, and 4 signals) and the fit's
#: temporaries; the excitation's temporaries (~16 per tick) are freed before the plant runs
VALUES_PER_TICK = 24


def n_ticks(stop_time: float) -> int:
    """Ticks in [0, stop_time): ParameterError unless a positive whole number of ticks, and
    ResourceError if a reference run that long would not fit in memory."""
    k = stop_time / TS if math.isfinite(stop_time) else math.nan
    if not (math.isfinite(k) and stop_time > 0 and abs(k - round(k)) < max(1e-9, 1e-12 * k)):
        raise ParameterError(f"stop time {stop_time} s must be a positive multiple of Ts = {TS}")
    n = int(round(k))
    check_memory(n, f"a reference run of {stop_time:g} s ({n} ticks)")
    return n


def check_memory(n: int, what: str) -> None:
    """ResourceError unless a run of ``n`` ticks fits in memory (before it allocates)."""
    check_fits(8.0 * n * VALUES_PER_TICK, what)


def run_position_loop(
    plant: Plant,
    r: np.ndarray,
    dr: np.ndarray,
    ar: np.ndarray,
    *,
    inertia: float,
    kp: float,
    kd: float,
    Kt: float,
    torque_ff: Callable[[float], float] | None = None,
    dither: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A PD position loop on the motor encoder around the plant, at the tick (Sec. 5.3's
    constant-speed experiments; the robot trajectories).

    I(k) = (J a_ref + Kp (r - y) + Kd (dr - dy) [+ torque_ff(y)]) / Kt [+ dither(k)], with y the
    encoder reading, dy its backward difference and r, dr, a_ref the motor-side reference.
    Returns the currents, the encoder readings and the plant states x(t_k) (K x 6).
    """
    K = len(r)
    u = np.zeros(K)
    y_log = np.zeros(K)
    X = np.zeros((K, 6))
    s = plant.initial_state()
    y_prev = plant.encoder(s)
    for k in range(K):
        y = plant.encoder(s)
        dy = (y - y_prev) / TS
        fb = inertia * ar[k] + kp * (r[k] - y) + kd * (dr[k] - dy)
        if torque_ff is not None:
            fb += torque_ff(y)
        uk = fb / Kt
        if dither is not None:
            uk = uk + dither[k]
        u[k], y_log[k], X[k] = uk, y, s.x
        plant.update(s, float(uk))
        y_prev = y
    return u, y_log, X


def run_plant(
    plant: Plant,
    iref2: np.ndarray | None = None,
    *,
    stop_time: float = 4.0,
    excitation: Excitation | None = None,
) -> PlantRun:
    """Run the plant over ``stop_time`` with Iref2 from ``iref2`` or the ``excitation``."""
    if iref2 is None:
        K = n_ticks(stop_time)  # checks the memory the run needs
        iref2 = (excitation or Excitation()).current(np.arange(K))
    else:
        K = len(iref2)
        check_memory(K, f"a reference run of {K} ticks")
    iref2 = np.asarray(iref2, dtype=float)
    if not np.all(np.isfinite(iref2)):
        raise ParameterError("Iref2 contains NaN or inf")
    X = np.zeros((K, 6))
    y = np.zeros(K)
    tau_f = np.zeros(K)
    s = plant.initial_state()
    for k in range(K):
        X[k] = s.x
        y[k] = plant.encoder(s)
        tau_f[k] = plant.motor_friction(float(s.x[2]))
        plant.update(s, float(iref2[k]))
    t = np.arange(K) * TS
    return PlantRun(t, iref2, y, X[:, 0], X[:, 1], X[:, 2], X[:, 3], X[:, 4], X[:, 5], tau_f)


def run_observer(
    design: ObserverDesign,
    Iref2: np.ndarray,
    q2m: np.ndarray,
    tau_pred: np.ndarray | None = None,
) -> ObserverRun:
    """Run observer (and its DO when the design has one) over recorded Iref2 and q2m."""
    obs = Observer(design)
    K = len(Iref2)
    tp = np.zeros(K) if tau_pred is None else np.asarray(tau_pred, dtype=float)
    do = None
    if design.disturbance is not None:
        dd = design.disturbance
        do = DisturbanceObserver(dd.A, dd.B, dd.C)
        z = do.initial_state()
    s = obs.initial_state()
    n = design.n
    Xh = np.zeros((K, n))
    yh = np.zeros(K)
    e = np.zeros(K)
    dh = np.zeros(K)
    for k in range(K):
        Xh[k] = s.x_hat
        yh[k] = obs.output_estimate(s)
        d = do.output(z) if do is not None else 0.0
        dh[k] = d
        e[k] = obs.update(s, float(Iref2[k]), float(q2m[k]), float(tp[k]), d)
        if do is not None:
            z = do.update(z, e[k])
    return ObserverRun(Xh[:, obs.dq2_index], yh, e, dh, Xh)


def simulate(
    design: ObserverDesign,
    plant_params: PlantParams | None = None,
    *,
    stop_time: float = 4.0,
    excitation: ExcitationConfig | None = None,
    encoder_bits: int = 20,
    noise_std: float = 0.0,
    seed: int = 0,
) -> tuple[PlantRun, ObserverRun]:
    """The monolithic closed loop: excitation -> plant -> observer <-> DO."""
    plant = Plant(
        plant_params or design.params, encoder_bits=encoder_bits, noise_std=noise_std, seed=seed
    )
    pr = run_plant(plant, stop_time=stop_time, excitation=Excitation(excitation))
    return pr, run_observer(design, pr.Iref2, pr.q2m)
