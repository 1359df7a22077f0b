"""LPV design over the q3 grid (flexobs.design.lpv, issue 18)."""

import math

import numpy as np
import pytest

from flexobs.design import design_observer
from flexobs.design.lpv import (
    DEFAULT_STEP,
    anchor_inputs,
    design_lpv,
    interpolation_error,
    pack,
)
from flexobs.design.luenberger import POLE_PRESETS, pole_targets
from flexobs.errors import DesignError, ParameterError
from flexobs.model.params import IDENTIFIED, NOMINAL
from flexobs.model.two_link import NOMINAL_ARM, params_at_q3
from flexobs.reference.lpv_observer import ScheduleGrid, pack_order


@pytest.fixture(scope="module")
def lpv6l(lpv_designs):
    return lpv_designs["6L+coulomb"]


@pytest.fixture(scope="module")
def lpv6k(lpv_designs):
    return lpv_designs["6K+coulomb"]


def test_grid_rows_are_the_designs_at_the_grid_angles(lpv6l):
    assert lpv6l.grid.count == 29 and lpv6l.grid.step == DEFAULT_STEP
    assert lpv6l.table.shape == (29, len(pack_order(6)))
    targets = np.sort_complex(pole_targets(6, POLE_PRESETS["simulation"][6], 4e-4))
    for q3, d, row in zip(lpv6l.grid.points, lpv6l.designs, lpv6l.table, strict=True):
        assert d.params.M22 == NOMINAL_ARM.inertia(q3)[0, 0]
        np.testing.assert_array_equal(row, pack(d))
        np.testing.assert_allclose(np.sort_complex(d.poles), targets, atol=1e-9)
    # the designs really differ: M22 spans the sweep's +-26 % and more
    assert np.ptp(lpv6l.table[:, 0]) > 0.0


@pytest.mark.parametrize("method", ["linear", "nearest"])
def test_interpolation_is_exact_on_the_grid(lpv6l, method):
    rows = lpv6l.table.tolist()
    for i in (0, 7, 28):
        q3 = lpv6l.grid.points[i]
        np.testing.assert_allclose(lpv6l.grid.interpolate(rows, q3, method), rows[i], rtol=1e-12)
    # outside the grid the end point's design holds
    assert lpv6l.grid.interpolate(rows, 10.0, method) == rows[-1]
    assert lpv6l.grid.interpolate(rows, -10.0, method) == rows[0]


def _midpoints(lpv, idx=(0, 9, 14, 20, 27)):
    return [lpv.grid.points[i] + 0.5 * lpv.grid.step for i in idx]


def test_linear_interpolation_error_against_exact_redesign(lpv6l, lpv6k):
    """Worst case between grid points (the midpoints), 5-deg grid; measured (docs/ARCHITECTURE
    Sec. 3): Phi 6.4e-6, L 3.8e-5 (6L) / 1.6e-5 (6K), Gamma_p 4.8e-4, Gamma_w and Gamma_v
    3.8e-4 relative; the 6L observer's
    clustered poles move by up to 5.6e-3 in z, the 6K's by 1.7e-5."""
    for lpv, l_bound, pole_bound in ((lpv6l, 1e-4, 1e-2), (lpv6k, 5e-5, 5e-5)):
        lin = interpolation_error(lpv, _midpoints(lpv), "linear")
        near = interpolation_error(lpv, _midpoints(lpv), "nearest")
        assert lin["Phi"] < 2e-5 and lin["Gamma1"] < 1e-8 and lin["Gamma_p"] < 1e-3
        assert lin["L"] < l_bound and lin["poles"] < pole_bound
        assert lin["Gamma_w"] < 1e-3 and lin["Gamma_v"] < 1e-3
        # linear is the better table: over 20x smaller matrix errors than nearest-neighbour
        for name in ("Phi", "Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "L", "Gamma_w", "Gamma_v"):
            assert lin[name] * 20 < near[name]


def test_interpolation_error_shrinks_with_the_square_of_the_step():
    coarse = design_lpv("4L", NOMINAL, span=math.radians(20), step=math.radians(10))
    fine = design_lpv("4L", NOMINAL, span=math.radians(20), step=math.radians(5))
    q3 = [math.radians(5.0)]  # a midpoint of the coarse grid, a node of the fine one
    e_coarse = interpolation_error(coarse, q3)["Phi"]
    q3_fine = [math.radians(2.5), math.radians(7.5)]
    e_fine = interpolation_error(fine, q3_fine)["Phi"]
    assert 3.0 < e_coarse / e_fine < 5.0  # second order: 4 for a smooth family


def test_anchor_inputs_only_where_the_model_has_link_3(lpv6l):
    d4 = design_observer("4L", NOMINAL)
    assert not np.any(np.concatenate(anchor_inputs(d4.dm, d4.params)))
    Gw, Gv = anchor_inputs(lpv6l.designs[14].dm, lpv6l.designs[14].params)
    # a link-3 spring torque accelerates both links: dq2 (M^-1)_23 < 0, dq3 (M^-1)_33 > 0
    assert Gw[0] < 0 < Gw[1] and Gv[0] < 0 < Gv[1]
    n = 6
    off = design_lpv("6L", NOMINAL, anchor=False, span=DEFAULT_STEP)
    assert not np.any(off.table[:, n * n + 5 * n :])


def test_exact_redesign_is_the_one_axis_design_on_the_frozen_parameters(lpv6k):
    d = lpv6k.exact(0.3)
    want = design_observer("6K+coulomb", params_at_q3(NOMINAL, NOMINAL_ARM, 0.3))
    np.testing.assert_array_equal(pack(d), pack(want))
    fixed = design_lpv("6K+coulomb", NOMINAL, scheduled=False, span=DEFAULT_STEP)
    assert np.array_equal(fixed.table[0], fixed.table[-1])
    np.testing.assert_array_equal(pack(fixed.exact(0.3)), fixed.table[0])


def test_bad_lpv_requests_are_refused():
    with pytest.raises(DesignError, match="not scheduled"):
        design_lpv("6L+do", NOMINAL)
    with pytest.raises(ParameterError, match="differs"):
        design_lpv("4L", IDENTIFIED)
    with pytest.raises(ParameterError, match="whole number"):
        ScheduleGrid.symmetric(1.0, 0.3)
    with pytest.raises(ParameterError, match="at least 2"):
        ScheduleGrid(0.0, 0.1, 1)
