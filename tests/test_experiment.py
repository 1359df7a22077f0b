"""flexobs.identify.experiment: the Sec. 5.3 friction experiment on the plant, and its CSV logs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexobs.errors import InputError, ParameterError
from flexobs.identify.experiment import (
    LOG_COLUMNS,
    FrictionExperimentConfig,
    profile_pieces,
    read_csv,
    reference_profile,
    run_friction_experiment,
    write_csv,
)
from flexobs.identify.friction import friction_torque
from flexobs.model.discretize import TS
from flexobs.model.params import NOMINAL


@pytest.fixture(scope="module")
def short_log():
    """Two speeds, short holds: enough to check the loop, ~1.5 s of simulation."""
    return run_friction_experiment(
        NOMINAL, FrictionExperimentConfig(speeds=(0.1, 0.5), hold=0.5, dwell=0.15)
    )


# --------------------------------------------------------------------------------- config


def test_axis_3_is_refused():
    with pytest.raises(ParameterError, match="only --axis 2"):
        FrictionExperimentConfig(axis=3)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"speeds": ()}, "speeds must be positive"),
        ({"speeds": (0.1, -0.2)}, "speeds must be positive"),
        ({"speeds": (math.nan,)}, "speeds must be positive"),
        ({"hold": 0.0}, "hold"),
        ({"accel": -1.0}, "accel"),
        ({"dwell": -0.1}, "dwell"),
        ({"g_sin22": math.inf}, "g_sin22"),
        ({"bandwidth_hz": 400.0}, "too high"),
    ],
)
def test_bad_config(kw, message):
    with pytest.raises(ParameterError, match=message):
        FrictionExperimentConfig(**kw)


# -------------------------------------------------------------------------------- profile


def test_profile_is_back_and_forth_at_each_speed():
    c = FrictionExperimentConfig()
    pieces = profile_pieces(c)
    holds = [(dt, v0) for dt, v0, acc in pieces if acc == 0 and v0 != 0]
    # one stroke pair per speed, forward then back, at exactly the speed
    assert [v0 for _, v0 in holds] == [s * d for s in c.speeds for d in (1, -1)]
    for (dt, _), s in zip(holds[::2], c.speeds, strict=True):
        assert dt == pytest.approx(min(c.hold, c.stroke / s))
    t = np.arange(0, sum(p[0] for p in pieces) + 0.5, TS)
    q, v, a = reference_profile(c, t)
    assert abs(q[-1]) < 1e-12  # every stroke comes back: both directions cover the same angles
    assert np.max(q) == pytest.approx(c.stroke + c.speeds[-1] ** 2 / c.accel, rel=1e-3)
    assert np.min(q) > -1e-12
    np.testing.assert_allclose(np.gradient(q, t)[1:-1], v[1:-1], atol=c.accel * TS)


# ------------------------------------------------------------------------------------ run


def test_log_holds_the_plants_truth(short_log):
    log = short_log
    assert log.params.g_sin22 == 25.0 and log.params.g_cos22 == 5.0  # gravity on
    assert log.truth["beta_m22"] == NOMINAL.beta_m22
    np.testing.assert_allclose(
        log.tau_f, friction_torque(log.dq2m, NOMINAL.beta_m22, NOMINAL.beta_c22), rtol=1e-13
    )
    np.testing.assert_allclose(np.diff(log.time), TS, rtol=1e-9)
    # the encoder is quantised to 2^20 counts per turn
    counts = log.q2m / (2 * math.pi * 2.0**-20)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.isfinite(log.Iref2)) and np.max(np.abs(log.Iref2)) < 5.0


def test_loop_holds_the_speed(short_log):
    """At the end of each constant-speed section the motor runs at the commanded speed."""
    log = short_log
    ref_speed = np.gradient(log.q2m_ref, log.time)
    t0 = 0.0
    checked = 0
    for dt, v0, acc in profile_pieces(log.config):
        if acc == 0 and v0 != 0:
            m = (log.time > t0 + 0.6 * dt) & (log.time < t0 + dt - 0.01)
            vm = v0 * log.params.Ntr2
            assert np.max(np.abs(log.dq2m[m] / vm - 1)) < 0.01
            assert np.max(np.abs(ref_speed[m] / vm - 1)) < 1e-6
            checked += 1
        t0 += dt
    assert checked == 4


def test_default_program_stays_short():
    """The 5-speed default program simulates < 16 s (its generation cost is measured by
    `flexobs experiment`, which prints it, not asserted: timing belongs to benchmarks)."""
    c = FrictionExperimentConfig()
    ticks = (sum(p[0] for p in profile_pieces(c)) + c.dwell) / TS
    assert ticks * TS < 16.0  # simulated seconds of the default program


# ------------------------------------------------------------------------------------ CSV


def test_csv_round_trip(tmp_path, short_log):
    path = tmp_path / "log.csv"
    write_csv(path, short_log.columns())
    header = path.read_text().splitlines()[0]
    assert header == ",".join(LOG_COLUMNS)
    back = read_csv(path, list(LOG_COLUMNS))
    for name in LOG_COLUMNS:
        np.testing.assert_array_equal(back[name], getattr(short_log, name))  # exact


def _write(tmp_path, text: str):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("time,q2m\n0,1\n", r"missing column\(s\) 'Iref2' \(columns: time, q2m\)"),
        ("time,q2m,Iref2\n0,1,2\n0.1,x,2\n", r"line 3, column 'q2m': 'x' is not a number"),
        ("time,q2m,Iref2\n0,1,2\n0.1,nan,2\n", r"line 3, column 'q2m': nan is not finite"),
        ("time,q2m,Iref2\n0,1,inf\n", r"column 'Iref2': inf is not finite \(NaN/inf not allowed\)"),
        ("time,q2m,Iref2\n0,1\n", r"line 2: 2 cells, the header has 3"),
        ("time,q2m,Iref2\n\n0,1,2\n\n0.1,2,\n", r"line 5, column 'Iref2': '' is not a number"),
        ("time,q2m,Iref2,q2m\n0,1,2,3\n", r"column\(s\) 'q2m' appear twice"),
    ],
)
def test_csv_errors(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        read_csv(_write(tmp_path, text), ["time", "q2m", "Iref2"])


def test_csv_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_csv(tmp_path / "nope.csv", ["time"])
    (tmp_path / "a-file").write_text("")
    with pytest.raises(InputError, match="cannot write"):
        write_csv(tmp_path / "a-file" / "log.csv", {"time": np.zeros(3)})
    # a missing folder is made, as for every output of flexobs (flexobs.outputs.write_atomic)
    assert write_csv(tmp_path / "new" / "log.csv", {"time": np.zeros(3)}).is_file()
