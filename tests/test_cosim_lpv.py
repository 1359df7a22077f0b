"""The master drives an FMU with two input clocks (issue 18): the Observer's `schedule` (10 ms)
is activated before `tick` at every 25th tick, by the Python and the native loop alike, and the
LPV Observer run through the product's SSPs equals flexobs.reference.lpv_observer bit for bit.
Clocks that are no whole multiple of the tick are refused (flexobs.cosim.timebase)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_native import assert_identical, both_engines

from flexobs.cosim.description import read_fmu_description
from flexobs.cosim.timebase import time_base
from flexobs.design import design_observer
from flexobs.design.fmu_parameters import disturbance_parameters, lpv_observer_parameters
from flexobs.errors import SSPError
from flexobs.model.params import NOMINAL
from flexobs.reference.lpv_observer import LPVObserver
from flexobs.reference.two_axis_runs import run_lpv_observer

HERE = Path(__file__).parent
STOP = 0.8  # 2000 ticks, 80 schedules
K = 2000
RECORD = ["Observer.Iref2", "Observer.q2m", "Observer.dq2_hat", "Observer.e"]


@pytest.mark.parametrize("variant,do", [("6K+coulomb", False), ("6L+coulomb", True)])
@pytest.mark.parametrize("flavour", ["fmi3", "fmi2", "fmi3-fixed"])
def test_lpv_observer_through_the_master_equals_reference(
    ssps, flavour, variant, do, lpv_designs, two_axis_run
):
    """The one-axis system with the LPV Observer fed the two-axis run's q3m (an input override
    of the unconnected Observer.q3m), without a DO and with the DO designed at q0 (+do+lpv):
    both engines, to the bit of the reference."""
    _, run = two_axis_run
    lpv = lpv_designs[variant]
    q3m = np.asarray(run.q3m[:K])
    at_q0 = design_observer(f"{variant}+do", NOMINAL) if do else lpv.designs[0]
    extra = {
        "Plant": ["resources/nominal.ssv", {"encoder_bits": 0}],
        "Observer": lpv_observer_parameters(lpv),
        "DisturbanceObserver": disturbance_parameters(at_q0),  # without: n_do = 0, d_hat = 0
    }
    py, nat = both_engines(
        ssps[flavour],
        STOP,
        extra_parameters=extra,
        record=RECORD,
        input_override={"Observer.q3m": q3m},
    )
    assert_identical(py, nat)
    ref = run_lpv_observer(
        LPVObserver(lpv),
        py["Observer.Iref2"],
        py["Observer.q2m"],
        q3m,
        at_q0.disturbance if do else None,
    )
    assert np.any(ref.d_hat) == do
    assert py["Observer.dq2_hat"].tobytes() == ref.dq2_hat.tobytes()
    assert py["Observer.e"].tobytes() == ref.e.tobytes()


def test_time_base_periods_of_the_observer(built_fmus):
    """The Observer's clocks: tick every Ts, schedule every 25 ticks (activated first)."""
    d = read_fmu_description(built_fmus["Observer"][3], "Observer")
    tb = time_base({"Observer": d})
    assert tb.tick == 0.0004
    names = {c.value_reference: c.name for c in d.input_clocks}
    periods = dict(
        zip((names[vr] for vr in tb.clocks["Observer"]), tb.period_of("Observer"), strict=True)
    )
    assert periods == {"tick": 1, "schedule": 25}


def test_a_clock_off_the_tick_is_refused(built_fmus):
    d = read_fmu_description(built_fmus["Observer"][3], "Observer")
    odd = tuple(
        replace(c, interval_decimal=0.0101, interval_text="0.0101") if c.name == "schedule" else c
        for c in d.clocks
    )
    with pytest.raises(SSPError, match=r"schedule interval = 0\.0101 s is not a whole multiple"):
        time_base({"Observer": replace(d, clocks=odd)})
    with pytest.raises(SSPError, match="disagree"):  # a step other than the tick, as before
        time_base({"Observer": d}, step_size=0.01)


def test_lpv_variant_parameters_with_and_without_the_q0_do():
    """`+lpv` names the LPV tables (linear interpolation) and no DO; `+do+lpv` the same tables
    and the DO of the variant designed at q0, to the bit of the `+do` variant's."""
    from flexobs.reference.lpv_observer import lpv_table_entries
    from flexobs.ssp.simulation import variant_parameters

    p = variant_parameters("6L+coulomb+lpv", set(), "nominal")
    obs = p["Observer"]
    assert obs["lpv"] is True and obs["lpv_interpolation"] == 0 and obs["lpv_points"] == 29
    tables = lpv_table_entries(obs["lpv_tables"])
    assert tables["Phi_lpv[1,1,1]"] != tables["Phi_lpv[29,1,1]"]  # designed per q3
    assert p["DisturbanceObserver"]["n_do"] == 0
    both = variant_parameters("6L+coulomb+do+lpv", set(), "nominal")
    assert both["Observer"] == obs
    assert (
        both["DisturbanceObserver"]
        == (variant_parameters("6L+coulomb+do", set(), "nominal")["DisturbanceObserver"])
    )
    assert both["DisturbanceObserver"]["n_do"] > 0


TWO_AXIS_RECORD = [
    "Excitation.Iref3",
    "Plant.q3m",
    "Plant.q3",
    "Plant.dq2",
    "Observer.dq2_hat",
    "DisturbanceObserver.d_hat",
]


def test_two_axis_ssp_agrees_across_flavours_and_engines(ssps):
    """flexobs-two-axis-<flavour>.ssp as built (two-axis plant and sweep, 6K+coulomb+lpv bound
    by its SSD), 0.4 s (16 schedules): FMI 3 (the `schedule` clock), FMI 2 and fmi3-fixed (the
    schedule inside every 25th tick) by both engines, and the pythonfmu FMUs by the Python
    loop: every recorded signal to the bit."""
    runs = {}
    for flavour in ("fmi3", "fmi2", "fmi3-fixed"):
        py, nat = both_engines(ssps[f"two-axis-{flavour}"], 0.4, record=TWO_AXIS_RECORD)
        assert_identical(py, nat)
        runs[flavour] = py
    # pythonfmu FMUs instantiate once per process (README): their run in a fresh one
    r = subprocess.run(
        [sys.executable, str(HERE / "ssp_case.py"), str(ssps["two-axis-pythonfmu"]),
         "--as-bound", "0.4", *TWO_AXIS_RECORD],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    runs["pythonfmu"] = {k: np.asarray(v) for k, v in json.loads(r.stdout).items()}
    for got in runs.values():
        assert_identical(got, runs["fmi3"])
    assert np.abs(runs["fmi3"]["Excitation.Iref3"]).max() > 0  # the sweep drives axis 3
    assert np.abs(runs["fmi3"]["Plant.q3"]).max() > 0


def test_one_axis_sets_override_the_two_axis_bindings(ssps):
    """Every shipped set states its switches: on flexobs-two-axis-fmi3.ssp (which binds the
    two-axis plant, the sweep and 6K+coulomb+lpv) the stored 6K+coulomb set runs the fixed
    design, not the bound LPV tables, and the nominal plant and multisine sets brake axis 3."""
    from flexobs.ssp.simulation import simulate_ssp

    ssp = ssps["two-axis-fmi3"]
    kw = {"stop_time": 0.6, "engine": "native", "extra_signals": ("Plant.q3",)}
    lpv = simulate_ssp(ssp, variant="6K+coulomb+lpv", params=None, **kw)
    stored = simulate_ssp(ssp, variant="6K+coulomb", params=None, **kw)
    fresh = simulate_ssp(
        ssp, variant="6K+coulomb", params=None, design_options={"preset": "simulation"}, **kw
    )
    assert abs(stored.fit - fresh.fit) < 1e-6  # the stored design = a design made here
    assert stored.fit < lpv.fit - 10.0  # and it is the fixed one
    assert np.abs(lpv.signals["Plant.q3"]).max() > np.radians(5.0)
    kw["extra_signals"] = ("Plant.q3m", "Excitation.Iref3")
    moving = simulate_ssp(ssp, variant="6K+coulomb", params=None, **kw)
    braked = simulate_ssp(ssp, variant="6K+coulomb", params="nominal", excitation="multisine", **kw)
    assert np.any(moving.signals["Plant.q3m"]) and np.any(moving.signals["Excitation.Iref3"])
    assert not np.any(braked.signals["Plant.q3m"])
    assert not np.any(braked.signals["Excitation.Iref3"])
