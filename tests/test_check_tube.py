"""Our use of pyfunnel's tube (flexobs.check.tube) on hand-made curves with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.check.tube import funnel
from flexobs.errors import InputError

TS = 4e-4
T = np.arange(0, 5000) * TS  # 2 s on the tick grid


def step(t: np.ndarray, at: float) -> np.ndarray:
    return (t >= at - 1e-12).astype(float)


@pytest.mark.parametrize(
    ("shift_ticks", "x_tol", "inside"),
    [
        (1, 2 * TS, True),  # a 400 us edge late by one tick, x tolerance two ticks
        (2, 2 * TS, True),  # exactly at the tolerance
        (3, 2 * TS, False),  # one tick beyond it
        (-3, 2 * TS, False),  # early as well as late
        (5, 10 * TS, True),
    ],
)
def test_a_shifted_step_is_inside_only_within_the_x_tolerance(shift_ticks, x_tol, inside):
    ref = step(T, 1.0)
    test = step(T, 1.0 + shift_ticks * TS)
    tube = funnel(T, ref, T, test, x_tol=x_tol, y_tol=1e-3)
    assert (tube.outside == 0) is inside
    if not inside:
        # the points outside are those of the edge, not elsewhere, and a whole step high
        bad = tube.x[tube.errors > 0]
        assert np.all(np.abs(bad - 1.0) <= abs(shift_ticks) * TS + 1e-9)
        assert tube.errors.max() == pytest.approx(1.0 - 1e-3, abs=1e-9)


def test_resampling_to_a_fixed_number_of_points_would_lose_the_edge_the_tube_keeps():
    """fmpy's validate_signal resamples; the tube compares on the run's own grid."""
    ref = step(T, 1.0)
    test = step(T, 1.0 + 10 * TS)  # 4 ms late: 10 ticks
    # the tube's lower bound rises one tick (x_tol) after the reference's edge: the late
    # edge's ticks 1..9 after it are outside, each by a whole step
    tube = funnel(T, ref, T, test, x_tol=TS, y_tol=1e-3)
    assert tube.outside == 9
    assert np.allclose(tube.x[tube.errors > 0], 1.0 + TS * np.arange(1, 10))


@pytest.mark.parametrize(("amplitude", "inside"), [(0.009, True), (0.011, False)])
def test_noise_inside_and_outside_the_y_tolerance(amplitude, inside):
    ref = np.sin(2 * np.pi * T)
    rng = np.random.default_rng(0)
    noise = amplitude * np.sign(rng.standard_normal(T.size))  # |noise| = amplitude exactly
    tube = funnel(T, ref, T, ref + noise, y_tol=0.01)
    assert (tube.outside == 0) is inside
    if not inside:
        assert tube.errors.max() == pytest.approx(0.001, rel=1e-6)
        assert tube.outside == T.size  # every sample is 1e-3 outside


def test_a_spike_is_one_violation_at_its_time_of_its_height_minus_the_tolerance():
    ref = np.cos(2 * np.pi * T)
    test = ref.copy()
    k = 2345
    test[k] += 0.5
    tube = funnel(T, ref, T, test, x_tol=TS / 2, y_tol=0.01)
    assert tube.outside == 1
    assert tube.x[tube.worst] == pytest.approx(T[k])
    # the tube's top at the spike is the reference's largest value within +-x_tol (the curve
    # linear between samples and rising here: at t + x_tol, half-way to the next sample) + y_tol
    assert ref[k + 1] > ref[k] > ref[k - 1]
    top = (ref[k] + ref[k + 1]) / 2 + 0.01
    assert tube.errors[tube.worst] == pytest.approx(test[k] - top, rel=1e-6)


def test_different_time_grids_compare_without_resampling_the_test():
    x_ref = np.linspace(0, 2, 2001)
    x_test = np.linspace(0, 2, 777)  # a coarser grid whose points fall between the reference's
    tube = funnel(x_ref, np.sin(x_ref), x_test, np.sin(x_test), x_tol=1e-3, y_tol=1e-6)
    assert tube.outside == 0
    assert tube.x.size == x_test.size
    tube = funnel(x_ref, np.sin(x_ref), x_test, np.sin(x_test) + 2e-6, x_tol=1e-3, y_tol=1e-6)
    assert tube.outside > 0


def test_different_time_spans_are_cut_to_the_common_one():
    x_ref = np.linspace(0, 2, 2001)
    x_test = np.linspace(0.5, 1.5, 501)
    tube = funnel(x_ref, x_ref**2, x_test, x_test**2, x_tol=1e-3, y_tol=1e-6)
    assert tube.outside == 0
    assert tube.x[0] == 0.5 and tube.x[-1] == 1.5


def test_relative_y_tolerance_is_relative_to_the_reference_range():
    ref = 10.0 * np.sin(2 * np.pi * T)  # range 20
    assert funnel(T, ref, T, ref + 0.19, y_rtol=0.01).outside == 0  # 1 % of 20 = 0.2
    assert funnel(T, ref, T, ref + 0.21, y_rtol=0.01).outside == T.size


def test_curves_without_a_common_span_are_one_error():
    with pytest.raises(InputError, match="share no time span"):
        funnel(T, T, T + 10.0, T, y_tol=1)
