"""A design as flat scalar parameters of the Observer and DisturbanceObserver FMUs
(ARCHITECTURE Sec. 4).

SSP 1.0 .ssv files and FMI 2 have no arrays, so matrices become 1-based scalar names
(``Phi[i,j]``, ``L[i]``, ...) sized for the largest model; entries beyond the order are zero.
"""

from __future__ import annotations

import numpy as np

from flexobs.design import ObserverDesign
from flexobs.design.disturbance import DO_STATES_MAX
from flexobs.design.lpv import DEFAULT_SPAN, DEFAULT_STEP, LPVDesign
from flexobs.errors import DesignError
from flexobs.model.two_link import NOMINAL_MOTOR3
from flexobs.packed import pack
from flexobs.reference.schedule import (
    INTERPOLATIONS,
    N_MAX,
    POINTS_MAX,
    VECTORS,
    ScheduleGrid,
    lpv_table_shapes,
)

__all__ = [
    "N_MAX",
    "N_DO_MAX",
    "LPV_POINTS_MAX",
    "observer_parameters",
    "lpv_observer_parameters",
    "lpv_off_parameters",
    "disturbance_parameters",
]

#: Largest observer order and largest DO order (n + m <= 9: m <= 2 on every model, m = 3 on
#: n <= 6; the 7-state DO is infeasible anyway); N_MAX is the schedule's table layout's.
N_DO_MAX = DO_STATES_MAX
#: Largest LPV grid the Observer FMU holds (fmus/observer/model.c GMAX, description.toml)
LPV_POINTS_MAX = POINTS_MAX


def _vector(name: str, v: np.ndarray, size: int) -> dict[str, float]:
    out = {f"{name}[{i + 1}]": 0.0 for i in range(size)}
    for i, x in enumerate(np.asarray(v, dtype=float)):
        out[f"{name}[{i + 1}]"] = float(x)
    return out


def _matrix(name: str, M: np.ndarray, size: int) -> dict[str, float]:
    out = {f"{name}[{i + 1},{j + 1}]": 0.0 for i in range(size) for j in range(size)}
    M = np.asarray(M, dtype=float)
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            out[f"{name}[{i + 1},{j + 1}]"] = float(M[i, j])
    return out


def observer_parameters(d: ObserverDesign) -> dict[str, float | int | bool]:
    """Parameters of the Observer FMU for design ``d`` (``comp_index`` is 1-based; the link-2
    velocity dq2 is state 1 in every model, so dq2_hat = x_hat[1])."""
    dm = d.dm
    p = d.params
    out: dict[str, float | int | bool] = {"n": d.n}
    out.update(_matrix("Phi", dm.Phi, N_MAX))
    for name, vec in (
        ("Gamma1", dm.Gamma1),
        ("Gamma2", dm.Gamma2),
        ("Gamma_d", dm.Gamma_d),
        ("Gamma_p", dm.Gamma_p),
        ("C", dm.C),
        ("L", d.L),
    ):
        out.update(_vector(name, vec, N_MAX))
    out["comp_index"] = d.comp_index + 1
    out["Cw"] = d.Cw
    out["coulomb"] = bool(d.variant.coulomb)
    out["coulomb_velocity"] = int(d.variant.coulomb_encoder)
    out["g_sin22"] = p.g_sin22
    out["g_cos22"] = p.g_cos22
    out["Ntr2"] = p.Ntr2
    # the schedule's switch too, so that this set overrides an LPV set bound before it (an
    # SSD binding +lpv, a run asking for the fixed design) instead of inheriting its tables
    out["lpv"] = False
    return out


def lpv_off_parameters() -> dict[str, float | int | bool]:
    """The LPV parameters of an Observer without a schedule (``lpv = false``; the FMU's start
    values): the default grid (``flexobs.design.lpv``), Ntr3 of the nominal axis-3 motor and
    zero tables, which an observer with lpv off never reads."""
    grid = ScheduleGrid.symmetric(DEFAULT_SPAN, DEFAULT_STEP)
    out: dict[str, float | int | bool] = {
        "lpv": False,
        "lpv_interpolation": 0,
        "lpv_points": grid.count,
        "lpv_q3_min": float(grid.q3_min),
        "lpv_q3_step": float(grid.step),
        "Ntr3": float(NOMINAL_MOTOR3.Ntr3),
        "lpv_tables": "",  # flexobs.packed: every table entry 0
    }
    return out


def lpv_observer_parameters(
    lpv: LPVDesign, interpolation: str = "linear"
) -> dict[str, float | int | bool]:
    """Parameters of the Observer FMU for the LPV design ``lpv`` (issue 18): the design nearest
    q0 as the matrices until the first schedule, ``lpv = true``, the grid and the tables
    ``Phi_lpv[g,i,j]``, ``Gamma1_lpv[g,i]``, ... (``g`` the 1-based grid point, the rows of
    ``lpv.table`` in ``pack_order``), zero beyond the order and beyond the grid's points, packed
    into the one String ``lpv_tables`` (flexobs.packed, issue 27: not 3,234 scalars)."""
    if interpolation not in INTERPOLATIONS:
        raise DesignError(f"interpolation {interpolation!r} must be one of {INTERPOLATIONS}")
    grid, n = lpv.grid, lpv.n
    if grid.count > LPV_POINTS_MAX:
        raise DesignError(
            f"an LPV grid of {grid.count} points exceeds the Observer FMU's {LPV_POINTS_MAX}"
        )
    points = np.asarray(grid.points)
    out = observer_parameters(lpv.designs[int(np.argmin(np.abs(points)))])
    out.update(
        {
            "lpv": True,
            "lpv_interpolation": INTERPOLATIONS.index(interpolation),
            "lpv_points": grid.count,
            "lpv_q3_min": float(grid.q3_min),
            "lpv_q3_step": float(grid.step),
            "Ntr3": float(lpv.Ntr3),
        }
    )
    table = np.zeros((LPV_POINTS_MAX, n * n + len(VECTORS) * n))
    table[: grid.count] = lpv.table
    tables = [np.zeros(shape) for shape in lpv_table_shapes()]  # Phi_lpv, then VECTORS'
    for g, row in enumerate(table):
        tables[0][g, :n, :n] = row[: n * n].reshape(n, n)
        for b in range(len(VECTORS)):
            tables[1 + b][g, :n] = row[n * n + b * n : n * n + (b + 1) * n]
    out["lpv_tables"] = pack(tables)
    return out


def disturbance_parameters(d: ObserverDesign) -> dict[str, float | int]:
    """Parameters of the DisturbanceObserver FMU; ``n_do = 0`` when the variant has no DO."""
    do = d.disturbance
    out: dict[str, float | int] = {"n_do": 0 if do is None else do.n_do}
    z = np.zeros((0, 0))
    empty = np.zeros(0)
    out.update(_matrix("A_do", z if do is None else do.A, N_DO_MAX))
    out.update(_vector("B_do", empty if do is None else do.B, N_DO_MAX))
    out.update(_vector("C_do", empty if do is None else do.C, N_DO_MAX))
    return out
