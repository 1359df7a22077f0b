import math

import numpy as np
import pytest

from flexobs.design import design_observer
from flexobs.errors import ParameterError
from flexobs.model.discretize import TS, discretize
from flexobs.model.models import build_model
from flexobs.model.params import NOMINAL
from flexobs.model.variants import TABLE_VARIANTS
from flexobs.reference import (
    Excitation,
    ExcitationConfig,
    Plant,
    rng,
    run_observer,
    run_plant,
    simulate,
)


def test_linear_plant_equals_delayed_zoh_model():
    """Friction and gravity off: the RK4 plant's tick map is the 6-state (Phi, Gamma1, Gamma2)."""
    p = NOMINAL.replace(beta_c22=0.0)
    plant = Plant(p, encoder_bits=0)
    dm = discretize(build_model(6, p))
    u = Excitation().current(np.arange(600))
    s = plant.initial_state()
    x = np.zeros(6)
    err = scale = 0.0
    for k in range(600):
        plant.update(s, float(u[k]))
        x = dm.Phi @ x + dm.Gamma1 * (u[k - 1] if k else 0) + dm.Gamma2 * (u[k - 2] if k > 1 else 0)
        err = max(err, np.abs(s.x - x).max())
        scale = max(scale, np.abs(x).max())
    # RK4 truncation at h = 50 us: (|lambda| h)^5 / 120 per step with |lambda| <= 2 pi 41 Hz
    # gives ~1e-12 per tick; it accumulates over 600 ticks
    assert err <= 1e-9 * scale


def test_torque_noise_enters_through_gamma_d():
    """The torque noise is constant over the tick and undelayed, so the tick map gains exactly
    Gamma_d w(k)/Kt2: the process noise Q = (std/Kt2)^2 Gamma_d Gamma_d^T that tuning estimates."""
    p = NOMINAL.replace(beta_c22=0.0)
    plant = Plant(p, encoder_bits=0, torque_noise_std=0.2, seed=5)
    dm = discretize(build_model(6, p))
    s = plant.initial_state()
    x = np.zeros(6)
    err = scale = 0.0
    for k in range(300):
        plant.update(s, 0.0)
        x = dm.Phi @ x + dm.Gamma_d * (plant.torque_noise(k) / p.Kt2)
        err = max(err, np.abs(s.x - x).max())
        scale = max(scale, np.abs(x).max())
    assert scale > 0 and err <= 1e-9 * scale


def test_delay_reaches_motor_after_650_us():
    plant = Plant(NOMINAL, encoder_bits=0)
    s = plant.initial_state()
    plant.update(s, 1.0)  # u(0) = 1, then zero
    assert s.x[2] == 0.0  # nothing arrived during the first tick
    plant.update(s, 0.0)  # [400, 800] us: u(0) acts from 650 us on
    assert s.x[2] > 0.0


def test_encoder_quantisation_and_noise():
    plant = Plant(NOMINAL, encoder_bits=12, noise_std=1e-3, seed=7)
    s = plant.initial_state()
    s.x[5] = 0.123456
    q = 2 * math.pi / 4096
    v = plant.encoder(s)
    assert v / q == pytest.approx(round(v / q), abs=1e-9)
    assert abs(v - 0.123456) < 0.01
    assert Plant(NOMINAL, encoder_bits=12, noise_std=1e-3, seed=7).encoder(s) == v
    assert Plant(NOMINAL, encoder_bits=12, noise_std=1e-3, seed=8).encoder(s) != v
    with pytest.raises(ParameterError):
        Plant(NOMINAL, delay=6.6e-4)
    with pytest.raises(ParameterError, match="not finite"):
        plant.update(s, float("nan"))


def test_torque_noise_is_seeded_per_tick_and_off_by_default():
    """w(k) comes from its own stream (not the encoder's), is constant over the tick, and a
    plant without it runs exactly as before (std 0: the noise term is not even added)."""
    iref2 = Excitation().current(np.arange(500))
    quiet = run_plant(Plant(NOMINAL, encoder_bits=0), iref2)
    noisy = Plant(NOMINAL, encoder_bits=0, torque_noise_std=0.05, seed=3)
    assert noisy.torque_noise(7) == 0.05 * rng.normal(3, rng.STREAM_TORQUE, 7)
    assert noisy.torque_noise(7) != 0.05 * rng.normal(3, rng.STREAM_ENCODER, 7)
    assert Plant(NOMINAL).torque_noise(7) == 0.0
    a = run_plant(noisy, iref2)
    assert np.array_equal(a.q2m, run_plant(noisy, iref2).q2m)
    # the noise moves the motor, and the encoder (no encoder noise) reads that motion
    assert not np.array_equal(a.dq2m, quiet.dq2m)
    assert np.array_equal(a.q2m, a.q2m_true)
    with pytest.raises(ParameterError, match="torque_noise_std"):
        Plant(NOMINAL, torque_noise_std=-1.0)
    with pytest.raises(ParameterError, match="torque_noise_std"):
        Plant(NOMINAL, torque_noise_std=float("nan"))


def test_multisine_rms_and_seed():
    ex = Excitation(ExcitationConfig(noise_rms=0.0))
    k = np.arange(int(round(20.0 / TS)))
    i = ex.current(k)
    assert np.sqrt(np.mean(i**2)) == pytest.approx(4.0, rel=0.05)
    assert ex.freqs[0] == pytest.approx(0.5) and ex.freqs[-1] == pytest.approx(50.0)
    a = Excitation(ExcitationConfig(seed=1)).current(k[:100])
    b = Excitation(ExcitationConfig(seed=2)).current(k[:100])
    assert not np.allclose(a, b)


def test_multisine_blocks_are_the_multisine():
    """current() evaluates sin(w t_k + p) by the addition theorem from its block's first tick:
    equal to the direct sum to rounding, exactly at the blocks' first ticks, and the scalar
    current_at (pythonfmu) equals the vector form to the bit in any order of ticks."""
    import mpmath as mp

    from flexobs.reference import MULTISINE_BLOCK, fxmath

    ex = Excitation(ExcitationConfig(noise_rms=0.0, seed=5))
    k = np.arange(0, int(round(30.0 / TS)), 7)
    t = k * TS
    direct = sum(fxmath.sin_v(w * t + p) for w, p in zip(ex.omegas, ex.phases, strict=True))
    got = ex.current(k)
    # against the exact multisine at t_k = k Ts: within the rounding of the phases w t_k + p
    # (1.5 ulp each, ~1e-12 rad at 30 s) and a few ulp of each sine
    mp.mp.prec = 120
    for kk, g in list(zip(k, got, strict=True))[::50]:
        tk = mp.mpf(int(kk)) * mp.mpf(TS)
        w_p = zip(ex.omegas, ex.phases, strict=True)
        theta = [mp.mpf(float(w)) * tk + mp.mpf(float(p)) for w, p in w_p]
        exact = ex.amplitude * mp.fsum(mp.sin(x) for x in theta)
        bound = ex.amplitude * sum(1.5 * abs(np.spacing(float(x))) + 4 * 2.0**-53 for x in theta)
        assert abs(g - exact) <= bound, kk
    first = k % MULTISINE_BLOCK == 0
    assert first.sum() > 100 and np.array_equal(got[first], ex.amplitude * direct[first])
    rng = np.random.default_rng(0)
    ticks = np.concatenate([rng.integers(0, 10**6, 40), np.arange(30, 70), [0, 15, 16, 17]])
    assert [ex.current_at(int(x)) for x in ticks] == Excitation(ex.config).current(ticks).tolist()


def test_slow_profile_moves_back_and_forth_with_stops():
    cfg = ExcitationConfig(kind="slow", noise_rms=0.0)
    pr = run_plant(Plant(NOMINAL), stop_time=2.0, excitation=Excitation(cfg))
    assert pr.dq2.max() > 0.1 and pr.dq2.min() < -0.1
    at_rest = np.abs(pr.dq2) < 0.01
    assert at_rest.mean() > 0.1  # friction brings the link to rest during the dwells
    assert abs(pr.dq2[int(0.55 / TS)] + 0.05) < 0.01  # the 0.05 rad/s stroke backwards


@pytest.fixture(scope="module")
def fits(multisine_run):
    pr = multisine_run
    out = {}
    for base in TABLE_VARIANTS:
        for comp in ("", "+coulomb"):
            d = design_observer(base + comp, NOMINAL)
            out[base + comp] = run_observer(d, pr.Iref2, pr.q2m).fit(pr)
    return out


def test_coulomb_compensation_improves_every_variant(fits):
    for base in TABLE_VARIANTS:
        without, with_ = fits[base], fits[base + "+coulomb"]
        assert with_ >= without, base
        if without < 99.0:
            assert with_ >= without + 1.0, base


def test_six_state_observers_with_compensation_reach_99(fits):
    assert fits["6L+coulomb"] >= 99.0
    assert fits["6K+coulomb"] >= 99.0


def test_do_estimates_friction(multisine_run):
    pr = multisine_run
    d = design_observer("6L+do", NOMINAL)
    r = run_observer(d, pr.Iref2, pr.q2m)
    # Kt d_hat ~ -(tau_f - beta_m dq2m): the DO sees the friction the model lacks
    nonlinear = -(pr.tau_f - NOMINAL.beta_m22 * pr.dq2m)
    c = np.corrcoef(NOMINAL.Kt2 * r.d_hat[500:], nonlinear[500:])[0, 1]
    assert c > 0.6


def test_simulate_matches_separate_runs():
    d = design_observer("4L+coulomb", NOMINAL)
    pr, r = simulate(d, stop_time=0.4)
    r2 = run_observer(d, pr.Iref2, pr.q2m)
    assert np.array_equal(r.dq2_hat, r2.dq2_hat)
    assert np.allclose(r.q2m_hat + r.e, pr.q2m, rtol=0, atol=1e-12)


@pytest.mark.parametrize("variant", ["6L+coulomb+do", "4L", "7K+coulomb", "6L+coulomb-enc+do"])
def test_observers_from_fmu_parameters_equal_those_from_the_design(variant):
    """Observer/DisturbanceObserver.from_parameters (stored numbers, e.g. an .ssv) build the
    very observer the design does, so a prediction from stored numbers runs the same code."""
    from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
    from flexobs.reference import DisturbanceObserver, Observer

    d = design_observer(variant, NOMINAL)
    a, b = Observer(d), Observer.from_parameters(observer_parameters(d))
    names = ("n", "Phi", "G1", "G2", "Gd", "Gp", "C", "L", "coulomb", "coulomb_velocity", "Cw")
    for name in (*names, "i", "dq2_index"):
        assert getattr(b, name) == getattr(a, name), name
    assert (b.g_sin, b.g_cos, b.Ntr) == (a.g_sin, a.g_cos, a.Ntr)
    do = DisturbanceObserver.from_parameters(disturbance_parameters(d))
    if d.disturbance is None:
        assert do.n == 0
    else:
        ref = DisturbanceObserver(d.disturbance.A, d.disturbance.B, d.disturbance.C)
        assert (do.A, do.B, do.C) == (ref.A, ref.B, ref.C)
    bad = dict(observer_parameters(d), comp_index=d.n + 1)
    with pytest.raises(ParameterError, match="comp_index"):
        Observer.from_parameters(bad)
    with pytest.raises(ParameterError, match="coulomb_velocity"):
        Observer.from_parameters(dict(observer_parameters(d), coulomb_velocity=2))


def test_coulomb_at_the_encoder_is_eq27_at_the_backward_difference():
    """``+coulomb-enc`` (issue 17): the observer is the one without compensation driven by
    d = -Cw atan((q2m(k) - q2m(k-1))/Ts), 0 at the first tick; it is that, to the bit, with
    the compensation fed in by hand through d_hat."""
    from flexobs.constants import TS
    from flexobs.reference import Observer, fxmath

    pr = run_plant(Plant(NOMINAL, encoder_bits=20), Excitation().current(np.arange(1500)))
    enc = design_observer("7K+coulomb-enc", NOMINAL)
    got = run_observer(enc, pr.Iref2, pr.q2m)
    plain = Observer(design_observer("7K", NOMINAL))
    s = plain.initial_state()
    out = []
    for k in range(len(pr.q2m)):
        out.append(s.x_hat[0])
        v = (pr.q2m[k] - pr.q2m[k - 1]) / TS if k else 0.0
        plain.update(s, float(pr.Iref2[k]), float(pr.q2m[k]), 0.0, -enc.Cw * fxmath.atan(v))
    assert np.array_equal(got.dq2_hat, np.array(out))
    bare = run_observer(design_observer("7K", NOMINAL), pr.Iref2, pr.q2m)
    assert not np.array_equal(got.dq2_hat, bare.dq2_hat)
