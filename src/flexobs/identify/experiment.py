"""The friction-identification experiment of the paper's Sec. 5.3, run on the simulated plant.

A movement program drives axis 2 back and forth at constant speed over a significant angle,
five times with a different speed ("the measurement cycle is repeated 5 times by changing the
speed"). Here the program is a trapezoidal link-speed profile per speed: ramp up, hold at
constant speed, ramp down, dwell at rest, then the same stroke backwards, so both directions
cover the same angles. A simple PD position loop on the motor encoder (400 us tick) tracks it,
with a feed-forward of the reference acceleration times the rigid-body inertia but NO gravity
and NO friction feed-forward: the logged current therefore holds friction and gravity, which
is what the identification (``flexobs.identify.friction``) has to separate.

Gravity is ON: the paper's simulation scenario has none, but its robot does, and method 2 of
Sec. 5.3 exists to remove it. The default link-2 gravity g_sin22 = 25 N m, g_cos22 = 5 N m is
illustrative (not Comau's data), an option of the config.

Only axis 2 can run: the plant brakes axis 3's motor (ARCHITECTURE Sec. 3).

This module also reads and writes the plain CSV logs (one header row of column names, one row
per tick) that ``flexobs identify`` consumes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexobs.constants import TS
from flexobs.cosim.csvlog import read_csv_columns, write_csv_columns
from flexobs.errors import ParameterError
from flexobs.model.params import NOMINAL, PlantParams, check_bounds, check_speeds
from flexobs.reference import Plant, run_position_loop
from flexobs.reference.profile import Piece, sample_profile, stroke_pieces

__all__ = [
    "FrictionExperimentConfig",
    "ExperimentLog",
    "profile_pieces",
    "reference_profile",
    "run_friction_experiment",
    "write_csv",
    "read_csv",
    "LOG_COLUMNS",
    "EXCITATION_LOG_COLUMNS",
    "run_excitation_experiment",
]

#: Column order of the experiment's CSV log.
LOG_COLUMNS: tuple[str, ...] = ("time", "q2m", "Iref2", "dq2m", "tau_f", "q2m_ref")


@dataclass(frozen=True)
class FrictionExperimentConfig:
    """Settings of the Sec. 5.3 movement program (link-side units unless named otherwise).

    ``speeds`` [rad/s link] one back-and-forth stroke pair per speed (motor speed = Ntr2 times);
    ``stroke`` [rad link] the longest constant-speed section and ``hold`` [s] its longest
    duration: each section lasts min(hold, stroke/speed), so the slow speeds do not make the log
    long; ``accel`` [rad/s^2 link] of the ramps; ``dwell`` [s] at rest after each stroke;
    ``settle`` [s] at rest before the first one (the plant starts at x = 0, off its gravity
    equilibrium). ``g_sin22``, ``g_cos22`` [N m, link side] replace the parameter set's gravity.
    ``bandwidth_hz`` and ``damping`` place the PD loop's rigid-body poles. 12 Hz is below the
    first resonance (zero 17.8 Hz, pole 22 Hz) and stays stable with it, because the loop is
    collocated (motor encoder, motor torque); it must not be much lower, because near zero
    speed the atan friction acts as a damper of slope beta_c22 = 0.34 N m s/rad, ~13 times the
    loop's Kd at 5 Hz, and the low-speed strokes would creep to their plateau over ~1 s.
    ``encoder_bits``, ``noise_std`` [rad], ``seed`` go to the plant's encoder.
    """

    axis: int = 2
    speeds: tuple[float, ...] = (0.04, 0.1, 0.2, 0.4, 0.8)
    stroke: float = 0.6
    hold: float = 1.0
    accel: float = 4.0
    dwell: float = 0.25
    settle: float = 0.4
    g_sin22: float = 25.0
    g_cos22: float = 5.0
    bandwidth_hz: float = 12.0
    damping: float = 1.0
    encoder_bits: int = 20
    noise_std: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.axis != 2:
            raise ParameterError(
                f"axis {self.axis} is not supported: the plant brakes axis 3's motor (ARCHITECTURE "
                "Sec. 3), so only --axis 2 can run the friction experiment"
            )
        object.__setattr__(self, "speeds", check_speeds(self.speeds, "experiment"))
        positive = ("stroke", "hold", "accel", "bandwidth_hz", "damping")
        check_bounds(self, "experiment", ("dwell", "settle", "noise_std"), positive)
        for name in ("g_sin22", "g_cos22"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"experiment parameter {name} must be finite")
        if self.bandwidth_hz >= 0.1 / TS:
            raise ParameterError(
                f"position-loop bandwidth {self.bandwidth_hz} Hz is too high for the "
                f"{TS * 1e6:.0f} us tick (keep it below {0.1 / TS:.0f} Hz)"
            )


def profile_pieces(config: FrictionExperimentConfig) -> list[Piece]:
    """(duration [s], start speed [rad/s], acceleration [rad/s^2]) pieces, link side."""
    c = config
    return [(c.settle, 0.0, 0.0)] + stroke_pieces(c.speeds, c.accel, c.hold, c.dwell, c.stroke)


def reference_profile(
    config: FrictionExperimentConfig, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Link-side reference position, speed and acceleration of the program at times ``t``."""
    return sample_profile(profile_pieces(config), t, periodic=False)


@dataclass
class ExperimentLog:
    """One run of the experiment, sampled at the ticks k = 0..K-1.

    ``q2m`` is the encoder reading [rad motor], ``Iref2`` the commanded current [A];
    ``dq2m`` [rad/s], ``tau_f`` [N m] (the plant's motor friction) and ``q2m_ref`` are the truth
    and the reference, kept for checking an identification, not for it.
    """

    time: np.ndarray
    q2m: np.ndarray
    Iref2: np.ndarray
    dq2m: np.ndarray
    tau_f: np.ndarray
    q2m_ref: np.ndarray
    params: PlantParams
    config: FrictionExperimentConfig
    truth: dict[str, float] = field(default_factory=dict)

    def columns(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in LOG_COLUMNS}


def run_friction_experiment(
    params: PlantParams = NOMINAL, config: FrictionExperimentConfig | None = None
) -> ExperimentLog:
    """Run the plant (``flexobs.reference.Plant``) under the PD loop through the program.

    The loop, at each tick k: I(k) = (J a_ref + Kp (r - y) + Kd (dr - dy)) / Kt2, with y the
    encoder reading, dy its backward difference, r, dr, a_ref the motor-side reference, and
    J = Jm2 + M22/Ntr2^2 the rigid-body inertia seen by the motor. The current reaches the
    motor 650 us later (the plant's delay).
    """
    c = config or FrictionExperimentConfig()
    p = params.replace(g_sin22=c.g_sin22, g_cos22=c.g_cos22)
    plant = Plant(p, encoder_bits=c.encoder_bits, noise_std=c.noise_std, seed=c.seed)
    N = p.Ntr2
    J = p.Jm2 + p.M22 / N**2
    w = 2.0 * math.pi * c.bandwidth_hz
    kp, kd = J * w * w, 2.0 * c.damping * J * w

    duration = sum(piece[0] for piece in profile_pieces(c)) + c.dwell
    K = int(math.ceil(duration / TS)) + 1
    t = np.arange(K) * TS
    ql, vl, al = reference_profile(c, t)
    r, dr, ar = N * ql, N * vl, N * al

    u, y, X = run_position_loop(plant, r, dr, ar, inertia=J, kp=kp, kd=kd, Kt=p.Kt2)
    dq2m = X[:, 2]
    tau_f = np.array([plant.motor_friction(float(v)) for v in dq2m])
    truth = {
        "beta_m22": p.beta_m22,
        "beta_c22": p.beta_c22,
        "g_sin22": p.g_sin22,
        "g_cos22": p.g_cos22,
        "Kt2": p.Kt2,
        "Ntr2": N,
        "inertia": J,
    }
    return ExperimentLog(t, y, u, dq2m, tau_f, r, p, c, truth)


# --------------------------------------------------------------- the observer's log (tune)

#: Column order of the excitation experiment's CSV log (dq2: the link's gyroscope).
EXCITATION_LOG_COLUMNS: tuple[str, ...] = ("time", "Iref2", "q2m", "dq2", "dq2m")


def run_excitation_experiment(
    params: PlantParams = NOMINAL,
    excitation: str = "multisine",
    *,
    stop_time: float = 4.0,
    encoder_bits: int = 20,
    noise_std: float = 0.0,
    torque_noise_std: float = 0.0,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """The paper's simulation scenario (Sec. 6: open-loop ``excitation`` current, gravity as in
    ``params``) on the plant with known noise: the encoder's quantisation and ``noise_std``
    [rad] (R = q^2/12 + sigma^2) and the seeded motor-torque noise ``torque_noise_std`` [N m]
    per tick (Q = (std/Kt2)^2 Gamma_d Gamma_d^T): the log on which ``flexobs tune`` must recover
    them. Columns ``EXCITATION_LOG_COLUMNS``; ``seed`` drives excitation and noise alike."""
    from flexobs.reference import Excitation, ExcitationConfig, run_plant

    plant = Plant(
        params,
        encoder_bits=encoder_bits,
        noise_std=noise_std,
        torque_noise_std=torque_noise_std,
        seed=seed,
    )
    ex = Excitation(ExcitationConfig(kind=excitation, seed=seed))
    r = run_plant(plant, stop_time=stop_time, excitation=ex)
    return {"time": r.t, "Iref2": r.Iref2, "q2m": r.q2m, "dq2": r.dq2, "dq2m": r.dq2m}


# ------------------------------------------------------------------------------- CSV logs


def write_csv(path: str | Path, columns: Mapping[str, np.ndarray]) -> Path:
    """Write equal-length columns as a plain CSV (a header row, then one row per sample); the
    path. Values round-trip exactly and the file is replaced atomically: the one CSV writer,
    :func:`flexobs.cosim.csvlog.write_csv_columns`."""
    return write_csv_columns(path, columns)


def read_csv(path: str | Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    """Read the named columns of a CSV log with one header row; every value must be a finite
    number (an empty cell, text, NaN or inf is an ``InputError`` naming the line and column).
    The one CSV reader of flexobs: :func:`flexobs.cosim.csvlog.read_csv_columns`."""
    return read_csv_columns(path, names, time_column=None)
