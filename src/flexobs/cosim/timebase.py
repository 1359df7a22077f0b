"""The system's tick: FMI 3.0 input clocks and FMI 2.0 fixed communication steps must agree.

SSP 1.0 has no clock connectors, so the master activates every FMI 3 FMU's input clocks itself
(FMI 3.0 Sec. 2.2 on clocks, Sec. 2.4.7 on the Clock type: an input clock with
``intervalVariability="constant"`` ticks every ``intervalDecimal`` seconds, and the importer
activates it).  One time base serves the whole
system: every FMU's fastest input clock, every FMI 2.0 ``DefaultExperiment stepSize`` and every
unclocked FMI 3 FMU's stepSize must be the same Ts; an FMU's slower input clocks (the Observer's
``schedule``, 25 Ts) must be whole multiples m * Ts and are activated at the ticks k = j * m,
before the faster ones (the FMU handles simultaneous clocks in its own stated order).  Time is
``k * Ts`` for the integer tick k, never a sum.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from flexobs.cosim.description import FmuDescription
from flexobs.errors import SSPError

__all__ = ["TimeBase", "time_base"]

_SUPPORTED_INTERVALS = ("constant", "fixed")  # both with an intervalDecimal the master keeps


@dataclass(frozen=True)
class TimeBase:
    """Ts and, per FMI 3 component, the value references of the input clocks to activate."""

    tick: float
    clocks: Mapping[str, tuple[int, ...]]  # component -> clock value references (may be empty)
    #: component -> ticks per activation of each of its clocks, in the order of ``clocks``
    #: (1 for a clock of interval Ts; absent: every clock ticks every Ts)
    periods: Mapping[str, tuple[int, ...]] = field(default_factory=dict)

    def period_of(self, component: str) -> tuple[int, ...]:
        """The periods of ``component``'s clocks, aligned with ``clocks[component]``."""
        clocks = self.clocks.get(component, ())
        return self.periods.get(component, (1,) * len(clocks))

    def ticks(self, stop_time: float) -> int:
        """Number of ticks in [0, stop_time); SSPError unless stop_time is k * Ts, k >= 1 (to
        1e-6 relative, at most 1e-3 ticks: a long run's stop time must still be a whole tick)."""
        n = stop_time / self.tick if math.isfinite(stop_time) else math.nan
        if not (
            math.isfinite(n) and stop_time > 0 and abs(n - round(n)) <= min(1e-6 * max(1, n), 1e-3)
        ):
            raise SSPError(
                f"stop time {stop_time!r} s is not a positive multiple of the tick "
                f"Ts = {self.tick!r} s ({n:.6g} ticks)"
            )
        return int(round(n))


def time_base(fmus: Mapping[str, FmuDescription], step_size: float | None = None) -> TimeBase:
    """Find and check the common tick of all components (see the module docstring)."""
    claims: list[tuple[str, float]] = []
    clocks: dict[str, tuple[int, ...]] = {}
    slower: dict[str, list[tuple[int, str, float]]] = {}  # component -> (vr, text, interval)
    for comp, d in fmus.items():
        if d.fmi_version == 3:
            for c in d.clocks:
                if c.causality == "output":
                    raise SSPError(f"{comp}: output clock {c.name} is not supported")
            inputs = d.input_clocks
            if inputs and not d.has_event_mode:
                raise SSPError(
                    f"{comp}: has input clocks but hasEventMode is not true; clocked "
                    f"Co-Simulation needs Event Mode (FMI 3.0 Sec. 4)"
                )
            for c in inputs:
                if c.interval_variability not in _SUPPORTED_INTERVALS:
                    raise SSPError(
                        f"{comp}: clock {c.name} has intervalVariability="
                        f"{c.interval_variability!r}; only periodic clocks (constant, fixed) "
                        f"are supported"
                    )
                if c.interval_decimal is None or not c.interval_decimal > 0:
                    raise SSPError(f"{comp}: clock {c.name} declares no positive intervalDecimal")
                if c.shift_decimal != 0.0:
                    raise SSPError(
                        f"{comp}: clock {c.name} has shiftDecimal={c.shift_decimal}; only "
                        f"unshifted clocks are supported"
                    )
            fastest = min((c.interval_decimal for c in inputs), default=None)
            for c in inputs:
                text = f"{comp}.{c.name} interval = {c.interval_text} s"
                if math.isclose(c.interval_decimal, fastest, rel_tol=1e-9, abs_tol=0.0):
                    claims.append((text, c.interval_decimal))
                else:
                    slower.setdefault(comp, []).append(
                        (c.value_reference, text, c.interval_decimal)
                    )
            clocks[comp] = tuple(c.value_reference for c in inputs)
            if inputs:
                continue
        if d.step_size is not None:
            claims.append(
                (f"{comp} (FMI {d.fmi_version} stepSize) = {d.step_size!r} s", d.step_size)
            )
    if step_size is not None:
        if not (math.isfinite(step_size) and step_size > 0):
            raise SSPError(f"step size {step_size!r} must be positive")
        claims.append((f"the requested step size = {step_size!r} s", step_size))
    if not claims:
        raise SSPError(
            "no FMU declares a clock interval or a DefaultExperiment stepSize: give step_size"
        )
    ts = claims[0][1]
    if any(not math.isclose(v, ts, rel_tol=1e-9, abs_tol=0.0) for _, v in claims):
        raise SSPError("FMUs whose clocks disagree: " + "; ".join(text for text, _ in claims))
    periods: dict[str, tuple[int, ...]] = {}
    for comp, slow in slower.items():
        of = {}
        for vr, text, interval in slow:
            m = interval / ts
            if not abs(m - round(m)) <= 1e-9 * m:
                raise SSPError(
                    f"{comp}: clock {text} is not a whole multiple of the tick Ts = {ts!r} s "
                    f"({m:.6g} ticks)"
                )
            of[vr] = int(round(m))
        periods[comp] = tuple(of.get(vr, 1) for vr in clocks[comp])
    return TimeBase(tick=ts, clocks=clocks, periods=periods)
