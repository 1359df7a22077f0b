"""flexobs.toolchain: the caches trust only what this user wrote and what hashes right."""

from __future__ import annotations

import os

import pytest

from flexobs.errors import FMUError
from flexobs.toolchain import cache_load, cache_store, private_dir, sha256_file


def test_private_dir_is_0700_and_refuses_a_link(tmp_path):
    d = private_dir(tmp_path / "a" / "b")
    assert d.stat().st_mode & 0o777 == 0o700
    os.chmod(d, 0o777)
    private_dir(d)
    assert d.stat().st_mode & 0o777 == 0o700  # a folder of ours that others may write is closed
    (tmp_path / "link").symlink_to(d)
    with pytest.raises(FMUError, match="not a directory"):
        private_dir(tmp_path / "link")


def test_cache_entry_is_used_only_if_it_hashes_right(tmp_path):
    entry = tmp_path / "key"
    cache_store(entry, b"binary")
    assert cache_load(entry) == b"binary"
    entry.write_bytes(b"planted")  # same length class, other content
    assert cache_load(entry) is None
    entry.write_bytes(b"bin")  # truncated
    assert cache_load(entry) is None
    cache_store(entry, b"binary")
    assert cache_load(entry) == b"binary"
    assert sha256_file(entry) == __import__("hashlib").sha256(b"binary").hexdigest()


def test_a_corrupt_native_library_is_rebuilt(tmp_path):
    """Issue 14: a truncated cached .so gave 'OSError: file too short' and was never rebuilt."""
    import ctypes

    from flexobs.cosim.native import build_native

    lib = build_native(tmp_path)
    lib.write_bytes(lib.read_bytes()[:100])
    again = build_native(tmp_path)
    assert again == lib and again.stat().st_size > 100
    ctypes.CDLL(str(again))  # loads


def test_a_corrupt_binary_cache_entry_is_not_copied(tmp_path, monkeypatch):
    from flexobs.fmu import build

    monkeypatch.setenv("FLEXOBS_BUILD_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "built.so"
    src.write_bytes(b"\x7fELF good binary")
    build._cache_put("k1", src)
    dest = tmp_path / "out.so"
    assert build._cache_get("k1", dest) and dest.read_bytes() == src.read_bytes()
    (tmp_path / "cache" / "k1").write_bytes(b"\x7fELF planted!!!!")
    dest.unlink()
    assert not build._cache_get("k1", dest) and not dest.exists()
