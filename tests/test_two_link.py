"""The rigid-body two-link arm (flexobs.model.two_link, issue 18)."""

import math

import numpy as np
import pytest

from flexobs.errors import ParameterError
from flexobs.model.params import IDENTIFIED, NOMINAL
from flexobs.model.two_link import NOMINAL_ARM, Axis3Motor, TwoLinkArm, params_at_q3

SWEEP = math.radians(60.0)


def test_reproduces_nominal_inertia_at_q0():
    np.testing.assert_allclose(NOMINAL_ARM.inertia(0.0), NOMINAL.M, rtol=1e-14)
    NOMINAL_ARM.check_matches(NOMINAL)


def test_m22_varies_at_least_20_percent_over_the_sweep_and_m33_does_not():
    qs = np.linspace(-SWEEP, SWEEP, 121)
    M = np.array([NOMINAL_ARM.inertia(q) for q in qs])
    assert (M[:, 0, 0].max() - M[:, 0, 0].min()) / NOMINAL.M22 >= 0.20
    assert np.all(M[:, 1, 1] == NOMINAL.M33)
    assert np.all(np.linalg.eigvalsh(M) > 0)  # positive definite everywhere


def _christoffel_coriolis(arm: TwoLinkArm, q3: float, dq: np.ndarray) -> np.ndarray:
    """C(q, dq) dq from the Christoffel symbols of M(q) (central differences in q3; M does not
    depend on q2): c_i = sum_jk (dM_ij/dq_k - 0.5 dM_jk/dq_i) dq_j dq_k."""
    h = 1e-6
    dM3 = (arm.inertia(q3 + h) - arm.inertia(q3 - h)) / (2 * h)
    dM = [np.zeros((2, 2)), dM3]  # dM/dq2, dM/dq3
    c = np.zeros(2)
    for i in range(2):
        for j in range(2):
            for k in range(2):
                c[i] += (dM[k][i, j] - 0.5 * dM[i][j, k]) * dq[j] * dq[k]
    return c


@pytest.mark.parametrize("q3", [-1.0, -0.3, 0.0, 0.4, 1.0])
def test_coriolis_is_the_christoffel_form_of_m(q3):
    dq = np.array([1.3, -2.1])
    want = _christoffel_coriolis(NOMINAL_ARM, q3, dq)
    np.testing.assert_allclose(NOMINAL_ARM.coriolis(q3, *dq), want, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize(("q2", "q3"), [(0.0, 0.0), (0.3, -0.8), (-1.2, 0.9)])
def test_gravity_is_the_gradient_of_the_potential(q2, q3):
    arm = TwoLinkArm(**{**NOMINAL_ARM.__dict__, "g": 9.80665})
    h = 1e-6
    grad = [
        (arm.potential(q2 + h, q3) - arm.potential(q2 - h, q3)) / (2 * h),
        (arm.potential(q2, q3 + h) - arm.potential(q2, q3 - h)) / (2 * h),
    ]
    np.testing.assert_allclose(arm.gravity(q2, q3), grad, rtol=1e-7, atol=1e-7)
    # at q3 = 0 link 2's gravity is today's g_sin22 sin q2 + g_cos22 cos q2
    gs, gc = arm.link2_gravity_at_q0()
    assert arm.gravity(q2, 0.0)[0] == pytest.approx(gs * math.sin(q2) + gc * math.cos(q2))


def test_params_at_q3_moves_m22_and_m23_only():
    p = params_at_q3(NOMINAL, NOMINAL_ARM, 0.5)
    M = NOMINAL_ARM.inertia(0.5)
    assert (p.M22, p.M23, p.M33) == (M[0, 0], M[0, 1], M[1, 1])
    assert p.replace(M22=NOMINAL.M22, M23=NOMINAL.M23) == NOMINAL


def test_bad_arms_and_motors_are_refused():
    with pytest.raises(ParameterError, match="m3"):
        TwoLinkArm(**{**NOMINAL_ARM.__dict__, "m3": -1.0})
    with pytest.raises(ParameterError, match="not finite"):
        TwoLinkArm(**{**NOMINAL_ARM.__dict__, "lc3": math.nan})
    with pytest.raises(ParameterError, match="singular"):
        TwoLinkArm(m2=1.0, l2=0.5, lc2=0.0, I2=0.0, m3=1.0, lc3=0.2, I3=0.0)
    with pytest.raises(ParameterError, match="Kt3"):
        Axis3Motor(Jm3=1e-4, Ntr3=100.0, Kt3=0.0, beta_m33=0.0, beta_c33=0.0)
    with pytest.raises(ParameterError, match="differs"):
        NOMINAL_ARM.check_matches(IDENTIFIED)
