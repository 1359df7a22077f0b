"""The problem collector and the naming rules that every table of a description.toml shares."""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from flexobs.errors import FMUError, unknown_name

__all__ = ["IDENT", "Errors", "check_identifier", "check_keys", "each_table"]

#: a C identifier: what every model, variable and struct-field name must be
IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary bool true false".split()
)


class Errors:
    """Collects every problem of a description, so that one run reports all of them."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.items: list[str] = []

    def add(self, where: str, message: str) -> None:
        self.items.append(f"{where}: {message}")

    def raise_if_any(self) -> None:
        if self.items:
            lines = "\n  ".join(self.items)
            raise FMUError(f"{self.path}: invalid FMU description:\n  {lines}")


def check_keys(errors: Errors, where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    """Reports the keys of ``table`` outside ``allowed`` (a misspelt key would be ignored)."""
    for key in table:
        if key not in allowed:
            errors.add(where, unknown_name("key", key, sorted(allowed)))


def each_table(
    errors: Errors, raw_tables: list[Any], kind: str, allowed: set[str] | None = None
) -> Iterator[tuple[str, dict[str, Any]]]:
    """(``"kind #n"``, table) for each entry of an array of tables ``[[kind]]``; reports the
    entries that are no table (and skips them) and, with ``allowed``, the keys outside it."""
    for n, raw in enumerate(raw_tables, 1):
        where = f"{kind} #{n}"
        if not isinstance(raw, dict):
            errors.add(where, "must be a table")
            continue
        if allowed is not None:
            check_keys(errors, where, raw, allowed)
        yield where, raw


def check_identifier(errors: Errors, where: str, name: Any) -> bool:
    """Whether ``name`` can name a C symbol or struct field; reports why not."""
    if not isinstance(name, str) or not re.fullmatch(IDENT, name):
        errors.add(where, f"{name!r} is not a C identifier")
        return False
    if name in _C_KEYWORDS or name in ("time", "tick"):
        errors.add(where, f"{name!r} is reserved")
        return False
    if name.startswith(("MODEL_", "FMU_", "fmi", "fmu_")):
        errors.add(where, f"{name!r}: prefixes MODEL_, FMU_, fmi and fmu_ are reserved")
        return False
    return True
