"""The numpy reference: the semantic truth every FMU must reproduce (DESIGN Sec. 3).

Four systems in the Drake manner — each declares its ports and a periodic update at the tick
t_k = k Ts, and its state lives apart from it in a small state object:

* ``Excitation``: Iref2(k), the seeded multisine + white noise of the paper's Sec. 6 or a slow
  back-and-forth profile with stops.
* ``Plant``: the nonlinear two-axis elastic-joint model (Eqs. (1)-(3), motor 3 braked, motor
  friction beta_c atan + beta_m, link-2 gravity), the 650 us input delay, RK4 at h = Ts/8, and
  the encoder sampled at the tick (quantisation, seeded noise).
* ``Observer``: x(k+1) = Phi x + G1 u(k-1) + G2 u(k-2) + Gd (d_hat - comp Cw atan(x_i))
  + Gp tau_pred + L e (Eqs. (19), (27)).
* ``DisturbanceObserver``: the strictly proper regulator of Sec. 5.2.

``simulate`` wires them in one loop. The observers do not act on the plant, so one plant run
serves every observer (``run_plant`` then ``run_observer``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from . import fxmath, rng
from .discretize import DELAY, TS
from .errors import ParameterError
from .metrics import fit_percent
from .params import NOMINAL, PlantParams

if TYPE_CHECKING:  # scipy-free at run time: the pythonfmu FMUs import this module
    from .design import ObserverDesign

__all__ = [
    "Excitation",
    "ExcitationConfig",
    "Plant",
    "PlantState",
    "Observer",
    "ObserverState",
    "DisturbanceObserver",
    "PlantRun",
    "ObserverRun",
    "run_plant",
    "run_position_loop",
    "run_observer",
    "simulate",
    "SUBSTEPS",
    "FIT_START",
]

#: RK4 sub-steps per tick (h = Ts/8 = 50 us: the delayed command switches at 250 us = 5 h).
SUBSTEPS = 8
#: The fit is computed after the first 0.2 s (DESIGN Sec. 3).
FIT_START = 0.2

# ------------------------------------------------------------------------------- excitation


@dataclass(frozen=True)
class ExcitationConfig:
    """Parameters of the Excitation FMU (DESIGN Sec. 3 defaults).

    ``multisine``: ``n_components`` log-spaced sines in [f_min, f_max] Hz with seeded phases,
    equal amplitudes scaled to ``rms`` A (the theoretical rms, sqrt(n/2) times the amplitude),
    plus seeded white noise of ``noise_rms`` A.
    ``slow``: a trapezoidal back-and-forth link-speed profile for each of ``speeds`` [rad/s]
    (accel ``accel`` rad/s^2, ``hold`` s at constant speed, ``dwell`` s at rest after each
    stroke), turned into a current by the rigid-body feed-forward
    I = (J_ff a_m + beta_m_ff v_m + beta_c_ff atan(v_m)) / Kt_ff, v_m = Ntr_ff v, plus noise.
    """

    kind: str = "multisine"
    rms: float = 4.0
    noise_rms: float = 0.5
    f_min: float = 0.5
    f_max: float = 50.0
    n_components: int = 40
    seed: int = 0
    speeds: tuple[float, ...] = (0.05, 0.2, 0.5)
    accel: float = 5.0
    hold: float = 0.25
    dwell: float = 0.15
    J_ff: float = NOMINAL.Jm2 + NOMINAL.M22 / NOMINAL.Ntr2**2
    Ntr_ff: float = NOMINAL.Ntr2
    Kt_ff: float = NOMINAL.Kt2
    beta_m_ff: float = NOMINAL.beta_m22
    beta_c_ff: float = NOMINAL.beta_c22

    def __post_init__(self) -> None:
        if self.kind not in ("multisine", "slow"):
            raise ParameterError(f"excitation kind {self.kind!r} must be 'multisine' or 'slow'")
        if not (0 < self.f_min < self.f_max < 0.5 / TS):
            raise ParameterError("excitation band needs 0 < f_min < f_max < Nyquist")
        if self.n_components < 1:
            raise ParameterError("the multisine needs at least one component")
        for name in ("rms", "noise_rms", "J_ff", "beta_m_ff", "beta_c_ff", "hold", "dwell"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"excitation parameter {name}={v} must be >= 0")
        for name in ("accel", "Ntr_ff", "Kt_ff"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"excitation parameter {name}={v} must be > 0")
        if self.kind == "slow" and (
            not self.speeds or any(not (math.isfinite(s) and s > 0) for s in self.speeds)
        ):
            raise ParameterError(f"slow profile speeds must be positive, got {self.speeds}")


#: multisine ticks per block (fmus/excitation/model.c BLOCK): Excitation.current
MULTISINE_BLOCK = 16


class Excitation:
    """Iref2(k) as a pure function of the tick (no state but a cache)."""

    def __init__(self, config: ExcitationConfig | None = None) -> None:
        self.config = c = config or ExcitationConfig()
        n = c.n_components
        i = np.arange(n)
        ratio = c.f_max / c.f_min
        # fxmath, not numpy: the same bits as the Excitation FMU (fx_pow_pos, fx_sin, fx_atan)
        self.freqs = (
            c.f_min * fxmath.pow_pos_v(ratio, i / (n - 1)) if n > 1 else np.array([c.f_min])
        )
        self.omegas = 2.0 * math.pi * self.freqs
        self.phases = 2.0 * math.pi * rng.uniform_v(c.seed, rng.STREAM_PHASE, i)
        self.amplitude = c.rms / math.sqrt(n / 2.0)
        self._omegas = [float(w) for w in self.omegas]
        self._phases = [float(p) for p in self.phases]
        tj = [float(j) * TS for j in range(MULTISINE_BLOCK if c.kind == "multisine" else 0)]
        self._sin_b = np.array([[fxmath.sin(w * t) for w in self._omegas] for t in tj])
        self._cos_b = np.array([[fxmath.cos(w * t) for w in self._omegas] for t in tj])
        self._block = -1  # current_at's cache: the block's first tick and its sin/cos
        self._sin_a: list[float] = []
        self._cos_a: list[float] = []
        self._segments = _profile_segments(c) if c.kind == "slow" else []

    def current(self, k: np.ndarray | int) -> np.ndarray:
        """Iref2 at ticks ``k`` [A]."""
        c = self.config
        ks = np.atleast_1d(np.asarray(k, dtype=np.int64))
        t = ks.astype(np.float64) * TS
        noise = c.noise_rms * rng.normal_v(c.seed, rng.STREAM_EXCITATION, ks)
        if c.kind == "multisine":
            # sin(w t_k + p) = sin(w t_a + p) cos(w t_j) + cos(w t_a + p) sin(w t_j) with the
            # block's first tick a and k = a + j, summed in component order, as the C code does
            a = ks // MULTISINE_BLOCK * MULTISINE_BLOCK
            j = ks - a
            blocks, which = np.unique(a, return_inverse=True)
            ta = blocks.astype(np.float64) * TS
            s = np.zeros(t.shape)
            for i, (w, ph) in enumerate(zip(self.omegas, self.phases, strict=True)):
                theta = w * ta + ph
                sa, ca = fxmath.sin_v(theta)[which], fxmath.cos_v(theta)[which]
                s = s + (sa * self._cos_b[j, i] + ca * self._sin_b[j, i])
            return self.amplitude * s + noise
        v, a = self.profile(t)
        vm, am = c.Ntr_ff * v, c.Ntr_ff * a
        ff = (c.J_ff * am + c.beta_m_ff * vm + c.beta_c_ff * fxmath.atan_v(vm)) / c.Kt_ff
        return ff + noise

    def current_at(self, k: int) -> float:
        """Iref2 at one tick, in scalar arithmetic; equal to ``current`` to the bit (same
        operations in the same order; fxmath.sin equals fxmath.sin_v elementwise)."""
        c = self.config
        noise = c.noise_rms * rng.normal(c.seed, rng.STREAM_EXCITATION, k)
        if c.kind != "multisine":
            return float(self.current(np.array([k]))[0])
        a = k // MULTISINE_BLOCK * MULTISINE_BLOCK
        j = k - a
        if a != self._block:
            ta = float(a) * TS
            theta = [w * ta + ph for w, ph in zip(self._omegas, self._phases, strict=True)]
            self._sin_a = [fxmath.sin(x) for x in theta]
            self._cos_a = [fxmath.cos(x) for x in theta]
            self._block = a
        s = 0.0
        for sa, ca, cb, sb in zip(
            self._sin_a, self._cos_a, self._cos_b[j].tolist(), self._sin_b[j].tolist(), strict=True
        ):
            s = s + (sa * cb + ca * sb)
        return self.amplitude * s + noise

    def profile(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link speed [rad/s] and acceleration [rad/s^2] of the slow profile at times t."""
        segs = self._segments
        period = segs[-1][1]
        tt = np.mod(t, period)
        v = np.zeros_like(tt)
        a = np.zeros_like(tt)
        for t0, t1, v0, acc in segs:
            m = (tt >= t0) & (tt < t1)
            v[m] = v0 + acc * (tt[m] - t0)
            a[m] = acc
        return v, a


def _profile_segments(c: ExcitationConfig) -> list[tuple[float, float, float, float]]:
    """(t_start, t_end, v_start, accel) pieces of one period of the slow profile."""
    segs: list[tuple[float, float, float, float]] = []
    t = 0.0
    for speed in c.speeds:
        for sign in (1.0, -1.0):
            ramp = speed / c.accel
            for dt, v0, acc in (
                (ramp, 0.0, sign * c.accel),
                (c.hold, sign * speed, 0.0),
                (ramp, sign * speed, -sign * c.accel),
                (c.dwell, 0.0, 0.0),
            ):
                segs.append((t, t + dt, v0, acc))
                t += dt
    return segs


# ------------------------------------------------------------------------------------ plant


@dataclass
class PlantState:
    """Continuous state x = [dq2, dq3, dq2m, q2, q3, q2m] at t_k and the command history."""

    x: np.ndarray
    k: int = 0
    history: list[float] = field(default_factory=list)  # u(k-1), u(k-2), ... newest first


class Plant:
    """The simulated robot: Eqs. (1)-(3) for axes 2-3 with motor 3 braked (DESIGN Sec. 3).

    Motor friction F = beta_c22 atan(dq2m) + beta_m22 dq2m acts without delay; the command
    reaches the motor after ``delay`` (a multiple of h); the link-2 load torque is gravity
    g_sin22 sin q2 + g_cos22 cos q2. The encoder reads q2m at the tick, adds seeded noise of
    ``noise_std`` rad and quantises to 2^``encoder_bits`` counts per motor turn (0 = ideal).

    Options richer than every observer model (off by default; the "robot" experiments): a
    Stribeck bump beta_s22 exp(-(dq2m/v_s22)^2) atan(dq2m) on the motor friction and a link-side
    Coulomb friction beta_lc22 atan(Ntr2 dq2) on link 2 (f_l of Eq. (1)).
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
    ) -> None:
        self.params = p = params
        for name, v in (("beta_s22", beta_s22), ("beta_lc22", beta_lc22)):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name}={v} must be >= 0 (friction dissipates energy)")
        if not (math.isfinite(v_s22) and v_s22 > 0):
            raise ParameterError(f"Stribeck velocity v_s22={v_s22} must be > 0")
        self.beta_s22, self.v_s22, self.beta_lc22 = float(beta_s22), float(v_s22), float(beta_lc22)
        self.h = TS / SUBSTEPS
        d = delay / self.h
        if not (math.isfinite(delay) and delay >= 0 and abs(d - round(d)) < 1e-9):
            raise ParameterError(
                f"plant delay {delay} s must be a non-negative multiple of h = {self.h} s"
            )
        if not (0 <= encoder_bits <= 40 and int(encoder_bits) == encoder_bits):
            raise ParameterError(f"encoder_bits={encoder_bits} must be an integer in 0..40")
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ParameterError(f"noise_std={noise_std} must be >= 0")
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
        self._hist_len = self.delay_substeps // SUBSTEPS + 2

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

    def derivative(self, x: Sequence[float], current: float) -> tuple[float, ...]:
        """dx/dt for motor current ``current`` [A] (already delayed)."""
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
        ddq2m = (p.Kt2 * current - self.motor_friction(dq2m) - tau_l2 * iN) * self._inv_Jm2
        return (ddq2, ddq3, ddq2m, dq2, dq3, dq2m)

    def _rk4(self, x: list[float], u: float, h: float) -> list[float]:
        f = self.derivative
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

    def update(self, state: PlantState, current: float) -> None:
        """Advance from t_k to t_k+1 with Iref2(k) = ``current`` set at t_k."""
        if not math.isfinite(current):
            raise ParameterError(f"Iref2 = {current} at tick {state.k} is not finite")
        hist = [current] + state.history  # hist[j] = u(k - j)
        x = [float(v) for v in state.x]
        D = self.delay_substeps
        for s in range(SUBSTEPS):
            j = (D - s + SUBSTEPS - 1) // SUBSTEPS  # command index: u(k - j) at sub-step s
            x = self._rk4(x, hist[j] if j < len(hist) else 0.0, self.h)
        state.x = np.array(x)
        state.history = hist[: self._hist_len]
        state.k += 1


# --------------------------------------------------------------------------------- observer


@dataclass
class ObserverState:
    x_hat: list[float]
    u1: float = 0.0  # u(k-1)
    u2: float = 0.0  # u(k-2)


class Observer:
    """The discrete observer of DESIGN Sec. 3 with ports Iref2, q2m, tau_pred, d_hat.

    The arithmetic runs in plain floats in the Observer FMU's order of operations (sequential
    row sums), so that reference and FMU agree to the bit and the observer's gain cannot
    amplify a mere difference in summation order.
    """

    def __init__(self, design: ObserverDesign, coulomb: bool | None = None) -> None:
        dm = design.dm
        self.design: ObserverDesign | None = design  # None: from_parameters
        self.n = n = design.n
        self.Phi = [[float(v) for v in row] for row in dm.Phi]
        self.G1, self.G2, self.Gd, self.Gp, self.C, self.L = (
            [float(v) for v in vec]
            for vec in (dm.Gamma1, dm.Gamma2, dm.Gamma_d, dm.Gamma_p, dm.C, design.L)
        )
        self.coulomb = design.variant.coulomb if coulomb is None else coulomb
        self.Cw = design.Cw
        self.i = design.comp_index
        p = design.params
        self.g_sin, self.g_cos, self.Ntr = p.g_sin22, p.g_cos22, p.Ntr2
        self.dq2_index = dm.model.dq2_index
        self._rows = range(n)

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> Observer:
        """The observer an Observer FMU runs with parameter values ``v`` (its variable names,
        e.g. an .ssv's): a test of an FMU fed stored numbers must run those very numbers, since
        a fresh design may differ in its last digits on another CPU or BLAS."""
        n = int(v["n"])
        if n not in (4, 5, 6, 7):
            raise ParameterError(f"n = {n} must be 4, 5, 6 or 7")
        if not 1 <= int(v["comp_index"]) <= n:
            raise ParameterError(f"comp_index = {v['comp_index']} must lie in 1..n = {n}")
        size = 7  # flexobs.design.fmu_parameters.N_MAX (not imported: it needs scipy)
        full = [[float(v[f"Phi[{i + 1},{j + 1}]"]) for j in range(size)] for i in range(size)]
        for i in range(size):
            for j in range(size):
                if (i >= n or j >= n) and full[i][j] != 0.0:
                    raise ParameterError(f"Phi[{i + 1},{j + 1}] lies beyond n = {n} and must be 0")
        obs = cls.__new__(cls)
        obs.design = None
        obs.n = n
        obs.Phi = [row[:n] for row in full[:n]]
        obs.G1, obs.G2, obs.Gd, obs.Gp, obs.C, obs.L = (
            [float(v[f"{b}[{i + 1}]"]) for i in range(n)]
            for b in ("Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "C", "L")
        )
        obs.coulomb = bool(v["coulomb"])
        obs.Cw = float(v["Cw"])
        obs.i = int(v["comp_index"]) - 1
        obs.g_sin, obs.g_cos, obs.Ntr = float(v["g_sin22"]), float(v["g_cos22"]), float(v["Ntr2"])
        obs.dq2_index = 0  # dq2 is state 1 in every model (observer_parameters)
        obs._rows = range(n)
        return obs

    def initial_state(self) -> ObserverState:
        return ObserverState([0.0] * self.n)

    def output_estimate(self, state: ObserverState) -> float:
        """y_hat(k) = C x_hat(k)."""
        y = 0.0
        for c, x in zip(self.C, state.x_hat, strict=True):
            y += c * x
        return y

    def output_error(self, state: ObserverState, q2m: float) -> float:
        """e(k) = q2m(k) - C x_hat(k) (depends on q2m only)."""
        return q2m - self.output_estimate(state)

    def tau_pred(self, q2m: float, tau_pred_in: float) -> float:
        """Predictable torque: the gravity model at the link angle q2m/Ntr2 plus the input."""
        t = tau_pred_in
        if self.g_sin != 0.0 or self.g_cos != 0.0:
            q2 = q2m / self.Ntr
            t = t + self.g_sin * fxmath.sin(q2) + self.g_cos * fxmath.cos(q2)
        return t

    def update(
        self, state: ObserverState, iref2: float, q2m: float, tau_pred: float, d_hat: float
    ) -> float:
        """Advance x_hat to k+1 and shift the input buffer; returns e(k)."""
        e = self.output_error(state, q2m)
        x = state.x_hat
        d = d_hat
        if self.coulomb:
            d = d - self.Cw * fxmath.atan(x[self.i])
        tp = self.tau_pred(q2m, tau_pred)
        u1, u2 = state.u1, state.u2
        new = []
        for i in self._rows:
            s = 0.0
            for a, xj in zip(self.Phi[i], x, strict=False):
                s += a * xj
            new.append(
                s
                + self.G1[i] * u1
                + self.G2[i] * u2
                + self.Gd[i] * d
                + self.Gp[i] * tp
                + self.L[i] * e
            )
        state.x_hat = new
        state.u2, state.u1 = u1, iref2
        return e


class DisturbanceObserver:
    """z(k+1) = A z + B e(k), d_hat(k) = C z(k): strictly proper (no feed-through).

    Plain floats in the DisturbanceObserver FMU's order of operations (see Observer).
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
        self.A = [[float(v) for v in row] for row in np.atleast_2d(A)]
        self.B = [float(v) for v in np.ravel(B)]
        self.C = [float(v) for v in np.ravel(C)]
        self.n = len(self.B)

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> DisturbanceObserver:
        """The DO a DisturbanceObserver FMU runs with parameter values ``v`` (``n_do``,
        ``A_do[i,j]``, ``B_do[i]``, ``C_do[i]``; see Observer.from_parameters for why)."""
        n = int(v["n_do"])
        if not 0 <= n <= 9:  # 9: flexobs.design.fmu_parameters.N_DO_MAX
            raise ParameterError(f"n_do = {n} must lie in 0..9")
        A = [[float(v[f"A_do[{i + 1},{j + 1}]"]) for j in range(n)] for i in range(n)]
        B = [float(v[f"B_do[{i + 1}]"]) for i in range(n)]
        C = [float(v[f"C_do[{i + 1}]"]) for i in range(n)]
        return cls(np.array(A).reshape(n, n), np.array(B), np.array(C))

    def initial_state(self) -> list[float]:
        return [0.0] * self.n

    def output(self, z: list[float]) -> float:
        s = 0.0
        for c, zi in zip(self.C, z, strict=True):
            s += c * zi
        return s

    def update(self, z: list[float], e: float) -> list[float]:
        out = []
        for row, b in zip(self.A, self.B, strict=True):
            s = 0.0
            for a, zj in zip(row, z, strict=True):
                s += a * zj
            out.append(s + b * e)
        return out


# ------------------------------------------------------------------------------ simulation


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


def n_ticks(stop_time: float) -> int:
    k = stop_time / TS
    if not (math.isfinite(stop_time) and stop_time > 0 and abs(k - round(k)) < 1e-9):
        raise ParameterError(f"stop time {stop_time} s must be a positive multiple of Ts = {TS}")
    return int(round(k))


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
    K = n_ticks(stop_time) if iref2 is None else len(iref2)
    if iref2 is None:
        iref2 = (excitation or Excitation()).current(np.arange(K))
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
