"""Writes the default design into the start values of the Observer and DisturbanceObserver FMUs.

The parameters' start values in ``fmus/observer/description.toml`` and
``fmus/disturbance_observer/description.toml`` are the design DEFAULT_VARIANT on the nominal
parameters; tests/test_fmus.py fails when they drift from the design code. Only ``start`` values
that differ are rewritten, element by element: comments, layout and everything else in the files
stay as they are, so the files can be edited by hand. A parameter the design has and a file lacks
(or the other way round), or a shape that does not match, is an error: such a change is made in
the file by hand (the C model reads the same struct). A family whose start is one scalar (the
Observer's LPV tables: zero, since the default design has no schedule) stays so while every
element the design gives equals it.

Usage: python tools/update_fmu_defaults.py [FMUS_DIR]   (default: the repository's fmus/)
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.items import Array

from flexobs.design import design_observer
from flexobs.design.fmu_parameters import (
    disturbance_parameters,
    lpv_off_parameters,
    observer_parameters,
)
from flexobs.model.params import NOMINAL
from flexobs.ssp.system import DEFAULT_VARIANT

FMUS = Path(__file__).resolve().parents[1] / "fmus"


def design_starts() -> dict[str, dict[str, Any]]:
    """``{component folder: {FMI scalar name: start value}}`` of the default design."""
    d = design_observer(DEFAULT_VARIANT, NOMINAL)
    return {
        "observer": {**observer_parameters(d), **lpv_off_parameters()},
        "disturbance_observer": disturbance_parameters(d),
    }


def _same(old: Any, new: Any) -> bool:
    """The file already holds ``new`` (same type and value; its spelling is kept)."""
    old = old.unwrap() if hasattr(old, "unwrap") else old  # tomlkit gives booleans as bool
    return type(old) is type(new) and old == new


def _update_array(array: Array, new: list[Any], where: str) -> None:
    """Sets the elements of ``array`` that differ from ``new``, keeping the array's layout."""
    if len(array) != len(new):
        raise SystemExit(f"{where}: {len(array)} entries in the file, {len(new)} in the design")
    for i, value in enumerate(new):
        if isinstance(value, list):
            if not isinstance(array[i], Array):
                raise SystemExit(f"{where}[{i}]: a scalar in the file, a list in the design")
            _update_array(array[i], value, f"{where}[{i}]")
        elif not _same(array[i], value):
            array[i] = value


def _family(name: str, shape: list[int], starts: dict[str, Any]) -> list[Any]:
    """The start of family ``name`` (``Phi[i,j]``) as nested lists of ``shape``, from scalars."""
    base = name.split("[")[0]

    def nest(index: tuple[int, ...]) -> Any:
        if len(index) == len(shape):
            return starts.pop(f"{base}[{','.join(map(str, index))}]")
        return [nest((*index, i)) for i in range(1, shape[len(index)] + 1)]

    try:
        return nest(())
    except KeyError as e:
        raise SystemExit(f"{name}: the design has no {e.args[0]}") from None


def _flat(values: list[Any]) -> list[Any]:
    """The elements of nested lists, in order."""
    out: list[Any] = []
    for v in values:
        out += _flat(v) if isinstance(v, list) else [v]
    return out


def update_description(path: Path, starts: dict[str, Any]) -> bool:
    """Writes ``starts`` into the parameters of ``path``; whether the file changed."""
    text = path.read_text(encoding="utf-8")
    doc = tomlkit.parse(text)
    starts = dict(starts)
    for table in doc["variable"]:
        if table.get("causality") != "parameter":
            continue
        name = str(table["name"])
        where = f"{path}: {name}"
        if "shape" in table:
            new = _family(name, list(table["shape"]), starts)
            if not isinstance(table["start"], Array):
                if all(_same(table["start"], x) for x in _flat(new)):
                    continue  # a scalar start for every element, as the design has it
                raise SystemExit(f"{where}: start must be a nested list to be updated")
            _update_array(table["start"], new, where)
        elif name not in starts:
            raise SystemExit(f"{where}: a parameter the design does not set")
        else:
            new = starts.pop(name)
            if not _same(table["start"], new):
                table["start"] = new
    if starts:
        raise SystemExit(f"{path}: no parameters for {', '.join(sorted(starts))}")
    if DEFAULT_VARIANT not in text:
        print(f"{path}: the comments do not name the design {DEFAULT_VARIANT}", file=sys.stderr)
    out = tomlkit.dumps(doc)
    if out == text:
        return False
    path.write_text(out, encoding="utf-8")
    return True


def main(argv: list[str]) -> None:
    fmus = Path(argv[0]) if argv else FMUS
    for folder, starts in design_starts().items():
        path = fmus / folder / "description.toml"
        print(f"{path}: {'updated' if update_description(path, starts) else 'unchanged'}")


if __name__ == "__main__":
    main(sys.argv[1:])
