"""The FMUs' own transcendental functions (fmus/common/fx_math.h) for a generated C file.

The generated library must stand alone, so it cannot include fx_math.h; it must also give the
FMUs' bits, so it may not carry a second copy of the functions either. They are emitted from
the one source file: its ``#define FX_...`` constants and the ``static inline`` functions a step
calls (fx_atan for Eq. (27), fx_sin/fx_cos for the gravity torque), each up to its closing brace.
The single-precision flavour (``--float32``) is the same text in float: ``double`` -> ``float``,
every floating literal with an ``f`` suffix, fabs/floor -> fabsf/floorf; the double one
returns math.h's (float) NAN through an explicit cast, for ``-Wdouble-promotion``.
"""

from __future__ import annotations

import re
from functools import lru_cache

from flexobs.errors import FlexobsError

__all__ = ["FX_FUNCTIONS", "fx_math_source", "fx_math_text"]

#: the functions a generated step calls, with what they call, in definition order
FX_FUNCTIONS = (
    "fx__poly",
    "fx__sin_kernel",
    "fx__cos_kernel",
    "fx__reduce",
    "fx_sin",
    "fx_cos",
    "fx__atan_tail",
    "fx_atan",
)

_FUNCTION = re.compile(r"^static inline \w+ (\w+)\(.*?^\}\n", re.M | re.S)
_DEFINE = re.compile(r"^#define (FX_\w+) .*\n", re.M)
#: a floating literal (hex or decimal with a point); integers and identifiers stay
_LITERAL = re.compile(
    r"(?<![\w.])(0x[0-9a-fA-F]*\.?[0-9a-fA-F]*p[+-]?\d+|\d+\.\d*(?:[eE][+-]?\d+)?)(?![\w.])"
)


@lru_cache(maxsize=1)
def fx_math_text() -> str:
    """fx_math.h as shipped with the FMU sources (package data)."""
    from flexobs.data import shipped_folder

    return (shipped_folder("fmus") / "common" / "fx_math.h").read_text()


def _to_float(code: str) -> str:
    code = _LITERAL.sub(lambda m: m.group(1) + "f", code)
    code = re.sub(r"\bdouble\b", "float", code)
    return re.sub(r"\b(fabs|floor)\(", r"\1f(", code)


def fx_math_source(real: str = "double", atan: bool = True) -> str:
    """The constants and functions of FX_FUNCTIONS from fx_math.h, in ``real`` precision;
    ``atan``: with fx_atan (a step without Coulomb compensation calls none: an unused static
    function is a warning)."""
    text = fx_math_text()
    functions = {m.group(1): m.group(0) for m in _FUNCTION.finditer(text)}
    missing = [f for f in FX_FUNCTIONS if f not in functions]
    if missing:
        raise FlexobsError(f"fx_math.h lacks {', '.join(missing)}: cannot emit the export's math")
    code = "".join(m.group(0) for m in _DEFINE.finditer(text)) + "\n"
    wanted = [f for f in FX_FUNCTIONS if atan or "atan" not in f]
    code += "\n".join(functions[f] for f in wanted)
    # math.h's NAN is a float: a double function returns it through an explicit conversion
    # (-Wdouble-promotion); the float flavour returns it as it is
    if real == "float":
        return _to_float(code)
    return re.sub(r"\bNAN\b", "(double)NAN", code)
