"""Kalman covariances tuned from a log: the paper's future work 3 ("how properly select
covariance matrices"), issue 17 item 3; ``flexobs tune``.

The steady-state Kalman observer (ARCHITECTURE Sec. 3, ``flexobs.design.kalman``) depends on Q
and R only through their ratio, so a design is fixed by the G of Q = G G^T once R is. Two ways
to choose G from a recorded Iref2 and encoder q2m:

* **with a link-velocity reference** (a gyroscope column, as in the paper's Sec. 7): scale the
  rows of a start G (the preset of Table 6/9, or a given one) by exp(theta), theta in R^n, and
  maximise the fit of dq2 (Sec. 6.2) on the training part of the log by Nelder-Mead; report the
  fit on the held-out rest. The start point is theta = 0, so the training fit never gets worse.
* **from the innovations alone** (a robot without gyroscope): the autocovariance least-squares
  (ALS) estimate of Odelson, Rajamani & Rawlings (Automatica 42 (2006) 303-308). For any stable
  predictor x_hat(k+1) = Phi x_hat + ... + L e(k), the innovation e = C x_tilde + v and the
  error x_tilde(k+1) = Abar x_tilde + w - L v, Abar = Phi - L C, give the autocovariances

      c_0 = C P C^T + R,   c_j = C Abar^j P C^T - C Abar^(j-1) L R   (j >= 1),
      P = Abar P Abar^T + Q + L R L^T,

  linear in (Q, R). With Q = sum_i q_i g_i g_i^T over physical noise channels g_i, the sample
  autocovariances of lags 0..N-1 give q_i >= 0 and R >= 0 by non-negative least squares. The
  channels: the motor torque, entering like the current through Gamma_d (the plant's torque
  noise does exactly that, ``reference.Plant``), and, for the 5-/7-state models, a random walk
  of their additional state (tau_ext, x7). ALS is consistent for any stable L, but its variance
  is smallest near the optimal one, so the estimate is repeated with the filter it designs.

What the estimate calls process noise is everything the model does not explain (an
uncompensated friction, a wrong stiffness) as well as true torque noise; the innovations'
whiteness before and after (normalised autocorrelations outside +-1.96/sqrt(K), Ljung-Box)
says how far a Gaussian linear model explains the log.

The G returned for ``flexobs design --kalman-g`` is normalised to the design's R (the one
``--encoder-bits``/``--noise-std`` give), so that the design with that R has the tuned gain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from flexobs.constants import FIT_START, TS
from flexobs.design import ObserverDesign, design_observer
from flexobs.design.kalman import kalman_g, kalman_gain, measurement_variance
from flexobs.errors import DesignError, InputError
from flexobs.model.metrics import fit_percent
from flexobs.model.params import PlantParams
from flexobs.model.variants import Variant
from flexobs.reference import run_observer

__all__ = [
    "MIN_TICKS",
    "InnovationStatistics",
    "TuningResult",
    "innovation_statistics",
    "autocovariance_least_squares",
    "noise_channels",
    "tune_from_innovations",
    "tune_from_gyro",
]

#: the log after FIT_START must hold at least this many ticks (0.6 s: a training and a held-out
#: part of 0.3 s each, or 15 times the ALS lags of innovations)
MIN_TICKS = int(round(FIT_START / TS)) + 1500
#: ALS: autocovariance lags 0..LAGS-1 (16 ms, longer than the observers' slowest time constant
#: that the innovations show)
LAGS = 40
#: gyro: the log row scales theta stay within +-THETA_BOUND (a factor 2.2e4 either way)
THETA_BOUND = 10.0
#: ALS: repetitions with the filter of the previous estimate, until q and R change by < 1 %
ALS_ITERATIONS = 6


@dataclass(frozen=True)
class InnovationStatistics:
    """Whiteness of the innovations e(k) after the start: their rms [rad], the share of the
    normalised autocorrelations rho_1..rho_N outside +-1.96/sqrt(K) (0.05 for white noise),
    the Ljung-Box statistic K (K+2) sum rho_j^2/(K-j) and its chi^2(N) p-value."""

    rms: float
    lags: int
    outside: float
    ljung_box: float
    p_value: float

    def to_dict(self) -> dict[str, float]:
        return {
            "rms": self.rms,
            "lags": self.lags,
            "outside": self.outside,
            "ljung_box": self.ljung_box,
            "p_value": self.p_value,
        }


@dataclass(frozen=True)
class TuningResult:
    """A tuned Kalman design and the evidence for it.

    ``G``: the tuned G of Q = G G^T, normalised to ``R_design`` (what ``--kalman-g`` takes).
    ``method``: "gyro" or "innovations". ``before``/``after``: the statistics of the given
    (or preset) G and of the tuned one: fits of dq2 [%] ("train", "held_out") with a
    gyroscope, else the innovation statistics. ``estimate`` (innovations): the ALS variances
    per channel (``motor_torque`` in N^2 m^2 per tick, the additional state's in its unit^2),
    ``R`` [rad^2]; (gyro): ``theta``, the log row scales of the search's ``start`` G.
    """

    variant: str
    method: str
    G: np.ndarray
    R_design: float
    design: ObserverDesign
    before: dict[str, object]
    after: dict[str, object]
    estimate: dict[str, float] = field(default_factory=dict)
    evaluations: int = 0
    start: str = "preset"  # gyro: the search's start G, "preset", "given" or "innovations"


#: the largest magnitude a log's column may reach, far beyond any robot's (A, rad, rad/s): a
#: log beyond is in other units or corrupt, and its squares overflow the statistics (issue 26)
COLUMN_LIMITS = {"current": 1e4, "position": 1e9, "gyro": 1e6}


def _check_log(Iref2: np.ndarray, q2m: np.ndarray, dq2: np.ndarray | None) -> int:
    arrays = [("current", Iref2), ("position", q2m)] + ([("gyro", dq2)] if dq2 is not None else [])
    K = len(Iref2)
    for name, a in arrays:
        if np.ndim(a) != 1 or len(a) != K:
            raise InputError(f"the {name} column must be a 1-D signal of {K} ticks")
        if not np.all(np.isfinite(a)):
            raise InputError(f"the {name} column holds NaN or inf")
        peak = float(np.max(np.abs(a))) if K else 0.0
        if peak > COLUMN_LIMITS[name]:
            raise InputError(
                f"the {name} column reaches {peak:.3g}, beyond +-{COLUMN_LIMITS[name]:g} (A, rad, "
                "rad/s): is the log in SI units?"
            )
    if K < MIN_TICKS:
        raise InputError(
            f"the log has {K} ticks ({K * TS:g} s); tuning needs at least {MIN_TICKS} "
            f"({MIN_TICKS * TS:g} s: {FIT_START:g} s of start-up, then 0.6 s)"
        )
    return K


def innovation_statistics(e: np.ndarray, start: int, lags: int = LAGS) -> InnovationStatistics:
    """Whiteness of ``e[start:]`` (mean removed) over lags 1..``lags``."""
    from scipy.stats import chi2

    x = np.asarray(e[start:], dtype=float)
    x = x - x.mean()
    K = len(x)
    c0 = float(x @ x)
    if c0 == 0.0:
        raise InputError("the innovations are all zero: the log's position column is constant")
    rho = np.array([float(x[j:] @ x[: K - j]) for j in range(1, lags + 1)]) / c0
    j = np.arange(1, lags + 1)
    q = float(K * (K + 2) * np.sum(rho**2 / (K - j)))
    return InnovationStatistics(
        rms=float(np.sqrt(c0 / K)),
        lags=lags,
        outside=float(np.mean(np.abs(rho) > 1.96 / math.sqrt(K))),
        ljung_box=q,
        p_value=float(chi2.sf(q, lags)),
    )


def noise_channels(design: ObserverDesign) -> dict[str, np.ndarray]:
    """The process-noise channels g_i of Q = sum q_i g_i g_i^T: ``motor_torque`` (per N m of
    torque: Gamma_d / Kt2, undelayed like friction) and, for the 5-/7-state models, a random
    walk of the additional state (its unit vector)."""
    dm = design.dm
    out = {"motor_torque": dm.Gamma_d / design.params.Kt2}
    names = dm.model.state_names
    for extra in ("tau_ext", "x7"):
        if extra in names and not (extra == "tau_ext" and "x7" in names):
            g = np.zeros(dm.n)
            g[names.index(extra)] = 1.0
            out[extra] = g
    return out


def autocovariance_least_squares(
    design: ObserverDesign,
    e: np.ndarray,
    start: int,
    channels: dict[str, np.ndarray],
    lags: int = LAGS,
) -> tuple[dict[str, float], float]:
    """ALS estimate (module docstring) of the channel variances q_i and of R from the
    innovations ``e[start:]`` of the observer ``design``."""
    from scipy.linalg import solve_discrete_lyapunov
    from scipy.optimize import nnls

    dm = design.dm
    n = dm.n
    C = dm.C.reshape(1, n)
    L = design.L.reshape(n, 1)
    Abar = dm.Phi - L @ C
    x = np.asarray(e[start:], dtype=float)
    K = len(x)
    c = np.array([float(x[j:] @ x[: K - j]) / K for j in range(lags)])
    rows = [C]  # C Abar^j, j = 0..lags-1
    for _ in range(1, lags):
        rows.append(rows[-1] @ Abar)
    O = np.vstack(rows)
    cols = []
    for g in channels.values():
        g = g.reshape(n, 1)
        # bilinear: Abar has eigenvalues near 1, where the Kronecker form is ill-conditioned
        P = solve_discrete_lyapunov(Abar, g @ g.T, method="bilinear")
        cols.append(O @ P @ C.T)
    col_r = O @ solve_discrete_lyapunov(Abar, L @ L.T, method="bilinear") @ C.T
    col_r[0, 0] += 1.0
    col_r[1:, 0] -= (O[:-1] @ L)[:, 0]
    cols.append(col_r)
    A = np.hstack(cols)
    scale = np.abs(A).max(axis=0)  # the unknowns differ by orders of magnitude
    if not np.all(np.isfinite(A)) or np.any(scale == 0):
        raise DesignError("the autocovariance least-squares problem is degenerate")
    sol, _ = nnls(A / scale, c)
    sol = sol / scale
    q = {name: float(v) for name, v in zip(channels, sol[:-1], strict=True)}
    return q, float(sol[-1])


def _design(
    variant: Variant, params: PlantParams, G: np.ndarray, encoder_bits: int, noise_std: float
) -> ObserverDesign:
    return design_observer(
        variant, params, kalman_G=G, encoder_bits=encoder_bits, noise_std=noise_std
    )


def _start_g(variant: Variant, params: PlantParams, G0: np.ndarray | None, preset: str):
    if G0 is not None:
        return np.asarray(G0, dtype=float)
    if variant.n == 4:
        raise DesignError(
            "the paper has no 4-state Kalman filter and so no preset to start from: give a start "
            "G (--start-g G.json)"
        )
    return kalman_g(variant.n, params.Ntr2, preset)


def _kalman_variant(variant: Variant | str) -> Variant:
    v = Variant.parse(variant) if isinstance(variant, str) else variant
    if v.kind != "K":
        raise DesignError(f"{v}: tuning chooses Kalman covariances; a Luenberger observer has none")
    if v.do:
        raise DesignError(f"{v}: tune the observer without the disturbance observer (+do)")
    return v


def tune_from_innovations(
    variant: Variant | str,
    params: PlantParams,
    Iref2: np.ndarray,
    q2m: np.ndarray,
    *,
    G0: np.ndarray | None = None,
    preset: str = "simulation",
    encoder_bits: int = 20,
    noise_std: float = 0.0,
    lags: int = LAGS,
) -> TuningResult:
    """G and R from the innovations of the log (ALS, module docstring), starting from the
    filter with ``G0`` (default: the preset); the design R from ``encoder_bits``/``noise_std``."""
    v = _kalman_variant(variant)
    K = _check_log(Iref2, q2m, None)
    start = int(round(FIT_START / TS))
    if not (int(lags) == lags and 2 <= lags <= (K - start) // 10):
        raise InputError(
            f"autocovariance lags {lags} must be an integer in 2..{(K - start) // 10} "
            "(a tenth of the log's ticks after the start)"
        )
    R_design = measurement_variance(encoder_bits, noise_std)
    d0 = _design(v, params, _start_g(v, params, G0, preset), encoder_bits, noise_std)
    fast = _FastObserver(d0, np.asarray(Iref2, dtype=float), np.asarray(q2m, dtype=float))
    channels = noise_channels(d0)
    torque_gain = abs(float(d0.dm.C @ channels["motor_torque"]))  # q2m after a tick per N m
    d, e = d0, fast.innovations(d0.L)
    q: dict[str, float] = {}
    R = math.nan
    for _ in range(ALS_ITERATIONS):
        q_new, R_new = autocovariance_least_squares(d, e, start, channels, lags)
        done = (
            bool(q)
            and R > 0
            and all(abs(q_new[k] - q[k]) <= 0.01 * max(q[k], 1e-300) for k in q)
            and abs(R_new - R) <= 0.01 * R
        )
        q, R = q_new, R_new
        if not any(val > 0 for val in q.values()):
            raise DesignError(
                f"the innovations show no process noise (ALS estimate q = {q}, R = {R:.3g} "
                "rad^2): the log cannot tune Q"
            )
        # far from the optimal filter, the ALS may put all of lag 0 into Q (R = 0): the next
        # filter is then designed with the design's R; the final estimate must have R > 0
        R_used = R if R > 0 else R_design
        # a motor-torque variance of 0 leaves the rigid-body modes unexcited (no stabilising
        # Riccati solution): design with a floor whose one-tick effect on q2m is 1e-3 of the
        # encoder's rms, which changes nothing else
        q_design = dict(q, motor_torque=max(q["motor_torque"], 1e-6 * R_used / torque_gain**2))
        G_phys = np.column_stack([math.sqrt(q_design[k]) * g for k, g in channels.items()])
        G = G_phys * math.sqrt(R_design / R_used)  # the same Q/R under the design's R
        try:
            d = replace(d0, L=kalman_gain(d0.dm, G, R_design)[0], G=G)
        except DesignError as exc:
            raise DesignError(
                f"the innovations' estimate (q = {q}, R = {R:.3g} rad^2) gives no Kalman "
                f"filter: {exc}"
            ) from None
        e = fast.innovations(d.L)
        if done:
            break
    if R <= 0:
        raise DesignError(
            f"the innovations give no positive measurement variance (ALS estimate R = {R:.3g} "
            f"rad^2, q = {q}): the log does not separate process and measurement noise"
        )
    # the reported statistics come from the reference observer: what the Observer FMU computes
    e0 = run_observer(d0, Iref2, q2m).e
    e = run_observer(d, Iref2, q2m).e
    estimate = {k: val for k, val in q.items()}
    estimate["R"] = R
    estimate["torque_noise_std"] = math.sqrt(q["motor_torque"])  # may be 0: 5-/7-state
    return TuningResult(
        str(v),
        "innovations",
        G,
        R_design,
        d,
        innovation_statistics(e0, start, lags).to_dict(),
        innovation_statistics(e, start, lags).to_dict(),
        estimate,
        start="given" if G0 is not None else "preset",
    )


class _FastObserver:
    """dq2_hat of the observers with one model and log but different gains L, as
    ``reference.run_observer`` computes it (the same equations, ARCHITECTURE Sec. 3, not its
    order of operations: equal to ~1e-10 of the signal, not to the bit): the inner loop of the
    Nelder-Mead search.

    x_hat(k+1) = F x_hat(k) + b0(k) + L q2m(k) [- Gamma_d Cw atan(x_hat_i(k))], F = Phi - L C,
    b0 = Gamma1 u(k-1) + Gamma2 u(k-2) + Gamma_p tau_pred(k) independent of L. Without the
    Coulomb term it is linear: in F's eigenvector basis each mode is a first-order recursion,
    which ``scipy.signal.lfilter`` runs in C; with it (or a badly conditioned basis), a loop.
    At the encoder's velocity (``+coulomb-enc``) the Coulomb term is an input, part of b0.
    """

    def __init__(self, design: ObserverDesign, Iref2: np.ndarray, q2m: np.ndarray) -> None:
        dm, p = design.dm, design.params
        self.design, self.q2m = design, q2m
        u1 = np.concatenate([[0.0], Iref2[:-1]])
        u2 = np.concatenate([[0.0, 0.0], Iref2[:-2]])
        b0 = np.outer(dm.Gamma1, u1) + np.outer(dm.Gamma2, u2)  # n x K
        if p.g_sin22 != 0.0 or p.g_cos22 != 0.0:  # the observer's own gravity prediction
            tp = p.g_sin22 * np.sin(q2m / p.Ntr2) + p.g_cos22 * np.cos(q2m / p.Ntr2)
            b0 += np.outer(dm.Gamma_p, tp)
        if design.variant.coulomb_encoder:  # Eq. (27) at (q2m(k) - q2m(k-1))/Ts, 0 at k = 0
            v = np.concatenate([[0.0], np.diff(q2m) / TS])
            b0 -= np.outer(dm.Gamma_d * design.Cw, np.arctan(v))
        self.b0 = b0
        self._loop = design.variant.coulomb and not design.variant.coulomb_encoder

    def states(self, L: np.ndarray) -> np.ndarray:
        """x_hat(k) for k = 0..K-1 (K x n) of the observer with gain ``L``."""
        from scipy.signal import lfilter

        d = self.design
        dm = d.dm
        F = dm.Phi - np.outer(L, dm.C)
        lam, V = np.linalg.eig(F)
        if not self._loop and np.linalg.cond(V) < 1e6:
            Vi = np.linalg.inv(V)
            W = Vi @ self.b0 + np.outer(Vi @ L, self.q2m)  # modal inputs, one row per mode
            Z = [lfilter([0.0, 1.0], [1.0, -li], wi) for li, wi in zip(lam, W, strict=True)]
            return np.real(V @ np.array(Z)).T
        drive = self.b0.T + np.outer(self.q2m, L)
        gd = dm.Gamma_d * d.Cw
        i = d.comp_index
        x = np.zeros(dm.n)
        out = np.empty((len(self.q2m), dm.n))
        for k in range(len(out)):
            out[k] = x
            xn = F @ x + drive[k]
            if self._loop:
                xn -= gd * math.atan(x[i])
            x = xn
        return out

    def dq2_hat(self, L: np.ndarray) -> np.ndarray:
        return self.states(L)[:, self.design.dm.model.dq2_index]

    def innovations(self, L: np.ndarray) -> np.ndarray:
        """e(k) = q2m(k) - C x_hat(k)."""
        return self.q2m - self.states(L) @ self.design.dm.C


def tune_from_gyro(
    variant: Variant | str,
    params: PlantParams,
    Iref2: np.ndarray,
    q2m: np.ndarray,
    dq2: np.ndarray,
    *,
    G0: np.ndarray | None = None,
    preset: str = "simulation",
    encoder_bits: int = 20,
    noise_std: float = 0.0,
    train_fraction: float = 0.5,
    max_evaluations: int = 300,
) -> TuningResult:
    """Row scales of a start G that maximise the dq2 fit [%] on the first ``train_fraction``
    of the log after FIT_START; the fits of ``G0`` (default: the preset) and of the tuned G on
    both parts. The start is ``G0`` if given, else the better on the training part of the
    preset and the innovations' estimate on the training part (``tune_from_innovations``):
    Nelder-Mead is a local search, and a preset far off (Table 9's printed G on the robot:
    -512 % held out) leaves it in a poor basin (87.7 %; 94.7 % from the estimate)."""
    from scipy.optimize import minimize

    v = _kalman_variant(variant)
    K = _check_log(Iref2, q2m, dq2)
    if not (math.isfinite(train_fraction) and 0.1 <= train_fraction <= 0.9):
        raise InputError(f"training fraction {train_fraction} must lie in 0.1..0.9")
    if not (int(max_evaluations) == max_evaluations and max_evaluations >= 1):
        raise InputError(f"max evaluations {max_evaluations} must be a positive integer")
    start = int(round(FIT_START / TS))
    split = start + int(round(train_fraction * (K - start)))
    for part, (a, b) in (("training", (start, split)), ("held-out", (split, K))):
        y = np.asarray(dq2[a:b], dtype=float)
        # Sec. 6.2's denominator, as fit_percent computes it: 0 for a constant gyro (an
        # unplugged sensor) and for one whose variation underflows float64 (issue 26 item 2)
        if not np.linalg.norm(y - y.mean()) > 0:
            raise InputError(
                f"the gyro column does not vary on the {part} part of the log (ticks {a}..{b}: "
                "constant, an unplugged sensor?, or below float64's range): the fit it would "
                "maximise is undefined"
            )
    G_start = _start_g(v, params, G0, preset)
    R_design = measurement_variance(encoder_bits, noise_std)
    Iref2, q2m, dq2 = (np.asarray(a, dtype=float) for a in (Iref2, q2m, dq2))

    def fits(dq2_hat: np.ndarray) -> dict[str, object]:
        return {
            "train": fit_percent(dq2[start:split], dq2_hat[start:split]),
            "held_out": fit_percent(dq2[split:], dq2_hat[split:]),
            "train_ticks": [start, split],
            "held_out_ticks": [split, K],
        }

    d0 = _design(v, params, G_start, encoder_bits, noise_std)
    fast = _FastObserver(d0, Iref2, q2m)

    def design_of(theta: Sequence[float]) -> ObserverDesign:
        # the model is discretised once; a new G only changes the Riccati solution
        G = np.exp(np.asarray(theta))[:, None] * G_start
        return replace(d0, L=kalman_gain(d0.dm, G, R_design)[0], G=G)

    def cost(theta: np.ndarray) -> float:
        try:
            d = design_of(theta)
        except DesignError:  # no stabilising Riccati solution there: a wall for the simplex
            return 1e6
        y = fast.dq2_hat(d.L)[start:split]
        return 1e6 if not np.all(np.isfinite(y)) else -fit_percent(dq2[start:split], y)

    start_from = "given" if G0 is not None else "preset"
    if G0 is None:
        try:
            als = tune_from_innovations(
                v, params, Iref2[:split], q2m[:split], G0=G_start, preset=preset,
                encoder_bits=encoder_bits, noise_std=noise_std,
            )  # fmt: skip
        except (DesignError, InputError):  # no estimate from this log: the preset alone
            als = None
        if als is not None:
            y = fast.dq2_hat(als.design.L)[start:split]
            if np.all(np.isfinite(y)) and -fit_percent(dq2[start:split], y) < cost(np.zeros(v.n)):
                G_start, start_from = als.G, "innovations"
    theta0 = np.zeros(v.n)
    res = minimize(
        cost,
        theta0,
        method="Nelder-Mead",
        # row scales within e^+-THETA_BOUND: beyond, the fit is flat and G meaningless
        bounds=[(-THETA_BOUND, THETA_BOUND)] * v.n,
        # initial simplex: each row scale x e (one natural-log step); stop at 0.01 % fit
        options={
            "maxfev": int(max_evaluations),
            "initial_simplex": np.vstack([theta0, np.eye(v.n)]),
            "fatol": 1e-4,
            "xatol": 1e-3,
        },
    )
    theta = res.x if res.fun <= cost(theta0) else theta0
    d = design_of(theta)
    # the reported fits come from the reference observer: what the Observer FMU computes
    before = fits(run_observer(d0, Iref2, q2m).dq2_hat)
    after = fits(run_observer(d, Iref2, q2m).dq2_hat)
    G = np.exp(theta)[:, None] * G_start
    return TuningResult(
        str(v),
        "gyro",
        G,
        R_design,
        d,
        before,
        after,
        {f"theta[{i + 1}]": float(t) for i, t in enumerate(theta)},
        int(res.nfev),
        start_from,
    )
