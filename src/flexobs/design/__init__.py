"""Observer and disturbance-observer design (paper Sec. 3, 5.2, 6.1; ARCHITECTURE Sec. 3).

``design_observer`` turns a variant name and a parameter set into everything an observer FMU
needs: the delayed-ZOH model, the gain L, the Coulomb compensation and, for ``+do``, the
disturbance observer's realisation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flexobs.constants import DELAY, TS
from flexobs.design.disturbance import DisturbanceObserverDesign, design_disturbance_observer
from flexobs.design.kalman import KALMAN_G_HINT, kalman_g, kalman_gain, measurement_variance
from flexobs.design.luenberger import POLE_PRESETS, luenberger_gain, pole_targets
from flexobs.errors import DesignError
from flexobs.model.discretize import DiscreteModel, discretize
from flexobs.model.models import build_model
from flexobs.model.params import PlantParams
from flexobs.model.variants import Variant

__all__ = ["ObserverDesign", "design_observer", "DisturbanceObserverDesign"]


@dataclass(frozen=True)
class ObserverDesign:
    """A designed observer: x(k+1) = Phi x + G1 u(k-1) + G2 u(k-2)
    + Gd (d_hat - comp Cw atan(x_i)) + Gp tau_pred + L e (ARCHITECTURE Sec. 3)."""

    variant: Variant
    params: PlantParams
    dm: DiscreteModel
    L: np.ndarray
    disturbance: DisturbanceObserverDesign | None
    G: np.ndarray | None = None  # Kalman: Q = G G^T
    R: float | None = None  # Kalman: measurement variance

    @property
    def n(self) -> int:
        return self.dm.n

    @property
    def comp_index(self) -> int:
        """0-based index of dq2m, whose velocity drives the Coulomb model (Eq. (27))."""
        return self.dm.model.dq2m_index

    @property
    def Cw(self) -> float:
        return self.params.Cw

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.dm.Phi - np.outer(self.L, self.dm.C))

    @property
    def rest_radius(self) -> float:
        """Spectral radius of the observer with Eq. (27)'s compensation linearised at rest,
        Phi - L C - Cw Gamma_d e_i^T (d/dv Cw atan(v) = Cw at v = 0; ARCHITECTURE Sec. 3).

        At rest the atan is a stiff viscous friction (slope beta_c22 per rad/s: a motor-side
        time constant Jm2/beta_c22 of about one tick), applied at x_hat_i(k) and held over the
        tick; the gain L is designed without it. Above 1 the compensated observer is unstable
        wherever dq2m stays near 0 (robot experiment: 7K 1.0097, 6L on the identified set with
        Table 8's poles 1.0014; the fits of those rows fall when the compensation is added).
        Evaluated at the encoder's velocity (``+coulomb-enc``) the compensation is an input, not
        part of the loop: the radius is then that of Phi - L C."""
        dm = self.dm
        F = dm.Phi - np.outer(self.L, dm.C)
        if not self.variant.coulomb_encoder:
            F = F - self.Cw * np.outer(dm.Gamma_d, np.eye(dm.n)[self.comp_index])
        return float(np.max(np.abs(np.linalg.eigvals(F))))


def design_observer(
    variant: Variant | str,
    params: PlantParams,
    *,
    poles_hz: Sequence[float] | None = None,
    preset: str = "simulation",
    kalman_G: np.ndarray | None = None,
    encoder_bits: int = 20,
    noise_std: float = 0.0,
    do_order: int | None = None,
    do_pole_hz: float | None = None,
    Ts: float = TS,
    delay: float = DELAY,
) -> ObserverDesign:
    """Design the observer ``variant`` on ``params``.

    Luenberger: pole rule on ``poles_hz`` or the preset (Table 5 "simulation", Table 8
    "identified"); 7-state needs explicit ``poles_hz``. Kalman: Q = G G^T with ``kalman_G`` or
    the preset, R from ``encoder_bits``/``noise_std``; 4-state needs an explicit G. ``+do``: the
    DO of Sec. 5.2 with ``do_order`` poles at ``do_pole_hz``; either left out is chosen from the
    noise gain, and a DO whose noise gain exceeds its bound is refused
    (``flexobs.design.disturbance``).
    """
    v = Variant.parse(variant) if isinstance(variant, str) else variant
    dm = discretize(build_model(v.n, params), Ts, delay)
    G = R = None
    if v.kind == "L":
        if poles_hz is None:
            table = POLE_PRESETS.get(preset)
            if table is None:
                raise DesignError(f"unknown pole preset {preset!r}; known: {sorted(POLE_PRESETS)}")
            if v.n not in table:
                raise DesignError(
                    f"the paper has no {v.n}-state Luenberger observer: give its pole "
                    "frequencies explicitly (--poles-hz)"
                )
            poles_hz = table[v.n]
        L = luenberger_gain(dm, pole_targets(v.n, poles_hz, Ts))
    else:
        if kalman_G is None:
            if v.n == 4:
                raise DesignError(
                    "the paper has no 4-state Kalman filter: give the matrix G of Q = G G^T "
                    f"explicitly {KALMAN_G_HINT}"
                )
            kalman_G = kalman_g(v.n, params.Ntr2, preset)
        G = np.asarray(kalman_G, dtype=float)
        R = measurement_variance(encoder_bits, noise_std)
        L, _ = kalman_gain(dm, G, R)
    do = design_disturbance_observer(dm, L, do_order, do_pole_hz) if v.do else None
    return ObserverDesign(v, params, dm, L, do, G, R)
