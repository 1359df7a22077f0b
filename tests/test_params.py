import pytest

from flexobs.errors import ParameterError
from flexobs.model.params import IDENTIFIED, NOMINAL, PARAM_NAMES, PlantParams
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
