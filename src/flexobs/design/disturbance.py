"""Disturbance observer: pole placement with cancellation of the inner observer's poles (Sec. 5.2).

The DO's output d_hat [A] enters the observer's input through Gamma_d, so the loop it closes is
d_hat -> e = -Pv(z) d_hat with Pv(z) = C (zI - F)^-1 Gamma_d, F = Phi - L C
(ARCHITECTURE Sec. 3). With Pv = N/D (D = det(zI - F), the inner observer's poles) the
Diophantine equation

    (z - 1) R'(z) + N(z) S'(z) = Am(z),  Am = (z - p)^m D(z),  p = exp(-2 pi f_do Ts)

(all poles of Pv cancelled, integral action, Eq. (41) with D+ = D, N+ = 1, l2 = 1) has the
minimal solution S' = (1 - p)^m / Pv(1) (a constant) and deg R' = n + m - 1, so
Do = D S' / ((z - 1) R') is strictly proper: d_hat(k) depends on e up to k - 1 only.

It is realised without high-degree polynomials (their roots near z = 1 make Sylvester matrices
ill-conditioned): r = e + C xi, d_hat = LP_m(r) / Pv(1) with LP_m = ((1 - p)/(z - p))^m, and
xi(k+1) = F xi(k) + Gamma_d d_hat(k) — an internal copy of the inner observer's response to d_hat.
Substituting C xi = Pv d_hat gives exactly Do above. Where Pv(1) = 0 (the 5-state tau_ext and the
7-state x7 integrators absorb a constant input) the design is infeasible.

Noise gain (issue 17). With the plant equal to the model, the loop gives
d_hat = T(z) d with T = LP_m(z) Pv(z) / Pv(1) for a motor-side disturbance or noise d, and
d_hat = T(z) / P(z) n for an encoder noise n (P = C (zI - Phi)^-1 Gamma_d, the plant's d -> y).
Where the inner observer is fast (Table 8's 200-300 Hz poles for the 6-state model) it absorbs a
constant input almost entirely: Pv(1) is small against Pv in the observer's band, T peaks far
above 1 there (94 at 248 Hz for 6L on the identified set) and the DO amplifies whatever reaches
it, friction transients and encoder noise alike, by that peak (and the encoder noise by 1/|P| on
top). The design therefore computes the **noise gain** max |T| over frequency and, above
``NOISE_GAIN_MAX``, does not return the design:

* the DO order m and pole frequency are the paper's (m = 1, 10 Hz) unless given; where that
  design's noise gain exceeds the bound, the first of ``AUTO_CHOICES`` (more roll-off first,
  m = 2 then m = 3 at the paper's 10 Hz, then a lower bandwidth) that meets it is taken, and
  the design records what it tried. Roll-off before bandwidth: T's peak lies at the inner
  observer's poles, far above f_do, where each further pole of LP_m divides it by about
  f_peak/f_do (6L on the identified set: 94 and 4.4 near 248 Hz for m = 1 and 2; for m = 3
  max |T| = 1.00, its DC value), while a
  lower f_do leaves friction transients longer in the estimate (robot experiment, exciting
  trajectory: m = 3 at 10 Hz fits 79.8 %, m = 2 at 5 Hz 75.9 %). m = 3 needs n <= 6 (the
  DisturbanceObserver FMU holds n + m <= 9 states; the 7-state DO is infeasible anyway);
* an explicitly requested m and f_do above the bound is refused (DesignError, one line with the
  gain, where it peaks and a choice that passes): a DO that amplifies a disturbance is a silent
  wrong answer (fit -634 % for 6L+do on the identified robot), never a warning's matter.

The bound is on max |T| (dimensionless), not on the encoder -> d_hat gain in A/rad: that one is
T/P, i.e. the plant's own 1/|P| times T, and on its own it does not sort the designs (measured:
4L+do/identified works at 6.8e3 A/rad, 6L+do/identified with m = 2 at 10 Hz fails at 1.8e3). It
is computed (``encoder_gain``, the H2 norm: d_hat rms per rad rms of white encoder noise) and
reported beside the noise gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance, solve_discrete_lyapunov

from flexobs.errors import DesignError
from flexobs.model.discretize import DiscreteModel

__all__ = [
    "DisturbanceObserverDesign",
    "design_disturbance_observer",
    "loop_gain_pv",
    "NOISE_GAIN_MAX",
    "AUTO_CHOICES",
]

#: Dominant closed-loop pole of the DO [Hz] (Sec. 5.2: "chosen at 10 Hz").
DO_POLE_HZ = 10.0

#: Bound on the noise gain max |LP_m Pv / Pv(1)|: 2 (6 dB), the usual bound on a loop's peak
#: complementary sensitivity. Measured (robot experiment, identified set): 6L+do with Table 5's
#: gains peaks at 1.33 (fit 91.8 %), 4L+do at 3.7 (84.7 %; 89.4 % at 5 Hz, peak 1.8), 6L+do
#: with Table 8's gains at 94 (-634 %), with m = 2 at 10 Hz at 4.4 (66 %), at 5 Hz at 1.10
#: (82.8 %), with m = 3 at 10 Hz at 1.00 (84.4 %; normal trajectory, 1.5 s, seed 0).
NOISE_GAIN_MAX = 2.0

#: (m, f_do [Hz]) tried in this order when neither is given: the paper's first, then more
#: roll-off at the same bandwidth, then lower bandwidths.
AUTO_CHOICES: tuple[tuple[int, float], ...] = (
    (1, DO_POLE_HZ),
    (2, DO_POLE_HZ),
    (3, DO_POLE_HZ),
    (1, 5.0),
    (2, 5.0),
    (2, 2.5),
    (2, 1.25),
)

#: states of the DisturbanceObserver FMU (flexobs.design.fmu_parameters.N_DO_MAX)
DO_STATES_MAX = 9

#: frequency grid of the noise gain [Hz], 0.1 Hz to 0.45/Ts (the observer's band and the DO's)
_GRID_POINTS = 600


@dataclass(frozen=True)
class DisturbanceObserverDesign:
    """Strictly proper state space z(k+1) = A z + B e, d_hat = C z (n_do = n + m states)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    m: int
    p: float
    Pv1: float
    poles: np.ndarray  # closed loop (inner observer + DO), z-plane
    pole_hz: float = DO_POLE_HZ
    noise_gain: float = 1.0  # max |T|, T = LP_m Pv / Pv(1): disturbance (or noise) -> d_hat
    noise_gain_hz: float = 0.0  # where it peaks
    encoder_gain: float = 0.0  # H2 norm encoder -> d_hat [A/rad]
    #: the (m, f_do, noise gain) of the designs tried before this one (automatic choice)
    rejected: tuple[tuple[int, float, float], ...] = ()

    @property
    def n_do(self) -> int:
        return self.A.shape[0]


def loop_gain_pv(dm: DiscreteModel, L: np.ndarray, z: complex | np.ndarray) -> np.ndarray:
    """Pv(z) = C (zI - F)^-1 Gamma_d, F = Phi - L C, at the points z."""
    F = dm.Phi - np.outer(L, dm.C)
    zs = np.atleast_1d(np.asarray(z, dtype=complex))
    n = dm.n
    return np.array([dm.C @ np.linalg.solve(zz * np.eye(n) - F, dm.Gamma_d) for zz in zs])


def design_disturbance_observer(
    dm: DiscreteModel,
    L: np.ndarray,
    m: int | None = None,
    pole_hz: float | None = None,
    *,
    noise_gain_max: float = NOISE_GAIN_MAX,
) -> DisturbanceObserverDesign:
    """The DO of Sec. 5.2 for the inner observer (dm, L), with m = 1 (paper), 2 or 3 poles at
    ``pole_hz``; what is not given is chosen (``AUTO_CHOICES``) so that the noise gain stays
    within ``noise_gain_max``; a request above it is refused (module docstring)."""
    if m is not None and m not in (1, 2, 3):
        raise DesignError(f"disturbance-observer order m={m} must be 1, 2 or 3")
    if pole_hz is not None and not (math.isfinite(pole_hz) and 0 < pole_hz < 0.5 / dm.Ts):
        raise DesignError(f"DO pole frequency {pole_hz} Hz must lie in (0, Nyquist)")
    if not (math.isfinite(noise_gain_max) and noise_gain_max >= 1):
        raise DesignError(f"noise-gain bound {noise_gain_max} must be >= 1")
    n = dm.n
    if m is not None and n + m > DO_STATES_MAX:
        raise DesignError(
            f"a DO of order m={m} on the {n}-state model has {n + m} states; the "
            f"DisturbanceObserver FMU holds at most {DO_STATES_MAX}"
        )
    F = dm.Phi - np.outer(L, dm.C)
    if np.max(np.abs(np.linalg.eigvals(F))) >= 1:
        raise DesignError("the inner observer is not stable: its poles cannot be cancelled")
    Pv1 = float(np.real(loop_gain_pv(dm, L, 1.0)[0]))
    # how large Pv is elsewhere: a zero at z = 1 makes Pv(1) vanish relative to it
    freqs = np.logspace(-1, math.log10(0.45 / dm.Ts), _GRID_POINTS)
    zs = np.exp(2j * np.pi * freqs * dm.Ts)
    Pv = loop_gain_pv(dm, L, zs)
    scale = float(np.max(np.abs(Pv)))
    if not abs(Pv1) > 1e-8 * scale:
        raise DesignError(
            f"the disturbance observer is infeasible for the {n}-state model: the loop "
            f"d_hat -> e has a zero at z = 1 (Pv(1) = {Pv1:.3g}, peak |Pv| = {scale:.3g}); the "
            "model's own integrator state absorbs a constant input, so friction cannot be told "
            "apart from it (paper Sec. 5.2)"
        )
    if m is not None and pole_hz is not None:
        choices: list[tuple[int, float]] = [(m, pole_hz)]
    elif m is None and pole_hz is None:
        choices = list(AUTO_CHOICES)
    elif m is not None:
        choices = [(m, f) for f in sorted({f for _, f in AUTO_CHOICES}, reverse=True)]
    else:
        choices = [(1, pole_hz), (2, pole_hz), (3, pole_hz)]
    choices = [(mm, ff) for mm, ff in choices if n + mm <= DO_STATES_MAX]
    tried: list[tuple[int, float, float]] = []
    peak_at = 0.0
    for mm, ff in choices:
        p = math.exp(-2 * math.pi * ff * dm.Ts)
        T = np.abs(((1 - p) / (zs - p)) ** mm * Pv / Pv1)
        k = int(np.argmax(T))
        if T[k] <= noise_gain_max:
            return _realise(dm, L, F, mm, ff, p, Pv1, float(T[k]), float(freqs[k]), tuple(tried))
        tried.append((mm, ff, float(T[k])))
        peak_at = peak_at or float(freqs[k])
    if len(tried) == 1:  # an explicit request: say what the automatic choice would take
        mm, ff, g = tried[0]
        what = f"m={mm}, {ff:g} Hz, amplifies a disturbance and the encoder noise by {g:.3g} "
        what += f"at {peak_at:.0f} Hz"
        try:
            auto = design_disturbance_observer(dm, L, noise_gain_max=noise_gain_max)
            what += f"; m={auto.m}, {auto.pole_hz:g} Hz passes with {auto.noise_gain:.3g}"
        except DesignError:
            pass
    else:
        what = "every choice amplifies a disturbance and the encoder noise: " + ", ".join(
            f"m={a}, {b:g} Hz: {c:.3g}" for a, b, c in tried
        )
    raise DesignError(
        f"the disturbance observer is refused: its noise gain max |LP Pv/Pv(1)| exceeds "
        f"{noise_gain_max:g} ({what}); the inner observer absorbs a constant input "
        f"(Pv(1) = {Pv1:.3g} is 1/{scale / abs(Pv1):.3g} of peak |Pv|): slower inner poles "
        "or a lower DO bandwidth"
    )


def _realise(
    dm: DiscreteModel,
    L: np.ndarray,
    F: np.ndarray,
    m: int,
    pole_hz: float,
    p: float,
    Pv1: float,
    gain: float,
    gain_hz: float,
    rejected: tuple[tuple[int, float, float], ...],
) -> DisturbanceObserverDesign:
    """The state-space realisation of the module docstring for one (m, p)."""
    n = dm.n
    # m-fold low-pass chain w_1(k+1) = p w_1 + (1-p) r, w_j(k+1) = p w_j + (1-p) w_(j-1);
    # d_hat = w_m / Pv(1)
    nd = n + m
    A = np.zeros((nd, nd))
    B = np.zeros(nd)
    Cd = np.zeros(nd)
    Cd[n + m - 1] = 1.0 / Pv1
    A[:n, :n] = F
    A[:n, :] += np.outer(dm.Gamma_d, Cd)  # xi+ = F xi + Gamma_d d_hat
    A[n, :n] = (1 - p) * dm.C  # w1+ = p w1 + (1-p)(e + C xi)
    A[n, n] = p
    B[n] = 1 - p
    _chain(A, n, m, p)
    poles = _closed_loop_poles(dm, L, A, B, Cd)
    if np.max(np.abs(poles)) >= 1:
        raise DesignError("the disturbance-observer loop is not stable")
    enc = _encoder_gain(dm, L, F, m, p, Pv1)
    return DisturbanceObserverDesign(
        A, B, Cd, m, p, Pv1, poles, pole_hz, gain, gain_hz, enc, rejected
    )


def _chain(A: np.ndarray, n: int, m: int, p: float) -> None:
    """The low-pass stages 2..m of LP_m in rows n+1.. of A: w_j(k+1) = p w_j + (1-p) w_(j-1)."""
    for j in range(n + 1, n + m):
        A[j, j - 1] = 1 - p
        A[j, j] = p


def _encoder_gain(
    dm: DiscreteModel, L: np.ndarray, F: np.ndarray, m: int, p: float, Pv1: float
) -> float:
    """H2 norm encoder -> d_hat [A/rad] (plant = model): d_hat = LP_m S_o y / Pv(1) with
    S_o = 1 - C (zI - F)^-1 L the observer's y -> e; as the n + m states x_hat (x+ = F x + L y)
    and the low-pass chain on e = y - C x, a well-scaled system (the 1/Pv(1) is an output
    factor), so the Lyapunov equation is well conditioned."""
    n = dm.n
    A = np.zeros((n + m, n + m))
    B = np.zeros(n + m)
    A[:n, :n] = F
    B[:n] = L
    A[n, :n] = -(1 - p) * dm.C
    A[n, n] = p
    B[n] = 1 - p
    _chain(A, n, m, p)
    # the states mix rad and rad/s of very different sizes: balance them (the norm is
    # invariant under the similarity) before the Kronecker solve
    Ab, (scale, _) = matrix_balance(A, permute=False, separate=True)
    Bb = B / scale
    W = solve_discrete_lyapunov(Ab, np.outer(Bb, Bb))
    c = scale[n + m - 1]  # the output row of C T: e_{n+m} scaled
    return float(math.sqrt(max(W[n + m - 1, n + m - 1], 0.0)) * c / abs(Pv1))


def _closed_loop_poles(
    dm: DiscreteModel, L: np.ndarray, A: np.ndarray, B: np.ndarray, Cd: np.ndarray
) -> np.ndarray:
    """Poles of inner observer + DO with the plant equal to the model (e = C(x - x_hat))."""
    # error dynamics: eps = x - x_hat, eps+ = F eps - Gamma_d d_hat, e = C eps
    n = dm.n
    F = dm.Phi - np.outer(L, dm.C)
    nd = A.shape[0]
    Acl = np.zeros((n + nd, n + nd))
    Acl[:n, :n] = F
    Acl[:n, n:] = -np.outer(dm.Gamma_d, Cd)
    Acl[n:, :n] = np.outer(B, dm.C)
    Acl[n:, n:] = A
    return np.linalg.eigvals(Acl)
