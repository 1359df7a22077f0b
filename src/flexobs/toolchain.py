"""The C toolchain on the user's machine: the compiler, the flags every C file gets, the cache.

flexobs compiles C in three places: the FMUs' binaries (:mod:`flexobs.fmu.build`), the
co-simulation master's native tick loop (:mod:`flexobs.cosim.native`) and the probes of the
tests and benchmarks.  They share one compiler lookup and one set of flags, because the
flags are what makes the C results equal the Python reference bit for bit: with
``-ffp-contract=off`` the compiler may not fuse ``x * a + b`` into one fused multiply-add,
which rounds once where Python (and numpy) round twice; there is no ``-ffast-math`` either.

This module knows nothing about models, FMI or the master, so every part of flexobs may use it.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import stat
import subprocess
from dataclasses import dataclass
from pathlib import Path

from flexobs.errors import FMUError

__all__ = [
    "COMPILE_FLAGS",
    "PORTABLE_FLAGS",
    "SHARED_LIBRARY_FLAGS",
    "Compiler",
    "cache_dir",
    "find_compiler",
    "private_dir",
    "sha256_file",
    "cache_store",
    "cache_load",
]

#: C99, every warning an error, no floating-point contraction and no fast-math: the numbers do
#: not depend on the compiler's whims (see the module docstring)
PORTABLE_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-ffp-contract=off",
)
#: a shared library that exports only what is marked ``visibility("default")`` (the fmi*
#: entry points of an FMU, the native loop's two functions)
SHARED_LIBRARY_FLAGS: tuple[str, ...] = ("-fPIC", "-shared", "-fvisibility=hidden")
#: the flags of every shared library flexobs builds
COMPILE_FLAGS: tuple[str, ...] = PORTABLE_FLAGS + SHARED_LIBRARY_FLAGS


@dataclass(frozen=True)
class Compiler:
    """The C compiler found on this machine."""

    path: str
    #: what ``--version`` prints: part of every build hash, so a new compiler rebuilds
    version: str


def find_compiler() -> Compiler:
    """``$CC`` if set, else the first of gcc, cc and clang on the PATH."""
    names = [os.environ["CC"]] if os.environ.get("CC") else ["gcc", "cc", "clang"]
    for name in names:
        path = shutil.which(name)
        if path:
            return Compiler(path, _version(path))
    raise FMUError(f"no C compiler found ({' or '.join(names)}): install one or set CC")


@functools.lru_cache(maxsize=8)
def _version(path: str) -> str:
    try:
        out = subprocess.run(
            [path, "--version"], capture_output=True, text=True, check=True, timeout=60
        )
    except (OSError, subprocess.SubprocessError) as e:
        raise FMUError(f"{path} --version failed: {e}") from None
    return out.stdout.strip()


def cache_dir() -> Path:
    """The per-user cache folder of flexobs: ``$FLEXOBS_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/flexobs``, else ``~/.cache/flexobs``.  What is kept there (compiled
    binaries) is a pure function of its inputs, so it may be deleted at any time."""
    env = os.environ.get("FLEXOBS_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "flexobs"


def private_dir(path: Path) -> Path:
    """``path`` as a folder only this user can write (created with 0700 rights).

    A cache is trusted with what flexobs compiles and runs, so a folder that another user owns,
    or one behind a symbolic link, is refused; one of ours that others may write is closed.
    """
    path = Path(path)
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = path.lstat()
    except OSError as e:
        raise FMUError(f"cannot create the cache folder {path}: {e.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise FMUError(f"the cache folder {path} is not a directory (a link or a file)")
    if hasattr(os, "getuid"):
        if st.st_uid != os.getuid():
            raise FMUError(f"the cache folder {path} belongs to another user: refusing to use it")
        if st.st_mode & 0o077:
            os.chmod(path, 0o700)
    return path


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's whole content, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cache_store(entry: Path, data: bytes) -> None:
    """Stores ``data`` as the cache entry ``entry`` with the digest of its content beside it
    (``<entry>.sha256``), both written atomically."""
    from flexobs.outputs import write_atomic

    write_atomic(entry, data)
    write_atomic(entry.with_name(entry.name + ".sha256"), hashlib.sha256(data).hexdigest().encode())


def cache_load(entry: Path) -> bytes | None:
    """The content of a cache entry if it is intact (its full hash is the stored digest); None
    if it is missing, corrupt or tampered with: the caller then builds it anew and stores it
    (a writer racing this read costs at most one needless rebuild, never a wrong entry)."""
    digest = entry.with_name(entry.name + ".sha256")
    try:
        data = entry.read_bytes()
        expected = digest.read_text().strip()
    except (OSError, UnicodeDecodeError):
        data, expected = b"", ""
    if data and hashlib.sha256(data).hexdigest() == expected:
        return data
    return None
