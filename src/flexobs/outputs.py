"""Output files: checked before a run, written atomically at its end.

:func:`check_output` is the one check every command makes of the paths it will write, before
the (possibly long) run: the parent folder exists or can be created and is a writable folder,
the target is not a folder, and a plot's suffix is a format matplotlib writes.

:func:`write_atomic` writes one file through a temporary file in the same folder, renamed into
place: a failed write or an interrupt leaves the old file (or none), never half a file.

:func:`exclusive_lock` keeps two processes from writing one file (a sweep's results table) at
once.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from flexobs.errors import InputError

__all__ = ["check_output", "exclusive_lock", "write_atomic"]


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_output(
    path: str | os.PathLike[str], what: str = "output", *, folder: bool = False, plot: bool = False
) -> Path:
    """Check that ``path`` can be written (``folder``: created and written into); the path.

    Creates the missing parent folders (or, with ``folder``, the folder itself).
    ``plot``: the suffix must be an image format matplotlib supports (png, pdf, svg, ...).
    """
    path = Path(path)
    parent = path if folder else path.parent
    if not folder and path.is_dir():
        raise InputError(f"{what} {path} is a folder, not a file")
    if folder and path.exists() and not path.is_dir():
        raise InputError(f"{what} {path} is a file, not a folder")
    for p in (parent, *parent.parents):
        if p.exists():
            if not p.is_dir():
                raise InputError(f"{what} {path}: {p} is not a folder")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the folder of {what} {path}: {_reason(exc)}") from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"cannot write {what} {path}: folder {parent} is not writable")
    if not folder and path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"cannot write {what} {path}: permission denied")
    if not folder and Path(os.path.realpath(parent)).parts[:2] in (("/", "proc"), ("/", "sys")):
        raise InputError(f"cannot write {what} {path}: {parent} holds no regular files")
    if not folder and path.exists() and not path.is_file():
        raise InputError(f"cannot write {what} {path}: not a regular file")
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.backend_bases import FigureCanvasBase

        formats = FigureCanvasBase.get_supported_filetypes()
        suffix = path.suffix.lower().lstrip(".")
        if suffix not in formats:
            raise InputError(
                f"{what} {path}: {'no' if not suffix else 'unknown'} image format "
                f"{suffix!r} (one of {', '.join(sorted(formats))})"
            )
    return path


def write_atomic(
    path: str | os.PathLike[str], data: bytes | Callable[[Path], object], what: str = ""
) -> Path:
    """Write ``data`` (bytes, or a function that writes the temporary file it is given) to
    ``path`` through a temporary file in the same folder (created if missing), renamed into
    place; the path.

    An OSError while writing is an :class:`InputError` naming ``path``; whatever goes wrong
    (an interrupt too), the temporary file is removed and ``path`` keeps its old content.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes | bytearray | memoryview):
            with open(tmp, "xb") as fh:
                fh.write(data)
        else:
            data(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        name = f"{what} {path}" if what else str(path)
        reason = _reason(exc)
        if exc.filename is not None and os.fspath(exc.filename) not in (str(tmp), str(path)):
            reason += f": {exc.filename}"  # a file the writer read, e.g. a zip member
        raise InputError(f"cannot write {name}: {reason}") from None
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
    return path


@contextmanager
def exclusive_lock(target: str | os.PathLike[str], what: str = "") -> Iterator[Path]:
    """Hold the lock of ``target`` (the file ``<target>.lock`` beside it, locked with flock on
    POSIX, msvcrt on Windows, holding the holder's pid) while the block runs; the lock file.

    A second holder does not wait: it gets an :class:`InputError` naming the holder's pid (two
    writers of one table would otherwise lose one's rows).
    """
    target = Path(target)
    lock = target.with_name(target.name + ".lock")
    label = f"{what} {target}" if what else str(target)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(f"cannot lock {label}: {_reason(exc)}") from None
        if not _try_lock(fd):
            try:
                holder = lock.read_text(errors="replace").strip() or "?"
            except OSError:
                holder = "?"
            os.close(fd)
            raise InputError(
                f"{label} is being written by another writer (pid {holder}, lock {lock}): "
                "wait for it to finish or write elsewhere"
            )
        try:  # the holder before us may have removed the file we opened: lock the new one
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except OSError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        if not _WINDOWS:  # Windows cannot remove a file that is open
            try:
                lock.unlink()
            except OSError:
                pass
        os.close(fd)  # releases the lock


#: msvcrt locks on Windows, flock elsewhere (a module constant so that tests can take both paths).
_WINDOWS = os.name == "nt"


def _try_lock(fd: int) -> bool:
    if _WINDOWS:
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True
