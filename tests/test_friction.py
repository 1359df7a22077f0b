"""flexobs.identify.friction: least-squares friction and gravity identification (Sec. 5.3)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexobs.errors import InputError, ParameterError
from flexobs.identify.experiment import (
    FrictionExperimentConfig,
    profile_pieces,
    read_csv,
    reference_profile,
    run_friction_experiment,
)
from flexobs.identify.friction import friction_torque, identify
from flexobs.identify.signals import detect_segments, filtered_kinematics, least_squares
from flexobs.identify.terms import DEFAULT_TERMS, IdentificationError, parse_terms
from flexobs.model.discretize import TS
from flexobs.model.params import IDENTIFIED, NOMINAL
from flexobs.reference import Plant

GRAVITY = {"g_sin22": 25.0, "g_cos22": 5.0}  # the experiment's default, link side
TOL = 0.03  # the acceptance: 3 %


# ------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def plant_log(friction_log_csv) -> dict[str, np.ndarray]:
    return read_csv(friction_log_csv, ["time", "q2m", "Iref2", "dq2m", "tau_f"])


def synthetic_log(
    speeds=(0.05, 0.2, 0.8),
    *,
    stroke=0.6,
    start=0.0,
    coulomb="atan",
    N=120.0,
    J=4.4e-4,
    bm=0.008,
    bc=0.34,
    level=0.5,
    gs=25.0,
    gc=5.0,
    offset=0.0,
):
    """The rigid model of the module docstring on the experiment's trapezoids: no plant, no
    flexibility, no delay, no quantisation -- the algebra must recover it almost exactly."""
    cfg = FrictionExperimentConfig(speeds=speeds, stroke=stroke)
    T = sum(p[0] for p in profile_pieces(cfg)) + cfg.dwell
    t = np.arange(int(T / TS)) * TS
    ql, vl, al = reference_profile(cfg, t)
    ql = ql + start
    q, v, a = N * ql, N * vl, N * al
    f = bc * np.arctan(v) if coulomb == "atan" else level * np.sign(v)
    tau = J * a + bm * v + f + (gs * np.sin(ql) + gc * np.cos(ql)) / N + offset
    return t, q, tau


def rel(a: float, b: float) -> float:
    return abs(a / b - 1.0)


# ---------------------------------------------------------------------- plant-log recovery


@pytest.mark.parametrize("method", ["regression", "constant-velocity"])
def test_recovers_plant_friction_and_gravity(plant_log, method):
    """Acceptance: beta_m22, beta_c22 and the link-side gravity within 3 % of the plant's."""
    r = identify(
        plant_log["time"],
        plant_log["q2m"],
        NOMINAL.Kt2 * plant_log["Iref2"],
        gear_ratio=NOMINAL.Ntr2,
        method=method,
        terms=DEFAULT_TERMS[method],
    )
    assert "coulomb_atan" in r.terms
    truth = {"beta_m22": NOMINAL.beta_m22, "beta_c22": NOMINAL.beta_c22, **GRAVITY}
    for name, value in truth.items():
        assert rel(r.value(name), value) < TOL, (name, r.value(name), value)
        assert 0 < r.estimates[name].stderr < abs(value)
    assert r.condition_number < 10
    assert r.residual_rms < 0.01  # N m, against friction of 0.5-1.3 N m
    assert len(r.segments) == 10  # 5 speeds x 2 directions
    # the identified viscous term includes the link's viscous friction seen at the motor
    bm_total = NOMINAL.beta_m22 + NOMINAL.beta_l22 / NOMINAL.Ntr2**2
    assert rel(r.value("beta_m22"), bm_total) < 0.005


def test_recovers_identified_set():
    """The other parameter set (Kt 0.615, beta_c22 0.37), on a shorter 3-speed log."""
    p = IDENTIFIED
    log = run_friction_experiment(p, FrictionExperimentConfig(speeds=(0.04, 0.2, 0.8)))
    for method in ("regression", "constant-velocity"):
        r = identify(log.time, log.q2m, p.Kt2 * log.Iref2, gear_ratio=p.Ntr2, method=method)
        for name, value in {"beta_m22": p.beta_m22, "beta_c22": p.beta_c22, **GRAVITY}.items():
            assert rel(r.value(name), value) < TOL, (method, name, r.value(name), value)


def test_segments_of_the_plant_log(plant_log):
    kin = filtered_kinematics(plant_log["time"], plant_log["q2m"], plant_log["Iref2"])
    segs = detect_segments(kin, min_speed=1.0)
    motor = [NOMINAL.Ntr2 * s for s in FrictionExperimentConfig().speeds]
    expected = [d * v for v in motor for d in (1, -1)]
    assert [round(s.speed / e, 2) for s, e in zip(segs, expected, strict=True)] == [1.0] * 10
    for s in segs:
        assert s.t_end - s.t_start > 0.2
        # truly constant: the plant's own speed on the segment is within 1 % of the mean
        dq = plant_log["dq2m"][s.start : s.stop]
        assert np.max(np.abs(dq / s.speed - 1)) < 0.01


def test_sign_coulomb_is_a_level_not_the_atan_coefficient(plant_log):
    """The paper's sign(v) term estimates a level; at these speeds atan(v) is near pi/2, so the
    level is ~1.45 beta_c22: the two are not interchangeable."""
    r = identify(
        plant_log["time"],
        plant_log["q2m"],
        NOMINAL.Kt2 * plant_log["Iref2"],
        gear_ratio=NOMINAL.Ntr2,
        method="constant-velocity",
        terms="viscous,coulomb,gravity",
    )
    assert "beta_c22" not in r.estimates
    ratio = r.value("coulomb_level") / NOMINAL.beta_c22
    assert 1.3 < ratio < math.pi / 2


# ----------------------------------------------------------------------- synthetic, exact


@pytest.mark.parametrize("method", ["regression", "constant-velocity"])
def test_synthetic_rigid_model_is_recovered(method):
    t, q, tau = synthetic_log()
    r = identify(t, q, tau, gear_ratio=120.0, method=method)
    truth = {"beta_m22": 0.008, "beta_c22": 0.34, "g_sin22": 25.0, "g_cos22": 5.0}
    if method == "regression":
        truth["inertia"] = 4.4e-4
    for name, value in truth.items():
        assert rel(r.value(name), value) < 2e-3, (name, r.value(name))
    assert set(r.estimates) == set(truth)


@pytest.mark.parametrize("method", ["regression", "constant-velocity"])
def test_synthetic_sign_coulomb_level_and_offset(method):
    t, q, tau = synthetic_log(coulomb="sign", level=0.5, gs=0.0, gc=0.0, offset=0.03)
    terms = "viscous,coulomb,offset" + (",inertia" if method == "regression" else "")
    r = identify(t, q, tau, gear_ratio=120.0, method=method, terms=terms)
    assert rel(r.value("coulomb_level"), 0.5) < 2e-3
    assert rel(r.value("beta_m22"), 0.008) < 2e-3
    assert rel(r.value("offset"), 0.03) < 1e-2


def test_gravity_is_reported_link_side():
    """The fit is motor side (gravity / Ntr); the report multiplies by the gear ratio."""
    t, q, tau = synthetic_log(N=50.0, gs=12.0, gc=-3.0)
    r = identify(t, q, tau, gear_ratio=50.0)
    assert rel(r.value("g_sin22"), 12.0) < 2e-3
    assert rel(r.value("g_cos22"), -3.0) < 2e-3


def test_gear_ratio_one_takes_the_position_as_it_is():
    t, q, tau = synthetic_log(N=1.0, J=0.05, bm=1.0, bc=2.0, gs=3.0, gc=1.0)
    r = identify(t, q, tau)  # gear_ratio defaults to 1
    assert rel(r.value("g_sin22"), 3.0) < 2e-3
    assert rel(r.value("beta_c22"), 2.0) < 2e-3


def test_friction_torque_is_the_plants():
    plant = Plant(NOMINAL)
    for v in (-90.0, -3.0, -0.2, 0.0, 0.5, 7.0, 96.0):
        assert float(friction_torque(v, NOMINAL.beta_m22, NOMINAL.beta_c22)) == pytest.approx(
            plant.motor_friction(v), rel=1e-15, abs=1e-15
        )


def test_result_is_json_ready(plant_log):
    r = identify(plant_log["time"], plant_log["q2m"], 0.6 * plant_log["Iref2"], gear_ratio=120.0)
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert set(d["parameters"]) == {"inertia", "beta_m22", "beta_c22", "g_sin22", "g_cos22"}
    assert d["parameters"]["g_sin22"]["unit"] == "N m (link side)"
    assert d["condition_number"] > 1 and d["residual_rms"] > 0
    assert len(d["segments"]) == 10


# ---------------------------------------------------------------------------- least squares


def test_least_squares_matches_the_normal_equations():
    rng = np.random.default_rng(1)
    Phi = rng.normal(size=(200, 3)) * [1.0, 100.0, 0.01]
    theta = np.array([2.0, -0.5, 30.0])
    y = Phi @ theta + 0.01 * rng.normal(size=200)
    fit = least_squares(Phi, y, ["a", "b", "c"])
    # App. B, Eq. (A12): theta = (Phi^T Phi)^-1 Phi^T y
    ref = np.linalg.solve(Phi.T @ Phi, Phi.T @ y)
    np.testing.assert_allclose(fit.theta, ref, rtol=1e-9)
    r = y - Phi @ ref
    cov = (r @ r) / (200 - 3) * np.linalg.inv(Phi.T @ Phi)
    np.testing.assert_allclose(fit.stderr, np.sqrt(np.diag(cov)), rtol=1e-9)
    assert fit.condition_number < 2  # the scaling removes the columns' units
    assert fit.residual_rms == pytest.approx(np.sqrt(np.mean(r * r)))


def test_least_squares_refuses_dependent_columns():
    x = np.linspace(1, 2, 50)
    with pytest.raises(IdentificationError, match=r"singular.*\ba\b.*\bb\b"):
        least_squares(np.column_stack([x, 2 * x, np.sin(x)]), x, ["a", "b", "c"])
    with pytest.raises(IdentificationError, match="zero on every usable sample"):
        least_squares(np.column_stack([x, 0 * x]), x, ["a", "b"])
    with pytest.raises(IdentificationError, match="2 usable sample"):
        least_squares(np.ones((2, 3)), np.ones(2), ["a", "b", "c"])


# ------------------------------------------------------------------------------ bad input


def test_terms_are_checked():
    assert parse_terms(None, "regression") == DEFAULT_TERMS["regression"]
    assert parse_terms(" viscous , coulomb ") == ("viscous", "coulomb")
    with pytest.raises(ParameterError, match="unknown term"):
        parse_terms("viscous,stribeck")
    with pytest.raises(ParameterError, match="listed twice"):
        parse_terms("viscous,coulomb,viscous")
    with pytest.raises(ParameterError, match="no terms"):
        parse_terms(" , ")
    with pytest.raises(ParameterError, match="cannot estimate inertia"):
        parse_terms("inertia,viscous", "constant-velocity")
    with pytest.raises(ParameterError, match="at least one friction term"):
        parse_terms("gravity", "constant-velocity")
    with pytest.raises(ParameterError, match="unknown method"):
        parse_terms(None, "newton")


def test_log_too_short():
    t, q, tau = synthetic_log()
    with pytest.raises(IdentificationError, match="log too short: 50 samples"):
        identify(t[:50], q[:50], tau[:50], gear_ratio=120.0)
    with pytest.raises(IdentificationError, match="log too short"):
        identify(t[:2], q[:2], tau[:2])


@pytest.mark.parametrize(
    "spoil, message",
    [
        (lambda t, q, tau: (t, np.where(np.arange(q.size) == 777, np.nan, q), tau), "position"),
        (lambda t, q, tau: (t, q, np.where(np.arange(q.size) == 5, np.inf, tau)), "torque"),
        (lambda t, q, tau: (t[::-1], q, tau), "strictly increasing"),
        (lambda t, q, tau: (t * (1 + 0.1 * (t > 3)), q, tau), "uniformly sampled"),
        (lambda t, q, tau: (t, q[:-1], tau), "samples, the time column"),
        (lambda t, q, tau: (t, np.vstack([q, q]), tau), "1-D"),
    ],
)
def test_bad_signals(spoil, message):
    with pytest.raises(InputError, match=message):
        identify(*spoil(*synthetic_log()), gear_ratio=120.0)


def test_nan_message_names_the_sample():
    t, q, tau = synthetic_log()
    q[777] = np.nan
    with pytest.raises(InputError, match="first at index 777"):
        identify(t, q, tau)


def test_bad_settings():
    t, q, tau = synthetic_log()
    with pytest.raises(ParameterError, match="cut-off"):
        identify(t, q, tau, cutoff_hz=2000.0)
    with pytest.raises(ParameterError, match="cut-off"):
        identify(t, q, tau, cutoff_hz=-1.0)
    with pytest.raises(ParameterError, match="gear ratio"):
        identify(t, q, tau, gear_ratio=0.0)
    with pytest.raises(ParameterError, match="unknown method"):
        identify(t, q, tau, method="lugre")


def test_no_constant_velocity_segment():
    """A sinusoidal motion never holds its speed: method 2 has nothing to work on (and says
    so), method 1 still fits."""
    t = np.arange(10000) * TS
    q = 120.0 * 0.3 * np.sin(2 * np.pi * 0.5 * t)
    v = np.gradient(q, t)
    tau = 0.008 * v + 0.34 * np.arctan(v)
    with pytest.raises(IdentificationError, match="no constant-velocity segment"):
        identify(t, q, tau, method="constant-velocity", terms="viscous,coulomb_atan")
    r = identify(t, q, tau, terms="viscous,coulomb_atan")
    assert rel(r.value("beta_c22"), 0.34) < 0.01


def test_constant_velocity_needs_as_many_speeds_as_terms():
    t, q, tau = synthetic_log(speeds=(0.2,))
    with pytest.raises(IdentificationError, match="1 speed level"):
        identify(t, q, tau, gear_ratio=120.0, method="constant-velocity")


def test_gravity_when_the_angle_hardly_moves():
    t, q, tau = synthetic_log(speeds=(0.01, 0.02), stroke=0.01)
    with pytest.raises(IdentificationError, match="sweeps only 0.0"):
        identify(t, q, tau, gear_ratio=120.0)
    # without gravity the same log is fine
    no_gravity = tau - (25 * np.sin(q / 120) + 5 * np.cos(q / 120)) / 120
    r = identify(t, q, no_gravity, gear_ratio=120.0, terms="inertia,viscous,coulomb_atan")
    assert rel(r.value("beta_c22"), 0.34) < 2e-3


@pytest.mark.parametrize("method", ["regression", "constant-velocity"])
def test_gravity_collinear_with_offset(method):
    """Strokes of 0.1 rad around 1 rad: sin, cos and a constant are nearly the same column."""
    t, q, tau = synthetic_log(stroke=0.1, start=1.0)
    terms = "viscous,coulomb_atan,gravity,offset" + (",inertia" if method == "regression" else "")
    with pytest.raises(IdentificationError, match=r"condition number .* > 100.*g_sin22, g_cos22"):
        identify(t, q, tau, gear_ratio=120.0, method=method, terms=terms)


def test_axis_that_does_not_move():
    t = np.arange(5000) * TS
    with pytest.raises(IdentificationError, match="does not move"):
        identify(t, np.full(t.size, 3.0), np.full(t.size, 0.1))
