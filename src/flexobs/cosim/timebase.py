"""The system's time base: the base step Ts, FMI 3.0 input clocks and each FMU's own step.

SSP 1.0 has no clock connectors, so the master activates every FMI 3 FMU's input clocks itself
(FMI 3.0 Sec. 2.2 on clocks, Sec. 2.4.7 on the Clock type: an input clock with
``intervalVariability="constant"`` ticks every ``intervalDecimal`` seconds, and the importer
activates it).  Every clocked FMU's fastest input clock must be the same Ts, and then Ts is the
base step; an FMU's slower input clocks (the Observer's ``schedule``, 25 Ts) must be whole
multiples m * Ts and are activated at the ticks k = j * m, before the faster ones (the FMU
handles simultaneous clocks in its own stated order).

Multi-rate (issue 24, ARCHITECTURE Sec. 5): an unclocked FMU steps at its own communication
step h, its ``DefaultExperiment stepSize`` (a suggestion in FMI) unless the caller gives one
for it, or the base step if it declares none.  The base step is the requested one, else the
clocks' Ts, else the greatest common divisor of the steps (within 1e-9 relative; none below
the smallest step / 1000 is refused, naming both FMUs); each h must be a whole number
m = h / Ts of base steps.  Time is ``t0 + k * Ts`` for the integer tick k, never a sum.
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
    #: component -> base steps per doStep, m > 1 (absent: 1, a doStep every tick)
    steps: Mapping[str, int] = field(default_factory=dict)

    def step_of(self, component: str) -> int:
        """Base steps per doStep of ``component`` (1 unless it is slower than the base)."""
        return self.steps.get(component, 1)

    def period_of(self, component: str) -> tuple[int, ...]:
        """The periods of ``component``'s clocks, aligned with ``clocks[component]``."""
        clocks = self.clocks.get(component, ())
        return self.periods.get(component, (1,) * len(clocks))

    def ticks(self, stop_time: float, start_time: float = 0.0) -> int:
        """Number of ticks in [start_time, stop_time); SSPError unless the span is k * Ts,
        k >= 1 (to 1e-6 relative, at most 1e-3 ticks: a long run's span must still be a whole
        number of ticks)."""
        span = stop_time - start_time
        n = span / self.tick if math.isfinite(span) else math.nan
        if not (math.isfinite(n) and span > 0 and abs(n - round(n)) <= min(1e-6 * max(1, n), 1e-3)):
            after = f" after the start time {start_time!r} s" if start_time else ""
            raise SSPError(
                f"stop time {stop_time!r} s is not a positive multiple of the tick "
                f"Ts = {self.tick!r} s{after} ({n:.6g} ticks)"
            )
        return int(round(n))


def time_base(
    fmus: Mapping[str, FmuDescription],
    step_size: float | None = None,
    component_steps: Mapping[str, float] | None = None,
) -> TimeBase:
    """Find and check the base step and every component's step (see the module docstring).

    ``step_size`` is the base step (else derived); ``component_steps`` gives some unclocked
    components a communication step other than their DefaultExperiment stepSize."""
    own = dict(component_steps or {})
    for comp, h in own.items():
        if comp not in fmus:
            raise SSPError(f"step size for {comp!r}: no such component (components: "
                           f"{', '.join(fmus)})")  # fmt: skip
        if not (math.isfinite(h) and h > 0):
            raise SSPError(f"step size for {comp}: {h!r} s must be positive")
    claims: list[tuple[str, float]] = []  # the clocked FMUs' fastest clocks: must agree
    steps: list[tuple[str, str, float]] = []  # (component, text, h) of the unclocked FMUs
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
                if comp in own:
                    raise SSPError(f"step size for {comp}: a clocked FMU steps at its clocks")
                continue
        if comp in own:
            steps.append((comp, f"{comp} (requested step) = {own[comp]!r} s", own[comp]))
        elif d.step_size is not None:
            steps.append(
                (comp, f"{comp} (FMI {d.fmi_version} stepSize) = {d.step_size!r} s", d.step_size)
            )
    if step_size is not None and not (math.isfinite(step_size) and step_size > 0):
        raise SSPError(f"step size {step_size!r} must be positive")
    if claims:  # the clocks define the tick; a requested base step must be the same
        if step_size is not None:
            claims.append((f"the requested step size = {step_size!r} s", step_size))
        ts = claims[0][1]
        if any(not math.isclose(v, ts, rel_tol=1e-9, abs_tol=0.0) for _, v in claims):
            raise SSPError("FMUs whose clocks disagree: " + "; ".join(text for text, _ in claims))
        of_base = "FMUs whose clocks disagree: " + "; ".join(text for text, _ in claims)
    elif step_size is not None:
        ts, of_base = step_size, f"the requested step size = {step_size!r} s"
    elif steps:
        ts = _common_step(steps)
        of_base = f"the base step {ts!r} s"
    else:
        raise SSPError(
            "no FMU declares a clock interval or a DefaultExperiment stepSize: give step_size"
        )
    multiples: dict[str, int] = {}
    for comp, text, h in steps:
        m = h / ts
        if not (round(m) >= 1 and abs(m - round(m)) <= 1e-9 * m):
            raise SSPError(f"{of_base}; {text} is not a whole multiple of it ({m:.6g} steps)")
        if round(m) > 1:
            multiples[comp] = int(round(m))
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
    return TimeBase(tick=ts, clocks=clocks, periods=periods, steps=multiples)


#: a common base step must be at least the smallest step / this
MAX_DIVISOR = 1000


def _whole(x: float) -> bool:
    return round(x) >= 1 and abs(x - round(x)) <= 1e-9 * x


def _common_step(steps: list[tuple[str, str, float]]) -> float:
    """The greatest common divisor of the steps h (within 1e-9 relative): the smallest step
    divided by the least q <= :data:`MAX_DIVISOR` that makes every h a whole multiple."""
    smallest = min(steps, key=lambda s: s[2])
    h0 = smallest[2]
    for q in range(1, MAX_DIVISOR + 1):
        if all(_whole(h * q / h0) for _, _, h in steps):
            return h0 / q
    # name a pair with no common divisor (one exists: else some q would have served all)
    lone = [t for _, t, h in steps if not any(_whole(h * q / h0) for q in range(1, 1001))]
    text = lone[0] if lone else " and ".join(s[1] for s in steps if s is not smallest)
    raise SSPError(
        f"no common base step of {smallest[1]} and {text} at or above {h0!r} s / {MAX_DIVISOR}: "
        f"give the base step (--step-size)"
    )
