"""The LPV observer (issue 18; the paper's future work 1, "updating the matrices every 10 ms"):
the Observer of ARCHITECTURE Sec. 3 whose Phi, Gamma1, Gamma2, Gamma_d, Gamma_p and L switch,
every ``SCHEDULE_TICKS`` ticks, to those designed for the current link-3 angle, plus the measured
motor-3 end of the 6-state model's link-3 spring (``flexobs.design.lpv.anchor_inputs``):

    x(k+1) = [the Observer's update] + (Gamma_w thetabar(k) + Gamma_v dtheta(k))
    theta(k) = q3m(k)/Ntr3,  dtheta(k) = (theta(k) - theta(k-1))/Ts,
    thetabar(k) = theta(k) + 0.5 (theta(k) - theta(k-1))   (the tick's mean of a ramp)

added last to each row, theta(-1) = 0 (the plant starts at rest at q0).

Schedule at tick k (k a multiple of 25, 10 ms; before the tick's update, with the tick's
inputs): q3 = q3m(k) / Ntr3, then each entry of the packed table (``pack_order``) is interpolated
over the q3 grid of ``ScheduleGrid`` (linear, or nearest-neighbour) in the order of operations
below, which a C twin repeats to the bit; outside the grid the end point's design holds. The
designs themselves come from ``flexobs.design.lpv`` (offline, in Python).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from flexobs.constants import TS
from flexobs.errors import ParameterError
from flexobs.packed import unpack
from flexobs.reference.observer import Observer, ObserverState
from flexobs.reference.schedule import (
    INTERPOLATIONS,
    LPV_TABLES,
    POINTS_MAX,
    SCHEDULE_TICKS,
    VECTORS,
    ScheduleGrid,
    lpv_table_shapes,
    pack_order,
)

if TYPE_CHECKING:  # scipy-free at run time, like observer.py
    from flexobs.design.lpv import LPVDesign

__all__ = [
    "SCHEDULE_TICKS",
    "ScheduleGrid",
    "LPVObserver",
    "LPVObserverState",
    "INTERPOLATIONS",
    "VECTORS",
    "LPV_TABLES",
    "lpv_table_shapes",
    "lpv_table_entries",
    "pack_order",
    "POINTS_MAX",
]


def lpv_table_entries(text: str) -> dict[str, float]:
    """The tables a value of ``lpv_tables`` carries, by entry: ``Phi_lpv[g,i,j]``,
    ``Gamma1_lpv[g,i]``, ... (1-based); ParameterError if the value is refused, as the C FMU
    refuses it (fmus/common/fmu_packed.c)."""
    out: dict[str, float] = {}
    for base, table in zip(LPV_TABLES, unpack(text, lpv_table_shapes(), "lpv_tables"), strict=True):
        for index, x in zip(itertools.product(*map(range, table.shape)), table.flat, strict=True):
            out[f"{base}_lpv[{','.join(str(i + 1) for i in index)}]"] = float(x)
    return out


@dataclass
class LPVObserverState(ObserverState):
    theta1: float = 0.0  # theta(k-1) = q3m(k-1)/Ntr3


class LPVObserver(Observer):
    """Observer with a schedule: ``schedule(q3m)`` at k % 25 == 0, before ``update``."""

    lpv: LPVDesign | None  # None: from_parameters

    def __init__(self, lpv: LPVDesign, method: str = "linear") -> None:
        if method not in INTERPOLATIONS:
            raise ParameterError(f"interpolation {method!r} must be one of {INTERPOLATIONS}")
        super().__init__(lpv.designs[0])
        self.lpv, self.method = lpv, method
        self.grid = lpv.grid
        self.Ntr3 = lpv.Ntr3
        self.table = [[float(v) for v in row] for row in lpv.table]
        self.q3 = math.nan  # the angle of the last schedule
        self.Gw, self.Gv = [0.0] * self.n, [0.0] * self.n

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> LPVObserver:
        """The LPV observer an Observer FMU runs with parameter values ``v`` (``lpv`` true;
        ``lpv_interpolation``, ``lpv_points``, ``lpv_q3_min``, ``lpv_q3_step``, ``Ntr3`` and the
        tables packed in ``lpv_tables``), refused as the C FMU refuses them; see
        ``Observer.from_parameters`` for why stored numbers, not a design."""
        obs = super().from_parameters(v)
        tables = lpv_table_entries(str(v["lpv_tables"]))
        assert isinstance(obs, cls)
        n = obs.n
        method = int(v["lpv_interpolation"])
        if method not in (0, 1):
            raise ParameterError(f"lpv_interpolation = {method} must be 0 (linear) or 1 (nearest)")
        count = int(v["lpv_points"])
        if not 2 <= count <= POINTS_MAX:
            raise ParameterError(f"lpv_points = {count} must lie in 2..{POINTS_MAX}")
        step = float(v["lpv_q3_step"])
        if not (math.isfinite(step) and step > 0.0):
            raise ParameterError(f"lpv_q3_step = {step} must be > 0 (the q3 grid must increase)")
        ntr3 = float(v["Ntr3"])
        if not (math.isfinite(ntr3) and ntr3 > 0.0):
            raise ParameterError(f"Ntr3 = {ntr3} must be positive")
        table = []
        for g in range(1, count + 1):
            for i in range(1, 8):
                for j in range(1, 8):
                    if (i > n or j > n) and float(tables[f"Phi_lpv[{g},{i},{j}]"]) != 0.0:
                        raise ParameterError(f"Phi_lpv[{g},{i},{j}] lies beyond n = {n}")
                for b in VECTORS:
                    if i > n and float(tables[f"{b}_lpv[{g},{i}]"]) != 0.0:
                        raise ParameterError(f"{b}_lpv[{g},{i}] lies beyond n = {n}")
            row = [
                float(tables[f"Phi_lpv[{g},{i + 1},{j + 1}]"]) for i in range(n) for j in range(n)
            ]
            for b in VECTORS:
                row += [float(tables[f"{b}_lpv[{g},{i + 1}]"]) for i in range(n)]
            table.append(row)
        obs.lpv, obs.method = None, INTERPOLATIONS[method]
        obs.grid = ScheduleGrid(float(v["lpv_q3_min"]), step, count)
        obs.Ntr3 = ntr3
        obs.table = table
        obs.q3 = math.nan
        obs.Gw, obs.Gv = [0.0] * n, [0.0] * n
        return obs

    def initial_state(self) -> LPVObserverState:
        return LPVObserverState([0.0] * self.n)

    def entries_at(self, q3: float) -> list[float]:
        """The packed matrices at q3 (the tables; a subclass may re-design exactly)."""
        return self.grid.interpolate(self.table, q3, self.method)

    def schedule(self, q3m: float) -> None:
        """Switch Phi, Gamma1, Gamma2, Gamma_d, Gamma_p and L to the design at q3m/Ntr3."""
        self.q3 = q3 = q3m / self.Ntr3
        v = self.entries_at(q3)
        n = self.n
        self.Phi = [v[i * n : (i + 1) * n] for i in range(n)]
        o = n * n
        self.G1, self.G2, self.Gd, self.Gp, self.L, self.Gw, self.Gv = (
            v[o + b * n : o + (b + 1) * n] for b in range(len(VECTORS))
        )

    def step(
        self,
        state: LPVObserverState,
        k: int,
        iref2: float,
        q2m: float,
        q3m: float,
        d_hat: float = 0.0,
        tau_pred: float = 0.0,
    ) -> float:
        """One tick: the schedule when k is a multiple of SCHEDULE_TICKS, then the update with
        the motor-3 anchor; returns e(k). ``tau_pred``: the Observer's input of that name."""
        if k % SCHEDULE_TICKS == 0:
            self.schedule(q3m)
        theta = q3m / self.Ntr3
        d = theta - state.theta1
        dtheta, thetabar = d / TS, theta + 0.5 * d
        e = self.update(state, iref2, q2m, tau_pred, d_hat)
        state.x_hat = [
            x + (gw * thetabar + gv * dtheta)
            for x, gw, gv in zip(state.x_hat, self.Gw, self.Gv, strict=True)
        ]
        state.theta1 = theta
        return e
