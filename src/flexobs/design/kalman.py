"""Steady-state Kalman gains in predictor form (paper Sec. 3 and 6.1; ARCHITECTURE Sec. 3).

P solves the DARE P = Phi (P - P C^T (C P C^T + R)^-1 C P) Phi^T + Q with Q = G G^T; the filter
gain is K = P C^T (C P C^T + R)^-1 and the observer uses L = Phi K, so the Kalman observer has
exactly the Luenberger structure x(k+1) = Phi x(k) + ... + L e(k) and one FMU serves both.

R is the variance of the encoder reading: quantisation q^2/12 with q = 2 pi / 2^bits plus the
noise variance sigma^2 [rad^2] (bits = 0 means an ideal encoder, no quantisation term).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_are

from flexobs.errors import DesignError
from flexobs.model.discretize import DiscreteModel

__all__ = ["KALMAN_G_PRESETS", "measurement_variance", "kalman_gain", "kalman_g"]


#: the plant's encoder resolutions (fmus/plant/description.toml: encoder_bits in 0..40)
ENCODER_BITS_MAX = 40


def measurement_variance(encoder_bits: int = 20, noise_std: float = 0.0) -> float:
    """R = q^2/12 + sigma^2 [rad^2], q = 2 pi / 2^bits (ARCHITECTURE Sec. 3); R <= 0 is refused."""
    if not (0 <= encoder_bits <= ENCODER_BITS_MAX and int(encoder_bits) == encoder_bits):
        raise DesignError(
            f"encoder bits must be an integer in 0..{ENCODER_BITS_MAX} (the plant's range), "
            f"got {encoder_bits}"
        )
    if not (math.isfinite(noise_std) and noise_std >= 0):
        raise DesignError(f"encoder noise sigma={noise_std} must be >= 0")
    q = 2 * math.pi / 2**encoder_bits if encoder_bits > 0 else 0.0
    R = q * q / 12.0 + noise_std**2
    if R <= 0:
        raise DesignError(
            "measurement variance R = q^2/12 + sigma^2 is 0 (ideal encoder, no noise): "
            "the Kalman design needs R > 0; give --encoder-bits or a noise sigma"
        )
    return R


def _preset_g(n: int, Ntr: float) -> np.ndarray:
    """G of Q = G G^T "in the paper's spirit" (Table 6; its printed matrices are garbled).

    5- and 7-state: the largest weight on the additional (most uncertain) state; 6-state: the
    largest on the measurable motor-2 states, couplings between link and motor positions via
    the gear ratio. Units follow the states (rad, rad/s, N m), per sample. The weights of the
    additional states were scaled (5-state x100, 7-state x10 against the printed 500 and 5e6)
    so that, in our illustrative plant, the fits land near the paper's Table 7.
    """
    r = 1.0 / Ntr
    if n == 5:  # [dq2, dq2m, q2, q2m, tau_ext]
        return np.array(
            [
                [0.1, r, 0.1, 0.0, 0.0],
                [r, 0.1, r, 0.1, 0.0],
                [0.1, r, 0.1, r, 0.0],
                [0.0, 0.1, r, 0.1, 0.0],
                [0.0, 0.0, 0.0, 0.0, 5.0e4],
            ]
        )
    if n == 6:  # [dq2, dq3, dq2m, q2, q3, q2m]
        return np.array(
            [
                [0.01, 0.0, 0.1 * r, 0.01, 0.0, 0.0],
                [0.0, 0.01, 0.0, 0.0, 0.01, 0.0],
                [0.1 * r, 0.0, 100.0, 0.1 * r, 0.0, 0.01],
                [0.01, 0.0, 0.1 * r, 0.01, 0.0, 0.1 * r],
                [0.0, 0.01, 0.0, 0.0, 0.01, 0.0],
                [0.0, 0.0, 0.01, 0.1 * r, 0.0, 100.0],
            ]
        )
    if n == 7:  # [dq2, dq2m, q2, q2m, tau_ext, dtau_ext, x7]
        return np.array(
            [
                [0.01, r, 0.1, 0.0, 0.0, 0.0, 0.0],
                [r, 1.0, r, 0.1, 0.0, 0.0, 0.0],
                [0.1, r, 0.01, r, 0.0, 0.0, 0.0],
                [0.0, 0.1, r, 500.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 0.0, 100.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0e7],
            ]
        )
    raise DesignError(
        f"there is no Kalman preset for the {n}-state model (the paper has no 4-state Kalman "
        f"filter): give the matrix G of Q = G G^T explicitly {KALMAN_G_HINT}"
    )


#: where a user gives G when there is no preset (the commands that have the option)
KALMAN_G_HINT = (
    "(`flexobs design`/`table` --kalman-g G.json, or kalman_g in a sweep spec; "
    "`flexobs simulate` runs only the preset filters 5K, 6K, 7K)"
)

#: Preset names; "simulation" = Table 6 spirit, "identified" = Table 9 spirit (the 6-state
#: filter with more uncertainty on the link-3 velocity, the interaction with axis 3).
KALMAN_G_PRESETS = ("simulation", "identified")

#: Table 9's printed 6-state diagonal [dq2, dq3, dq2m, q2, q3, q2m] (its off-diagonal entries
#: are Table 6's); the "identified" preset takes only its dq3 entry (see ``kalman_g``).
TABLE9_DIAGONAL_6 = (1.0, 100.0, 1.0, 1.0, 1.0, 1.0)


def kalman_g(n: int, Ntr: float, preset: str = "simulation") -> np.ndarray:
    """G of the preset: "simulation" = Table 6; "identified" = Table 9 as Sec. 7.2 describes it.

    6-state "identified": Table 6's G with Table 9's weight 100 on the link-3 velocity, "the
    uncertainty raises on ... link 3 velocity" (Sec. 7.2). Table 9 also lowers the motor states'
    weights from 100 to 1 and raises the link states' from 0.01 to 1 (``TABLE9_DIAGONAL_6``); on
    our model that filter has a DC sensitivity of dq2_hat to a motor-side disturbance of
    0.92 rad/s per A (Table 6's G: 0.0015, this preset: 0.11) and its slowest pole at 3.1 Hz, so
    any friction transient goes into the estimate: the robot's 6K+do fits -3.4 % (normal) and
    21.6 % (exciting) with it, 88.9 % and 86.6 % with this preset (issue 17; measured with the
    numpy reference on experiments/robot.toml --quick, seed 0).
    """
    if preset not in KALMAN_G_PRESETS:
        raise DesignError(f"unknown Kalman preset {preset!r}; known: {KALMAN_G_PRESETS}")
    G = _preset_g(n, Ntr)
    if preset == "identified":
        G = G.copy()
        if n == 5:
            G[4, 4] = 1.0e4
        elif n == 6:
            G[1, 1] = TABLE9_DIAGONAL_6[1]
    return G


def kalman_gain(dm: DiscreteModel, G: np.ndarray, R: float) -> tuple[np.ndarray, np.ndarray]:
    """Predictor gain L = Phi K and the a-priori covariance P of the steady-state filter."""
    n = dm.n
    G = np.asarray(G, dtype=float)
    if G.ndim != 2 or G.shape[0] != n or not np.all(np.isfinite(G)):
        raise DesignError(f"G must be a finite matrix with {n} rows, got shape {G.shape}")
    if not (math.isfinite(R) and R > 0):
        raise DesignError(f"measurement variance R={R} must be positive")
    Q = G @ G.T
    C = dm.C.reshape(1, n)
    try:
        P = solve_discrete_are(dm.Phi.T, C.T, Q, np.array([[R]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"the Riccati equation has no stabilising solution: {exc}") from None
    S = float((C @ P @ C.T)[0, 0]) + R
    K = (P @ C.T).ravel() / S
    L = dm.Phi @ K
    if np.max(np.abs(np.linalg.eigvals(dm.Phi - np.outer(L, dm.C)))) >= 1:
        raise DesignError("the Kalman observer is not stable (is the model detectable?)")
    return L, P
