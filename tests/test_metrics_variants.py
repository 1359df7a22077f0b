import numpy as np
import pytest

from flexobs.errors import DesignError
from flexobs.model.metrics import fit_percent
from flexobs.model.variants import Variant


def test_fit_percent():
    y = np.sin(np.linspace(0, 10, 500))
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, 0.9 * y + 0.1 * y.mean()) == pytest.approx(90.0)
    with pytest.raises(ValueError):
        fit_percent(np.ones(5), np.ones(5))


def test_variant_names_round_trip_either_suffix_order():
    assert str(Variant.parse("6K+do+coulomb")) == "6K+coulomb+do"
    v = Variant.parse("4l+DO")
    assert (v.n, v.kind, v.coulomb, v.do) == (4, "L", False, True)
    assert v.compensation == "do"
    for bad in ("8L", "6X", "6L+friction", "6L+do+do", "L6", ""):
        with pytest.raises(DesignError):
            Variant.parse(bad)


def test_lpv_suffix_parses_with_and_without_the_do():
    v = Variant.parse("6k+Coulomb+LPV")
    assert (v.n, v.kind, v.coulomb, v.do, v.lpv) == (6, "K", True, False, True)
    assert str(v) == "6K+coulomb+lpv" and Variant.parse(str(v)) == v
    assert not Variant.parse("6L+coulomb").lpv
    v = Variant.parse("4L+do+lpv")
    assert v.do and v.lpv and str(v) == "4L+do+lpv" and str(v.without_lpv()) == "4L+do"
    assert str(Variant.parse("6L+coulomb+do+lpv").without_do()) == "6L+coulomb+lpv"
    with pytest.raises(DesignError, match="once each"):
        Variant.parse("4L+lpv+lpv")


def test_coulomb_enc_suffix_is_eq27_at_the_encoder():
    """``+coulomb-enc`` (issue 17): Coulomb compensation at the encoder's velocity; it is a
    Coulomb compensation (``coulomb`` true), kept through without_do/without_lpv and spelled
    back as parsed; with ``+coulomb`` it is refused, and ``coulomb_encoder`` needs ``coulomb``."""
    v = Variant.parse("7k+Coulomb-Enc")
    assert (v.coulomb, v.coulomb_encoder, v.do) == (True, True, False)
    assert str(v) == "7K+coulomb-enc" and v.compensation == "coulomb-enc"
    w = Variant.parse("6L+do+coulomb-enc+lpv")
    assert str(w) == "6L+coulomb-enc+do+lpv" and Variant.parse(str(w)) == w
    assert str(w.without_do()) == "6L+coulomb-enc+lpv"
    assert str(w.without_lpv()) == "6L+coulomb-enc+do"
    assert str(Variant.parse("4L").with_compensation("coulomb-enc+do")) == "4L+coulomb-enc+do"
    assert not Variant.parse("6L+coulomb").coulomb_encoder
    for bad in ("6L+coulomb+coulomb-enc", "6L+enc", "6L+coulomb-enc+coulomb-enc"):
        with pytest.raises(DesignError):
            Variant.parse(bad)
    with pytest.raises(DesignError, match="needs coulomb"):
        Variant(6, "L", coulomb=False, coulomb_encoder=True)
