"""The reference LPV observer on its 10-ms schedule and the two-axis runs (issue 18)."""

from dataclasses import replace

import numpy as np
import pytest

from flexobs.design import design_observer
from flexobs.design.lpv import design_lpv
from flexobs.errors import ParameterError
from flexobs.model.params import NOMINAL
from flexobs.reference import Observer, run_observer
from flexobs.reference.lpv_observer import SCHEDULE_TICKS, LPVObserver
from flexobs.reference.two_axis_runs import run_lpv_observer

VARIANTS = ("4L+coulomb", "6L+coulomb", "6K+coulomb")


@pytest.fixture(scope="module")
def lpvs(lpv_designs):
    return lpv_designs


@pytest.fixture(scope="module")
def fits(lpvs, two_axis_run):
    """variant -> (fixed design's fit, LPV observer's fit) on the two-axis run."""
    _, run = two_axis_run
    out = {}
    for v in VARIANTS:
        fixed = run_observer(design_observer(v, NOMINAL), run.Iref2, run.q2m).fit(run)
        lpv = run_lpv_observer(LPVObserver(lpvs[v]), run.Iref2, run.q2m, run.q3m).fit(run)
        out[v] = (fixed, lpv)
    return out


def test_schedule_every_25_ticks_before_the_update(lpvs, two_axis_run):
    _, run = two_axis_run
    obs = LPVObserver(lpvs["6L+coulomb"])
    s = obs.initial_state()
    seen = []
    for k in range(3 * SCHEDULE_TICKS + 1):
        before = obs.q3
        obs.step(s, k, float(run.Iref2[k]), float(run.q2m[k]), float(run.q3m[k]))
        seen.append((k, before, obs.q3))
    ntr3 = lpvs["6L+coulomb"].Ntr3
    for k, before, after in seen:
        if k % SCHEDULE_TICKS == 0:  # the tick's own q3m, before its update
            assert after == run.q3m[k] / ntr3
        else:
            assert after == before


def test_lpv_observer_on_a_grid_angle_is_that_grid_design_bit_for_bit(lpvs, multisine_run):
    """Nearest-neighbour at q3m = 0 runs the centre row: the Observer of that design."""
    lpv = lpvs["6K+coulomb"]
    pr = multisine_run
    got = run_lpv_observer(LPVObserver(lpv, "nearest"), pr.Iref2, pr.q2m, np.zeros(len(pr.t)))
    want = run_observer(lpv.designs[lpv.grid.count // 2], pr.Iref2, pr.q2m)
    np.testing.assert_array_equal(got.x_hat, want.x_hat)
    # and the centre design is the fixed q0 design up to M22's last bit (3.9675 + 4e-16)
    fixed = run_observer(design_observer("6K+coulomb", NOMINAL), pr.Iref2, pr.q2m)
    assert abs(got.fit(pr) - fixed.fit(pr)) < 1e-6


def test_a_q0_disturbance_observer_closes_the_loop_as_in_run_observer(lpvs, multisine_run):
    """With axis 3 braked (q3m = 0) the centre row and the q0 DO give run_observer's +do run
    bit for bit: d_hat(k) before the tick, the DO's update with e(k) after it."""
    lpv = lpvs["6L+coulomb"]
    pr = multisine_run
    centre = lpv.designs[lpv.grid.count // 2]
    with_do = design_observer("6L+coulomb+do", centre.params)
    zeros = np.zeros(len(pr.t))
    got = run_lpv_observer(
        LPVObserver(lpv, "nearest"), pr.Iref2, pr.q2m, zeros, with_do.disturbance
    )
    want = run_observer(with_do, pr.Iref2, pr.q2m)
    np.testing.assert_array_equal(got.d_hat, want.d_hat)
    np.testing.assert_array_equal(got.x_hat, want.x_hat)
    assert np.abs(got.d_hat).max() > 0  # the outer loop did act


def test_lpv_beats_the_fixed_design_when_q3_moves(lpvs, two_axis_run, fits):
    """Measured on these 2 s (seed 0): 4L 95.14 -> 95.41, 6L 95.15 -> 99.09, 6K 59.71 -> 99.21 %;
    fed the wrong side of the sweep (-q3m) the LPV design is worse than fixed."""
    _, run = two_axis_run
    gain = {"4L+coulomb": 0.15, "6L+coulomb": 3.0, "6K+coulomb": 30.0}
    for v in VARIANTS:
        fixed, lpv = fits[v]
        assert lpv > fixed + gain[v], (v, fixed, lpv)
        if v == "6L+coulomb":
            wrong = LPVObserver(lpvs[v])
            assert run_lpv_observer(wrong, run.Iref2, run.q2m, -run.q3m).fit(run) < fixed


def test_lpv_holds_its_one_axis_fit_within_a_point(fits, multisine_run):
    """The issue's expectation: on the two-axis run the LPV observer's fit stays within one
    point of the fixed design's on the one-axis run (the same multisine, axis 3 braked);
    measured 4L 94.15 -> 95.41, 6L 99.16 -> 99.09, 6K 99.97 -> 99.21 %."""
    one = multisine_run
    for v in VARIANTS:
        ref = run_observer(design_observer(v, NOMINAL), one.Iref2, one.q2m).fit(one)
        assert fits[v][1] > ref - 1.0, (v, ref, fits[v][1])


def test_both_parts_of_the_lpv_design_matter(lpvs, two_axis_run):
    """6K: the schedule on M(q3) alone and the anchor of the link-3 spring at q3m alone each
    leave most of the loss (measured 64.9 % and 77.0 % against 99.2 % with both)."""
    _, run = two_axis_run
    full = lpvs["6K+coulomb"]
    full_fit = run_lpv_observer(LPVObserver(full), run.Iref2, run.q2m, run.q3m).fit(run)
    n = full.n
    braked = full.table.copy()
    braked[:, n * n + 5 * n :] = 0.0  # Gamma_w, Gamma_v: the spring on a braked motor 3
    parts = (
        replace(full, table=braked, anchor=False),
        design_lpv("6K+coulomb", NOMINAL, scheduled=False),
    )
    for lpv in parts:
        fit = run_lpv_observer(LPVObserver(lpv), run.Iref2, run.q2m, run.q3m).fit(run)
        assert fit < full_fit - 10.0, (lpv.anchor, lpv.scheduled, fit, full_fit)


def test_bad_lpv_observer_inputs_are_refused(lpvs):
    with pytest.raises(ParameterError, match="interpolation"):
        LPVObserver(lpvs["4L+coulomb"], "cubic")
    obs = LPVObserver(lpvs["4L+coulomb"])
    with pytest.raises(ParameterError, match="not finite"):
        obs.schedule(float("nan"))
    with pytest.raises(ParameterError, match="same length"):
        run_lpv_observer(obs, np.zeros(3), np.zeros(3), np.zeros(2))
    assert isinstance(obs, Observer)
