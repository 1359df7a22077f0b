"""Scenario files: a TOML file of co-simulation scenarios and their acceptance criteria.

Read with the standard library's TOML parser (``tomllib``; the ``tomli`` backport before Python
3.11), whose syntax errors already name the line.  It gives no line numbers for keys and
values, so :class:`_Lines` finds them in the text: table headers (``[[scenario]]``,
``[defaults]``) and ``key =`` lines, and each criterion's string.  tomlkit (a test dependency)
keeps the text but exposes no line numbers either, so it would be a runtime dependency that
still needs the same scan.  Every unknown key, bad value or unknown criterion is an
:class:`~flexobs.errors.InputError` ``FILE:LINE: message``, raised before any run; signal
names are checked against the system by :func:`flexobs.check.system.check_names`, also before
any run.  The file format is docs/check.md's.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexobs.check.criteria import Criterion, parse_criterion
from flexobs.cosim.engines import ENGINES
from flexobs.errors import InputError, unknown_name

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Scenario", "SCENARIO_KEYS", "load_scenarios", "scenario_from_mapping"]

#: key -> what its value must be (the message of a wrong one)
SCENARIO_KEYS: dict[str, str] = {
    "name": "a string",
    "system": "the path of an .ssp or .fmu (relative to the scenario file)",
    "start_time": "a number of seconds >= 0",
    "stop_time": "a number of seconds > 0",
    "step_size": "the base step in seconds (> 0; default: the clocks' or the FMUs' steps)",
    "step_sizes": "a table component -> step size in seconds",
    "variant": "an observer variant, e.g. '6L+coulomb+do' (our system only)",
    "params": "nominal, identified, two-axis or a plant .ssv (our system only)",
    "excitation": "multisine, slow or two-axis (our system only)",
    "seed": "the Excitation's seed, an integer in 0..2**31-1 (our system only)",
    "parameters": "a table component -> .ssv file(s) (in the .ssp or relative to this file)",
    "set": "a table 'Component.variable' -> value",
    "input": "a CSV file whose columns 'Component.variable' drive those endpoints",
    "record": "a list of 'Component.variable' names",
    "engine": f"one of {', '.join(ENGINES)}",
    "timeout": "the run's wall-clock bound in seconds (> 0; the run goes to a child process)",
    "isolate": "true or false: run the FMUs in a child process",
    "criteria": "a list of criterion strings",
}
_OUR_SYSTEM = ("variant", "params", "excitation", "seed")
_FILE_KEYS = {"defaults", "scenario"}


@dataclass(frozen=True)
class Scenario:
    """One scenario of a file: the run and its criteria (times in s)."""

    name: str
    file: Path
    line: int
    system: Path
    stop_time: float
    start_time: float = 0.0
    step_size: float | None = None
    step_sizes: Mapping[str, float] = field(default_factory=dict)
    variant: str | None = None
    params: str | None = None
    excitation: str | None = None
    seed: int | None = None
    parameters: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    set: Mapping[str, float | int | bool | str] = field(default_factory=dict)
    input: Path | None = None
    record: tuple[str, ...] = ()
    engine: str = "python"
    criteria: tuple[Criterion, ...] = ()
    #: None: not in the file (``flexobs check --timeout/--isolate`` decide)
    timeout: float | None = None
    isolate: bool | None = None

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"

    @property
    def our_system(self) -> bool:
        """Does it use our system's options (variant, plant set, excitation, seed)?"""
        return any(getattr(self, k) is not None for k in _OUR_SYSTEM)

    def signals(self) -> tuple[str, ...]:
        """Everything the run records: ``record`` and the criteria's signals, in order."""
        names = list(self.record)
        for c in self.criteria:
            names.extend(n for n in c.signal_names() if n not in names)
        return tuple(dict.fromkeys(names))

    def goldens(self) -> tuple[Path, ...]:
        """The golden files its criteria compare with."""
        return tuple(dict.fromkeys(c.golden for c in self.criteria if c.golden is not None))


class _Lines:
    """Line numbers of a TOML file's table headers, keys and strings (1-based)."""

    _HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\]?")
    _KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')\s*=")

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        #: (table name, occurrence) -> header line; (table, occurrence, key) -> line
        self.tables: dict[tuple[str, int], int] = {}
        self.keys: dict[tuple[str, int, str], int] = {}
        count: dict[str, int] = {}
        table, index = "", 0
        for no, line in enumerate(self.lines, 1):
            m = self._HEADER.match(line)
            if m and not self._KEY.match(line):
                table = m.group(2).replace(" ", "")
                index = count.get(table, 0) if m.group(1) == "[[" else 0
                count[table] = index + 1
                self.tables[table, index] = no
                continue
            m = self._KEY.match(line)
            if m:
                self.keys.setdefault((table, index, m.group(1).strip("\"'")), no)

    def key(self, table: str, index: int, key: str) -> int:
        return self.keys.get((table, index, key), self.tables.get((table, index), 1))

    def string(self, value: str, start: int) -> int:
        """The first line at or after ``start`` that holds ``value`` as written."""
        for no in range(max(start, 1), len(self.lines) + 1):
            if value in self.lines[no - 1]:
                return no
        return start


def load_scenarios(path: str | Path) -> list[Scenario]:
    """All scenarios of one file, checked (docs/check.md: the format)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the scenario file: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = m.group(1) if m else "1"
        raise InputError(f"{path}:{line}: not TOML: {str(exc).split(' (at line')[0]}") from None
    lines = _Lines(text)
    for key in doc:
        if key not in _FILE_KEYS:
            where = lines.key("", 0, key) if (("", 0, key)) in lines.keys else 1
            for (t, _), no in lines.tables.items():
                if t == key:
                    where = no
            raise InputError(f"{path}:{where}: {unknown_name('top-level key', key, _FILE_KEYS)}")
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        raise InputError(f"{path}:{lines.key('', 0, 'defaults')}: defaults must be a table")
    raw = doc.get("scenario", [])
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{path}:1: no [[scenario]] table: nothing to check")
    out: list[Scenario] = []
    for i, table in enumerate(raw):
        out.append(_scenario(path, lines, i, defaults, table))
    names = [s.name for s in out]
    for s in out:
        if names.count(s.name) > 1:
            raise InputError(f"{s.where}: scenario name {s.name!r} appears twice in the file")
    return out


def scenario_from_mapping(table: Mapping[str, Any], *, where: str, base: Path) -> Scenario:
    """A scenario from keywords (the ``cosim.run`` fixture): the same checks as in a file, its
    paths relative to ``base``, criteria optional; errors name ``where``."""
    table = {"name": "run", **table}
    return _scenario(Path(where), _Lines(""), 0, {}, table, base=base, criteria_needed=False)


def _scenario(
    path: Path,
    lines: _Lines,
    i: int,
    defaults: dict[str, Any],
    table: dict[str, Any],
    *,
    base: Path | None = None,
    criteria_needed: bool = True,
) -> Scenario:
    header = lines.tables.get(("scenario", i), 1)
    base = path.parent if base is None else base

    def where(key: str) -> str:
        if key in table:
            return f"{path}:{lines.key('scenario', i, key)}"
        return f"{path}:{lines.key('defaults', 0, key)}"

    for src, tname in ((defaults, "defaults"), (table, "scenario")):
        for key in src:
            if key not in SCENARIO_KEYS or (tname == "defaults" and key == "name"):
                no = lines.key(tname, 0 if tname == "defaults" else i, key)
                raise InputError(f"{path}:{no}: {unknown_name('key', key, SCENARIO_KEYS)}")
    merged = {**defaults, **table}

    def bad(key: str) -> InputError:
        return InputError(f"{where(key)}: {key} must be {SCENARIO_KEYS[key]}, not {merged[key]!r}")

    def number(key: str, low: float, strict: bool) -> float:
        v = merged[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise bad(key)
        if v < low or (strict and v == low):
            raise bad(key)
        return float(v)

    def string(key: str) -> str | None:
        if key not in merged:
            return None
        if not isinstance(merged[key], str) or not merged[key]:
            raise bad(key)
        return merged[key]

    name = string("name") or f"scenario{i + 1}"
    if not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        raise InputError(f"{where('name')}: name {name!r}: use letters, digits, '_', '-', '.'")
    system = string("system")
    if system is None:
        raise InputError(f"{path}:{header}: scenario {name!r} names no system")
    system_path = (base / system).resolve()
    if system_path.suffix.lower() not in (".ssp", ".fmu"):
        raise InputError(f"{where('system')}: system {system!r} is neither an .ssp nor an .fmu")
    if not system_path.exists():
        raise InputError(f"{where('system')}: system {system!r}: no such file ({system_path})")
    if "stop_time" not in merged:
        raise InputError(f"{path}:{header}: scenario {name!r} has no stop_time")
    stop = number("stop_time", 0.0, strict=True)
    start = number("start_time", 0.0, strict=False) if "start_time" in merged else 0.0
    if start >= stop:
        raise InputError(f"{where('start_time')}: start_time {start:g} s >= stop_time {stop:g} s")
    step_size = number("step_size", 0.0, strict=True) if "step_size" in merged else None
    step_sizes = _table(merged, "step_sizes", where, bad)
    for comp, h in step_sizes.items():
        if isinstance(h, bool) or not isinstance(h, int | float) or not (h > 0 and h < math.inf):
            raise InputError(f"{where('step_sizes')}: step size of {comp!r}: {h!r} is not > 0")
    seed = merged.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise bad("seed")
    if seed is not None and not 0 <= seed <= 2**31 - 1:
        raise bad("seed")
    parameters: dict[str, tuple[str, ...]] = {}
    for comp, files in _table(merged, "parameters", where, bad).items():
        files = [files] if isinstance(files, str) else files
        if not isinstance(files, list) or not all(isinstance(f, str) and f for f in files):
            raise bad("parameters")
        parameters[comp] = tuple(_ssv(base, f) for f in files)
    values = _table(merged, "set", where, bad)
    for key, v in values.items():
        if not isinstance(v, bool | int | float | str) or (
            isinstance(v, float) and not math.isfinite(v)
        ):
            raise InputError(f"{where('set')}: set {key!r} = {v!r}: not a number, bool or string")
        if "." not in key and system_path.suffix.lower() == ".ssp":
            raise InputError(f"{where('set')}: set {key!r}: not of the form Component.variable")
    input_csv = string("input")
    input_path = None
    if input_csv is not None:
        input_path = (base / input_csv).resolve()
        if not input_path.is_file():
            raise InputError(f"{where('input')}: input {input_csv!r}: no such file")
        if start > 0:  # the master takes sample k at tick k, counted from the run's start
            raise InputError(
                f"{where('input')}: input {input_csv!r} with start_time {start:g} s: an input "
                "CSV's rows are the ticks from t = 0; start at 0 and judge from 'after'"
            )
    record = merged.get("record", [])
    if not isinstance(record, list) or not all(isinstance(r, str) and r for r in record):
        raise bad("record")
    engine = string("engine") or "python"
    if engine not in ENGINES:
        raise InputError(f"{where('engine')}: {unknown_name('engine', engine, ENGINES)}")
    timeout = number("timeout", 0.0, strict=True) if "timeout" in merged else None
    isolate = merged.get("isolate")
    if isolate is not None and not isinstance(isolate, bool):
        raise bad("isolate")
    texts = merged.get("criteria", [])
    if not isinstance(texts, list) or not all(isinstance(c, str) for c in texts):
        raise bad("criteria")
    if not texts and criteria_needed:
        raise InputError(f"{path}:{header}: scenario {name!r} has no criteria: it checks nothing")
    if "criteria" in table:
        start_line = lines.key("scenario", i, "criteria")
    else:
        start_line = lines.key("defaults", 0, "criteria")
    criteria = []
    for text in texts:
        no = lines.string(text, start_line)
        criteria.append(parse_criterion(text, f"{path}:{no}", base=base, line=no))
    if len({c.name for c in criteria}) < len(criteria):
        raise InputError(f"{where('criteria')}: scenario {name!r} lists a criterion twice")
    return Scenario(
        name=name,
        file=path,
        line=header,
        system=system_path,
        stop_time=stop,
        start_time=start,
        step_size=step_size,
        step_sizes={k: float(v) for k, v in step_sizes.items()},
        variant=string("variant"),
        params=string("params"),
        excitation=string("excitation"),
        seed=seed,
        parameters=parameters,
        set=values,
        input=input_path,
        record=tuple(record),
        engine=engine,
        criteria=tuple(criteria),
        timeout=timeout,
        isolate=isolate,
    )


def _table(merged: dict[str, Any], key: str, where, bad) -> dict[str, Any]:
    v = merged.get(key, {})
    if not isinstance(v, dict):
        raise bad(key)
    return v


def _ssv(base: Path, ref: str) -> str:
    """A parameter file: a path relative to the scenario file if it exists there, else as
    written (a reference inside the .ssp, e.g. ``resources/identified.ssv``)."""
    local = base / ref
    return str(local.resolve()) if local.is_file() else ref
