import numpy as np
import pytest

from flexobs.design import design_observer
from flexobs.design.disturbance import loop_gain_pv
from flexobs.errors import DesignError
from flexobs.model.params import NOMINAL
from flexobs.reference import run_observer

FEASIBLE = ["4L", "6L", "6K"]


def _polynomial_do(d, z):
    """Independent oracle: Do = D S' / ((z-1) R') from the Diophantine equation in polynomials."""
    dm, L, do = d.dm, d.L, d.disturbance
    F = dm.Phi - np.outer(L, dm.C)
    D = np.real(np.poly(np.linalg.eigvals(F)))
    Pv1 = do.Pv1
    Sp = (1 - do.p) ** do.m / Pv1
    # N(z) = Pv(z) D(z): deg n-1, recovered by interpolation at n points on a circle
    n = dm.n
    pts = 0.5 * np.exp(2j * np.pi * np.arange(n) / n)
    Nvals = loop_gain_pv(dm, L, pts) * np.polyval(D, pts)
    N = np.real(np.linalg.solve(np.vander(pts, n), Nvals))
    Am = np.polymul(np.poly([do.p] * do.m), D)
    rhs = np.polysub(Am, Sp * N)
    Rp, rem = np.polydiv(rhs, [1.0, -1.0])
    assert np.abs(rem).max() <= 1e-9 * np.abs(rhs).max()
    return Sp * np.polyval(D, z) / ((z - 1) * np.polyval(Rp, z))


def _do_tf(do, z):
    return do.C @ np.linalg.solve(z * np.eye(do.n_do) - do.A, do.B)


@pytest.mark.parametrize("base", ["4L", "6L"])
@pytest.mark.parametrize("m", [1, 2])
def test_realisation_equals_polynomial_diophantine_solution(base, m):
    """Polynomial oracle where it is well conditioned (observer poles away from z = 1)."""
    d = design_observer(f"{base}+do", NOMINAL, do_order=m)
    for f in (0.3, 3.0, 30.0, 300.0):
        z = np.exp(2j * np.pi * f * d.dm.Ts)
        ref = _polynomial_do(d, z)
        assert abs(_do_tf(d.disturbance, z) - ref) <= 1e-6 * abs(ref)


@pytest.mark.parametrize("base", FEASIBLE)
@pytest.mark.parametrize("m", [1, 2])
def test_realisation_equals_closed_form(base, m):
    """Do = D S'/((z-1) R') = S' / ((z-p)^m - S' Pv(z)), since (z-1) R' = Am - N S'."""
    d = design_observer(f"{base}+do", NOMINAL, do_order=m)
    do = d.disturbance
    assert do.n_do == d.n + m
    Sp = (1 - do.p) ** m / do.Pv1
    for f in (0.3, 3.0, 30.0, 300.0, 1000.0):
        z = np.exp(2j * np.pi * f * d.dm.Ts)
        ref = Sp / ((z - do.p) ** m - Sp * loop_gain_pv(d.dm, d.L, z)[0])
        assert abs(_do_tf(do, z) - ref) <= 1e-9 * abs(ref)
    # strictly proper with relative degree m: the first m-1 Markov parameters vanish
    markov = [do.C @ np.linalg.matrix_power(do.A, j) @ do.B for j in range(m)]
    assert all(mk == 0.0 for mk in markov[:-1]) and markov[-1] != 0.0
    assert np.max(np.abs(do.poles)) < 1


@pytest.mark.parametrize("base", FEASIBLE)
def test_constant_friction_offset_is_estimated_and_error_vanishes(base):
    d = design_observer(f"{base}+do", NOMINAL)
    dm = d.dm
    K, d0 = 6000, 0.3
    u = 0.5 * np.sin(2 * np.pi * 3 * np.arange(K) * dm.Ts)
    x = np.zeros(dm.n)
    y = np.zeros(K)
    for k in range(K):  # the observer's own model as plant, with a constant input offset
        y[k] = dm.C @ x
        x = dm.Phi @ x + dm.Gamma1 * (u[k - 1] if k else 0) + dm.Gamma2 * (u[k - 2] if k > 1 else 0)
        x = x + dm.Gamma_d * d0
    r = run_observer(d, u, y)
    assert r.d_hat[-1] == pytest.approx(d0, rel=1e-4)
    assert np.abs(r.e[-500:]).max() <= 1e-6 * np.abs(y).max()
    r0 = run_observer(design_observer(base, NOMINAL), u, y)
    assert np.abs(r0.e[-500:]).max() > 1e3 * np.abs(r.e[-500:]).max()


@pytest.mark.parametrize("variant", ["5L+do", "5K+do", "7K+do", "7L+do"])
def test_five_and_seven_state_do_infeasible(variant):
    kw = {"poles_hz": [100, 150, 200, 300]} if variant.startswith("7L") else {}
    with pytest.raises(DesignError, match="zero at z = 1"):
        design_observer(variant, NOMINAL, **kw)


def test_bad_do_order():
    with pytest.raises(DesignError, match="m=3"):
        design_observer("4L+do", NOMINAL, do_order=3)
