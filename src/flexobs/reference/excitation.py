"""The Excitation: Iref2(k), the paper's seeded multisine + white noise (Sec. 6) or a slow
back-and-forth profile with stops, where friction matters most (ARCHITECTURE Sec. 3); as an
option, Iref3(k) driving axis 3 through a slow seeded sweep (the two-axis scenario, issue 18)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexobs.constants import TS
from flexobs.errors import ParameterError
from flexobs.model.params import NOMINAL, check_bounds, check_seed, check_speeds
from flexobs.reference import fxmath, rng
from flexobs.reference.axis3_sweep import Axis3Sweep, Axis3SweepConfig
from flexobs.reference.profile import feed_forward_current, sample_profile, stroke_pieces


@dataclass(frozen=True)
class ExcitationConfig:
    """Parameters of the Excitation FMU (ARCHITECTURE Sec. 3 defaults).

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
        if not (int(self.n_components) == self.n_components and 1 <= self.n_components <= 256):
            raise ParameterError(
                f"the multisine needs 1..256 components (the FMU's range), not {self.n_components}"
            )
        check_seed(self.seed, "excitation")
        nonneg = ("rms", "noise_rms", "J_ff", "beta_m_ff", "beta_c_ff", "hold", "dwell")
        check_bounds(self, "excitation", nonneg, ("accel", "Ntr_ff", "Kt_ff"))
        if self.kind == "slow":
            check_speeds(self.speeds, "slow profile")


#: multisine ticks per block (fmus/excitation/model.c BLOCK): Excitation.current
MULTISINE_BLOCK = 16


class Excitation:
    """Iref2(k) as a pure function of the tick (no state but a cache); with ``axis3`` also
    Iref3(k) of the axis-3 sweep (else Iref3 = 0: the one-axis scenario)."""

    def __init__(
        self, config: ExcitationConfig | None = None, axis3: Axis3SweepConfig | None = None
    ) -> None:
        self.config = c = config or ExcitationConfig()
        self.axis3 = Axis3Sweep(axis3) if axis3 is not None else None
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
        self._pieces = stroke_pieces(c.speeds, c.accel, c.hold, c.dwell) if c.kind == "slow" else []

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
        return feed_forward_current(c, v, a) + noise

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

    def current3(self, k: np.ndarray | int) -> np.ndarray:
        """Iref3 at ticks ``k`` [A]: the axis-3 sweep's feed-forward, or 0 without it."""
        if self.axis3 is None:
            return np.zeros(np.atleast_1d(np.asarray(k)).shape)
        return self.axis3.current(k)

    def profile(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link speed [rad/s] and acceleration [rad/s^2] of the slow profile at times t."""
        _, v, a = sample_profile(self._pieces, t, periodic=True)
        return v, a
