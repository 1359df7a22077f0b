"""The two-axis reference plant and the axis-3 sweep (issue 18)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexobs.constants import DELAY, TS
from flexobs.errors import ParameterError
from flexobs.model.params import IDENTIFIED, NOMINAL
from flexobs.model.two_link import NOMINAL_ARM, NOMINAL_MOTOR3, TwoLinkArm
from flexobs.reference import Excitation, ExcitationConfig, Plant
from flexobs.reference.axis3_sweep import Axis3Sweep, Axis3SweepConfig
from flexobs.reference.two_axis_plant import TwoAxisPlant


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"noise_std": 1e-6, "seed": 3, "beta_s22": 0.1, "beta_lc22": 0.05},
        {"params": NOMINAL.replace(g_sin22=4.0, g_cos22=-2.5), "encoder_bits": 0},
    ],
)
def test_axis3_braked_is_the_one_axis_plant_bit_for_bit(options):
    options = dict(options)
    params = options.pop("params", NOMINAL)
    one = Plant(params, **options)
    two = TwoAxisPlant(params, axis3_moving=False, **options)
    ex = Excitation()
    u = ex.current(np.arange(500))
    s1, s2 = one.initial_state(), two.initial_state()
    for k in range(500):
        assert two.encoder(s2) == one.encoder(s1)
        assert two.encoder3(s2) == 0.0  # the braked motor stays at q0
        one.update(s1, float(u[k]))
        two.update(s2, float(u[k]), 3.0)  # the brake holds whatever Iref3 says
        assert np.array_equal(s2.x, s1.x)


def _independent_rhs(arm: TwoLinkArm, i2: float, i3: float):
    """The two-axis equations from the arm's M(q), C(q, dq) dq, G(q) with numpy's solve."""
    p, m3 = NOMINAL, NOMINAL_MOTOR3

    def rhs(_t, x):
        dq2, dq3, dq2m, q2, q3, q2m, dq3m, q3m = x
        tau_l = np.array(
            [
                p.K22 * (q2m / p.Ntr2 - q2) + p.beta_ml22 * (dq2m / p.Ntr2 - dq2),
                p.K33 * (q3m / m3.Ntr3 - q3) + p.beta_ml33 * (dq3m / m3.Ntr3 - dq3),
            ]
        )
        rhs_l = (
            tau_l
            - np.array([p.beta_l22 * dq2, p.beta_l33 * dq3])
            - arm.coriolis(q3, dq2, dq3)
            - arm.gravity(q2, q3)
        )
        ddq = np.linalg.solve(arm.inertia(q3), rhs_l)
        f2 = p.beta_c22 * math.atan(dq2m) + p.beta_m22 * dq2m
        f3 = m3.beta_c33 * math.atan(dq3m) + m3.beta_m33 * dq3m
        ddq2m = (p.Kt2 * i2 - f2 - tau_l[0] / p.Ntr2) / p.Jm2
        ddq3m = (m3.Kt3 * i3 - f3 - tau_l[1] / m3.Ntr3) / m3.Jm3
        return [ddq[0], ddq[1], ddq2m, dq2, dq3, dq2m, ddq3m, dq3m]

    return rhs


def test_moving_axis3_integrates_the_rigid_body_equations():
    """Step currents on both motors, gravity on: the RK4 plant against scipy's solve_ivp of the
    same equations written from the arm's M, C, G (the step reaches the motors at DELAY)."""
    arm = TwoLinkArm(**{**NOMINAL_ARM.__dict__, "g": 9.80665})
    plant = TwoAxisPlant(NOMINAL, arm=arm, axis3_moving=True, encoder_bits=0)
    i2, i3 = 2.0, 1.5
    K = 250  # 0.1 s
    s = plant.initial_state()
    for _ in range(K):
        plant.update(s, i2, i3)
    tol = {"rtol": 1e-11, "atol": 1e-13, "method": "DOP853"}
    first = solve_ivp(_independent_rhs(arm, 0.0, 0.0), (0.0, DELAY), np.zeros(8), **tol)
    rest = solve_ivp(_independent_rhs(arm, i2, i3), (DELAY, K * TS), first.y[:, -1], **tol)
    want = rest.y[:, -1]
    scale = np.abs(rest.y).max(axis=1)
    # measured: up to 8e-9 of each state's range (RK4 at h = 50 us against the DOP853 solution)
    assert np.all(np.abs(s.x - want) <= 1e-7 * scale)
    assert abs(want[4]) > 0.01 and abs(want[7]) > 1.0  # axis 3 really moved


def test_two_axis_plant_refuses_inconsistent_setups():
    with pytest.raises(ParameterError, match="differs"):
        TwoAxisPlant(IDENTIFIED, axis3_moving=True)
    with pytest.raises(ParameterError, match="g_sin22"):
        TwoAxisPlant(NOMINAL.replace(g_sin22=1.0), axis3_moving=True)
    plant = TwoAxisPlant(NOMINAL, axis3_moving=True)
    with pytest.raises(ParameterError, match="Iref3"):
        plant.update(plant.initial_state(), 0.0, math.inf)


def test_sweep_waypoints_start_at_rest_and_alternate():
    sw = Axis3Sweep(Axis3SweepConfig(seed=1))
    amp = sw.config.amplitude
    assert sw.trajectory(0) == (0.0, 0.0, 0.0)
    w = [sw.waypoint(j) for j in range(1, 9)]
    assert all((wj > 0) == (j % 2 == 1) for j, wj in enumerate(w, start=1))
    assert all(0.75 * amp <= abs(wj) < amp for wj in w)
    assert w != [Axis3Sweep(Axis3SweepConfig(seed=2)).waypoint(j) for j in range(1, 9)]
    # a stroke ends at rest on its waypoint
    end = int(round(sw.config.segment / TS))
    q, v, a = sw.trajectory(end)
    assert q == pytest.approx(w[0], abs=1e-12) and v == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ParameterError, match="90 deg"):
        Axis3SweepConfig(amplitude=2.0)
    with pytest.raises(ParameterError, match="at least one tick"):
        Axis3SweepConfig(segment=1e-300)  # floor(t / segment) would outgrow the C int64


def test_sweep_current_is_the_shared_feed_forward():
    """Iref3 = profile.feed_forward_current of the sweep's speed and acceleration (the formula
    the slow profile of axis 2 uses), scalar and vector forms alike."""
    from flexobs.reference.profile import feed_forward_current

    sw = Axis3Sweep(Axis3SweepConfig(seed=4))
    ks = np.arange(0, 6000, 7)
    va = np.array([sw.trajectory(int(k))[1:] for k in ks])
    scalar = [feed_forward_current(sw.config, float(v), float(a)) for v, a in va]
    assert np.array_equal(sw.current(ks), scalar)
    assert np.array_equal(feed_forward_current(sw.config, va[:, 0], va[:, 1]), scalar)


def test_open_loop_sweep_moves_q3_about_its_reference(two_axis_run):
    ex, run = two_axis_run
    ref = ex.axis3.reference(np.arange(len(run.t)))
    assert np.degrees(run.q3).max() > 45.0 and np.degrees(run.q3).min() < -45.0
    # measured over these 2 s: 3.8 deg (the inertial coupling is not fed forward)
    assert np.degrees(np.abs(run.q3 - ref)).max() < 6.0
    # the encoder q3m reads the motor: q3m/Ntr3 is q3 up to the joint's deflection
    assert np.abs(run.q3m / NOMINAL_MOTOR3.Ntr3 - run.q3).max() < 0.03
    assert np.array_equal(run.Iref2, Excitation(ExcitationConfig(seed=0)).current(np.arange(5000)))
