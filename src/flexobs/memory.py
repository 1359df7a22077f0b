"""How much memory a run may hold: checked before a long run allocates its arrays.

A run records every signal at every tick, so its arrays grow with the stop time: 1e5 s at the
400 us tick is 2.5e8 ticks, about 2 GB per recorded float64 signal.  Rather than a MemoryError
deep inside numpy (or the machine swapping), :func:`check_fits` refuses such a run up front
with a :class:`flexobs.errors.ResourceError` saying how much it needs and how much there is.
"""

from __future__ import annotations

import os

from flexobs.errors import ResourceError

__all__ = ["available_memory", "check_fits", "format_bytes"]


def available_memory() -> int:
    """Bytes the process can use: ``MemAvailable`` of /proc/meminfo (Linux), else half of the
    physical memory (os.sysconf), else 4 GiB."""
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
    """ResourceError unless ``nbytes`` fit in the memory available now; ``what`` names the
    run in the message ("a 100000 s run (250000000 ticks, 10 recorded signals)")."""
    have = available_memory()
    if nbytes > have:
        raise ResourceError(
            f"{what} needs about {format_bytes(nbytes)} of memory, but only "
            f"{format_bytes(have)} is available; {hint}"
        )
