"""FMU instances kept between runs: reset, not unpacked, loaded and instantiated again.

Batch runs (sweeps, Monte-Carlo) run one system hundreds of times.  Unpacking an FMU, loading
its shared library and instantiating it costs ~30 ms per FMU (measured, 4 FMUs), the ticks of
a 2-s run in the native engine ~12 ms.  A :class:`InstancePool` keeps each component's
instance after a run (:meth:`give`) and hands it to the next run (:meth:`take`) after
``fmi3Reset`` / ``fmi2Reset`` (:meth:`.fmu.FmuInstance.reset`), which put the FMU "in the same
state as if newly instantiated" (FMI 3.0 Sec. 2.3.1, FMI 2.0 Sec. 2.1.6); the master then sets
the run's start values and initialises it as a new one, so a run's results do not depend on
what the instance ran before (``tests/test_cosim_pool.py``).  An instance that reached a Fatal
status, whose instantiation failed or whose reset is refused is freed, and the next run gets a
new one.

A pool belongs to one thread: an FMU instance must not be called from two threads at once
(FMI 3.0 Sec. 2.2.2), so workers that run several threads keep one pool each.  pythonfmu FMUs
(one instantiation per process with pythonfmu 0.6.9/0.7.0) are not for pools: batch runs take
the native C flavours only.
"""

from __future__ import annotations

import weakref
from pathlib import Path

from flexobs.cosim.fmu import FmuInstance

__all__ = ["InstancePool"]


class InstancePool:
    """Idle FMU instances by (component, FMU file, debug logging); see the module docstring."""

    def __init__(self) -> None:
        self._idle: dict[tuple[str, str, bool], FmuInstance] = {}
        #: instances made and instances reused (the measure of what the pool saves)
        self.created = 0
        self.reused = 0
        # freed with the pool, also at interpreter exit (the instances' unpacked folders)
        self._finalizer = weakref.finalize(self, _free_all, self._idle)

    @staticmethod
    def key(name: str, fmu_path: Path, debug_logging: bool) -> tuple[str, str, bool]:
        return (name, str(fmu_path), bool(debug_logging))

    def take(self, key: tuple[str, str, bool]) -> FmuInstance | None:
        """A reset instance for ``key`` (in the Instantiated state), or None: make a new one."""
        inst = self._idle.pop(key, None)
        if inst is not None:
            self.reused += 1
        return inst

    def give(self, key: tuple[str, str, bool], inst: FmuInstance, *, new: bool) -> None:
        """Return ``inst`` after a run: reset and kept, or freed if it cannot be reused."""
        self.created += bool(new)
        if not inst.reset():
            inst.free()
            return
        old = self._idle.pop(key, None)
        if old is not None:  # one per key is enough
            old.free()
        self._idle[key] = inst

    def __len__(self) -> int:
        return len(self._idle)

    def close(self) -> None:
        """Free every idle instance."""
        self._finalizer()


def _free_all(idle: dict[tuple[str, str, bool], FmuInstance]) -> None:
    for inst in idle.values():
        inst.free()
    idle.clear()
