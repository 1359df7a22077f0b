"""The report's tables: the paper's numbers, runs summarised per cell, Markdown tables."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "PAPER_TABLE7",
    "PAPER_ROBOT",
    "PAPER_ROBOT_COMPENSATION",
    "paper_robot_variant",
    "PAPER_TABLE1",
    "COMPENSATIONS",
    "KALMAN_ROWS",
    "LUENBERGER_ROWS",
    "ROBOT_COLUMNS",
    "Cell",
    "experiments_folder",
    "summarise",
    "table7_markdown",
    "robot_markdown",
    "table1_markdown",
]


#: Paper Table 7: fit % without / with Coulomb compensation (simulation).
PAPER_TABLE7: dict[str, tuple[float, float]] = {
    "4L": (85.6434, 91.8784),
    "6L": (92.5305, 99.9934),
    "6K": (99.4536, 99.9998),
    "5L": (81.2818, 96.0253),
    "5K": (83.6964, 93.9618),
    "7K": (84.1938, 93.9047),
}

#: Paper Tables 10-13: fit % (nominal data, identified data), by trajectory and variant.
PAPER_ROBOT: dict[str, dict[str, tuple[float, float]]] = {
    "normal": {  # Tables 10 (Kalman) and 11 (Luenberger), 400 Hz gyroscope
        "6K+do": (97.9797, 97.9565),
        "5K": (97.5994, 98.2280),
        "7K": (97.9799, 98.0004),
        "6L+do": (97.9236, 98.0433),
        "5L": (97.6289, 98.0528),
        "4L+do": (97.8717, 98.0949),
    },
    "exciting": {  # Tables 12 and 13
        "6K+do": (90.8822, 93.5114),
        "5K": (89.3559, 92.7743),
        "7K": (90.8286, 93.9836),
        "6L+do": (91.3721, 93.4999),
        "5L": (89.6073, 93.2436),
        "4L+do": (90.1289, 93.8911),
    },
}

#: Paper Table 1, "computational complexity" per model (its words, shortened).
PAPER_TABLE1: dict[int, str] = {
    4: "Low",
    5: "Low",
    6: "Higher, still cheap in a modern robot control",
    7: "Higher, still cheap in a modern robot control",
}

TABLE7_ORDER = ("4L", "6L", "6K", "5L", "5K", "7K")  # the paper's row order
COMPENSATIONS = ("none", "coulomb", "do", "coulomb+do")
#: The friction compensation of our rows for the paper's Tables 10-13 (issue 17). The paper
#: labels its robot observers by their DO only (Sec. 5: a Coulomb feed-forward, a DO, or both
#: handle the motor friction) and does not say whether they had a Coulomb model. Ours have
#: Eq. (27) at the encoder's velocity: at the estimate it destabilises 7K at rest
#: (ObserverDesign.rest_radius 1.0097), and our robot's Coulomb + Stribeck friction left to the
#: DO alone is faster than any DO within the noise-gain bound can follow. The rows as labelled
#: and with Eq. (27) at the estimate are reported beside them.
PAPER_ROBOT_COMPENSATION = "coulomb-enc"


def paper_robot_variant(label: str) -> str:
    """Our variant for the paper's robot row ``label`` (``7K`` -> ``7K+coulomb-enc``, ``6L+do``
    -> ``6L+coulomb-enc+do``): :data:`PAPER_ROBOT_COMPENSATION` added."""
    from flexobs.model.variants import Variant

    v = Variant.parse(label)
    return str(v.with_compensation(PAPER_ROBOT_COMPENSATION + ("+do" if v.do else "")))


KALMAN_ROWS = ("6K+do", "5K", "7K")
LUENBERGER_ROWS = ("6L+do", "5L", "4L+do")
#: robot design columns: (design set, gain preset, heading)
ROBOT_COLUMNS = (
    ("nominal", "simulation", "nominal data (Tab. 5/6 gains)"),
    ("identified", "identified", "identified data (Tab. 8/9 gains)"),
    ("identified", "simulation", "identified set, Tab. 5/6 gains"),
)


def experiments_folder() -> Path:
    """The installed ``experiments/`` folder (simulation.toml and robot.toml)."""
    from flexobs.data import shipped_folder

    return shipped_folder("experiments")


# --------------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Cell:
    """Fits of one table cell over seeds (``failed``: runs that did not complete)."""

    fits: tuple[float, ...]
    failed: int = 0
    reason: str = ""

    @property
    def n(self) -> int:
        return len(self.fits)

    @property
    def mean(self) -> float:
        return float(np.mean(self.fits)) if self.fits else math.nan

    @property
    def std(self) -> float:
        return float(np.std(self.fits, ddof=1)) if len(self.fits) > 1 else 0.0

    @property
    def spread(self) -> float:
        """max - min over the seeds."""
        return float(np.ptp(self.fits)) if self.fits else 0.0

    def text(self) -> str:
        if not self.fits:
            return "refused" if "infeasible" in self.reason else ("failed" if self.failed else "")
        s = f"{self.mean:.3f}"
        if self.n > 1:
            s += f" ± {self.std:.3f}"
        if self.failed:
            s += f" ({self.failed} failed)"
        return s


def summarise(rows: Sequence[Mapping[str, Any]], by: Sequence[str]) -> dict[tuple[Any, ...], Cell]:
    """Group rows by the columns ``by``; each group's fits (ok runs) and failures."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[c] for c in by), []).append(r)
    out = {}
    for k, rs in groups.items():
        fits = tuple(float(r["fit"]) for r in rs if r["status"] == "ok" and r["fit"] is not None)
        bad = [r for r in rs if r["status"] != "ok"]
        out[k] = Cell(fits, len(bad), (bad[0]["error"] or "") if bad else "")
    return out


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def table7_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    cells = summarise(rows, ("observer", "compensation"))
    n_seeds = len({r["seed"] for r in rows})
    body = []
    for base in TABLE7_ORDER:
        paper = PAPER_TABLE7[base]
        line = [base]
        line += [cells.get((base, c), Cell(())).text() for c in COMPENSATIONS]
        line += [f"{paper[0]:.2f}", f"{paper[1]:.2f}"]
        body.append(line)
    header = ["observer", *COMPENSATIONS, "paper: none", "paper: Coulomb"]
    return (
        _md_table(header, body)
        + f"\n\nFit % of dq2 after 0.2 s, mean ± sample std over {n_seeds} seeds; "
        "'refused': the design is infeasible (the DO of the 5- and 7-state models)."
    )


def robot_markdown(rows: Sequence[Mapping[str, Any]], trajectory: str, kind: str) -> str:
    """One of Tables 10-13: ``kind`` "K" (Kalman) or "L" (Luenberger); each of the paper's
    rows as labelled (DO yes/no) and, where the sweep has them, with Eq. (27) at the estimate
    and at the encoder; the row checked against the paper's (:func:`paper_robot_variant`) in
    bold."""
    from flexobs.model.variants import Variant

    rs = [r for r in rows if r["trajectory"] == trajectory]
    cells = summarise(rs, ("variant", "design", "preset"))
    have = {r["variant"] for r in rs}
    body = []
    for v in KALMAN_ROWS if kind == "K" else LUENBERGER_ROWS:
        pv = Variant.parse(v)
        ours = paper_robot_variant(v)
        for variant in (v, str(pv.with_compensation("coulomb+do" if pv.do else "coulomb")), ours):
            if variant not in have:
                continue
            name = f"**{variant}**" if variant == ours else variant
            line = [f"{pv.n}-state", "YES" if pv.do else "NO", name]
            line += [cells.get((variant, d, p), Cell(())).text() for d, p, _ in ROBOT_COLUMNS]
            paper = PAPER_ROBOT[trajectory][v]
            line += [f"{paper[0]:.2f}", f"{paper[1]:.2f}"]
            body.append(line)
    header = [
        "states",
        "DO",
        "our variant",
        *(h for _, _, h in ROBOT_COLUMNS),
        "paper: nominal",
        "paper: ident.",
    ]
    return (
        _md_table(header, body)
        + "\n\nIn bold: our row for the paper's, with Eq. (27)'s Coulomb compensation at the "
        "encoder's velocity (the paper does not say whether its robot observers had one)."
    )


def table1_markdown(
    costs: Sequence[Any],
    note: str = "",
    exported: Mapping[str, Any] | None = None,
    missing: str = "not measured",
) -> str:
    """Table 1's "computational complexity" made quantitative: per variant the multiply-adds
    and the C nanoseconds of one observer (+ DO) tick (``flexobs.fmu.step_cost``) beside the
    paper's label, and the generated C library's (``flexobs export-c``, ``exported``: variant ->
    ``flexobs.export.cost.ExportCost``) MACs, median and largest step and that step's share of
    Ts; a variant without one says ``missing`` (e.g. no C compiler)."""
    exported = exported or {}
    body = []
    for c in costs:
        e = exported.get(c.variant)
        line = [
            f"{c.n}-state",
            PAPER_TABLE1.get(c.n, ""),
            c.variant,
            str(c.n_do or "-"),
            f"{c.mac_observer} + {c.mac_do} = {c.mac}",
            f"{c.ns_observer:.0f} + {c.ns_do:.0f} = {c.ns:.0f}",
            f"{100 * c.share_of_ts:.3f} %",
        ]
        if e is None:
            line += [missing] * 3
        else:
            line += [
                f"{e.mac:.0f}",
                f"{e.times.median:.0f} / {e.times.max:.0f}",
                f"{100 * e.share_of_ts:.3f} %",
            ]
        body.append(line)
    header = ["model", "paper (Table 1)", "variant", "n_do", "MAC obs + DO", "ns obs + DO", "of Ts"]
    header += ["export-c MAC", "export-c ns median / max", "export-c max of Ts"]
    return _md_table(header, body) + (f"\n\n{note}" if note else "")
