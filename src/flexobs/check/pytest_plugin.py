"""The flexobs pytest plugin (entry point ``pytest11``; docs/check.md): co-simulation tests
without Python, and fixtures for those written in Python.

* Scenario files named ``test_*.cosim.toml`` are collected: one collector per scenario, one
  test item per criterion, named as the criterion is written (lists in parentheses:
  :func:`item_name`).  A scenario runs once per
  process, at its first item; a file that is wrong is one collection error naming file and
  line, before any run.
* The ``cosim`` fixture: ``cosim.run(system, stop_time=..., record=[...], ...)`` returns the
  recorded signals; ``cosim.assert_fit(...)`` and ``cosim.assert_tube(...)`` fail with the
  value, the bound and where the worst sample is.
* ``--cosim-update-golden`` writes the golden files of what runs; ``--cosim-artifacts DIR``
  keeps each failure's PNG and CSV (:mod:`flexobs.check.artifacts`); ``--cosim-timeout S``
  and ``--cosim-isolate`` run the scenarios without their own ``timeout``/``isolate`` keys in
  a child process (:func:`flexobs.cosim.isolation.run_isolated`): a crash or hang is an error
  of that scenario's items, the others still run.  The measured value and
  the bound are each item's ``user_properties``, so ``--junitxml`` carries them.

Under pytest-xdist each worker runs the scenarios of the items it gets; ``--dist loadfile``
keeps a file's items on one worker, so that each scenario runs once.  Importing this module
imports no numpy or fmpy: pytest loads it in every session of a project that installs flexobs.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest

__all__ = ["Cosim", "CosimFailure"]


class CosimFailure(AssertionError):
    """A criterion that failed, or a scenario that could not run: its one-line report."""


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("flexobs", "co-simulation tests (flexobs check)")
    group.addoption(
        "--cosim-update-golden",
        action="store_true",
        help="write the golden files of the co-simulations that run, then compare with them",
    )
    group.addoption(
        "--cosim-artifacts",
        metavar="DIR",
        default=None,
        help="keep a PNG and a CSV of every failed co-simulation criterion in DIR",
    )
    group.addoption(
        "--cosim-timeout",
        metavar="SECONDS",
        type=_positive_seconds,
        default=None,
        help="bound each scenario's run in wall-clock time (in a child process); a scenario's "
        "'timeout' key wins",
    )
    group.addoption(
        "--cosim-isolate",
        action="store_true",
        help="run each scenario's FMUs in a child process (a crash or hang is an error of that "
        "scenario's tests); a scenario's 'isolate' key wins",
    )


def _positive_seconds(text: str) -> float:
    """A finite number of seconds > 0 (``--cosim-timeout``)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number of seconds > 0")
    return value


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    name = file_path.name
    if name.startswith("test_") and name.endswith(".cosim.toml"):
        return CosimFile.from_parent(parent, path=file_path)
    return None


def item_name(criterion: str) -> str:
    """A criterion as a test's name: its lists in parentheses, since pytest reads a name's
    ``[`` as the start of parameters (and its JUnit XML then adds a ``]``)."""
    return criterion.replace("[", "(").replace("]", ")")


def _one_line(exc: BaseException) -> str:
    return " | ".join(ln.strip() for ln in str(exc).splitlines() if ln.strip())


class CosimFile(pytest.File):
    """A scenario file: its scenarios, checked against their systems before any run."""

    def collect(self) -> Iterator[pytest.Collector]:
        from flexobs.check.session import load_checked

        update = self.config.getoption("cosim_update_golden")
        for s in load_checked([self.path], update_golden=update):
            yield CosimScenario.from_parent(self, name=s.name, scenario=s)

    def repr_failure(self, excinfo, style=None):  # type: ignore[override]
        from flexobs.errors import FlexobsError

        if isinstance(excinfo.value, FlexobsError):
            return _one_line(excinfo.value)
        return super().repr_failure(excinfo, style)


class CosimScenario(pytest.Collector):
    """One scenario: its criteria as items; runs once, at the first item that needs it."""

    def __init__(self, *, scenario: Any, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.scenario = scenario
        self._result: Any = None

    def collect(self) -> Iterator[pytest.Item]:
        for i, c in enumerate(self.scenario.criteria):
            yield CosimItem.from_parent(self, name=item_name(c.name), index=i)

    def result(self) -> Any:
        if self._result is None:
            from flexobs.check.session import run_one

            update = self.config.getoption("cosim_update_golden")
            self._result = run_one(
                self.scenario,
                update_golden=update,
                timeout=self.config.getoption("cosim_timeout"),
                isolate=self.config.getoption("cosim_isolate"),
            )
        return self._result


class CosimItem(pytest.Item):
    """One criterion of a scenario."""

    def __init__(self, *, index: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.index = index

    @property
    def criterion(self) -> Any:
        return self.parent.scenario.criteria[self.index]  # type: ignore[attr-defined]

    def setup(self) -> None:
        """The scenario's run: one that could not run (an FMU error, a crash or a hang) is an
        error of each of its items, not a failure, as in ``flexobs check``'s JUnit XML."""
        parent: CosimScenario = self.parent  # type: ignore[assignment]
        r = parent.result()
        if r.error is not None:
            where = f"{parent.scenario.where}: scenario {r.scenario.name!r}"
            pytest.fail(f"{where} could not run: {r.error}", pytrace=False)

    def runtest(self) -> None:
        parent: CosimScenario = self.parent  # type: ignore[assignment]
        r = parent.result()
        c, o = r.outcomes[self.index]
        self.user_properties.extend(
            [("value", o.value), ("bound", o.bound), ("worst_time", o.worst_time)]
        )
        if not o.passed:
            folder = self.config.getoption("cosim_artifacts")
            if folder:
                from flexobs.check.artifacts import write_criterion_artifacts

                write_criterion_artifacts(folder, r, self.index)
            raise CosimFailure(f"{c.where}: {c.name}: {o.message}")

    def repr_failure(self, excinfo, style=None):  # type: ignore[override]
        if isinstance(excinfo.value, CosimFailure):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self) -> tuple[os.PathLike[str] | str, int | None, str]:
        line = int(self.criterion.where.rsplit(":", 1)[1])
        return self.path, line - 1, f"{self.parent.name}: {self.name}"


class Cosim:
    """The ``cosim`` fixture: runs and assertions for co-simulation tests in Python."""

    def __init__(self, config: pytest.Config, node: pytest.Item) -> None:
        self.update_golden: bool = config.getoption("cosim_update_golden")
        self.artifacts: str | None = config.getoption("cosim_artifacts")
        self.timeout: float | None = config.getoption("cosim_timeout")
        self.isolate: bool = config.getoption("cosim_isolate")
        self.node = node
        self.base = Path(str(node.path)).parent
        self._system: Path | None = None  # of the last run, for a golden's header

    def run(
        self,
        system: str | os.PathLike[str],
        *,
        stop_time: float,
        record: Sequence[str] = (),
        **options: Any,
    ) -> dict[str, Any]:
        """Run ``system`` (an .ssp) with the scenario file's keys as keywords (``variant``,
        ``seed``, ``parameters``, ``set``, ``input``, ``engine``, ``timeout``, ``isolate``,
        ...; ``--cosim-timeout``/``--cosim-isolate`` where not given); ``{"time": ..., name:
        samples}`` of ``record``.  A run that crashes or hangs in its child raises
        :class:`~flexobs.errors.FlexobsError` with the one line."""
        from flexobs.check.scenario import scenario_from_mapping
        from flexobs.check.system import check_names, run_scenario_system, system_variables

        s = scenario_from_mapping(
            {"system": str(system), "stop_time": stop_time, "record": list(record), **options},
            where=f"{self.node.path}",
            base=self.base,
        )
        check_names(s, system_variables(s))
        self._system = s.system
        return run_scenario_system(s, timeout=self.timeout, isolate=self.isolate)

    def _check(self, text: str, signals: Mapping[str, Any], golden: Any = None) -> Any:
        from flexobs.check.criteria import evaluate, parse_criterion

        c = parse_criterion(text, str(self.node.path), base=self.base)
        missing = [n for n in c.signal_names() if n not in signals]
        if missing:
            raise CosimFailure(f"{c.name}: not in the signals: {', '.join(missing)}")
        o = evaluate(c, signals, float(signals["time"][0]), golden)
        if not o.passed:
            raise CosimFailure(f"{c.name}: {o.message}")
        return o

    def assert_fit(
        self,
        signals: Mapping[str, Any],
        reference: str,
        estimate: str,
        at_least: float,
        *,
        after: float = 0.0,
    ) -> float:
        """Sec. 6.2's fit of ``estimate`` to ``reference`` after ``after`` s is >= ``at_least``
        %; the fit."""
        text = f"fit({reference!r}, {estimate!r}, after={after!r}) >= {float(at_least)!r}"
        return self._check(text, signals).value

    def assert_tube(
        self,
        signals: Mapping[str, Any],
        golden: str | os.PathLike[str],
        names: Sequence[str],
        *,
        x_tol: float = 0.0,
        y_tol: float = 0.0,
        x_rtol: float = 0.0,
        y_rtol: float = 0.0,
    ) -> None:
        """Each of ``names`` inside the tube around its curve in the golden file (relative to
        the test file); with ``--cosim-update-golden`` the golden is written from ``signals``
        first."""
        from flexobs.check.golden import read_golden, write_golden

        path = (self.base / golden).resolve()
        if self.update_golden:
            from flexobs.check.system import system_digest

            keep = {"time": signals["time"], **{n: signals[n] for n in names}}
            system = self._system or Path("(not run by cosim.run)")
            digest = system_digest(system) if self._system else ""
            write_golden(path, keep, system=system, system_sha256=digest, scenario=self.node.nodeid)
        tol = f"x_tol={x_tol!r}, y_tol={y_tol!r}, x_rtol={x_rtol!r}, y_rtol={y_rtol!r}"
        text = f"tube({str(path)!r}, [{', '.join(map(repr, names))}], {tol})"
        self._check(text, signals, read_golden(path))


@pytest.fixture
def cosim(request: pytest.FixtureRequest) -> Cosim:
    """Co-simulation runs and assertions (:class:`Cosim`)."""
    return Cosim(request.config, request.node)
