"""``fmpy validate`` with the structured-name check memoised across FMUs.

fmpy checks every variable name of an FMU with ``structured`` naming against the FMI grammar,
one Earley parse (lark) per name, about 6 ms each: the Observer's 3356 scalars (its LPV tables,
issue 18) take 20 s per flavour. The four Observer flavours carry the very same names, so a
name that parsed once is not parsed again: :func:`validate` is ``validate_fmu`` with lark's
parse answered from a cache of the names that passed (a failing name is parsed every time, so
every problem is still reported). Nothing else of the validation changes.
"""

from __future__ import annotations

from typing import Any

import lark
from fmpy.validation import validate_fmu

__all__ = ["validate"]

_PASSED: dict[tuple[str, str | None, str], Any] = {}


def validate(path: str) -> list[str]:
    """The problems ``fmpy.validation.validate_fmu`` finds in the FMU at ``path``."""
    original = lark.Lark.parse

    def parse(self: lark.Lark, text: str, start: str | None = None, *args: Any, **kw: Any) -> Any:
        key = (self.source_grammar, start, text)
        if key not in _PASSED:
            _PASSED[key] = original(self, text, start, *args, **kw)  # raises on a bad name
        return _PASSED[key]

    lark.Lark.parse = parse  # type: ignore[method-assign]
    try:
        return validate_fmu(path)
    finally:
        lark.Lark.parse = original  # type: ignore[method-assign]
