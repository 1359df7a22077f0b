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


# --------------------------------------------------------------------- unpacking an .ssp / .fmu


def _copy_zip(src, dst, extra=(), stored=()):
    """``src``'s members into ``dst`` plus ``extra`` (name, bytes) members; ``stored``: names
    written without compression (so that their bytes appear verbatim in the file)."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info.filename, zin.read(info))
        for name, data in extra:
            kind = zipfile.ZIP_STORED if name in stored else zipfile.ZIP_DEFLATED
            zout.writestr(name, data, compress_type=kind, compresslevel=1)
    return dst


def _size(folder):
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def test_unreferenced_member_is_not_unpacked(ssps, tmp_path):
    from flexobs.cosim import load_ssp

    big = 30 << 20  # zeros: ~30 KB compressed, beyond the zip-bomb ratio too
    p = _copy_zip(ssps["fmi3"], tmp_path / "big.ssp", [("resources/zeros.bin", bytes(big))])
    assert p.stat().st_size < 10 << 20
    with load_ssp(p) as s:
        assert _size(s.directory) < 10 << 20
        assert not (s.directory / "resources" / "zeros.bin").exists()
        # members the SSD does not name are still there on demand (run-time .ssv files) ...
        assert s.resource("resources/nominal.ssv") is not None
        # ... within the same limits
        with pytest.raises(SSPError, match=r"'resources/zeros.bin' unpacks .* zip bomb"):
            s.resource("resources/zeros.bin")


def test_product_ssp_still_runs_from_referenced_members(ssps):
    from flexobs.ssp.simulation import simulate_ssp

    r = simulate_ssp(ssps["fmi3"], variant="6L", excitation="slow", stop_time=0.04)
    assert len(r.signals["time"]) == 100


def _binding_ssp(tmp_path, data, stored=False):
    """A one-component SSP (Gain) whose binding reads resources/a.ssv = ``data``."""
    import zipfile

    from cosim_fixtures.support import Comp, session_fmus, ssd

    fmus = session_fmus(tmp_path / "fmus")
    text = ssd(
        [
            Comp(
                "A",
                "resources/Gain.fmu",
                bindings='<ssd:ParameterBinding source="resources/a.ssv"/>',
            )
        ]
    )
    p = tmp_path / "t.ssp"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", text)
        zf.write(fmus.gain, "resources/Gain.fmu")
        kind = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
        zf.writestr("resources/a.ssv", data, compress_type=kind, compresslevel=1)
    return p


def test_zip_bomb_refused(tmp_path):
    from flexobs.cosim import load_ssp

    p = _binding_ssp(tmp_path, bytes(20 << 20))
    with pytest.raises(
        SSPError, match=r"member 'resources/a.ssv' unpacks .* refused as a zip bomb"
    ):
        load_ssp(p)


def test_total_unpacked_size_is_capped(tmp_path, monkeypatch):
    from flexobs.cosim import archive, load_ssp

    p = _binding_ssp(tmp_path, b"<not even xml>")
    monkeypatch.setattr(archive, "MAX_UNPACKED_BYTES", 10_000)
    with pytest.raises(SSPError, match=r"unpacking needs \d+ bytes, more than the limit"):
        load_ssp(p)


def test_flipped_byte_is_an_ssp_error_naming_the_member(tmp_path):
    from cosim_fixtures.support import ssv

    from flexobs.cosim import load_ssp

    data = ssv({"k": 2.0}).encode()
    p = _binding_ssp(tmp_path, data, stored=True)
    raw = bytearray(p.read_bytes())
    i = raw.index(b'name="k"') + 6  # inside the stored member's bytes
    raw[i] ^= 0x01
    p.write_bytes(bytes(raw))
    with pytest.raises(SSPError, match=r"member 'resources/a.ssv' is corrupt: Bad CRC"):
        load_ssp(p)


def test_fmu_unpacking_has_the_same_limits(built_fmus, tmp_path):
    from flexobs.cosim.description import read_fmu_description
    from flexobs.cosim.fmu import open_fmu

    src = built_fmus["Plant"][3]
    d = read_fmu_description(src, "Plant.fmu")
    bomb = _copy_zip(src, tmp_path / "Plant.fmu", [("resources/zeros.bin", bytes(20 << 20))])
    with pytest.raises(FMUError, match=r"cannot unpack: .*'resources/zeros.bin'.*zip bomb"):
        open_fmu("Plant", d, bomb)
    evil = _copy_zip(src, tmp_path / "Evil.fmu", [("../evil.txt", b"x")])
    with pytest.raises(FMUError, match=r"cannot unpack: .*points outside"):
        open_fmu("Plant", d, evil)
    assert not (tmp_path.parent / "evil.txt").exists()
    open_fmu("Plant", d, src).free()  # a sound FMU still loads
