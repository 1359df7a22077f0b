"""Kalman covariances tuned from data (flexobs.identify.tuning; issue 17 item 3): on logs of the
experiment generator with known noise the estimates recover it, and on the robot experiment the
tuned 6K beats the G of Tables 6 and 9 on the held-out part of the log."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexobs.batch.spec import PLANT_OPTIONS, load_spec
from flexobs.batch.trajectory import make_trajectory
from flexobs.data import shipped_folder
from flexobs.design import design_observer
from flexobs.design.kalman import measurement_variance
from flexobs.errors import DesignError, InputError
from flexobs.identify.experiment import run_excitation_experiment
from flexobs.identify.tuning import (
    MIN_TICKS,
    _FastObserver,
    innovation_statistics,
    tune_from_gyro,
    tune_from_innovations,
)
from flexobs.model.params import IDENTIFIED, NOMINAL
from flexobs.reference import run_observer

BITS, SIGMA, TORQUE = 16, 2e-5, 0.05  # encoder 16 bits + 20 urad noise; 0.05 N m per tick
R_TRUE = measurement_variance(BITS, SIGMA)  # q^2/12 + sigma^2 = 1.166e-9 rad^2
STOP = 1.6  # s: 3500 ticks after the 0.2 s start


def _log(params, seed=1):
    return run_excitation_experiment(
        params,
        stop_time=STOP,
        encoder_bits=BITS,
        noise_std=SIGMA,
        torque_noise_std=TORQUE,
        seed=seed,
    )


@pytest.fixture(scope="module")
def linear_log():
    """The plant without Coulomb friction: every observer model is exact but for the noise."""
    p = NOMINAL.replace(beta_c22=0.0)
    return p, _log(p)


@pytest.fixture(scope="module")
def nominal_log():
    return NOMINAL, _log(NOMINAL)


def test_als_recovers_torque_noise_and_r_on_the_exact_model(linear_log):
    """Measured: torque noise 1.03 x, R 1.01 x the truth (seed 1, 1.6 s); stated factor 1.15."""
    p, log = linear_log
    r = tune_from_innovations("6K", p, log["Iref2"], log["q2m"], encoder_bits=BITS, noise_std=SIGMA)
    assert r.estimate["torque_noise_std"] / TORQUE == pytest.approx(1.0, rel=0.15)
    assert r.estimate["R"] / R_TRUE == pytest.approx(1.0, rel=0.15)
    # the preset's innovations are far from white, the tuned filter's are white
    assert r.before["p_value"] < 1e-6 and r.before["outside"] > 0.5
    assert r.after["p_value"] > 0.01 and r.after["outside"] <= 0.15
    assert r.after["rms"] < r.before["rms"]
    # the G file designs exactly the tuned gain under the design's R
    d = design_observer("6K", p, kalman_G=r.G, encoder_bits=BITS, noise_std=SIGMA)
    assert np.allclose(d.L, r.design.L, rtol=1e-9, atol=0)


def test_als_with_coulomb_compensation_counts_its_error_as_torque_noise(nominal_log):
    """The nominal plant's Coulomb friction, compensated at the estimate atan(dq2m_hat) instead
    of the truth, leaves a torque error the estimate counts as process noise: measured 1.25 x
    the torque noise (1.6 s, seed 1), R 1.00 x. Stated: R within 15 %, torque noise 0.9-1.6 x."""
    p, log = nominal_log
    r = tune_from_innovations(
        "6K+coulomb", p, log["Iref2"], log["q2m"], encoder_bits=BITS, noise_std=SIGMA
    )
    assert r.estimate["R"] / R_TRUE == pytest.approx(1.0, rel=0.15)
    assert 0.9 <= r.estimate["torque_noise_std"] / TORQUE <= 1.6
    assert r.after["ljung_box"] < 0.01 * r.before["ljung_box"]


def test_als_5_state_recovers_the_torque_noise(linear_log):
    """The 5-state model (no axis 3) gains a second channel, the random walk of tau_ext."""
    p, log = linear_log
    r = tune_from_innovations("5K", p, log["Iref2"], log["q2m"], encoder_bits=BITS, noise_std=SIGMA)
    assert set(r.estimate) == {"motor_torque", "tau_ext", "R", "torque_noise_std"}
    assert r.estimate["torque_noise_std"] / TORQUE == pytest.approx(1.0, rel=0.25)
    assert r.estimate["R"] / R_TRUE == pytest.approx(1.0, rel=0.15)
    assert r.G.shape == (5, 2)


def test_als_7_state_is_refused_with_the_reason(linear_log):
    """Measured: the estimate puts all the process noise on x7; the filter it designs is
    unstable, which tune says instead of writing a G."""
    p, log = linear_log
    with pytest.raises(DesignError, match="innovations' estimate.*gives no Kalman filter"):
        tune_from_innovations("7K", p, log["Iref2"], log["q2m"], encoder_bits=BITS, noise_std=SIGMA)


@pytest.mark.parametrize("variant", ["6K", "6K+coulomb", "5K", "7K+coulomb-enc"])
def test_fast_observer_equals_the_reference(nominal_log, variant):
    """The search's observer (modal lfilter / matrix loop) is the reference's equations."""
    p, log = nominal_log
    d = design_observer(variant, p.replace(g_sin22=3.0, g_cos22=1.0))
    ref = run_observer(d, log["Iref2"], log["q2m"])
    fast = _FastObserver(d, log["Iref2"], log["q2m"])
    scale = np.ptp(ref.dq2_hat)
    assert np.abs(fast.dq2_hat(d.L) - ref.dq2_hat).max() <= 1e-9 * scale
    assert np.abs(fast.innovations(d.L) - ref.e).max() <= 1e-9 * np.ptp(log["q2m"])


def test_gyro_tuning_improves_the_held_out_fit(linear_log):
    p, log = linear_log
    r = tune_from_gyro(
        "6K",
        p,
        log["Iref2"],
        log["q2m"],
        log["dq2"],
        encoder_bits=BITS,
        noise_std=SIGMA,
        max_evaluations=40,
    )
    assert r.evaluations <= 41
    assert r.after["train"] >= r.before["train"]
    assert r.after["held_out"] > r.before["held_out"]
    k0, k1 = r.before["held_out_ticks"]
    assert k1 == len(log["q2m"]) and k0 == r.before["train_ticks"][1]


@pytest.fixture(scope="module")
def robot_log():
    """The robot experiment (experiments/robot.toml: identified plant with Stribeck, link
    Coulomb friction 8 N m, gravity, 18-bit encoder with noise), trajectory "normal", 2 s."""
    spec = load_spec(shipped_folder("experiments") / "robot.toml")
    run = next(r for r in spec.runs if r.inputs["trajectory"] == "normal")
    po = run.plant_overrides()
    opts = {k: po[k] for k in PLANT_OPTIONS if k in po}
    log = make_trajectory(run.trajectory_def, run.plant_params(), opts, 0, 2.0)
    return log, opts


@pytest.mark.parametrize(
    "params, preset", [(NOMINAL, "simulation"), (IDENTIFIED, "identified")], ids=["T6", "T9"]
)
def test_tuned_6k_beats_tables_6_and_9_on_the_robot(robot_log, params, preset):
    """Held-out fit of dq2, measured (2 s, 60 designs): Table 6's G 96.411 -> 96.546 %
    (searched from the preset), the "identified" preset (Table 6 with Table 9's link-3 weight)
    23.31 -> 94.68 % (searched from the innovations' estimate, better on the training part).
    The observer predicts gravity with the identified model, as robot.toml's observers do."""
    log, opts = robot_log
    obs = params.replace(g_sin22=25.0622, g_cos22=4.98587)
    r = tune_from_gyro(
        "6K",
        obs,
        log["Iref2"],
        log["q2m"],
        log["dq2"],
        preset=preset,
        encoder_bits=opts["encoder_bits"],
        noise_std=opts["noise_std"],
        max_evaluations=60,
    )
    assert r.after["held_out"] > r.before["held_out"]
    assert r.after["held_out"] > 90.0
    assert r.start == ("preset" if preset == "simulation" else "innovations")


def test_innovation_statistics_of_white_noise():
    e = np.random.default_rng(0).standard_normal(20000)
    s = innovation_statistics(e, 0, 40)
    assert s.rms == pytest.approx(1.0, rel=0.02)
    assert s.outside <= 0.15 and s.p_value > 0.01
    walk = np.cumsum(e)
    assert innovation_statistics(walk, 0, 40).p_value < 1e-12


def test_bad_requests(linear_log):
    p, log = linear_log
    u, y, g = log["Iref2"], log["q2m"], log["dq2"]
    with pytest.raises(DesignError, match="Luenberger"):
        tune_from_innovations("6L", p, u, y)
    with pytest.raises(DesignError, match="disturbance observer"):
        tune_from_innovations("6K+do", p, u, y)
    with pytest.raises(DesignError, match="start G"):
        tune_from_innovations("4K", p, u, y)
    with pytest.raises(InputError, match="ticks"):
        tune_from_innovations("6K", p, u[: MIN_TICKS - 1], y[: MIN_TICKS - 1])
    bad = y.copy()
    bad[100] = math.nan
    with pytest.raises(InputError, match="NaN"):
        tune_from_innovations("6K", p, u, bad)
    with pytest.raises(InputError, match="lags"):
        tune_from_innovations("6K", p, u, y, lags=1)
    with pytest.raises(InputError, match="training fraction"):
        tune_from_gyro("6K", p, u, y, g, train_fraction=0.95)
    with pytest.raises(InputError, match="gyro"):
        tune_from_gyro("6K", p, u, y, g[:-1])
