"""The engines that run the ticks of a :class:`~.plan.Plan`: strategies of ``Master.run``.

``python`` is the tick loop in Python over the raw ctypes FMI functions (:mod:`.loop`);
``native`` is the same loop compiled to C (:mod:`.native`), without the interpreter's cost
per call.  Both run the very same plan, so they give the same results bit for bit.

An engine is looked up by name and imported at first use: this module imports nothing heavy,
so that the command line can offer :data:`ENGINES` without loading fmpy.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Protocol

from flexobs.errors import InputError

if TYPE_CHECKING:
    from flexobs.cosim.plan import Plan

__all__ = ["ENGINES", "Engine", "PreparedRun", "default_engine", "get_engine"]

# engine name -> the module whose ENGINE it is
_MODULES = {"python": "flexobs.cosim.loop", "native": "flexobs.cosim.native"}

#: the values of ``Master.run(engine=...)``, the default first
ENGINES: tuple[str, ...] = tuple(_MODULES)


class PreparedRun(Protocol):
    """A run ready to go: :meth:`run` executes the ticks of the plan (the caller frees the
    FMUs in any case)."""

    #: after :meth:`run` with ``profile=True``: ns per tick inside each component's FMI calls
    profile: Mapping[str, float] | None

    def run(self) -> None: ...


class Engine(Protocol):
    """A way to run the ticks of a plan."""

    name: str
    #: whether :meth:`prepare` accepts ``profile=True``
    profiles: bool

    def load(self) -> None:
        """Get ready before any FMU is instantiated (the native engine compiles its loop)."""

    def prepare(self, plan: Plan, *, progress: bool | None, profile: bool) -> PreparedRun:
        """Check that this engine can run ``plan`` and build what it needs for that."""
        ...


def get_engine(name: str) -> Engine:
    """The engine called ``name`` (one of :data:`ENGINES`)."""
    if name not in _MODULES:
        raise InputError(f"engine {name!r}: must be {' or '.join(map(repr, ENGINES))}")
    return importlib.import_module(_MODULES[name]).ENGINE


def default_engine() -> str:
    """The engine of batch runs unless one is chosen: ``native`` where a C compiler is found
    (the engine compiles its loop at first use), else ``python``; the results are the same
    bit for bit, so this choice changes only the speed."""
    from flexobs.errors import FMUError
    from flexobs.toolchain import find_compiler

    try:
        find_compiler()
    except FMUError:
        return "python"
    return "native"
