"""Observer variant names: ``<n><L|K>[+coulomb][+do][+lpv]`` (e.g. ``6L+coulomb``, ``4L+do``,
``6K+coulomb+lpv``, ``6L+do+lpv``)."""

from __future__ import annotations

from dataclasses import dataclass

from flexobs.errors import DesignError

__all__ = ["Variant", "TABLE_VARIANTS", "COMPENSATIONS"]


@dataclass(frozen=True)
class Variant:
    """An observer of order n, Luenberger ("L") or Kalman ("K"), with optional Coulomb
    feed-forward compensation (Eq. (27)) and disturbance observer (Sec. 5.2); ``lpv``: the
    observer re-scheduled every 10 ms on the link-3 angle (issue 18, the paper's future work 1;
    ``flexobs.design.lpv``); with ``do`` too, the DO designed at q0 closes the loop around it
    unscheduled (why that suffices, measured: ``flexobs.batch.report.two_axis``)."""

    n: int
    kind: str
    coulomb: bool = False
    do: bool = False
    lpv: bool = False

    def __post_init__(self) -> None:
        if self.n not in (4, 5, 6, 7):
            raise DesignError(f"observer order {self.n} is not one of 4, 5, 6, 7")
        if self.kind not in ("L", "K"):
            raise DesignError(f"observer kind {self.kind!r} must be 'L' or 'K'")

    @property
    def observer(self) -> str:
        return "luenberger" if self.kind == "L" else "kalman"

    @property
    def base(self) -> str:
        return f"{self.n}{self.kind}"

    @property
    def compensation(self) -> str:
        """'none', 'coulomb', 'do' or 'coulomb+do' (the columns of the Table 7 analogue)."""
        parts = [p for p, on in (("coulomb", self.coulomb), ("do", self.do)) if on]
        return "+".join(parts) if parts else "none"

    def __str__(self) -> str:
        return (
            self.base
            + ("+coulomb" if self.coulomb else "")
            + ("+do" if self.do else "")
            + ("+lpv" if self.lpv else "")
        )

    @classmethod
    def parse(cls, text: str) -> Variant:
        parts = [p.strip() for p in str(text).strip().split("+")]
        head = parts[0]
        if len(head) < 2 or not head[:-1].isdigit() or head[-1].upper() not in "LK":
            raise DesignError(
                f"bad variant {text!r}: expected <n><L|K>[+coulomb][+do][+lpv], e.g. 6L+coulomb"
            )
        flags = parts[1:]
        bad = [f for f in flags if f.lower() not in ("coulomb", "do", "lpv")]
        if bad or len(set(f.lower() for f in flags)) != len(flags):
            raise DesignError(
                f"bad variant {text!r}: suffixes are +coulomb, +do and +lpv, once each"
            )
        low = [f.lower() for f in flags]
        return cls(int(head[:-1]), head[-1].upper(), "coulomb" in low, "do" in low, "lpv" in low)

    def without_lpv(self) -> Variant:
        """The same observer designed once, at q0."""
        return Variant(self.n, self.kind, self.coulomb, self.do, False)

    def without_do(self) -> Variant:
        """The same observer without its disturbance observer (the inner observer alone)."""
        return Variant(self.n, self.kind, self.coulomb, False, self.lpv)

    def with_compensation(self, compensation: str) -> Variant:
        return Variant(self.n, self.kind, "coulomb" in compensation, "do" in compensation, self.lpv)


#: The observers of the paper's Table 7, in its order.
TABLE_VARIANTS = ("4L", "5L", "6L", "5K", "6K", "7K")
COMPENSATIONS = ("none", "coulomb", "do", "coulomb+do")
