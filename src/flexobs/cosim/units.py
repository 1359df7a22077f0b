"""Units: SSD ``ssc:Unit`` / FMI ``UnitDefinitions`` and the conversion between two of them.

SSP 1.0/2.0 (SSC, Units) and FMI 2.0 Sec. 2.2.2 / FMI 3.0 Sec. 2.4.3 define a unit by its
base unit: the exponents of the SI units kg, m, s, A, K, mol, cd and rad, and ``factor`` /
``offset`` with ``value_SI = factor * value + offset``.  Two units are compatible when their
exponents agree; a value in unit ``a`` then reads in unit ``b`` as
``(a.factor / b.factor) * x + (a.offset - b.offset) / b.factor``: an affine map, which a
connection applies like its LinearTransformation (SSP: the unit conversion comes first, the
transformation after it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from lxml import etree

from flexobs.errors import SSPError

__all__ = ["BaseUnit", "parse_units", "from_fmpy", "conversion", "EXPONENTS"]

#: (factor, offset): y = factor * x + offset
Affine = tuple[float, float]

#: the SI exponents of a base unit, in the order of the standards' attribute lists
EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class BaseUnit:
    """A unit as its SI exponents and ``value_SI = factor * value + offset``."""

    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0

    def dimension(self) -> str:
        """The exponents as text, e.g. ``m.s-1`` (``1`` for a dimensionless unit)."""
        pairs = zip(EXPONENTS, self.exponents, strict=True)
        parts = [f"{e}{'' if x == 1 else x}" for e, x in pairs if x]
        return ".".join(parts) or "1"


def parse_units(root: etree._Element, ns: str, where: str) -> dict[str, BaseUnit]:
    """The ``ssc:Unit`` definitions under ``root``'s ``Units`` element (``ns``: the SSC
    namespace); a unit defined twice is an SSPError naming it and its line."""
    out: dict[str, BaseUnit] = {}
    for el in root.iterfind(f"{{*}}Units/{{{ns}}}Unit"):
        name = el.get("name")
        base = el.find(f"{{{ns}}}BaseUnit")
        if name in out:
            raise SSPError(f"{where}: line {el.sourceline}: unit {name!r} is defined twice")
        if base is None:  # the XSD requires it; a 2.0 document is checked in code
            raise SSPError(f"{where}: line {el.sourceline}: unit {name!r} has no ssc:BaseUnit")
        try:
            out[name] = BaseUnit(
                tuple(int(base.get(e, "0")) for e in EXPONENTS),
                float(base.get("factor", "1")),
                float(base.get("offset", "0")),
            )
        except ValueError:
            raise SSPError(
                f"{where}: line {base.sourceline}: unit {name!r}: invalid BaseUnit"
            ) from None
    return out


def from_fmpy(unit_definitions: object) -> dict[str, BaseUnit]:
    """An FMU's ``UnitDefinitions`` as read by fmpy (units without a BaseUnit are left out:
    they can be compared by name only)."""
    out: dict[str, BaseUnit] = {}
    for u in unit_definitions or ():  # type: ignore[attr-defined]
        b = getattr(u, "baseUnit", None)
        if u.name and b is not None:
            out[u.name] = BaseUnit(
                tuple(int(getattr(b, e, 0) or 0) for e in EXPONENTS),
                float(getattr(b, "factor", 1.0) or 1.0),
                float(getattr(b, "offset", 0.0) or 0.0),
            )
    return out


def conversion(source: str, target: str, units: Mapping[str, BaseUnit], ctx: str) -> Affine:
    """(factor, offset) that convert a value in ``source`` to ``target``; (1, 0) for the same
    name.  SSPError naming both units when one is not defined or they are incompatible."""
    if source == target:
        return 1.0, 0.0
    missing = [u for u in (source, target) if u not in units]
    if missing:
        raise SSPError(
            f"{ctx}: units differ ({source!r} -> {target!r}) and {missing[0]!r} is not defined "
            f"(by the Units of the SSD or the .ssv, or the FMU's UnitDefinitions); define it "
            f'or set suppressUnitConversion="true"'
        )
    a, b = units[source], units[target]
    if a.exponents != b.exponents:
        raise SSPError(
            f"{ctx}: incompatible units: {source!r} is {a.dimension()}, {target!r} is "
            f"{b.dimension()}"
        )
    if a.factor == b.factor and a.offset == b.offset:
        return 1.0, 0.0
    return a.factor / b.factor, (a.offset - b.offset) / b.factor
