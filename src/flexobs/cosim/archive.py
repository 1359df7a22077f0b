"""Unpacking .ssp and .fmu zip archives with limits: no path traversal, no zip bombs, no
corrupt members.

An archive is untrusted input: a member named ``../x`` or ``/etc/x`` would be written outside
the unpacking folder (zip-slip), a small archive may declare gigabytes of zeros (a zip bomb),
and a damaged member fails its CRC only once it is read.  :class:`Unpacker` checks every member
name when it opens the archive, unpacks only the members asked for, refuses a member whose
compression ratio is beyond :data:`MAX_RATIO` once it is larger than :data:`RATIO_MIN_BYTES`,
stops at :data:`MAX_UNPACKED_BYTES` in all, and turns a bad CRC or corrupt data into an
:class:`SSPError` naming the member.
"""

from __future__ import annotations

import os
import shutil
import zipfile
import zlib
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

from flexobs.errors import SSPError

__all__ = [
    "MAX_UNPACKED_BYTES",
    "MAX_RATIO",
    "RATIO_MIN_BYTES",
    "MAX_DESCRIPTION_BYTES",
    "Unpacker",
    "member_key",
    "check_member",
    "remove_unpacked",
]

#: total uncompressed bytes one archive may unpack (a product FMU is ~1 MB, an .ssp ~4 MB)
MAX_UNPACKED_BYTES = 1 << 30
#: a member larger than RATIO_MIN_BYTES may not be compressed more than MAX_RATIO : 1
MAX_RATIO = 200
RATIO_MIN_BYTES = 10 << 20
#: a modelDescription.xml read straight from its FMU (ours are ~0.1 MB; Reference-FMUs' < 1 MB)
MAX_DESCRIPTION_BYTES = 64 << 20

_CHUNK = 1 << 20


def remove_unpacked(directory: str | os.PathLike[str], owner_pid: int) -> None:
    """Remove an unpacking folder, in the process that made it (``owner_pid``) only: a forked
    child (a user's fork-based multiprocessing, dask's ``fork`` start method) holds copies of
    its parent's objects, whose folders the parent still runs from."""
    if os.getpid() == owner_pid:
        shutil.rmtree(directory, ignore_errors=True)


def member_key(name: str) -> str:
    """A member name as compared with references: POSIX, without ``./`` parts."""
    return PurePosixPath(name).as_posix().removeprefix("./")


class Unpacker:
    """Unpacks chosen members of one zip ``archive`` into ``directory``, within the limits of
    this module; ``label`` names the archive in messages."""

    def __init__(
        self, archive: Path, directory: Path, label: str | None = None, *, what: str = "archive"
    ) -> None:
        self.archive = Path(archive)
        self.directory = Path(directory)
        self.label = label or str(archive)
        self.unpacked = 0  # bytes written so far
        try:
            with zipfile.ZipFile(self.archive) as zf:
                infos = zf.infolist()
        except (zipfile.BadZipFile, OSError) as exc:
            raise SSPError(f"{self.label} is not a valid {what} (not a zip file: {exc})") from None
        root = self.directory.resolve()
        self.members: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            name = info.filename
            bad = "\\" in name or ":" in name or name.startswith("/")
            target = (self.directory / name).resolve()
            if bad or (root != target and root not in target.parents):
                raise SSPError(f"{self.label}: member {name!r} points outside the archive")
            if not info.is_dir():
                self.members[member_key(name)] = info

    def extract(self, names: Iterable[str] | None = None) -> None:
        """Unpack the members ``names`` (as :func:`member_key` spells them; names the archive
        does not hold are skipped) or, for None, all of them."""
        if names is None:
            infos = list(self.members.values())
        else:
            keys = dict.fromkeys(map(member_key, names))
            infos = [self.members[k] for k in keys if k in self.members]
            infos = [i for i in infos if not (self.directory / i.filename).exists()]
        for info in infos:
            self._check(info)
        total = self.unpacked + sum(i.file_size for i in infos)
        if total > MAX_UNPACKED_BYTES:
            raise SSPError(
                f"{self.label}: unpacking needs {total} bytes, more than the limit of "
                f"{MAX_UNPACKED_BYTES} bytes"
            )
        if not infos:
            return
        with zipfile.ZipFile(self.archive) as zf:
            for info in infos:
                self._extract(zf, info)

    def has(self, name: str) -> bool:
        return member_key(name) in self.members

    def _check(self, info: zipfile.ZipInfo) -> None:
        _check_ratio(info, self.label)

    def _extract(self, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> None:
        target = self.directory / info.filename
        target.parent.mkdir(parents=True, exist_ok=True)
        written = 0
        try:
            with zf.open(info) as src, open(target, "wb") as dst:
                while chunk := src.read(_CHUNK):
                    written += len(chunk)
                    if written > info.file_size:  # more than declared: never trust the header
                        raise SSPError(
                            f"{self.label}: member {info.filename!r} holds more than the "
                            f"{info.file_size} bytes it declares"
                        )
                    dst.write(chunk)
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as exc:
            target.unlink(missing_ok=True)
            raise SSPError(f"{self.label}: member {info.filename!r} is corrupt: {exc}") from None
        except SSPError:
            target.unlink(missing_ok=True)
            raise
        finally:
            self.unpacked += written


def check_member(archive: Path, name: str, label: str, limit: int) -> None:
    """Before a member is read straight out of ``archive`` (fmpy reads modelDescription.xml
    so): it declares at most ``limit`` bytes and passes the zip-bomb rule. A reader cannot get
    more than the declared size from zipfile, so this bounds what it holds."""
    try:
        with zipfile.ZipFile(archive) as zf:
            info = zf.getinfo(name)
    except KeyError:
        return  # the reader reports the missing member in its own words
    except (zipfile.BadZipFile, OSError) as exc:
        raise SSPError(f"{label} is not a valid zip archive: {exc}") from None
    if info.file_size > limit:
        raise SSPError(
            f"{label}: member {name!r} declares {info.file_size} bytes, more than the limit of "
            f"{limit} bytes"
        )
    _check_ratio(info, label)


def _check_ratio(info: zipfile.ZipInfo, label: str) -> None:
    size, packed = info.file_size, max(info.compress_size, 1)
    if size > RATIO_MIN_BYTES and size / packed > MAX_RATIO:
        raise SSPError(
            f"{label}: member {info.filename!r} unpacks {packed} bytes to {size} "
            f"(ratio {size / packed:.0f} > {MAX_RATIO}): refused as a zip bomb"
        )
