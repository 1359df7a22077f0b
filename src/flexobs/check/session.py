"""A check: scenario files loaded and checked, their runs (in parallel), the criteria's outcomes.

Everything that can be checked before a run is (the files, the systems' names, the golden
files), so a typo costs no co-simulation.  The runs go to ``workers`` threads; each thread
keeps its loaded .ssp and FMU instances between runs (:mod:`flexobs.batch.worker`), and the
native engine's tick loop runs outside the GIL, so threads use the cores.  A run that cannot
run (a refused parameter, an FMU error) is that scenario's error, not the check's end; so is
an FMU that crashes or hangs in a run isolated in a child process (``timeout``, ``isolate``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexobs.check.criteria import Criterion, Outcome, evaluate
from flexobs.check.golden import Golden, read_golden, write_golden
from flexobs.check.scenario import Scenario, load_scenarios
from flexobs.check.system import check_names, run_scenario_system, system_digest, system_variables
from flexobs.errors import FlexobsError, InputError

__all__ = ["ScenarioResult", "load_checked", "run_check", "run_one"]


@dataclass
class ScenarioResult:
    """One scenario's run: its signals and each criterion's outcome, or why it did not run."""

    scenario: Scenario
    outcomes: list[tuple[Criterion, Outcome]] = field(default_factory=list)
    signals: dict[str, np.ndarray] | None = None
    goldens: dict[Path, Golden] = field(default_factory=dict)
    error: str | None = None
    updated: list[Path] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        return self.error is None and all(o.passed for _, o in self.outcomes)


def load_checked(
    files: Iterable[str | Path], only: Sequence[str] = (), update_golden: bool = False
) -> list[Scenario]:
    """The scenarios of ``files`` (``only``: those names), checked against their systems and
    (unless their goldens are to be written) their golden files, before any run."""
    scenarios = [s for f in files for s in load_scenarios(f)]
    if only:
        known = {s.name for s in scenarios}
        for name in only:
            if name not in known:
                from flexobs.errors import unknown_name

                raise InputError(unknown_name("scenario", name, sorted(known)))
        scenarios = [s for s in scenarios if s.name in only]
    systems: dict[Path, dict[str, set[str]]] = {}
    for s in scenarios:
        if s.system not in systems:
            systems[s.system] = system_variables(s)
        check_names(s, systems[s.system])
        if update_golden:
            from flexobs.outputs import check_output

            for g in s.goldens():  # writable, before any run
                check_output(g, "golden file")
        else:
            for c in s.criteria:
                if c.golden is not None:
                    _check_golden(c, read_golden(c.golden), systems[s.system])
    return scenarios


def _check_golden(c: Criterion, golden: Golden, variables: dict[str, set[str]]) -> None:
    """The golden file has the criterion's signals (bit_equal without signals: all of its
    columns, which must then be the system's)."""
    from flexobs.cosim.parameters import split_name

    names = c.signal_names()
    missing = [n for n in names if n not in golden.signals]
    if missing:
        raise InputError(
            f"{c.where}: the golden file {c.golden} has no {', '.join(missing)} "
            "(update it with --update-golden)"
        )
    if not names:
        for n in golden.signals:
            parts = split_name(n, variables) if n != "time" else ("", "")
            if parts is None or (n != "time" and parts[1] not in variables[parts[0]]):
                raise InputError(f"{c.where}: the golden file {c.golden} has {n!r}: not a variable")


def run_one(
    s: Scenario,
    update_golden: bool = False,
    *,
    timeout: float | None = None,
    isolate: bool = False,
) -> ScenarioResult:
    """Run one scenario and evaluate its criteria (``update_golden``: write its golden files
    from this run first; ``timeout``, ``isolate``: for a scenario without those keys, a run in
    a child process, :func:`~flexobs.check.system.run_scenario_system`)."""
    r = ScenarioResult(s)
    t0 = time.perf_counter()
    try:
        also: list[str] = []  # bit_equal without signals compares every column of its golden
        if not update_golden:
            for c in s.criteria:
                if c.kind == "bit_equal" and not c.signals and c.golden is not None:
                    also.extend(n for n in read_golden(c.golden).signals if n != "time")
        r.signals = run_scenario_system(s, also, timeout=timeout, isolate=isolate)
        if update_golden and s.goldens():
            digest = system_digest(s.system)
            for g in s.goldens():
                write_golden(g, r.signals, system=s.system, system_sha256=digest, scenario=s.name)
                r.updated.append(g)
        r.goldens = {g: read_golden(g) for g in s.goldens()}
        for c in s.criteria:
            golden = r.goldens.get(c.golden) if c.golden is not None else None
            r.outcomes.append((c, evaluate(c, r.signals, s.start_time, golden)))
    except FlexobsError as exc:
        r.error = " | ".join(ln.strip() for ln in str(exc).splitlines() if ln.strip())
    except Exception as exc:  # an FMU library's or fmpy's own error: still this scenario's
        r.error = f"{type(exc).__name__}: {exc}"
    r.seconds = time.perf_counter() - t0
    return r


def run_check(
    scenarios: Sequence[Scenario],
    *,
    workers: int = 1,
    update_golden: bool = False,
    timeout: float | None = None,
    isolate: bool = False,
    on_result: Callable[[ScenarioResult], None] | None = None,
) -> list[ScenarioResult]:
    """Run ``scenarios`` on ``workers`` threads; the results in the scenarios' order
    (``timeout``, ``isolate``: :func:`run_one`'s)."""
    if workers < 1:
        raise InputError(f"workers {workers} must be >= 1")
    results: list[ScenarioResult] = []
    if workers == 1 or len(scenarios) == 1:
        for s in scenarios:
            results.append(run_one(s, update_golden, timeout=timeout, isolate=isolate))
            if on_result is not None:
                on_result(results[-1])
        return results
    with ThreadPoolExecutor(max_workers=min(workers, len(scenarios))) as pool:
        futures = [
            pool.submit(run_one, s, update_golden, timeout=timeout, isolate=isolate)
            for s in scenarios
        ]
        for f in futures:
            results.append(f.result())
            if on_result is not None:
                on_result(results[-1])
    return results
