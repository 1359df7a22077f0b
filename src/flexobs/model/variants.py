"""Observer variant names: ``<n><L|K>[+coulomb|+coulomb-enc][+do][+lpv]`` (e.g. ``6L+coulomb``,
``4L+do``, ``6K+coulomb+lpv``, ``6L+do+lpv``, ``7K+coulomb-enc``)."""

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
    unscheduled (why that suffices, measured: ``flexobs.batch.report.two_axis``).

    ``coulomb_encoder`` (``+coulomb-enc``, issue 17): Eq. (27)'s compensation evaluated at the
    encoder's velocity (q2m(k) - q2m(k-1))/Ts instead of the estimate x_hat_dq2m. The
    compensation is then an input computed from the measurement, outside the observer's loop:
    it cannot destabilise the observer at rest, where Eq. (27)'s atan on the estimate is a
    stiff friction the gain was not designed for (``ObserverDesign.rest_radius``)."""

    n: int
    kind: str
    coulomb: bool = False
    do: bool = False
    lpv: bool = False
    coulomb_encoder: bool = False

    def __post_init__(self) -> None:
        if self.coulomb_encoder and not self.coulomb:
            raise DesignError("coulomb_encoder needs coulomb: it says where Eq. (27) is evaluated")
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
        parts = [p for p, on in ((self._coulomb_token, self.coulomb), ("do", self.do)) if on]
        return "+".join(parts) if parts else "none"

    @property
    def _coulomb_token(self) -> str:
        return "coulomb-enc" if self.coulomb_encoder else "coulomb"

    def __str__(self) -> str:
        return (
            self.base
            + ("+" + self._coulomb_token if self.coulomb else "")
            + ("+do" if self.do else "")
            + ("+lpv" if self.lpv else "")
        )

    @classmethod
    def parse(cls, text: str) -> Variant:
        parts = [p.strip() for p in str(text).strip().split("+")]
        head = parts[0]
        if len(head) < 2 or not head[:-1].isdigit() or head[-1].upper() not in "LK":
            raise DesignError(
                f"bad variant {text!r}: expected <n><L|K>[+coulomb|+coulomb-enc][+do][+lpv], "
                "e.g. 6L+coulomb"
            )
        low = [f.lower() for f in parts[1:]]
        bad = [f for f in low if f not in ("coulomb", "coulomb-enc", "do", "lpv")]
        if bad or len(set(low)) != len(low) or {"coulomb", "coulomb-enc"} <= set(low):
            raise DesignError(
                f"bad variant {text!r}: suffixes are +coulomb or +coulomb-enc, +do and +lpv, "
                "once each"
            )
        enc = "coulomb-enc" in low
        coulomb = enc or "coulomb" in low
        return cls(int(head[:-1]), head[-1].upper(), coulomb, "do" in low, "lpv" in low, enc)

    def without_lpv(self) -> Variant:
        """The same observer designed once, at q0."""
        return Variant(self.n, self.kind, self.coulomb, self.do, False, self.coulomb_encoder)

    def without_do(self) -> Variant:
        """The same observer without its disturbance observer (the inner observer alone)."""
        return Variant(self.n, self.kind, self.coulomb, False, self.lpv, self.coulomb_encoder)

    def with_compensation(self, compensation: str) -> Variant:
        """The same observer with ``compensation`` (one of :data:`COMPENSATIONS`, or with
        ``coulomb-enc`` in place of ``coulomb``)."""
        parts = compensation.split("+")
        enc = "coulomb-enc" in parts
        coulomb = enc or "coulomb" in parts
        return Variant(self.n, self.kind, coulomb, "do" in parts, self.lpv, enc)


#: The observers of the paper's Table 7, in its order.
TABLE_VARIANTS = ("4L", "5L", "6L", "5K", "6K", "7K")
COMPENSATIONS = ("none", "coulomb", "do", "coulomb+do")
