"""What an exported observer is made of: a design's numbers, flattened for the C generator.

``from_design`` takes an ``ObserverDesign`` (the observer of ARCHITECTURE Sec. 3 with its DO),
``from_lpv`` an ``LPVDesign`` and the DO designed at q0 (``+do+lpv``, as
``flexobs.ssp.simulation`` runs it). The numbers are the very floats the numpy reference runs
(``reference.Observer``, ``reference.lpv_observer.LPVObserver``), so the C tables built from
them give the reference's bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from flexobs.errors import DesignError
from flexobs.model.variants import Variant

if TYPE_CHECKING:
    from flexobs.design import ObserverDesign
    from flexobs.design.disturbance import DisturbanceObserverDesign
    from flexobs.design.lpv import LPVDesign

__all__ = ["ExportDesign", "LPVTables", "from_design", "from_lpv"]


@dataclass(frozen=True)
class LPVTables:
    """The LPV schedule (issue 18): the q3 grid, Ntr3 and one packed row per grid point
    (``reference.lpv_observer.pack_order``: Phi row by row, Gamma1, Gamma2, Gamma_d, Gamma_p,
    L, Gamma_w, Gamma_v)."""

    q3_min: float
    q3_step: float
    Ntr3: float
    table: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class ExportDesign:
    """One observer (and its DO) as plain floats: x(k+1) = Phi x + G1 u(k-1) + G2 u(k-2)
    + Gd (d_hat - Cw atan(v)) + Gp tau_pred + L e (Eqs. (19), (27))."""

    variant: Variant
    Phi: tuple[tuple[float, ...], ...]
    Gamma1: tuple[float, ...]
    Gamma2: tuple[float, ...]
    Gamma_d: tuple[float, ...]
    Gamma_p: tuple[float, ...]
    C: tuple[float, ...]
    L: tuple[float, ...]
    comp_index: int  # 0-based index of dq2m in x
    Cw: float
    g_sin22: float
    g_cos22: float
    Ntr2: float
    do_A: tuple[tuple[float, ...], ...] | None = None
    do_B: tuple[float, ...] | None = None
    do_C: tuple[float, ...] | None = None
    lpv: LPVTables | None = None
    #: what it was made from (the reference runs it): an ObserverDesign, or (LPVDesign, DO)
    source: Any = field(default=None, compare=False, repr=False)

    @property
    def n(self) -> int:
        return len(self.C)

    @property
    def n_do(self) -> int:
        return 0 if self.do_B is None else len(self.do_B)

    def check_finite(self) -> None:
        """DesignError unless every number is finite (a C literal of a NaN is no design)."""
        values = [*self.Gamma1, *self.Gamma2, *self.Gamma_d, *self.Gamma_p, *self.C, *self.L]
        values += [v for row in self.Phi for v in row]
        values += [self.Cw, self.g_sin22, self.g_cos22, self.Ntr2]
        if self.do_B is not None and self.do_A is not None and self.do_C is not None:
            values += [*self.do_B, *self.do_C, *(v for row in self.do_A for v in row)]
        if self.lpv is not None:
            values += [self.lpv.q3_min, self.lpv.q3_step, self.lpv.Ntr3]
            values += [v for row in self.lpv.table for v in row]
        if not all(math.isfinite(v) for v in values):
            raise DesignError(f"{self.variant}: the design holds a NaN or inf: nothing to export")


def _vec(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def _mat(M) -> tuple[tuple[float, ...], ...]:
    return tuple(_vec(row) for row in M)


def _do_fields(dd: DisturbanceObserverDesign | None) -> dict:
    if dd is None:
        return {}
    import numpy as np

    return {
        "do_A": _mat(np.atleast_2d(dd.A)),
        "do_B": _vec(np.ravel(dd.B)),
        "do_C": _vec(np.ravel(dd.C)),
    }


def from_design(d: ObserverDesign) -> ExportDesign:
    """The export of a fixed design (any variant without +lpv)."""
    dm, p = d.dm, d.params
    out = ExportDesign(
        variant=d.variant,
        Phi=_mat(dm.Phi),
        Gamma1=_vec(dm.Gamma1),
        Gamma2=_vec(dm.Gamma2),
        Gamma_d=_vec(dm.Gamma_d),
        Gamma_p=_vec(dm.Gamma_p),
        C=_vec(dm.C),
        L=_vec(d.L),
        comp_index=d.comp_index,
        Cw=float(d.Cw),
        g_sin22=float(p.g_sin22),
        g_cos22=float(p.g_cos22),
        Ntr2=float(p.Ntr2),
        **_do_fields(d.disturbance),
        source=d,
    )
    out.check_finite()
    return out


def from_lpv(lpv: LPVDesign, do: DisturbanceObserverDesign | None = None) -> ExportDesign:
    """The export of an LPV design; ``do``: the DO designed at q0 for ``+do+lpv``. Phi ... L
    are those of the first grid point (what ``LPVObserver`` starts with); the first tick's
    schedule replaces them before they are used."""
    base = from_design(lpv.designs[0])
    variant = Variant(
        base.variant.n,
        base.variant.kind,
        base.variant.coulomb,
        do is not None,
        True,
        base.variant.coulomb_encoder,
    )
    tables = LPVTables(
        float(lpv.grid.q3_min),
        float(lpv.grid.step),
        float(lpv.Ntr3),
        tuple(_vec(row) for row in lpv.table),
    )
    fields = {k: getattr(base, k) for k in ExportDesign.__dataclass_fields__}
    fields.update(variant=variant, lpv=tables, source=(lpv, do), **_do_fields(do))
    out = ExportDesign(**fields)
    out.check_finite()
    return out
