"""flexobs.batch.report.two_axis: band fits, the table and the expected-result findings on
synthetic traces (each statement made to pass and to fail), and the report's section."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.batch.report.two_axis import (
    BANDS_DEG,
    Trace,
    band_fits,
    two_axis_findings,
    two_axis_markdown,
)
from flexobs.constants import TS

K = 5000
T = np.arange(K) * TS
DQ2 = np.sin(2 * np.pi * 3.0 * T)
Q3 = np.radians(60.0) * np.sin(2 * np.pi * 0.5 * T)  # sweeps every band


def _trace(err_near: float, err_far: float, q3: np.ndarray = Q3) -> Trace:
    """dq2_hat = dq2 plus an error that grows with |q3| from err_near to err_far."""
    w = np.abs(np.degrees(q3)) / 60.0
    noise = np.cos(2 * np.pi * 37.0 * T)
    return Trace(T, DQ2, DQ2 + ((1 - w) * err_near + w * err_far) * noise, q3)


def _traces(lpv_err: float, anchored_far: float, do_err: float | None = None) -> dict:
    """Synthetic traces; ``do_err``: the LPV + q0 DO run's error (default: the LPV's, i.e. the
    DO changes nothing on either arm)."""
    out = {}
    for v in ("4L+coulomb", "6K+coulomb"):
        for s in (0, 1):
            out[v, "one-axis", s] = _trace(0.01, 0.01, np.zeros(K))
            out[v, "fixed", s] = _trace(0.5, 0.5)
            out[v, "fixed+q3m", s] = _trace(0.05, anchored_far)
            out[v, "lpv", s] = _trace(lpv_err, lpv_err)
            out[v, "one-axis+do", s] = _trace(0.01, 0.01, np.zeros(K))
            e = lpv_err if do_err is None else do_err
            out[v, "lpv+do", s] = _trace(e, e)
    return out


def test_band_fits_follow_the_error_per_band():
    fits = band_fits(_trace(0.0, 0.3))
    assert len(fits) == len(BANDS_DEG) - 1
    assert fits[0] > fits[1] > fits[2]
    assert fits[0] > 90.0 and fits[2] < 80.0
    # a band the angle never reaches has no fit
    assert np.isnan(band_fits(_trace(0.0, 0.3, 0.1 * Q3))[-1])


def test_findings_pass_and_fail_on_the_numbers():
    good = two_axis_findings(_traces(lpv_err=0.012, anchored_far=0.3))
    assert [f.passed for f in good] == [True, True, True]
    assert "6K+coulomb" in good[0].detail and "->" in good[1].detail
    # the LPV estimate 5 points worse than the one-axis fit, the anchored q0 design not degrading
    bad = two_axis_findings(_traces(lpv_err=0.06, anchored_far=0.02, do_err=0.12))
    assert [f.passed for f in bad] == [False, False, False]
    # the q0 DO is judged by its change of the fit, not by the LPV observer's own shortfall
    assert two_axis_findings(_traces(lpv_err=0.06, anchored_far=0.3))[2].passed
    # a run that does not hold is explained by the callback, named by variant and seed
    why = two_axis_findings(_traces(0.06, 0.02), lambda v, s: f"because {v} seed {s}")
    assert "because 4L+coulomb+lpv seed 0" in why[1].detail
    # one seed a point and a half short is enough to differ, though the mean holds
    tr = _traces(0.012, 0.3)
    tr["6K+coulomb", "lpv", 1] = _trace(0.05, 0.05)
    one_seed = two_axis_findings(tr)[1]
    assert not one_seed.passed and "worst seed: 6K+coulomb seed 1" in one_seed.detail


def test_markdown_has_a_row_per_variant_and_seed_and_the_bands():
    md = two_axis_markdown(_traces(0.012, 0.3), "note")
    assert md.count("| 6K+coulomb | 0 |") == 1 and md.count("| 4L+coulomb | 1 |") == 1
    assert "| 6K+coulomb | fixed+q3m |" in md and "40-90 deg" in md and md.endswith("note")


@pytest.mark.parametrize("seed", [0])
def test_reference_traces_lpv_holds_where_the_q0_design_does_not(seed):
    """The shipped scenario (1 s: a stroke of axis 3), 6K: the LPV design stays within a point
    of the one-axis fit, the q0 design loses more than ten; the same with the q0 DO."""
    from flexobs.batch.report.two_axis import reference_traces

    tr = reference_traces(("6K+coulomb",), (seed,), stop_time=1.0)
    one, fixed, lpv = (tr["6K+coulomb", d, seed].fit() for d in ("one-axis", "fixed", "lpv"))
    assert lpv >= one - 1.0
    assert fixed < one - 10.0
    one_do, lpv_do = (tr["6K+coulomb", d, seed].fit() for d in ("one-axis+do", "lpv+do"))
    assert lpv_do >= one_do - 1.0


@pytest.mark.parametrize("flavour", ["two-axis-fmi3", "two-axis-fmi2"])
def test_ssp_traces_equal_the_reference_to_the_bit(ssps, flavour):
    """The report's co-simulated runs (C FMUs through our master, native engine; the FMI 2 one
    with the schedule inside every 25th tick) are the numpy reference's, bit for bit: every
    design, 0.6 s (24 schedules, two axis-3 strokes begun). Designed in this process as the
    reference's are (the .ssp's stored sets carry the last digits of the machine that made
    them)."""
    from flexobs.batch.report.two_axis import reference_traces, ssp_traces

    want = reference_traces(("6L+coulomb",), (1,), stop_time=0.6)
    fresh = {"preset": "simulation"}
    got = ssp_traces(ssps[flavour], ("6L+coulomb",), (1,), stop_time=0.6, design_options=fresh)
    assert got.keys() == want.keys() and len(got) == 6
    for key, w in want.items():
        g = got[key]
        for name in ("dq2", "dq2_hat", "q3"):
            assert getattr(g, name).tobytes() == getattr(w, name).tobytes(), (key, name)
    assert np.abs(want["6L+coulomb", "lpv", 1].q3).max() > np.radians(5.0)  # axis 3 did move


def test_coriolis_reason_measures_the_predictor_on_the_reference():
    """The sentence names the run and the fit with the true link-2 Coriolis torque as tau_pred,
    which is higher than without it (the torque is what the linear models lack)."""
    import re

    from flexobs.batch.report.two_axis import coriolis_reason

    text = coriolis_reason("6K+coulomb+lpv", 2, 1.0)
    m = re.search(r"seed 2 from ([-\d.]+) to ([-\d.]+) %", text)
    assert m is not None, text
    assert float(m.group(2)) > float(m.group(1))
