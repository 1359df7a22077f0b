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


def test_export_step_costs_beside_the_fmu_model_code():
    """Issue 29 item 4: the exported library's MACs are export's own count, equal to the FMU
    model code's for a fixed design; its steps are timed (median <= p99.9 <= max, all > 0)."""
    from flexobs.export import design_export
    from flexobs.export.cost import export_macs, export_step_costs
    from flexobs.fmu.step_cost import lpv_mac_count
    from flexobs.reference.lpv_observer import SCHEDULE_TICKS
    from flexobs.toolchain import find_compiler

    variants = ["4L", "6K+coulomb+do", "5L+do", "6L+do+lpv"]
    costs = export_step_costs(variants, NOMINAL, 3000, find_compiler().path)
    assert [c.variant for c in costs] == ["4L", "6K+coulomb+do", "6L+do+lpv"]  # 5L+do refused
    for c in costs:
        assert c.real == "double" and c.iterations == 3000
        assert c.mac == export_macs(design_export(c.variant, NOMINAL))
        t = c.times
        assert 0 < t.median <= t.p999 <= t.max and t.mean > 0 and t.timer >= 0
        assert c.share_of_ts == t.max * 1e-9 / 400e-6
    fmu = {c.variant: c.mac for c in observer_step_costs(["4L", "6K+coulomb+do"], iterations=10)}
    assert [c.mac for c in costs[:2]] == [fmu["4L"], fmu["6K+coulomb+do"]] == [40, 146]
    # +do+lpv: the tick, 1/25 of a linear schedule update, and the DO (n_do = 7: 49 + 14)
    schedule, tick = lpv_mac_count(design_observer("6L", NOMINAL))
    assert costs[2].mac == tick + schedule / SCHEDULE_TICKS + 63 == 72 + 2 * 6 + 2 + 78 / 25 + 63


def test_export_step_costs_in_float32():
    from flexobs.export.cost import export_step_costs
    from flexobs.toolchain import find_compiler

    (c,) = export_step_costs(["6L+coulomb"], NOMINAL, 1000, find_compiler().path, real="float")
    assert c.real == "float" and c.mac == 72 + 1 + ATAN_MAC and 0 < c.times.median <= c.times.max


def test_export_step_costs_refuse_an_iteration_count_out_of_range():
    import pytest

    from flexobs.export.cost import export_step_costs
    from flexobs.export.runner import MAX_ITERS

    for bad in (0, MAX_ITERS + 1):
        with pytest.raises(ValueError, match="iterations must be 1"):
            export_step_costs(["4L"], NOMINAL, bad, "cc")
