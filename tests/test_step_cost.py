"""flexobs.fmu.step_cost: Table 1's computational burden, counted and timed in C."""

from __future__ import annotations

import math

from flexobs.design import design_observer
from flexobs.fmu.step_cost import ATAN_MAC, mac_count, observer_step_costs
from flexobs.model.params import NOMINAL


def test_mac_count_follows_the_c_code():
    assert mac_count(design_observer("6L", NOMINAL)) == (36 + 36, 0)
    assert mac_count(design_observer("6L+coulomb", NOMINAL)) == (72 + 1 + ATAN_MAC, 0)
    # 6L+do keeps the paper's m = 1 (n_do = 7); 4L+do takes m = 2 by its noise gain (n_do = 6)
    assert mac_count(design_observer("6L+do", NOMINAL)) == (72, 49 + 14)
    assert mac_count(design_observer("4L+do", NOMINAL)) == (40, 36 + 12)


def test_step_costs_are_measured_per_feasible_variant():
    costs = observer_step_costs(["4L", "6K+coulomb+do", "5L+do"], iterations=2000, reps=1)
    assert [c.variant for c in costs] == ["4L", "6K+coulomb+do"]  # 5L+do is infeasible
    for c in costs:
        assert math.isfinite(c.ns) and c.ns > 0 and 0 < c.share_of_ts < 1
    assert costs[0].ns_do == 0.0 and costs[1].ns_do > 0.0 and costs[1].mac == 83 + 63


def test_lpv_schedule_update_is_counted_and_timed():
    """Issue 18: a schedule update interpolates n^2 + 7n entries (linear) or copies them."""
    from flexobs.fmu.step_cost import lpv_mac_count, lpv_step_costs

    d = design_observer("6K+coulomb", NOMINAL)
    assert lpv_mac_count(d, "linear") == (36 + 42, 83 + 12 + 2)
    assert lpv_mac_count(d, "nearest") == (0, 83 + 12 + 2)
    costs = lpv_step_costs(["4L+coulomb"], iterations=2000, reps=1, stop_time=0.1)
    assert [(c.variant, c.interpolation) for c in costs] == [
        ("4L+coulomb", "linear"),
        ("4L+coulomb", "nearest"),
    ]
    for c in costs:
        assert math.isfinite(c.ns_schedule) and c.ns_schedule > 0 and c.ns_tick > 0
        assert 0 < c.share_of_ts < 1
    assert costs[0].mac_schedule == 16 + 28
