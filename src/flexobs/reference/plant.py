"""The Plant: the nonlinear two-axis elastic-joint model (Eqs. (1)-(3), motor 3 braked, motor
friction beta_c atan + beta_m, link-2 gravity), the 650 us input delay, RK4 at h = Ts/8, and the
encoder sampled at the tick (quantisation, seeded noise)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from flexobs.constants import DELAY, SUBSTEPS, TS
from flexobs.errors import ParameterError
from flexobs.model.params import NOMINAL, PlantParams, check_seed
from flexobs.reference import fxmath, rng

#: the Plant's keyword options beyond the physical set: the Plant FMU's other parameters
PLANT_OPTIONS: tuple[str, ...] = (
    "delay",
    "encoder_bits",
    "noise_std",
    "seed",
    "beta_s22",
    "v_s22",
    "beta_lc22",
    "torque_noise_std",
)


@dataclass
class PlantState:
    """Continuous state x = [dq2, dq3, dq2m, q2, q3, q2m] at t_k and the command history."""

    x: np.ndarray
    k: int = 0
    history: list[float] = field(default_factory=list)  # u(k-1), u(k-2), ... newest first


class Plant:
    """The simulated robot: Eqs. (1)-(3) for axes 2-3 with motor 3 braked (ARCHITECTURE Sec. 3).

    Motor friction F = beta_c22 atan(dq2m) + beta_m22 dq2m acts without delay; the command
    reaches the motor after ``delay`` (a multiple of h); the link-2 load torque is gravity
    g_sin22 sin q2 + g_cos22 cos q2. The encoder reads q2m at the tick, adds seeded noise of
    ``noise_std`` rad and quantises to 2^``encoder_bits`` counts per motor turn (0 = ideal).

    Options richer than every observer model (off by default; the "robot" experiments): a
    Stribeck bump beta_s22 exp(-(dq2m/v_s22)^2) atan(dq2m) on the motor friction and a link-side
    Coulomb friction beta_lc22 atan(Ntr2 dq2) on link 2 (f_l of Eq. (1)).

    Process noise (off by default): a seeded motor-torque noise w(k) = ``torque_noise_std``
    [N m] times normal(seed, STREAM_TORQUE, k), added to Kt2 Iref2 on the motor, undelayed and
    constant over the whole tick [t_k, t_k+1) (all its sub-steps). Constant per tick, because then
    the discrete process noise of every observer model is exactly Gamma_d w(k)/Kt2 (Gamma_d =
    int_0^Ts e^As ds B, ARCHITECTURE Sec. 3): Q = (torque_noise_std/Kt2)^2 Gamma_d Gamma_d^T,
    the truth that ``flexobs tune`` must recover.

    ``substeps``: RK4 sub-steps per tick, h = Ts/substeps. The default (8, h = 50 us) is the
    semantics every FMU reproduces bit for bit; finer ones (>= 16) give the accurate solution
    the Model Exchange plant is checked against (tests/test_model_exchange.py).
    """

    def __init__(
        self,
        params: PlantParams = NOMINAL,
        *,
        delay: float = DELAY,
        encoder_bits: int = 20,
        noise_std: float = 0.0,
        seed: int = 0,
        beta_s22: float = 0.0,
        v_s22: float = 5.0,
        beta_lc22: float = 0.0,
        torque_noise_std: float = 0.0,
        substeps: int = SUBSTEPS,
    ) -> None:
        self.params = p = params
        for name, v in (("beta_s22", beta_s22), ("beta_lc22", beta_lc22)):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name}={v} must be >= 0 (friction dissipates energy)")
        if not (math.isfinite(v_s22) and v_s22 > 0):
            raise ParameterError(f"Stribeck velocity v_s22={v_s22} must be > 0")
        self.beta_s22, self.v_s22, self.beta_lc22 = float(beta_s22), float(v_s22), float(beta_lc22)
        if not (isinstance(substeps, int) and 1 <= substeps <= 4096):
            raise ParameterError(f"substeps={substeps} must be an integer in 1..4096")
        self.substeps = substeps
        self.h = TS / substeps
        d = delay / self.h
        if not (math.isfinite(delay) and delay >= 0 and abs(d - round(d)) < 1e-9):
            raise ParameterError(
                f"plant delay {delay} s must be a non-negative multiple of h = {self.h} s"
            )
        if not (0 <= encoder_bits <= 40 and int(encoder_bits) == encoder_bits):
            raise ParameterError(f"encoder_bits={encoder_bits} must be an integer in 0..40")
        check_seed(seed, "plant")
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ParameterError(f"noise_std={noise_std} must be >= 0")
        if not (math.isfinite(torque_noise_std) and torque_noise_std >= 0):
            raise ParameterError(f"torque_noise_std={torque_noise_std} must be >= 0")
        self.torque_noise_std = float(torque_noise_std)
        self.delay_substeps = int(round(d))
        self.encoder_bits = int(encoder_bits)
        self.noise_std = float(noise_std)
        self.seed = int(seed)
        # quantum as an exact power-of-two scaling of 2 pi, as in C
        self.quantum = 2.0 * math.pi * 2.0**-self.encoder_bits if self.encoder_bits else 0.0
        det = p.M22 * p.M33 - p.M23 * p.M23
        self._mi = (p.M33 / det, -p.M23 / det, p.M22 / det)  # M^-1 = [[a, b], [b, c]]
        # products, not quotients, in the derivative: a division's latency is on the RK4
        # stages' critical path (the Plant FMU does the same)
        self._inv_N, self._inv_Jm2 = 1.0 / p.Ntr2, 1.0 / p.Jm2
        self._hist_len = self.delay_substeps // substeps + 2

    def initial_state(self) -> PlantState:
        return PlantState(np.zeros(6), 0, [0.0] * self._hist_len)

    # ---- equations -------------------------------------------------------------------
    def motor_friction(self, dq2m: float) -> float:
        """tau_f = beta_c22 atan(dq2m) + beta_m22 dq2m [N m] (Sec. 5.1, Eq. (26)), plus the
        optional Stribeck bump."""
        p = self.params
        c = p.beta_c22
        if self.beta_s22 != 0.0:
            r = dq2m / self.v_s22
            c = c + self.beta_s22 * fxmath.exp(-(r * r))
        return c * fxmath.atan(dq2m) + p.beta_m22 * dq2m

    def derivative(
        self, x: Sequence[float], current: float, tau_w: float = 0.0
    ) -> tuple[float, ...]:
        """dx/dt for motor current ``current`` [A] (already delayed) and motor-torque noise
        ``tau_w`` [N m] (added only when the plant has torque noise: bit for bit without)."""
        p = self.params
        dq2, dq3, dq2m, q2, q3, q2m = x
        N, iN = p.Ntr2, self._inv_N
        tau_l2 = p.K22 * (q2m * iN - q2) + p.beta_ml22 * (dq2m * iN - dq2)
        tau_l3 = -p.K33 * q3 - p.beta_ml33 * dq3
        # gravity off (the paper's scenario): skip sin/cos, as the Plant FMU does
        tau_ext = (
            p.g_sin22 * fxmath.sin(q2) + p.g_cos22 * fxmath.cos(q2)
            if p.g_sin22 != 0.0 or p.g_cos22 != 0.0
            else 0.0
        )
        r2 = tau_l2 - p.beta_l22 * dq2 - tau_ext
        if self.beta_lc22 != 0.0:
            r2 = r2 - self.beta_lc22 * fxmath.atan(N * dq2)
        r3 = tau_l3 - p.beta_l33 * dq3
        a, b, c = self._mi
        ddq2 = a * r2 + b * r3
        ddq3 = b * r2 + c * r3
        tau_m = p.Kt2 * current
        if self.torque_noise_std > 0.0:
            tau_m = tau_m + tau_w
        ddq2m = (tau_m - self.motor_friction(dq2m) - tau_l2 * iN) * self._inv_Jm2
        return (ddq2, ddq3, ddq2m, dq2, dq3, dq2m)

    def _rk4(self, x: list[float], u: float, h: float, w: float = 0.0) -> list[float]:
        """One RK4 step of ``derivative``; the torque noise ``w`` reaches it only when non-zero
        (w = 0 adds nothing either way), so a derivative without the argument still works."""
        f = self.derivative if w == 0.0 else partial(self.derivative, tau_w=w)
        k1 = f(x, u)
        k2 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True)], u)
        k3 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True)], u)
        k4 = f([xi + h * ki for xi, ki in zip(x, k3, strict=True)], u)
        return [
            xi + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d)
            for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
        ]

    # ---- ports ----------------------------------------------------------------------
    def encoder(self, state: PlantState) -> float:
        """q2m as the encoder reports it at the tick [rad]."""
        v = float(state.x[5])
        if self.noise_std > 0:
            v = v + self.noise_std * rng.normal(self.seed, rng.STREAM_ENCODER, state.k)
        if self.quantum > 0:
            v = math.floor(v / self.quantum + 0.5) * self.quantum
        return v

    def torque_noise(self, k: int) -> float:
        """w(k) [N m]: the motor-torque noise over tick k (0 without torque noise)."""
        if self.torque_noise_std > 0.0:
            return self.torque_noise_std * rng.normal(self.seed, rng.STREAM_TORQUE, k)
        return 0.0

    def update(self, state: PlantState, current: float) -> None:
        """Advance from t_k to t_k+1 with Iref2(k) = ``current`` set at t_k."""
        if not math.isfinite(current):
            raise ParameterError(f"Iref2 = {current} at tick {state.k} is not finite")
        hist = [current] + state.history  # hist[j] = u(k - j)
        x = [float(v) for v in state.x]
        D, n = self.delay_substeps, self.substeps
        w = self.torque_noise(state.k)
        for s in range(n):
            j = (D - s + n - 1) // n  # command index: u(k - j) at sub-step s
            x = self._rk4(x, hist[j] if j < len(hist) else 0.0, self.h, w)
        state.x = np.array(x)
        state.history = hist[: self._hist_len]
        state.k += 1
