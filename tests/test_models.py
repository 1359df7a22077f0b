import warnings

import numpy as np
import pytest
import scipy.signal

from flexobs.errors import DesignError
from flexobs.model.models import build_model, check_observable
from flexobs.model.params import NOMINAL


def _motor_speed_tf(n):
    m = build_model(n, NOMINAL)
    c = np.zeros(n)
    c[m.dq2m_index] = 1.0
    with warnings.catch_warnings():  # ss2zpk warns about the tiny leading coefficient
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        z, p, _ = scipy.signal.ss2zpk(m.A, m.B[:, None], c[None, :], np.zeros((1, 1)))
    return z, p


def test_six_state_current_to_motor_speed_alternates_like_figure_2():
    z, p = _motor_speed_tf(6)
    zf = sorted({round(abs(v) / (2 * np.pi), 1) for v in z if abs(v) > 1})
    pf = sorted({round(abs(v) / (2 * np.pi), 1) for v in p if abs(v.imag) > 1})
    assert zf == [17.8, 29.9]
    assert pf == [22.0, 40.6]


def test_signs_rebuilt_from_equations():
    m = build_model(4, NOMINAL)
    p = NOMINAL
    # link: restoring spring and damping, motor drives the link
    assert m.A[0, 2] == pytest.approx(-p.K22 / p.M22)
    assert m.A[0, 3] == pytest.approx(p.K22 / (p.Ntr2 * p.M22))
    assert m.A[1, 1] == pytest.approx(-(p.beta_m22 + p.beta_ml22 / p.Ntr2**2) / p.Jm2)
    assert m.B[1] == pytest.approx(p.Kt2 / p.Jm2)
    assert m.B1[0] == pytest.approx(-1 / p.M22)
    six = build_model(6, NOMINAL)
    det = p.M22 * p.M33 - p.M23**2
    assert six.B1[:2] == pytest.approx([-p.M33 / det, p.M23 / det])
    # every model is (marginally) stable: no energy from nowhere
    for n in (4, 5, 6, 7):
        assert np.max(np.linalg.eigvals(build_model(n, NOMINAL).A).real) <= 1e-9


def test_seven_state_filter_reading_of_q():
    m = build_model(7, NOMINAL)
    wn = 2 * np.pi * 50
    assert m.A[5, 4] == pytest.approx(-(wn**2))
    assert m.A[5, 5] == pytest.approx(-2 * 0.9 * wn)  # zeta = bw/(2 fn) = 90/100
    assert m.A[5, 6] == pytest.approx(wn**2)


def test_state_names_and_indices():
    assert build_model(6, NOMINAL).dq2m_index == 2
    for n in (4, 5, 7):
        m = build_model(n, NOMINAL)
        assert m.dq2m_index == 1 and m.state_names[m.q2m_index] == "q2m"
        assert m.C[m.q2m_index] == 1.0


def test_all_models_observable_and_pbh_refuses_hidden_mode():
    for n in (4, 5, 6, 7):
        m = build_model(n, NOMINAL)
        check_observable(m.A, m.C)
    m = build_model(4, NOMINAL)
    A = np.zeros((5, 5))
    A[:4, :4] = m.A
    A[4, 4] = -3.0  # a decoupled mode the encoder never sees
    with pytest.raises(DesignError, match="not observable"):
        check_observable(A, np.append(m.C, 0.0))
    with pytest.raises(DesignError):
        build_model(3, NOMINAL)


def test_link_velocity_is_state_one_everywhere():
    """The Observer FMU reads dq2_hat from x_hat[1] for every order."""
    for n in (4, 5, 6, 7):
        assert build_model(n, NOMINAL).dq2_index == 0
