"""The LPV observer's schedule (issue 18; ARCHITECTURE Sec. 3): the q3 grid its tables are
designed on, where a scheduling angle falls in it and how one packed table row is laid out. The
design (``flexobs.design.lpv``) and the reference observer (``flexobs.reference.lpv_observer``)
both need it, so it lives below both; plain Python, like the observer that runs in pythonfmu."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from flexobs.errors import ParameterError

__all__ = [
    "SCHEDULE_TICKS",
    "POINTS_MAX",
    "INTERPOLATIONS",
    "VECTORS",
    "LPV_TABLES",
    "N_MAX",
    "lpv_table_shapes",
    "pack_order",
    "ScheduleGrid",
]

#: 10 ms of 400 us ticks: the schedule clock's period in ticks
SCHEDULE_TICKS = 25
#: grid points the Observer FMU holds (fmus/observer/model.c GMAX; design.fmu_parameters)
POINTS_MAX = 33

INTERPOLATIONS = ("linear", "nearest")


#: the packed vectors after Phi, in table order
VECTORS = ("Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "L", "Gamma_w", "Gamma_v")


#: the Observer FMU's LPV tables, in the order its String parameter ``lpv_tables`` packs them
#: (fmus/observer/description.toml, flexobs.packed): Phi_lpv[g,i,j], then each vector's
LPV_TABLES = ("Phi", *VECTORS)
N_MAX = 7  # the Observer FMU's largest model


def lpv_table_shapes() -> list[tuple[int, ...]]:
    """The shapes of the packed tables: (33, 7, 7) for Phi_lpv, (33, 7) for each vector's."""
    return [(POINTS_MAX, N_MAX, N_MAX)] + [(POINTS_MAX, N_MAX)] * len(VECTORS)


def pack_order(n: int) -> list[str]:
    """Names of the packed entries of one grid point: Phi row by row, then Gamma1, Gamma2,
    Gamma_d, Gamma_p, L, Gamma_w and Gamma_v (1-based, the Observer FMU's names)."""
    names = [f"Phi[{i + 1},{j + 1}]" for i in range(n) for j in range(n)]
    for b in VECTORS:
        names += [f"{b}[{i + 1}]" for i in range(n)]
    return names


@dataclass(frozen=True)
class ScheduleGrid:
    """Equally spaced link-3 angles q3_min + i step, i = 0..count-1 [rad] (relative to q0)."""

    q3_min: float
    step: float
    count: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.q3_min) and math.isfinite(self.step) and self.step > 0):
            raise ParameterError(f"schedule grid needs a finite q3_min and step > 0, got {self}")
        if not (int(self.count) == self.count and self.count >= 2):
            raise ParameterError(f"schedule grid needs at least 2 points, got {self.count}")

    @classmethod
    def symmetric(cls, span: float, step: float) -> ScheduleGrid:
        """The grid -span..+span [rad] (span a whole number of steps)."""
        m = span / step
        if not (math.isfinite(m) and m >= 1 and abs(m - round(m)) < 1e-9):
            raise ParameterError(f"grid span {span} rad must be a whole number >= 1 of steps")
        return cls(-round(m) * step, step, 2 * round(m) + 1)

    @property
    def points(self) -> list[float]:
        return [self.q3_min + i * self.step for i in range(self.count)]

    def locate(self, q3: float, method: str) -> tuple[int, float]:
        """(i, w): the value at q3 is row i + w (row i+1 - row i); w = 0 for nearest."""
        if not math.isfinite(q3):
            raise ParameterError(f"scheduling angle q3 = {q3} is not finite")
        pos = (q3 - self.q3_min) / self.step
        last = self.count - 1
        if pos < 0.0:
            pos = 0.0
        if pos > last:
            pos = float(last)
        if method == "nearest":
            return int(math.floor(pos + 0.5)), 0.0
        i = int(math.floor(pos))
        if i > last - 1:
            i = last - 1
        return i, pos - i

    def interpolate(self, table: Sequence[Sequence[float]], q3: float, method: str) -> list[float]:
        """The packed entries at q3 from ``table[i]`` (one row per grid point)."""
        i, w = self.locate(q3, method)
        a = table[i]
        if method == "nearest":
            return list(a)
        b = table[i + 1]
        return [ai + w * (bi - ai) for ai, bi in zip(a, b, strict=True)]
