"""A design as flat scalar parameters of the Observer and DisturbanceObserver FMUs
(ARCHITECTURE Sec. 4).

SSP 1.0 .ssv files and FMI 2 have no arrays, so matrices become 1-based scalar names
(``Phi[i,j]``, ``L[i]``, ...) sized for the largest model; entries beyond the order are zero.
"""

from __future__ import annotations

import numpy as np

from flexobs.design import ObserverDesign
from flexobs.design.disturbance import DO_STATES_MAX

__all__ = ["N_MAX", "N_DO_MAX", "observer_parameters", "disturbance_parameters"]

#: Largest observer order and largest DO order (n + m <= 9: m <= 2 on every model, m = 3 on
#: n <= 6; the 7-state DO is infeasible anyway).
N_MAX = 7
N_DO_MAX = DO_STATES_MAX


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
    out["g_sin22"] = p.g_sin22
    out["g_cos22"] = p.g_cos22
    out["Ntr2"] = p.Ntr2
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
