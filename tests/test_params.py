import math

import pytest

from flexobs.errors import ParameterError
from flexobs.model.params import (
    IDENTIFIED,
    NOMINAL,
    PARAM_NAMES,
    PlantParams,
    check_seed,
    check_speeds,
)
from flexobs.ssp.parameters import get_params


def test_sets_are_valid_and_differ_realistically():
    for name in PARAM_NAMES:
        a, b = getattr(NOMINAL, name), getattr(IDENTIFIED, name)
        if a == 0:
            assert b == 0
        elif name != "Ntr2":
            assert abs(b - a) / abs(a) <= 0.3, name
    assert any(getattr(NOMINAL, n) != getattr(IDENTIFIED, n) for n in PARAM_NAMES)


@pytest.mark.parametrize("name", ["M22", "M33", "Jm2", "Ntr2", "Kt2", "K22", "K33"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_non_positive_refused(name, value):
    with pytest.raises(ParameterError, match=name):
        NOMINAL.replace(**{name: value})


@pytest.mark.parametrize("name", ["beta_l22", "beta_ml33", "beta_m22", "beta_c22"])
def test_negative_damping_refused(name):
    with pytest.raises(ParameterError, match="negative"):
        NOMINAL.replace(**{name: -0.1})


def test_inertia_not_positive_definite():
    with pytest.raises(ParameterError, match="positive definite"):
        NOMINAL.replace(M23=3.0)


def test_unknown_and_nonfinite_names():
    with pytest.raises(ParameterError, match="unknown parameter"):
        NOMINAL.replace(M44=1.0)
    with pytest.raises(ParameterError, match="unknown parameter"):
        PlantParams.from_dict({"Kt": 1.0}, base=NOMINAL)
    with pytest.raises(ParameterError, match="not finite"):
        NOMINAL.replace(K22=float("nan"))
    with pytest.raises(ParameterError, match="unknown parameter set"):
        get_params("robot-from-mars")


def test_json_file(tmp_path):
    f = tmp_path / "p.json"
    f.write_text('{"K22": 9e4}')
    p = get_params(str(f))
    assert p.K22 == 9e4 and p.M22 == NOMINAL.M22
    f.write_text("[1, 2]")
    with pytest.raises(ParameterError):
        get_params(str(f))


@pytest.mark.parametrize("seed", [-1, 2**31, 1.5, math.nan, math.inf, "3"])
def test_a_seed_outside_the_fmus_int32_is_refused(seed):
    with pytest.raises(
        ParameterError, match=r"plant seed=.* must be an integer in 0\.\.2147483647"
    ):
        check_seed(seed, "plant")


def test_seeds_at_both_ends_pass():
    check_seed(0, "plant")
    check_seed(2**31 - 1, "plant")
    check_seed(7.0, "plant")


@pytest.mark.parametrize("speeds", [(), (0.1, 0.0), (math.nan,), (-0.2,), ("x",)])
def test_speeds_must_be_positive(speeds):
    with pytest.raises(ParameterError, match="slow profile speeds must be positive"):
        check_speeds(speeds, "slow profile")


def test_speeds_become_floats():
    assert check_speeds([1, 0.5], "experiment") == (1.0, 0.5)
