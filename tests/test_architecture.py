"""The layout's rules (docs/ARCHITECTURE.md Sec. 2, 7): no import cycle, no module over 700
lines, the numerics free of FMI and files, the library free of the command line."""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import flexobs

SRC = Path(flexobs.__file__).parent
MAX_LINES = 700


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """flexobs modules ``name`` imports anywhere: at module level, inside functions and
    classes, under ``if TYPE_CHECKING`` (every Import/ImportFrom node at any depth), since a
    cycle through a function-level import is still a cycle of the design."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            for a in node.names:  # `from pkg import module` imports that module
                found.add(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base)
    return {m for m in found if m in modules and m != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _imports(p, n, modules) for n, p in modules.items()}


def test_no_import_cycle():
    graph = _graph()
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        raise AssertionError(f"import cycle: {' -> '.join(exc.args[1])}") from None


def test_imports_inside_functions_and_type_checking_count(tmp_path):
    """The graph sees what a module-level scan misses: a cycle through a function's import."""
    src = tmp_path / "a.py"
    src.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from flexobs import b\n"
        "def f():\n    from flexobs.c import g\n"
        "class K:\n    def m(self):\n        import flexobs.d\n"
    )
    modules = {f"flexobs.{m}": src for m in "abcd"}
    assert _imports(src, "flexobs.a", modules) == {"flexobs.b", "flexobs.c", "flexobs.d"}


def test_no_module_over_700_lines():
    long = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert {n: k for n, k in long.items() if k > MAX_LINES} == {}


def test_no_c_file_over_700_lines():
    """The C framework and models too (fmus/, src/): one file per concern (issue 28)."""
    from flexobs.data import shipped_folder

    files = [p for root in (shipped_folder("fmus"), SRC) for p in root.rglob("*.[ch]")]
    assert any(p.name == "fmu_core.c" for p in files)  # the rule sees the framework
    long = {p.name: len(p.read_text().splitlines()) for p in files}
    assert {n: k for n, k in long.items() if k > MAX_LINES} == {}


def _imports_anywhere(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_numerics_know_no_fmi_files_or_cli():
    """model, design and reference are pure numerics (identify too, but its experiment's CSV):
    no fmpy, no FMU build, no SSP, no master, no batch runs, no command line."""
    forbidden = ("fmpy", "flexobs.fmu", "flexobs.ssp", "flexobs.cosim", "flexobs.batch")
    forbidden += ("flexobs.cli",)
    allowed = {"identify/experiment.py": {"flexobs.cosim.csvlog"}}  # the experiment's CSV log
    for package in ("model", "design", "reference", "identify"):
        for path in (SRC / package).rglob("*.py"):
            ok = allowed.get(str(path.relative_to(SRC)), set())
            bad = sorted(
                m for m in _imports_anywhere(path) if m.startswith(forbidden) and m not in ok
            )
            assert not bad, (str(path.relative_to(SRC)), bad)


def test_only_the_cli_imports_the_cli():
    for path in SRC.rglob("*.py"):
        if "cli" in path.relative_to(SRC).parts:
            continue
        bad = sorted(m for m in _imports_anywhere(path) if m.startswith("flexobs.cli"))
        assert not bad, (str(path.relative_to(SRC)), bad)
