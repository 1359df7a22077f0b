"""The plan of one run: every buffer and FMI function a tick touches, built once.

The master loads, parameterises and initialises the FMUs, then builds a :class:`Plan` from
them and hands it to an engine (:mod:`.engines`).  The plan fixes what happens at every tick
and in which order, but not how the ticks are driven:

* per FMU (:class:`FmuCalls`, in the SSD's component order), the raw FMI functions of the tick:
  FMI 3 with input clocks ``fmi3EnterEventMode`` (from tick 1 on), ``fmi3SetClock``,
  ``fmi3UpdateDiscreteStates``, ``fmi3EnterStepMode``; then ``fmi3DoStep`` or ``fmi2DoStep``;
* the exchange in schedule order (:mod:`.schedule`): batched get and set calls with their
  ctypes value arrays, and before every set the copies into its array along the connections
  (``x`` or ``x * factor + offset``), from the same tick's outputs (Gauss-Seidel);
* the ``input_override`` samples, fed through one-element buffers;
* the recording: extra batched gets after the exchange and one recorder per recorded variable
  into a preallocated numpy array;
* multi-rate (ARCHITECTURE Sec. 5): an FMU's step of ``period`` base steps; its doStep, its
  sets (with the copies before them) and its gets run only at the ticks k = j * period (and
  the doStep only while it ends by the stop time), so between its steps its outputs hold in
  their buffers and its inputs keep the values of its step's start.

Because the Python loop and the C loop run the same plan (the same buffers, calls and
arithmetic in the same order), their results agree bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.cosim.description import FmuDescription, Variable
from flexobs.cosim.fmu import Fmi3Instance, FmuInstance, Transfer
from flexobs.cosim.hierarchy import MappedSource
from flexobs.cosim.schedule import Schedule
from flexobs.cosim.ssp import Connection, Endpoint

__all__ = ["MAX_EVENT_ITERATIONS", "RECORD_DTYPES", "FmuCalls", "OverrideFeed", "Plan"]

#: bound on fmi3UpdateDiscreteStates repetitions at one tick (super-dense time iterations)
MAX_EVENT_ITERATIONS = 100

#: the numpy dtype a recorded (or overridden) variable of each SSP type is kept in
RECORD_DTYPES = {
    "Real": np.float64,
    "Integer": np.int64,
    "Enumeration": np.int64,
    "Boolean": np.bool_,
}


@dataclass(frozen=True)
class FmuCalls:
    """The raw FMI functions one FMU is called with every tick, besides the exchange.

    Raw: without ctypes argtypes (:meth:`.fmu.FmuInstance.raw`), so every argument must be an
    exactly typed ctypes object.  The four Event Mode functions are set only for an FMI 3 FMU
    with input clocks (``clocked``).
    """

    instance: FmuInstance
    do_step: Callable[..., int]  # fmi3DoStep or fmi2DoStep
    clocked: bool = False
    enter_event_mode: Callable[..., int] | None = None
    set_clock: Transfer | None = None  # fmi3SetClock(the clocks of interval Ts, true)
    #: (m, fmi3SetClock(one slower clock, true)) for the clocks of interval m * Ts, m > 1, the
    #: slowest first: called before ``set_clock`` at the ticks k = j * m
    slow_clocks: tuple[tuple[int, Transfer], ...] = ()
    update_discrete_states: Callable[..., int] | None = None
    enter_step_mode: Callable[..., int] | None = None
    #: base steps per doStep (1: every tick); the doStep's communication step is period * Ts
    period: int = 1
    #: the last tick at which a doStep starts: n - period (a step never passes the stop time)
    last_start: int = 0


@dataclass(frozen=True)
class OverrideFeed:
    """An ``input_override``: sample k is written into ``buffer[0]`` at the start of tick k;
    the copies of the exchange read it from there."""

    buffer: list[Any]
    samples: np.ndarray  # the first n samples


#: ``(dst, dst_index, src, src_index)``: ``dst[dst_index] = src[src_index]``
Copy = tuple[Any, int, Any, int]
#: ``(dst, dst_index, src, src_index, factor, offset)``: ``dst[di] = src[si] * factor + offset``
Affine = tuple[Any, int, Any, int, float, float]


class Plan:
    """The prebuilt data plane of one run of ``n`` ticks (see the module docstring).

    Attributes: ``fmus`` (:class:`FmuCalls` per FMU), ``override_feeds``, ``exchange`` (per
    batched call: the :class:`~.fmu.Transfer`, the plain copies and the affine copies that run
    before it), ``record_gets`` and ``recorders`` (``(out, src, src_index)``: ``out[k] =
    src[src_index]`` at tick k).
    """

    def __init__(
        self,
        instances: Mapping[str, FmuInstance],
        *,
        fmus: Mapping[str, FmuDescription],
        clocks: Mapping[str, Sequence[int]],
        periods: Mapping[str, Sequence[int]] | None = None,
        connections: Sequence[Connection],
        schedule: Schedule,
        input_override: Mapping[Endpoint, np.ndarray],
        record: Sequence[Endpoint],
        tick: float,
        n: int,
        steps: Mapping[str, int] | None = None,
        start_time: float = 0.0,
        buffers: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        self.tick, self.n, self.start_time = tick, n, start_time
        #: an int64 array [tick, component, call] the engine keeps current (isolated runs,
        #: :mod:`.isolation`), or None
        self.watch: Any = None
        self.record = tuple(record)
        period = {name: (steps or {}).get(name, 1) for name in instances}
        self.fmus: list[FmuCalls] = [
            _calls(inst, clocks.get(name), (periods or {}).get(name), period[name], n)
            for name, inst in instances.items()
        ]
        #: base steps per call of each :attr:`exchange` entry and each :attr:`record_gets` one:
        #: its component's period
        self.exchange_periods: list[int] = []
        self.record_get_periods: list[int] = []

        self.override_feeds: list[OverrideFeed] = []
        feed: dict[Endpoint, list[Any]] = {}
        for ep, samples in input_override.items():
            buf = [samples[0].item()]
            feed[ep] = buf
            self.override_feeds.append(OverrideFeed(buf, samples[:n]))

        # where each exchanged value lives: endpoint -> (ctypes array, index)
        where: dict[Endpoint, tuple[Any, int]] = {}
        source_of = {c.target: c for c in connections}
        self.exchange: list[tuple[Transfer, list[Copy], list[Affine]]] = []
        for step in schedule.steps:
            inst = instances[step.component]
            variables = [fmus[step.component].variables[v] for v in step.variables]
            for group in inst.by_call(variables):
                tr = inst.transfer("Get" if step.action == "get" else "Set", group)
                copies: list[Copy] = []
                affine: list[Affine] = []
                for i, var in enumerate(group):
                    ep = Endpoint(step.component, var.name)
                    where[ep] = (tr.values, i)
                    if step.action == "get":
                        continue
                    if ep in feed:
                        copies.append((tr.values, i, feed[ep], 0))
                        continue
                    c = source_of[ep]
                    src = (feed[c.source], 0) if c.source in feed else where[c.source]
                    if c.mapping is not None:  # SSC mapping transformation: a looked-up copy
                        copies.append((tr.values, i, MappedSource(src[0], c.mapping), src[1]))
                    elif c.factor == 1.0 and c.offset == 0.0:
                        copies.append((tr.values, i, *src))
                    else:
                        affine.append((tr.values, i, *src, c.factor, c.offset))
                self.exchange.append((tr, copies, affine))
                self.exchange_periods.append(period[step.component])

        # recording: from the exchange buffers when the value passes through them, else one
        # extra get per component and type after the exchange (all inputs are set by then)
        self.record_gets: list[Transfer] = []
        self.recorders: list[tuple[np.ndarray, Any, int]] = []
        self._results: dict[str, np.ndarray] = {}
        extra: dict[str, list[Variable]] = {}
        arrays: dict[tuple[str, str], tuple[Variable, list[tuple[np.ndarray, int]]]] = {}
        for ep in self.record:
            var = fmus[ep.component].variables.get(ep.variable)
            element = fmus[ep.component].element(ep.variable) if var is None else None
            var = element[0] if element else var
            key = str(ep)
            if buffers is not None and key in buffers:  # given (e.g. shared with a parent)
                out = buffers[key][:n]
            else:
                out = np.zeros(n, dtype=RECORD_DTYPES[var.ssp_type])
            if ep in input_override:
                out[:] = input_override[ep][:n]
                self._results[key] = out
                continue
            self._results[key] = out
            if element:  # an FMI 3 array's element: one get of the whole array
                arrays.setdefault((ep.component, var.name), (var, []))[1].append((out, element[1]))
            elif ep in where:
                self.recorders.append((out, *where[ep]))
            else:
                extra.setdefault(ep.component, []).append(var)
        for comp, variables in extra.items():
            inst = instances[comp]
            for group in inst.by_call(variables):
                tr = inst.transfer("Get", group)
                self.record_gets.append(tr)
                self.record_get_periods.append(period[comp])
                for i, var in enumerate(group):
                    self.recorders.append((self._results[f"{comp}.{var.name}"], tr.values, i))
        for (comp, _), (var, outs) in arrays.items():
            tr = instances[comp].array_transfer("Get", var)
            self.record_gets.append(tr)
            self.record_get_periods.append(period[comp])
            self.recorders += [(out, tr.values, offset) for out, offset in outs]

    @property
    def instances(self) -> list[FmuInstance]:
        """The FMU instances, in the order of :attr:`fmus`."""
        return [f.instance for f in self.fmus]

    def results(self, rows: int | None = None) -> dict[str, np.ndarray]:
        """``{"time": t_k, "Comp.var": values, ...}`` (after the engine has run the ticks);
        ``rows``: only the first ticks (a run that ended early)."""
        n = self.n if rows is None else rows
        t = np.arange(n, dtype=np.float64)  # t0 + k * Ts, in place: no temporaries of n
        t *= self.tick
        t += self.start_time
        out: dict[str, np.ndarray] = {"time": t}
        for ep in self.record:
            out[str(ep)] = self._results[str(ep)][:n]
        return out


def _calls(
    inst: FmuInstance,
    clocks: Sequence[int] | None,
    periods: Sequence[int] | None,
    period: int,
    n: int,
) -> FmuCalls:
    last = n - period
    if not isinstance(inst, Fmi3Instance):
        return FmuCalls(inst, inst.raw("fmi2DoStep"), period=period, last_start=last)
    if not clocks:
        return FmuCalls(inst, inst.raw("fmi3DoStep"), period=period, last_start=last)
    periods = tuple(periods or (1,) * len(clocks))
    every = [vr for vr, m in zip(clocks, periods, strict=True) if m == 1]
    slow = sorted(
        ((m, vr) for vr, m in zip(clocks, periods, strict=True) if m > 1), key=lambda p: -p[0]
    )
    return FmuCalls(
        inst,
        inst.raw("fmi3DoStep"),
        clocked=True,
        enter_event_mode=inst.raw("fmi3EnterEventMode"),
        set_clock=inst.clock_activation(every),
        slow_clocks=tuple((m, inst.clock_activation([vr])) for m, vr in slow),
        update_discrete_states=inst.raw("fmi3UpdateDiscreteStates"),
        enter_step_mode=inst.raw("fmi3EnterStepMode"),
        last_start=last,
    )
