import numpy as np
import pytest

from flexobs.errors import DesignError
from flexobs.model.discretize import DELAY, TS, discretize
from flexobs.model.models import build_model
from flexobs.model.params import NOMINAL


def _rk4_fine(A, b, x0, u_of_t, T, steps):
    """Finely sub-stepped RK4 of dx/dt = A x + b u(t) over [0, T]."""
    h = T / steps
    x = x0.copy()
    for i in range(steps):
        t = i * h
        u = u_of_t(t + 0.5 * h)  # piecewise-constant input: constant inside each sub-step

        def f(y, u=u):
            return A @ y + b * u

        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("n", [4, 5, 6, 7])
def test_delayed_zoh_matches_fine_integration(n):
    m = build_model(n, NOMINAL)
    dm = discretize(m)
    rng = np.random.default_rng(n)
    x0 = rng.normal(size=n) * 1e-3
    u1, u2, d, tp = 0.7, -1.3, 0.25, 2.0
    tau = DELAY - TS  # u(k-2) acts on [0, tau), u(k-1) on [tau, Ts)
    steps = 1600  # multiple of Ts/tau's grid: 250 us and 150 us both land on sub-step bounds

    def u_total(t):
        return (u2 if t < tau else u1) + d

    x_fine = _rk4_fine(m.A, m.B, x0, u_total, TS, steps)
    # the load torque through B1, integrated the same way
    x_fine += _rk4_fine(m.A, m.B1, np.zeros(n), lambda t: tp, TS, steps)
    x_zoh = dm.Phi @ x0 + dm.Gamma1 * u1 + dm.Gamma2 * u2 + dm.Gamma_d * d + dm.Gamma_p * tp
    scale = np.abs(x_fine).max()
    assert np.abs(x_zoh - x_fine).max() <= 1e-10 * scale


def test_gamma_split_adds_up_to_undelayed_input():
    dm = discretize(build_model(6, NOMINAL))
    # constant input: the delayed pieces together equal the undelayed ZOH input matrix
    scale = np.abs(dm.Gamma_d).max()
    assert np.abs(dm.Gamma1 + dm.Gamma2 - dm.Gamma_d).max() <= 1e-14 * scale


def test_delay_outside_supported_range():
    with pytest.raises(DesignError, match="delay"):
        discretize(build_model(4, NOMINAL), delay=9e-4)
    with pytest.raises(DesignError, match="delay"):
        discretize(build_model(4, NOMINAL), delay=1e-4)
