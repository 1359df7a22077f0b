"""The Python engine: the tick loop of a :class:`~.plan.Plan` in Python (the default).

Per tick k, t_k = k * Ts (an integer times Ts, never an accumulated sum):

* FMI 3 with input clocks: ``[k > 0: fmi3EnterEventMode] -> fmi3SetClock(clocks, true)``,
  first each slower clock due at k (interval m * Ts, k a multiple of m; the slowest first),
  then the clocks of interval Ts;
* the override samples into their buffers, then the exchange in schedule order (the copies
  into a set's array, then the set; or a get), the extra gets for recording, the recorders;
* FMI 3 with input clocks: ``fmi3UpdateDiscreteStates`` (repeated while the FMU asks, at
  most :data:`~.plan.MAX_EVENT_ITERATIONS` times) ``-> fmi3EnterStepMode``;
* ``fmi3DoStep(t_k, h)`` for every FMI 3 FMU, then ``fmi2DoStep(t_k, h)`` for every FMI 2 one,
  h = m * Ts for an FMU of period m (:mod:`.plan`): one whose period m > 1 steps, and is set
  and read, only at the ticks k = j * m (its doStep while it ends by the stop time).

A request to terminate raises :class:`~.fmu.Terminated` (the master keeps the ticks so far).

The FMI functions are the raw ctypes ones (no argtypes), called with exactly typed ctypes
arguments built before the first tick; a status worse than Warning, a request to terminate or
an early return raises :meth:`~.fmu.FmuInstance.error` naming the call and the tick.
"""

from __future__ import annotations

import ctypes
import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from flexobs.cosim.plan import MAX_EVENT_ITERATIONS, Plan
from flexobs.cosim.progress import Progress

__all__ = ["ENGINE", "PythonEngine", "PythonRun"]


class PythonRun:
    """One prepared run: the plan's calls sorted into per-phase lists for the loop."""

    profile: Mapping[str, float] | None = None  # no profiling in Python

    def __init__(self, plan: Plan, progress: bool | None) -> None:
        self.plan, self.progress = plan, progress
        self.watch = plan.watch
        clocked = [f for f in plan.fmus if f.clocked]
        self.enter_event = [(f.enter_event_mode, f.instance.handle, f.instance) for f in clocked]
        self.set_clocks = [f.set_clock for f in clocked]
        self.slow_clocks = [(m, tr) for f in clocked for m, tr in f.slow_clocks]
        self.overrides = [(feed.buffer, feed.samples.tolist()) for feed in plan.override_feeds]
        self.updates = [(f.update_discrete_states, f.instance) for f in clocked]
        self.enter_step = [(f.enter_step_mode, f.instance.handle, f.instance) for f in clocked]
        # (.., h = period * Ts, period, last start): the same double as the native engine's
        self.steps3 = [
            (f.do_step, f.instance.handle, f.instance, f.instance.step_flags,
             ctypes.c_double(f.period * plan.tick), f.period, f.last_start)
            for f in plan.fmus
            if f.instance.fmi_version == 3
        ]  # fmt: skip
        self.steps2 = [
            (f.do_step, f.instance.handle, f.instance, ctypes.c_double(f.period * plan.tick),
             f.period, f.last_start)
            for f in plan.fmus
            if f.instance.fmi_version == 2
        ]  # fmt: skip
        self.exchange = [(*x, m) for x, m in zip(plan.exchange, plan.exchange_periods, strict=True)]
        self.record_gets = list(zip(plan.record_gets, plan.record_get_periods, strict=True))
        if self.watch is not None:
            self._watch_calls(self.watch)

    def _watch_calls(self, watch: Any) -> None:
        """Wrap every FMI call so that it first writes (component, call) into ``watch[1:3]``
        (:mod:`.isolation`: the parent names the call a crashed or hung child was in)."""
        from flexobs.cosim.isolation import call_code

        index = {id(f.instance): i for i, f in enumerate(self.plan.fmus)}

        def wrap(func: Callable[..., int], inst: Any, call: str) -> Callable[..., int]:
            comp, code = index[id(inst)], call_code(call)

            def watched(*args: Any) -> int:
                watch[1], watch[2] = comp, code
                return func(*args)

            return watched

        def tr(t: Any) -> Any:
            return dataclasses.replace(t, func=wrap(t.func, t.instance, t.call))

        self.enter_event = [
            (wrap(f, i, "fmi3EnterEventMode"), h, i) for f, h, i in self.enter_event
        ]
        self.set_clocks = [tr(t) for t in self.set_clocks]
        self.slow_clocks = [(m, tr(t)) for m, t in self.slow_clocks]
        self.exchange = [(tr(t), *rest) for t, *rest in self.exchange]
        self.record_gets = [(tr(t), m) for t, m in self.record_gets]
        self.updates = [(wrap(f, i, "fmi3UpdateDiscreteStates"), i) for f, i in self.updates]
        self.enter_step = [(wrap(f, i, "fmi3EnterStepMode"), h, i) for f, h, i in self.enter_step]
        self.steps3 = [(wrap(f, i, "fmi3DoStep"), h, i, *r) for f, h, i, *r in self.steps3]
        self.steps2 = [(wrap(f, i, "fmi2DoStep"), h, i, *r) for f, h, i, *r in self.steps2]

    def run(self) -> None:
        plan = self.plan
        n, ts, t0 = plan.n, plan.tick, plan.start_time
        # locals: the loop reads every list once per tick
        enter_event, set_clocks, overrides = self.enter_event, self.set_clocks, self.overrides
        slow_clocks, watch = self.slow_clocks, self.watch
        exchange, record_gets, recorders = self.exchange, self.record_gets, plan.recorders
        updates, enter_step = self.updates, self.enter_step
        steps3, steps2 = self.steps3, self.steps2
        c_double = ctypes.c_double
        true3 = ctypes.c_bool(True)  # noSetFMUStatePriorToCurrentPoint
        true2 = ctypes.c_int(1)
        bar = Progress(n, self.progress)
        try:
            for k in range(n):
                t = c_double(t0 + k * ts)  # t_k = t0 + k * Ts, never accumulated
                if watch is not None:
                    watch[0] = k
                if k:
                    for f, h, inst in enter_event:
                        st = f(h)
                        if st > 1:
                            raise inst.error("fmi3EnterEventMode", st, k)
                for m, tr in slow_clocks:
                    if k % m == 0:
                        st = tr.func(*tr.args)
                        if st > 1:
                            raise tr.instance.error(tr.call, st, k)
                for tr in set_clocks:
                    st = tr.func(*tr.args)
                    if st > 1:
                        raise tr.instance.error(tr.call, st, k)
                for buf, samples in overrides:
                    buf[0] = samples[k]
                for tr, copies, affine, m in exchange:
                    if m > 1 and k % m:
                        continue  # a slower FMU: set and read at its steps only
                    for dst, di, src, si in copies:
                        dst[di] = src[si]
                    for dst, di, src, si, fa, of in affine:
                        dst[di] = src[si] * fa + of
                    st = tr.func(*tr.args)
                    if st > 1:
                        raise tr.instance.error(tr.call, st, k)
                for tr, m in record_gets:
                    if m > 1 and k % m:
                        continue
                    st = tr.func(*tr.args)
                    if st > 1:
                        raise tr.instance.error(tr.call, st, k)
                for out, src, si in recorders:
                    out[k] = src[si]
                for f, inst in updates:
                    for _ in range(MAX_EVENT_ITERATIONS):
                        st = f(*inst.update_args)
                        if st > 1:
                            raise inst.error("fmi3UpdateDiscreteStates", st, k)
                        if inst.terminate_requested.value:
                            raise inst.terminated("fmi3UpdateDiscreteStates", k)
                        if not inst.need_update.value:
                            break
                    else:
                        raise inst.error(
                            "fmi3UpdateDiscreteStates",
                            0,
                            k,
                            f"still needs updates after {MAX_EVENT_ITERATIONS} event iterations",
                        )
                for f, h, inst in enter_step:
                    st = f(h)
                    if st > 1:
                        raise inst.error("fmi3EnterStepMode", st, k)
                for f, h, inst, flags, hc, m, last in steps3:
                    if m > 1 and (k % m or k > last):
                        continue
                    st = f(h, t, hc, true3, *flags)
                    if st > 1:
                        raise inst.error("fmi3DoStep", st, k)
                    if inst.terminate_requested.value or inst.early_return.value:
                        inst.check_step_flags(k)
                for f, h, inst, hc, m, last in steps2:
                    if m > 1 and (k % m or k > last):
                        continue
                    st = f(h, t, hc, true2)
                    if st > 1:
                        raise inst.step_error("fmi2DoStep", st, k)
                if not k & 255:
                    bar.update(k)
        finally:
            bar.close()


class PythonEngine:
    """The tick loop in Python (see the module docstring)."""

    name = "python"
    profiles = False

    def load(self) -> None:
        pass

    def prepare(self, plan: Plan, *, progress: bool | None, profile: bool = False) -> PythonRun:
        return PythonRun(plan, progress)


#: the engine this module provides (:func:`.engines.get_engine`)
ENGINE = PythonEngine()
