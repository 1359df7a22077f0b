from dataclasses import replace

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
    """Polynomial oracle where it is well conditioned (observer poles away from z = 1; with
    m = 3 the degree-9 polynomials of 6L lose 1.3e-6 at 0.3 Hz: the closed form covers it)."""
    d = design_observer(f"{base}+do", NOMINAL, do_order=m)
    for f in (0.3, 3.0, 30.0, 300.0):
        z = np.exp(2j * np.pi * f * d.dm.Ts)
        ref = _polynomial_do(d, z)
        assert abs(_do_tf(d.disturbance, z) - ref) <= 1e-6 * abs(ref)


@pytest.mark.parametrize("base", FEASIBLE)
@pytest.mark.parametrize("m", [1, 2, 3])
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
    with pytest.raises(DesignError, match="m=4"):
        design_observer("4L+do", NOMINAL, do_order=4)
    # m = 3 fits the FMU's 9 DO states on n <= 6 only
    with pytest.raises(DesignError, match="m=3 on the 7-state model has 10 states"):
        design_observer("7K+do", NOMINAL, do_order=3)


# ---- noise gain (issue 17): the DO never amplifies a disturbance by more than the bound


def _transfer_peak_and_encoder_gain(d):
    """Independent of the design code's shortcuts: T = d -> d_hat and y -> d_hat = T / P
    (P = C (zI - Phi)^-1 Gamma_d) on a dense linear grid, the H2 norm by quadrature."""
    dm, do = d.dm, d.disturbance
    w = np.linspace(1e-4, np.pi, 40001)
    z = np.exp(1j * w)
    Pv = loop_gain_pv(dm, d.L, z)
    P = np.array([dm.C @ np.linalg.solve(zz * np.eye(dm.n) - dm.Phi, dm.Gamma_d) for zz in z])
    T = ((1 - do.p) / (z - do.p)) ** do.m * Pv / do.Pv1
    return float(np.abs(T).max()), float(np.sqrt(np.trapezoid(np.abs(T / P) ** 2, w) / np.pi))


@pytest.mark.parametrize(
    "variant, params, preset",
    [("6L+do", "nominal", "simulation"), ("6L+do", "identified", "identified")],
)
def test_noise_gains_match_an_independent_frequency_response(variant, params, preset):
    from flexobs.model.params import NAMED

    d = design_observer(variant, NAMED[params], preset=preset)
    peak, enc = _transfer_peak_and_encoder_gain(d)
    assert d.disturbance.noise_gain == pytest.approx(peak, rel=2e-2)
    assert d.disturbance.encoder_gain == pytest.approx(enc, rel=1e-2)


def test_paper_prescription_kept_where_its_noise_gain_is_low():
    """6L+do on the nominal set with Table 5's poles: m = 1 at 10 Hz as in the paper."""
    do = design_observer("6L+do", NOMINAL).disturbance
    assert (do.m, do.pole_hz, do.rejected) == (1, 10.0, ())
    assert do.noise_gain < 1.5


def test_fast_inner_observer_gets_a_do_within_the_bound():
    """6L on the identified set with Table 8's 200-300 Hz poles: the paper's DO would amplify
    a disturbance 94 times near 250 Hz (the identified rows' collapse); the design takes more
    roll-off instead (m = 3 at the paper's 10 Hz: T's peak near 250 Hz falls by ~f_peak/f_do
    per pole) and records what it rejected."""
    from flexobs.design.disturbance import NOISE_GAIN_MAX
    from flexobs.model.params import IDENTIFIED

    do = design_observer("6L+do", IDENTIFIED, preset="identified").disturbance
    assert do.noise_gain <= NOISE_GAIN_MAX
    assert (do.m, do.pole_hz) == (3, 10.0) and do.n_do == 9
    assert do.rejected[0][:2] == (1, 10.0) and do.rejected[0][2] > 50
    assert do.rejected[1][:2] == (2, 10.0) and do.rejected[1][2] > NOISE_GAIN_MAX
    with pytest.raises(
        DesignError, match=r"noise gain .* exceeds 2 \(m=1, 10 Hz.*m=3, 10 Hz passes"
    ):
        design_observer("6L+do", IDENTIFIED, preset="identified", do_order=1, do_pole_hz=10.0)


def test_identified_6l_do_no_longer_collapses_on_the_identified_plant():
    """The closed loop of the case above on its own plant (multisine, 1 s): the paper's DO
    (accepted here by raising the bound) collapses the estimate, as in issue 14 item 10; the
    design within the bound does not. (Table 8's fast inner observer itself fits only ~31 %
    on this friction-rich scenario, with or without the DO: the DO no longer makes it diverge.)
    """
    from flexobs.design.disturbance import design_disturbance_observer
    from flexobs.model.params import IDENTIFIED
    from flexobs.reference import simulate

    d = design_observer("6L+do", IDENTIFIED, preset="identified")
    plant, obs = simulate(d, IDENTIFIED, stop_time=1.0)
    paper_do = design_disturbance_observer(d.dm, d.L, 1, 10.0, noise_gain_max=1e3)
    plant, paper = simulate(replace(d, disturbance=paper_do), IDENTIFIED, stop_time=1.0)
    assert paper.fit(plant) < -1000.0
    assert obs.fit(plant) > 0.0
