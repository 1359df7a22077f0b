"""Issue 14 (reliability): out-of-range integers, unbounded stop times, unsafe .ssp archives."""

from __future__ import annotations

import pytest

from flexobs.errors import FMUError, ParameterError, SSPError

# ------------------------------------------------------- integers beyond the FMI type's range


@pytest.mark.parametrize("flavour", ["fmi3", "fmi2"])
def test_seed_beyond_int32_is_refused_before_any_fmu_call(ssps, flavour, monkeypatch):
    from flexobs.cosim import fmu as cosim_fmu
    from flexobs.ssp.simulation import simulate_ssp

    def no_fmu(*a, **k):
        raise AssertionError("an FMU was opened")

    monkeypatch.setattr(cosim_fmu.Fmi3Instance, "__init__", no_fmu)
    monkeypatch.setattr(cosim_fmu.Fmi2Instance, "__init__", no_fmu)
    msg = r"Excitation\.seed = 4294967296 is out of range.*0\.\.2147483647"
    with pytest.raises(SSPError, match=msg):
        simulate_ssp(ssps[flavour], seed=2**32, stop_time=0.04, progress=False)
    # the declared max of encoder_bits (40), and the Int32 range, for a plant override
    with pytest.raises(SSPError, match=r"Plant\.encoder_bits = 4294967306 is out of range"):
        simulate_ssp(ssps[flavour], plant_overrides={"encoder_bits": 2**32 + 10}, stop_time=0.04)
    with pytest.raises(SSPError, match=r"Plant\.encoder_bits = 41 is out of range.*0\.\.40"):
        simulate_ssp(ssps[flavour], plant_overrides={"encoder_bits": 41}, stop_time=0.04)
    with pytest.raises(SSPError, match=r"Plant\.seed = -1 is out of range"):
        simulate_ssp(ssps[flavour], plant_overrides={"seed": -1}, stop_time=0.04)


def test_seed_within_range_still_runs(ssps):
    from flexobs.ssp.simulation import simulate_ssp

    r = simulate_ssp(ssps["fmi3"], seed=2**31 - 1, stop_time=0.04, progress=False)
    assert len(r.signals["time"]) == 100


def test_set_start_values_refuses_out_of_range_before_setting(built_fmus):
    """The FMU layer checks too (defence in depth), before any fmiXSet* call."""
    from flexobs.cosim.description import read_fmu_description
    from flexobs.cosim.fmu import open_fmu
    from flexobs.cosim.parameters import AppliedParameter

    d = read_fmu_description(built_fmus["Plant"][3], "Plant.fmu")
    inst = open_fmu("Plant", d, built_fmus["Plant"][3])
    try:
        bad = AppliedParameter(d.variables["seed"], 2**32, "test")
        with pytest.raises(FMUError, match=r"seed = 4294967296 .*out of range"):
            inst.set_start_values([bad])
        assert inst.handle is None  # nothing was instantiated or set
    finally:
        inst.free()


def test_reference_refuses_the_same_integers():
    from flexobs.reference import Plant
    from flexobs.reference.excitation import ExcitationConfig

    for bad in (2**32, 2**31, -1):
        with pytest.raises(ParameterError, match="seed"):
            Plant(seed=bad)
        with pytest.raises(ParameterError, match="seed"):
            ExcitationConfig(seed=bad)
    with pytest.raises(ParameterError, match="encoder_bits"):
        Plant(encoder_bits=2**32 + 10)
    Plant(seed=2**31 - 1)
    ExcitationConfig(seed=2**31 - 1)
