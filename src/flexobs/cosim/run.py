"""One run of any system (``flexobs simulate SYSTEM.ssp|MODEL.fmu``, issue 24): load or wrap
it (:mod:`.system`), record, set, choose the steps, run in this process or in a child
(:mod:`.isolation`); the caller writes the results (:mod:`flexobs.results`)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexobs.cosim.master import Master
from flexobs.cosim.system import open_system, parameter_overrides, recorded
from flexobs.errors import SSPError

__all__ = ["SystemRun", "run_system"]


@dataclass
class SystemRun:
    """The outcome of :func:`run_system`: the results (the rows that were completed), a
    one-line summary, who stopped the run early (an FMU's request: not an error) and why it
    did not finish (a crash or a hang in an isolated run: an error, once the results so far
    are written)."""

    results: dict[str, np.ndarray]
    summary: str
    stopped: str | None = None
    failure: str | None = None


def run_system(
    path: str | os.PathLike[str],
    *,
    ssd: str | None = None,
    system: str | None = None,
    lenient: bool = False,
    start_time: float | None = None,
    stop_time: float | None = None,
    step_size: float | None = None,
    component_steps: Mapping[str, float] | None = None,
    record: Sequence[str] = (),
    assignments: Sequence[str] = (),
    params: str | os.PathLike[str] | None = None,
    engine: str = "python",
    timeout: float | None = None,
    isolate: bool = False,
) -> SystemRun:
    """Simulate an .ssp or a single .fmu (see :mod:`.system` for the names and files).

    ``timeout`` or ``isolate`` run the ticks in a child process (:mod:`.isolation`); a
    crash or hang there is :attr:`SystemRun.failure`, with the results up to the last
    completed step kept."""
    watched = timeout is not None or isolate
    ssp = open_system(path, ssd=ssd, system=system, lenient=lenient)
    try:
        names = recorded(ssp, record)
        overrides = parameter_overrides(ssp, assignments, params)
        with Master(
            ssp,
            extra_parameters=overrides,
            record=names,
            step_size=step_size,
            component_steps=component_steps,
            start_time=start_time,
        ) as m:
            stop = stop_time if stop_time is not None else ssp.default_stop_time
            if stop is None:
                raise SSPError(
                    f"{Path(path).name}: no DefaultExperiment stopTime: give --stop-time"
                )
            failure = None
            if watched:
                from flexobs.cosim.isolation import run_isolated

                iso = run_isolated(m, stop, timeout=timeout, engine=engine)
                results, stopped, failure, seconds = (
                    iso.results,
                    iso.terminated,
                    iso.failure,
                    iso.seconds,
                )
            else:
                results = m.run(stop, engine=engine)
                assert m.last_run is not None
                stopped, seconds = m.last_run.terminated, m.last_run.seconds
            rows = len(results["time"])
            steps = ", ".join(
                f"{c} {m.tick * m.time_base.step_of(c):g} s"
                for c in ssp.components
                if c not in m.time_base.clocks or not m.time_base.clocks[c]
            )
            summary = (
                f"{Path(path).name}: {len(ssp.components)} component(s), base step "
                f"{m.tick:g} s{f' ({steps})' if steps else ''}, {rows} steps from t = "
                f"{m.start_time:g} s, {len(names)} signals recorded, "
                f"{f'{1e6 * seconds / rows:.2f} us per step ' if seconds and rows else ''}"
                f"({'isolated, ' if watched else ''}{engine} engine)"
            )
    finally:
        ssp.close()
    return SystemRun(results, summary, stopped, failure)
