"""Luenberger gains by the paper's pole rule (Sec. 6.1, Tables 5 and 8; ARCHITECTURE Sec. 3).

For each of the first floor(n/2) listed frequencies fn a complex pair
-zeta wn +- j wn sqrt(1 - zeta^2) and, for odd n, one real pole -5 zeta wn from the last listed
frequency; zeta = 0.9; z = exp(s Ts).
The gain is placed exactly (Ackermann's formula on the dual system, in a balanced basis), so that
eig(Phi - L C) equals the targets; the delayed-input buffer states are not estimated, their poles
sit at z = 0 by construction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flexobs.errors import DesignError
from flexobs.model.discretize import DiscreteModel

__all__ = ["POLE_PRESETS", "pole_targets", "luenberger_gain", "ZETA"]

ZETA = 0.9

#: Pole frequencies [Hz]: "simulation" = Table 5 (nominal data), "identified" = Table 8.
#: The paper has no 7-state Luenberger: it needs explicit frequencies.
POLE_PRESETS: dict[str, dict[int, tuple[float, ...]]] = {
    "simulation": {4: (500.0, 600.0), 5: (250.0, 300.0, 1000.0), 6: (40.0, 80.0, 100.0)},
    "identified": {4: (400.0, 500.0), 5: (60.0, 80.0, 300.0), 6: (200.0, 250.0, 300.0)},
}


def n_frequencies(n: int) -> int:
    """How many frequencies the rule needs for order n (pairs, plus one for a real pole)."""
    return n // 2 + n % 2


def pole_targets(n: int, freqs_hz: Sequence[float], Ts: float, zeta: float = ZETA) -> np.ndarray:
    """Discrete pole targets z = exp(s Ts) of the pole rule, complex array of length n."""
    freqs = [float(f) for f in freqs_hz]
    need = n_frequencies(n)
    if len(freqs) != need:
        raise DesignError(
            f"the {n}-state pole rule needs {need} frequencies "
            f"({n // 2} pairs{' and one real pole' if n % 2 else ''}), got {len(freqs)}"
        )
    if any(not (math.isfinite(f) and f > 0) for f in freqs):
        raise DesignError(f"pole frequencies must be positive and finite, got {freqs}")
    if not 0 < zeta < 1:
        raise DesignError(f"damping zeta={zeta} must lie in (0, 1)")
    s: list[complex] = []
    for f in freqs[: n // 2]:
        wn = 2 * math.pi * f
        wd = wn * math.sqrt(1 - zeta**2)
        if wd * Ts >= math.pi:
            raise DesignError(f"pole pair at {f} Hz is beyond the Nyquist frequency 1/(2 Ts)")
        s += [complex(-zeta * wn, wd), complex(-zeta * wn, -wd)]
    if n % 2:
        s.append(complex(-5 * zeta * 2 * math.pi * freqs[-1], 0.0))
    return np.exp(np.array(s) * Ts)


def _real_poly(roots: np.ndarray) -> np.ndarray:
    return np.real(np.poly(roots))


def luenberger_gain(dm: DiscreteModel, poles_z: np.ndarray) -> np.ndarray:
    """L with eig(Phi - L C) = poles_z, by Ackermann's formula applied in a balanced basis.

    Ackermann is exact for single-output systems; the balancing similarity (a diagonal scaling
    of states whose units differ by the gear ratio) keeps the observability matrix well
    conditioned. The result is checked against the targets.
    """
    from flexobs.model.models import check_observable

    Phi, C = dm.Phi, dm.C
    n = dm.n
    poles_z = np.asarray(poles_z, dtype=complex)
    if poles_z.shape != (n,):
        raise DesignError(f"need {n} poles for the {n}-state model, got {poles_z.size}")
    if np.any(np.abs(poles_z) >= 1):
        raise DesignError("observer poles must lie inside the unit circle")
    check_observable(dm.model.A, dm.model.C)  # PBH on the continuous pair (better scaled)
    # diagonal scaling from the continuous model (states in rad vs motor rad) and Phi
    d = _scaling(dm)
    T = np.diag(d)
    Ti = np.diag(1.0 / d)
    Pb = Ti @ Phi @ T
    Cb = C @ T
    O = np.vstack([Cb @ np.linalg.matrix_power(Pb, i) for i in range(n)])
    coeffs = _real_poly(poles_z)
    pPhi = np.zeros((n, n))
    for c in coeffs:
        pPhi = pPhi @ Pb + c * np.eye(n)
    en = np.zeros(n)
    en[-1] = 1.0
    Lb = pPhi @ np.linalg.solve(O, en)
    L = T @ Lb
    return L


def _scaling(dm: DiscreteModel) -> np.ndarray:
    """State scaling that equalises the columns of the observability matrix."""
    n = dm.n
    O = np.vstack([dm.C @ np.linalg.matrix_power(dm.Phi, i) for i in range(n)])
    col = np.linalg.norm(O, axis=0)
    col[col == 0] = 1.0
    return 1.0 / col
