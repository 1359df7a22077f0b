"""The co-simulation master: Gauss-Seidel exchange, FMI 3 clocks and FMI 2 steps on one tick.

Per tick k (t_k = k * Ts, k an integer, never an accumulated sum), for every FMU:

FMI 3.0 with input clocks (FMI 3.0 Sec. 4.2, the Co-Simulation state machine with Event Mode;
instantiated with ``eventModeUsed = true``, so after ``fmi3ExitInitializationMode`` the FMU is
in Event Mode at t = 0):

    [k > 0: fmi3EnterEventMode] -> fmi3SetClock(input clocks, true)
    -> set inputs / get outputs, in dependency order across ALL FMUs (the schedule)
    -> record -> fmi3UpdateDiscreteStates -> fmi3EnterStepMode -> fmi3DoStep(t_k, Ts)

FMI 2.0 (FMI 2.0 Sec. 4.2, fmi2DoStep) and unclocked FMI 3.0: the same exchange at t_k, then
``fmi2DoStep(t_k, h)`` / ``fmi3DoStep(t_k, h)``, h the FMU's own step m * Ts: multi-rate, an
FMU of m > 1 base steps is set, read and stepped every m ticks (:mod:`.timebase`, ARCHITECTURE
Sec. 5).  t_k = t0 + k * Ts from the start time t0.  An FMU that asks to terminate ends the run
there: the results up to its last completed step are returned and :attr:`RunStats.terminated`
says who stopped it and when.

Clocked variables are read and written only while their clock is active, i.e. between
``fmi3SetClock`` and ``fmi3UpdateDiscreteStates``; recording happens there too.  The exchange
order comes from :mod:`flexobs.cosim.schedule`: values of the same tick propagate along chains
(Gauss-Seidel), unlike fmpy's ``simulate_ssp``, which sets every input from the previous step's
outputs (Jacobi, one step of delay per connection).

The master checks the system, instantiates and initialises the FMUs, builds the run's
:class:`~flexobs.cosim.plan.Plan` (the raw ctypes FMI functions and the arrays they exchange,
built once) and hands it to an engine, the Python loop or the same loop in C
(:mod:`flexobs.cosim.engines`); :attr:`Master.last_run` reports the measured cost per tick.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.cosim.engines import ENGINES, get_engine
from flexobs.cosim.fmu import Fmi2Instance, Fmi3Instance, FmuInstance, Terminated, open_fmu
from flexobs.cosim.parameters import (
    AppliedParameter,
    ParameterSet,
    apply_overrides,
    parameter_set_from_mapping,
    split_name,
)
from flexobs.cosim.plan import RECORD_DTYPES, Plan
from flexobs.cosim.pool import InstancePool
from flexobs.cosim.schedule import Schedule, build_schedule
from flexobs.cosim.ssp import SSP, Endpoint, load_ssp, read_parameter_source
from flexobs.cosim.timebase import TimeBase, time_base
from flexobs.errors import InputError, SSPError
from flexobs.memory import check_fits

__all__ = ["Master", "RunStats", "ParameterSource", "simulate"]

#: one run-time parameter source: an .ssv (SSP-relative reference or file path) or name -> value
ParameterSource = str | os.PathLike | Mapping[str, float | int | bool | str]

#: causalities whose values can be recorded
_RECORDABLE = (
    "input",
    "output",
    "parameter",
    "local",
    "calculatedParameter",
    "structuralParameter",
)


@dataclass(frozen=True)
class RunStats:
    """Measured cost of the last run (tick loop only, without instantiation)."""

    ticks: int
    seconds: float
    engine: str = "python"
    #: ``run(engine="native", profile=True)``: ns per tick inside each component's FMI calls
    #: and ``"(master)"`` for the loop itself (see :class:`.native.NativeRun`)
    profile: Mapping[str, float] | None = None
    #: CPU time of the calling thread during the loop (the FMU calls run on it): unlike
    #: ``seconds``, not inflated by other processes competing for the core
    cpu_seconds: float = 0.0
    #: the run ended early because an FMU asked to terminate: who and when, one line
    terminated: str | None = None

    @property
    def us_per_tick(self) -> float:
        return 1e6 * self.seconds / self.ticks if self.ticks else 0.0


class Master:
    """Runs an SSP 1.0 system of FMI 2.0 / 3.0 Co-Simulation FMUs on one tick.

    Parameters
    ----------
    ssp:
        the ``.ssp`` archive, its unpacked directory, or an :class:`SSP` from :func:`load_ssp`.
    extra_parameters:
        run-time parameter overrides per component, applied after all SSD bindings:
        ``{"Observer": "resources/6L+coulomb.Observer.ssv"}`` (a reference inside the SSP, else a
        file path), a ``{name: value}`` dict, or a sequence of those (applied in order).
    record:
        variables to record, ``"Component.variable"``; values are taken at every tick once that
        tick's outputs are known (after the exchange, before the discrete update).
    input_override:
        ``{"Excitation.Iref2": samples}``: an *output* replaced by the samples (its FMU is still
        stepped but its value is not used), or an *input* set from the samples instead of its
        connection.  Sample k is used at tick k.
    step_size:
        the base step Ts; default: the FMI 3 clocks' interval, else the greatest common
        divisor of the FMUs' steps (:mod:`.timebase`).
    component_steps:
        ``{"Gain": 0.002}``: an unclocked component's communication step instead of its
        DefaultExperiment stepSize (a whole multiple of the base step).
    start_time:
        t0 [s]; default: the SSD's DefaultExperiment startTime (else 0).
    progress:
        progress bar on stderr for runs longer than ~2 s: None = only on a terminal.
    debug_logging:
        enable all of the FMUs' log categories (slow; for debugging).
    pool:
        an :class:`~.pool.InstancePool` (one per thread): the FMU instances are taken from it
        (reset by ``fmi3Reset``/``fmi2Reset``) and returned to it after each run instead of
        being unpacked, loaded, instantiated and freed every time; the results are the same.
    """

    def __init__(
        self,
        ssp: str | os.PathLike[str] | SSP,
        *,
        extra_parameters: Mapping[str, ParameterSource | Sequence[ParameterSource]] | None = None,
        record: Sequence[str] = (),
        input_override: Mapping[str, Any] | None = None,
        step_size: float | None = None,
        progress: bool | None = None,
        debug_logging: bool = False,
        ssd: str = "SystemStructure.ssd",
        pool: InstancePool | None = None,
        component_steps: Mapping[str, float] | None = None,
        start_time: float | None = None,
    ) -> None:
        self.pool = pool
        self._owns_ssp = not isinstance(ssp, SSP)
        self.ssp: SSP = load_ssp(ssp, ssd=ssd) if self._owns_ssp else ssp  # type: ignore[arg-type]
        try:
            self.fmus = {name: c.fmu for name, c in self.ssp.components.items()}
            self.time_base: TimeBase = time_base(self.fmus, step_size, component_steps)
            if start_time is None:
                start_time = getattr(self.ssp, "default_start_time", 0.0)
            if not math.isfinite(start_time):
                raise SSPError(f"start time {start_time!r} s must be finite")
            self.start_time = float(start_time)
            # the SSD's own bindings were resolved (and checked) by load_ssp
            self.parameters: dict[str, dict[str, AppliedParameter]] = apply_overrides(
                self.ssp.parameters,
                self.fmus,
                self._overrides(extra_parameters or {}),
                memo=self.ssp._applied_sets,
                lasting={id(ps) for ps in self.ssp._parameter_sets.values()},
            )
            self.record: tuple[Endpoint, ...] = tuple(
                self._endpoint(n, "record", _RECORDABLE) for n in record
            )
            self.input_override: dict[Endpoint, np.ndarray] = dict(
                self._samples(n, v) for n, v in (input_override or {}).items()
            )
            # a function of the system and of which endpoints are overridden: kept on the SSP
            # for its next runs (batch runs of one loaded SSP)
            over = frozenset(self.input_override)
            schedule = self.ssp._schedules.get(over)
            if schedule is None:
                schedule = build_schedule(self.fmus, self.ssp.connections, over)
                self.ssp._schedules[over] = schedule
            self.schedule: Schedule = schedule
        except BaseException:
            self.close()
            raise
        self.progress = progress
        self.debug_logging = debug_logging
        self.last_run: RunStats | None = None

    # ----------------------------------------------------------------------------- set-up

    @property
    def tick(self) -> float:
        """Ts [s]."""
        return self.time_base.tick

    def close(self) -> None:
        """Release the unpacked SSP (if this master loaded it)."""
        if self._owns_ssp and getattr(self, "ssp", None) is not None:
            self.ssp.close()

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _overrides(
        self, extra: Mapping[str, ParameterSource | Sequence[ParameterSource]]
    ) -> dict[str, list[ParameterSet]]:
        out: dict[str, list[ParameterSet]] = {}
        for comp, sources in extra.items():
            if comp not in self.fmus:
                raise SSPError(
                    f"extra parameters for {comp!r}: no such component (components: "
                    f"{', '.join(self.fmus)})"
                )
            if isinstance(sources, (str, os.PathLike, Mapping)):
                sources = [sources]
            sets = []
            for i, src in enumerate(sources, 1):
                if isinstance(src, Mapping):
                    origin = f"extra_parameters dict {i}"
                    sets.append(parameter_set_from_mapping(src, self.fmus[comp], comp, origin))
                else:
                    sets.append(read_parameter_source(self.ssp, src, comp))
            out[comp] = sets
        return out

    def _endpoint(self, name: str, what: str, causalities: Sequence[str]) -> Endpoint:
        parts = split_name(name, self.fmus)
        if parts is None:
            raise SSPError(
                f"{what} {name!r}: not of the form <Component>.<variable> (components: "
                f"{', '.join(self.fmus)})"
            )
        best, variable = parts
        var = self.fmus[best].resolve(variable)  # a name or an FMI 3 alias
        element = self.fmus[best].element(variable) if var is None else None  # name[i,j]
        if element is not None and what != "record":
            raise SSPError(f"{what} {name!r}: elements of FMI 3 arrays are only recorded")
        if element is not None:
            var, variable = element[0], f"{element[0].name}{variable[variable.index('[') :]}"
        if var is None:
            raise SSPError(f"{what} {name!r}: component {best} has no such variable")
        if var.causality not in causalities:
            raise SSPError(f"{what} {name!r}: causality {var.causality} is not allowed here")
        if element is not None:
            return Endpoint(best, variable)  # an FMI 3 array element, recorded element-wise
        if not var.scalar:
            shape = "x".join(str(n) for n in var.shape)
            hint = f"record its elements {var.name}[i]" if what == "record" else "not here"
            raise SSPError(
                f"{what} {name!r}: {var.name} is an array ({shape}) of {var.type}; {hint}"
            )
        if var.ssp_type not in RECORD_DTYPES:
            raise SSPError(f"{what} {name!r}: {var.type} variables are not supported here")
        return Endpoint(best, var.name)

    def _samples(self, name: str, values: Any) -> tuple[Endpoint, np.ndarray]:
        """The endpoint and checked samples of one ``input_override`` entry."""
        ep = self._endpoint(name, "input_override", ("input", "output"))
        var = self.fmus[ep.component].variables[ep.variable]
        try:
            a = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"input_override {name!r}: samples are not numeric") from None
        if a.ndim != 1 or a.size == 0:
            raise InputError(f"input_override {name!r}: need a 1-D array of samples")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(
                f"input_override {name!r}: sample {bad[0]} is {a[bad[0]]} (NaN/inf not allowed)"
            )
        if var.ssp_type in ("Integer", "Enumeration"):
            if np.any(a != np.round(a)):
                raise InputError(f"input_override {name!r}: {var.type} samples must be integers")
            return ep, a.astype(np.int64)
        if var.ssp_type == "Boolean":
            return ep, a != 0
        return ep, a

    # -------------------------------------------------------------------------------- run

    def run(
        self,
        stop_time: float | None = None,
        *,
        engine: str = "python",
        profile: bool = False,
        buffers: Mapping[str, np.ndarray] | None = None,
        watch: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Simulate [t0, stop_time) and return ``{"time": t_k, "Comp.var": values, ...}``.

        ``stop_time`` defaults to the SSD's DefaultExperiment stopTime; stop_time - t0 must be
        a multiple of the tick.  An FMU's request to terminate ends the run with the ticks
        recorded so far (``last_run.terminated`` says who and when).
        The FMUs are instantiated afresh (or taken reset from the ``pool``) and
        always freed (or reset and returned to the pool), also on errors.
        ``engine="native"`` runs the same tick loop compiled to C (:mod:`.native`; same
        results bit for bit); fmpy still loads, instantiates and frees the FMUs (or the
        ``pool`` keeps them).  ``profile`` (native only) times every FMI call:
        :attr:`last_run` ``.profile``.
        """
        strategy = get_engine(engine)
        if profile and not strategy.profiles:
            can = [e for e in ENGINES if get_engine(e).profiles]
            raise InputError(f"profile=True needs engine={' or '.join(map(repr, can))}")
        if stop_time is None:
            stop_time = self.ssp.default_stop_time
            if stop_time is None:
                raise SSPError("no stop time given and the SSD has no DefaultExperiment stopTime")
        n = self.time_base.ticks(float(stop_time), self.start_time)
        # the recording buffers and the time column, 8 bytes per value (before any FMU call)
        check_fits(
            8.0 * n * (len(self.record) + 1),
            f"a run of {stop_time:g} s ({n} ticks, {len(self.record)} recorded signals)",
            "shorten the stop time or record fewer signals",
        )
        strategy.load()  # e.g. compile, before any FMU is instantiated
        for ep, samples in self.input_override.items():
            if samples.size < n:
                raise InputError(
                    f"input_override {ep}: {samples.size} samples, the run needs {n} "
                    f"({stop_time} s at Ts = {self.tick} s)"
                )
        instances: dict[str, FmuInstance] = {}
        reused: set[str] = set()
        pool = self.pool
        try:
            for name, comp in self.ssp.components.items():
                inst = None
                if pool is not None:
                    inst = pool.take(pool.key(name, comp.fmu_path, self.debug_logging))
                if inst is not None:
                    reused.add(name)
                else:
                    inst = open_fmu(
                        name,
                        comp.fmu,
                        comp.fmu_path,
                        debug_logging=self.debug_logging,
                        tick_length=self.tick,
                    )
                inst.start_time = self.start_time
                instances[name] = inst
                if name not in reused:
                    self._instantiate(name, inst)
            self._initialize(instances)
            plan = Plan(
                instances,
                fmus=self.fmus,
                clocks=self.time_base.clocks,
                periods=self.time_base.periods,
                connections=self.ssp.connections,
                schedule=self.schedule,
                input_override=self.input_override,
                record=self.record,
                tick=self.tick,
                n=n,
                steps=self.time_base.steps,
                start_time=self.start_time,
                buffers=buffers,
            )
            plan.watch = watch
            prepared = strategy.prepare(plan, progress=self.progress, profile=profile)
            t0, c0 = time.perf_counter(), time.thread_time()
            rows, stopped = n, None
            try:
                prepared.run()
            except Terminated as e:  # the ticks up to e.tick are recorded (before its steps)
                rows, stopped = e.tick + 1, str(e)
            seconds, cpu = time.perf_counter() - t0, time.thread_time() - c0
            self.last_run = RunStats(rows, seconds, strategy.name, prepared.profile, cpu, stopped)
            return plan.results(rows)
        finally:
            for name, inst in instances.items():
                if pool is None:
                    inst.free()
                else:  # reset and kept for the next run, or freed if it cannot be reused
                    key = pool.key(name, self.ssp.components[name].fmu_path, self.debug_logging)
                    pool.give(key, inst, new=name not in reused)

    def _instantiate(self, name: str, inst: FmuInstance) -> None:
        if isinstance(inst, Fmi3Instance):
            inst.fmi3InstantiateCoSimulation(event_mode_used=bool(self.time_base.clocks.get(name)))
        else:
            assert isinstance(inst, Fmi2Instance)
            inst.fmi2Instantiate()

    def _initialize(self, instances: Mapping[str, FmuInstance]) -> None:
        for name, inst in instances.items():
            inst.set_start_values(self.parameters[name].values())
        for inst in instances.values():
            # no stop time: (n-1)*Ts + Ts may exceed n*Ts by an ulp, and FMUs may refuse that
            if isinstance(inst, Fmi3Instance):
                inst.fmi3EnterInitializationMode(self.start_time, None)
            else:
                assert isinstance(inst, Fmi2Instance)
                inst.fmi2SetupExperiment(self.start_time, None)
                inst.fmi2EnterInitializationMode()
        for inst in instances.values():
            if isinstance(inst, Fmi3Instance):
                inst.fmi3ExitInitializationMode()
            else:
                inst.fmi2ExitInitializationMode()  # type: ignore[union-attr]


def simulate(
    ssp: str | os.PathLike[str] | SSP,
    stop_time: float | None = None,
    **kwargs: Any,
) -> dict[str, np.ndarray]:
    """One-shot ``Master(ssp, **kwargs).run(stop_time)``."""
    with Master(ssp, **kwargs) as m:
        return m.run(stop_time)
