import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from flexobs.design import design_observer
from flexobs.design.luenberger import POLE_PRESETS, pole_targets
from flexobs.errors import DesignError
from flexobs.model.params import IDENTIFIED, NOMINAL


def _max_pole_error(actual, target):
    cost = np.abs(actual[:, None] - target[None, :])
    r, c = linear_sum_assignment(cost)
    return cost[r, c].max()


CASES = [
    (preset, n, params)
    for preset, params in (("simulation", NOMINAL), ("identified", IDENTIFIED))
    for n in POLE_PRESETS[preset]
]


@pytest.mark.parametrize("preset,n,params", CASES)
def test_poles_placed_exactly(preset, n, params):
    d = design_observer(f"{n}L", params, preset=preset)
    target = pole_targets(n, POLE_PRESETS[preset][n], d.dm.Ts)
    assert _max_pole_error(d.poles, target) <= 1e-7


def test_pole_rule_shape():
    Ts = 4e-4
    z = pole_targets(5, [250, 300, 1000], Ts)
    s = np.log(z) / Ts
    wn = 2 * np.pi * np.array([250, 250, 300, 300])
    assert np.allclose(np.abs(s[:4]), wn)
    assert np.allclose(-s[:4].real / np.abs(s[:4]), 0.9)
    assert s[4].imag == 0 and s[4].real == pytest.approx(-5 * 0.9 * 2 * np.pi * 1000)


def test_seven_state_luenberger_needs_explicit_poles():
    with pytest.raises(DesignError, match="no 7-state Luenberger"):
        design_observer("7L", NOMINAL)
    d = design_observer("7L", NOMINAL, poles_hz=[100, 150, 200, 300])
    target = pole_targets(7, [100, 150, 200, 300], d.dm.Ts)
    assert _max_pole_error(d.poles, target) <= 1e-7


def test_bad_pole_requests():
    with pytest.raises(DesignError, match="needs 2 frequencies"):
        design_observer("4L", NOMINAL, poles_hz=[100.0])
    with pytest.raises(DesignError, match="positive"):
        design_observer("4L", NOMINAL, poles_hz=[100.0, -5.0])
    with pytest.raises(DesignError, match="Nyquist"):
        design_observer("4L", NOMINAL, poles_hz=[100.0, 4000.0])
