"""How much memory a run may hold: checked before a long run allocates its arrays.

A run records every signal at every tick, so its arrays grow with the stop time: 1e5 s at the
400 us tick is 2.5e8 ticks, about 2 GB per recorded float64 signal.  Rather than a MemoryError
deep inside numpy (or the machine swapping), :func:`check_fits` refuses such a run up front
with a :class:`flexobs.errors.ResourceError` saying how much it needs and how much there is.
"""

from __future__ import annotations

import os

from flexobs.errors import ResourceError

__all__ = ["available_memory", "check_fits", "format_bytes", "machine_memory"]


def available_memory() -> int:
    """Bytes the process can still allocate: the least of the machine's ``MemAvailable``
    (:func:`machine_memory`), the room under this process's address-space limit (RLIMIT_AS,
    ``ulimit -v``: its soft limit minus the size mapped now) and the room in its cgroup's
    memory limit (v2 ``memory.max``, v1 ``memory.limit_in_bytes``, minus what the group uses).
    The machine's figure alone let a run under a 3 GB limit start and die in numpy (issue 26
    item 9)."""
    have = machine_memory()
    for room in (_address_space_room(), _cgroup_room()):
        if room is not None:
            have = min(have, room)
    return max(have, 0)


def _address_space_room() -> int | None:
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return soft - int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return soft


#: where the cgroup file systems are mounted (a parameter of the tests)
CGROUP_ROOT = "/sys/fs/cgroup"


def _read_int(path: str) -> int | None:
    try:
        with open(path, encoding="ascii") as f:
            text = f.read().strip()
        return None if text == "max" else int(text)
    except (OSError, ValueError):
        return None


def _cgroup_room() -> int | None:
    """The room in this process's cgroup memory limit, v2 or v1, or None without one."""
    try:
        with open("/proc/self/cgroup", encoding="utf-8") as f:
            entries = [line.rstrip("\n").split(":", 2) for line in f]
    except OSError:
        return None
    for entry in entries:
        if len(entry) != 3:
            continue
        _, controllers, path = entry
        if controllers == "":  # v2: the unified hierarchy
            files = [(f"{CGROUP_ROOT}{p}/memory.max", f"{CGROUP_ROOT}{p}/memory.current")
                     for p in (path.rstrip("/"), "")]  # fmt: skip
        elif "memory" in controllers.split(","):  # v1: the memory controller's hierarchy
            base = f"{CGROUP_ROOT}/memory"
            files = [(f"{base}{p}/memory.limit_in_bytes", f"{base}{p}/memory.usage_in_bytes")
                     for p in (path.rstrip("/"), "")]  # fmt: skip
        else:
            continue
        for limit_file, usage_file in files:
            limit = _read_int(limit_file)
            # v1 says "no limit" with a huge number (2^63 rounded to pages)
            if limit is not None and limit < 1 << 60:
                return limit - (_read_int(usage_file) or 0)
    return None


def machine_memory() -> int:
    """The machine's memory available now: ``MemAvailable`` of /proc/meminfo (Linux), else
    half of the physical memory (os.sysconf), else 4 GiB."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (AttributeError, ValueError, OSError):
        return 4 << 30


def format_bytes(n: float) -> str:
    """``n`` bytes for a message: 512 B, 1.5 MiB, 24.2 GiB, 2.21 PiB."""
    units = ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB")
    i = 0
    while abs(n) >= 1024 and i < len(units) - 1:
        n, i = n / 1024, i + 1
    return f"{n:.0f} B" if i == 0 else f"{n:.3g} {units[i]}"


def check_fits(nbytes: float, what: str, hint: str = "shorten the stop time") -> None:
    """ResourceError unless ``nbytes`` fit in the memory this process may still allocate
    (:func:`available_memory`); ``what`` names the run in the message ("a 100000 s run
    (250000000 ticks, 10 recorded signals)")."""
    have = available_memory()
    if nbytes > have:
        raise ResourceError(
            f"{what} needs about {format_bytes(nbytes)} of memory, but only "
            f"{format_bytes(have)} is available; {hint}"
        )
