"""flexobs.cosim.description: the digests of valid modelDescriptions are kept in the user's
cache under the SHA-256 of what they are made from; a hit equals a fresh read, a changed or
damaged entry is a miss, a refusal is never kept."""

from __future__ import annotations

import zipfile

import pytest

from flexobs.cosim import description
from flexobs.cosim.description import read_fmu_description
from flexobs.errors import FMUError


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FLEXOBS_CACHE_DIR", str(folder))
    return folder / "descriptions"


def _entries(cache):
    return sorted(cache.glob("*.pickle")) if cache.is_dir() else []


def test_a_second_read_is_the_cached_digest_with_its_own_label(built_fmus, cache, monkeypatch):
    fmu = built_fmus["Observer"][3]
    first = read_fmu_description(fmu, "resources/Observer.fmu")
    (entry,) = _entries(cache)

    def refuse(*a, **k):  # a hit reads nothing
        raise AssertionError("the description was read again")

    monkeypatch.setattr(description, "_read_description", refuse)
    again = read_fmu_description(fmu, "another label")
    assert again.label == "another label"
    assert again == first.__class__(**{**first.__dict__, "label": "another label"})
    assert _entries(cache) == [entry]


def test_a_changed_description_or_a_damaged_entry_is_read_again(built_fmus, cache, tmp_path):
    src = built_fmus["Plant"][2]
    first = read_fmu_description(src, "Plant")
    (entry,) = _entries(cache)
    entry.write_bytes(b"not a pickle")  # damaged: a miss, then replaced
    assert read_fmu_description(src, "Plant") == first
    assert entry.read_bytes() != b"not a pickle"
    # the same FMU with one description attribute changed: another key, another digest
    changed = tmp_path / "Plant.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(changed, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'modelName="Plant"', b'modelName="Plant2"', 1)
                assert b'modelName="Plant2"' in data
            zout.writestr(item, data)
    assert read_fmu_description(changed, "Plant").model_name == "Plant2"
    assert len(_entries(cache)) == 2


def test_a_refused_description_is_never_kept(built_fmus, cache, tmp_path):
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(built_fmus["Plant"][2]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'fmiVersion="2.0"', b'fmiVersion="2.0" bogus="1"', 1)
            zout.writestr(item, data)
    for _ in range(2):
        with pytest.raises(FMUError, match="invalid modelDescription.xml"):
            read_fmu_description(broken, "Broken")
    assert _entries(cache) == []
