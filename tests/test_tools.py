"""The maintenance scripts under tools/: the start-value updater edits description.toml in place."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pytest

from flexobs.fmu.spec import load_model

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
COMPONENTS = ("observer", "disturbance_observer")


@pytest.fixture(scope="module")
def updater() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "update_fmu_defaults", REPO / "tools" / "update_fmu_defaults.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def fmus(tmp_path: Path) -> Path:
    """A copy of the two descriptions the updater writes."""
    for component in COMPONENTS:
        (tmp_path / component).mkdir()
        shutil.copy(REPO / "fmus" / component / "description.toml", tmp_path / component)
    return tmp_path


def _parameter_starts(directory: Path) -> dict[str, object]:
    """The start values a description holds, by FMI scalar name (as the design gives them)."""
    spec = load_model(directory)
    return {v.name: v.start for v in spec.variables if v.causality == "parameter"}


def _without_starts(path: Path) -> dict:
    doc = tomllib.loads(path.read_text())
    for table in doc["variable"]:
        table.pop("start", None)
    return doc


def test_values_already_there_leave_the_file_byte_identical(updater, fmus) -> None:
    for component in COMPONENTS:
        path = fmus / component / "description.toml"
        before = path.read_bytes()
        assert not updater.update_description(path, _parameter_starts(fmus / component))
        assert path.read_bytes() == before


def test_a_hand_edit_survives_and_only_the_changed_start_is_rewritten(updater, fmus) -> None:
    path = fmus / "observer" / "description.toml"
    text = path.read_text()
    row = "    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],\n]"
    assert text.count(row) == 1 and text.count("start = 6\n") == 1
    edited = (
        text.replace("[[variable]]\n", "# a hand-written note\n[[variable]]\n", 1)
        .replace("start = 6\n", "start = 6  # order by hand\n")
        .replace(row, "    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # last row: n < 7\n]")
    )
    path.write_text(edited)
    starts = _parameter_starts(path.parent)
    starts["Phi[7,7]"] = 0.5
    starts["n"] = 5
    assert updater.update_description(path, starts)
    expected = edited.replace("start = 6  #", "start = 5  #").replace(
        "0.0, 0.0],  # last row", "0.0, 0.5],  # last row"
    )
    assert path.read_text() == expected


def test_the_design_run_changes_start_values_only_and_is_idempotent(updater, fmus) -> None:
    before = {c: (fmus / c / "description.toml").read_text() for c in COMPONENTS}
    updater.main([str(fmus)])
    after = {c: (fmus / c / "description.toml").read_text() for c in COMPONENTS}
    for component in COMPONENTS:
        path = fmus / component / "description.toml"
        assert _without_starts(path) == _without_starts(
            REPO / "fmus" / component / "description.toml"
        )
        comments = [line for line in before[component].splitlines() if line.startswith("#")]
        assert [line for line in after[component].splitlines() if line.startswith("#")] == comments
    updater.main([str(fmus)])  # a second run finds nothing to do
    assert {c: (fmus / c / "description.toml").read_text() for c in COMPONENTS} == after


def test_a_parameter_the_design_does_not_set_is_an_error(updater, fmus) -> None:
    path = fmus / "disturbance_observer" / "description.toml"
    starts = _parameter_starts(path.parent)
    del starts["B_do[3]"]
    with pytest.raises(SystemExit, match=r"B_do\[i\]: the design has no B_do\[3\]"):
        updater.update_description(path, starts)
    starts = _parameter_starts(path.parent) | {"extra": 1.0}
    with pytest.raises(SystemExit, match="no parameters for extra"):
        updater.update_description(path, starts)
