import control
import numpy as np
import pytest

from flexobs.design import design_observer
from flexobs.design.kalman import measurement_variance
from flexobs.errors import DesignError
from flexobs.model.params import NOMINAL


@pytest.mark.parametrize("n", [5, 6, 7])
def test_gain_equals_control_dare_oracle(n):
    d = design_observer(f"{n}K", NOMINAL)
    Phi, C = d.dm.Phi, d.dm.C.reshape(1, -1)
    Q = d.G @ d.G.T
    P, _, Gc = control.dare(Phi.T, C.T, Q, np.array([[d.R]]))
    L_oracle = np.asarray(Gc).ravel()  # (C P C' + R)^-1 C P Phi' = (Phi K)'
    assert np.abs(d.L - L_oracle).max() <= 1e-9 * np.abs(L_oracle).max()
    # DARE residual of the oracle's P, and the closed loop is stable
    S = C @ P @ C.T + d.R
    res = Phi @ (P - P @ C.T @ np.linalg.solve(S, C @ P)) @ Phi.T + Q - P
    assert np.abs(res).max() <= 1e-9 * np.abs(P).max()
    assert np.max(np.abs(d.poles)) < 1


def test_measurement_variance():
    q = 2 * np.pi / 2**20
    assert measurement_variance(20) == pytest.approx(q * q / 12)
    assert measurement_variance(20, 1e-5) == pytest.approx(q * q / 12 + 1e-10)
    with pytest.raises(DesignError, match="R"):
        measurement_variance(0, 0.0)
    # 1000 bits is not "an ideal encoder": the plant's range is the rule
    for bits in (41, 1000, -1, 2.5):
        with pytest.raises(DesignError, match=r"integer in 0\.\.40"):
            measurement_variance(bits, 1e-5)


def test_four_state_kalman_needs_explicit_g():
    with pytest.raises(DesignError, match="no 4-state Kalman"):
        design_observer("4K", NOMINAL)
    G = np.diag([1.0, 10.0, 1e-2, 1.0])
    d = design_observer("4K", NOMINAL, kalman_G=G)
    assert np.max(np.abs(d.poles)) < 1
    with pytest.raises(DesignError, match="rows"):
        design_observer("4K", NOMINAL, kalman_G=np.eye(3))


def test_identified_6k_preset_is_table9_dq3_weight_on_table6():
    """Issue 17: Table 9's printed diagonal makes dq2_hat's DC sensitivity to a motor-side
    disturbance 0.92 rad/s per A on our model (the robot's 6K+do fit -3.4 %); the preset takes
    only its link-3 velocity weight, which keeps it near 0.1 (Table 6: 0.0015)."""
    import numpy as np

    from flexobs.design import design_observer
    from flexobs.design.kalman import TABLE9_DIAGONAL_6, kalman_g
    from flexobs.model.params import IDENTIFIED

    def sensitivity(G):
        d = design_observer("6K", IDENTIFIED, kalman_G=G, encoder_bits=18, noise_std=5e-6)
        F = d.dm.Phi - np.outer(d.L, d.dm.C)
        return float(np.linalg.solve(np.eye(6) - F, d.dm.Gamma_d)[0])

    G6, G9 = kalman_g(6, IDENTIFIED.Ntr2), kalman_g(6, IDENTIFIED.Ntr2, "identified")
    assert np.array_equal(np.delete(G9.ravel(), 7), np.delete(G6.ravel(), 7))  # only [1, 1]
    assert G9[1, 1] == TABLE9_DIAGONAL_6[1] == 100.0
    literal = G6.copy()
    np.fill_diagonal(literal, TABLE9_DIAGONAL_6)
    assert sensitivity(literal) > 0.5
    assert 0.05 < sensitivity(G9) < 0.2
    assert sensitivity(G6) < 0.01


def test_rest_radius_is_the_compensated_observers_stability_at_rest():
    """Eq. (27)'s compensation linearised at rest (slope Cw of Cw atan at 0) destabilises the
    7K preset (a stiff motor-side friction of time constant Jm2/beta_c22 ~ Ts, issue 17): the
    number says so, and the reference observer left at rest with a tiny estimate error grows
    with it and decays without it."""
    from flexobs.reference import Observer

    d = design_observer("7K+coulomb", NOMINAL)
    assert max(abs(d.poles)) < 1 < d.rest_radius < 1.02
    assert design_observer("6L+coulomb", NOMINAL).rest_radius < 1

    def grown(design) -> float:
        obs = Observer(design)
        st = obs.initial_state()
        st.x_hat[design.comp_index] = 1e-9  # rad/s, deep in the atan's linear range
        for _ in range(3000):
            obs.update(st, 0.0, 0.0, 0.0, 0.0)
        return abs(st.x_hat[design.comp_index]) / 1e-9

    assert grown(d) > 10 and grown(design_observer("7K", NOMINAL)) < 1
    # at the encoder's velocity the compensation is an input: at rest it is atan(0) = 0, and
    # the radius is that of the observer without it (issue 17)
    enc = design_observer("7K+coulomb-enc", NOMINAL)
    assert enc.rest_radius == max(abs(enc.poles)) < 1
    assert grown(enc) < 1
