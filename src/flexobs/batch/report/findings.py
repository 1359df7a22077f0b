"""The paper's qualitative statements, checked on our sweeps: PASS or DIFFERS, with numbers."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.batch.report.tables import TABLE7_ORDER, summarise

__all__ = ["Finding", "simulation_findings", "robot_findings"]


# ------------------------------------------------------------------------------- findings


@dataclass(frozen=True)
class Finding:
    name: str
    passed: bool
    detail: str


def simulation_findings(rows: Sequence[Mapping[str, Any]]) -> list[Finding]:
    """The paper's Sec. 6 findings, checked on the simulation experiment's rows."""
    cells = summarise(rows, ("observer", "compensation"))
    out: list[Finding] = []
    by_seed = {
        (r["observer"], r["compensation"], r["seed"]): float(r["fit"])
        for r in rows
        if r["status"] == "ok" and r["fit"] is not None
    }
    details, ok = [], True
    for base in TABLE7_ORDER:
        a, b = cells.get((base, "none")), cells.get((base, "coulomb"))
        if a is None or b is None or not a.fits or not b.fits:
            ok = False
            details.append(f"{base}: missing")
            continue
        gain = b.mean - a.mean
        spread = max(a.std, b.std)  # the table's "±": sample std over the seeds
        paired = [
            by_seed[(base, "coulomb", sd)] - by_seed[(base, "none", sd)]
            for (bb, c, sd) in by_seed
            if bb == base and c == "none" and (base, "coulomb", sd) in by_seed
        ]
        room = 100.0 - a.mean > 0.1  # "where the fit leaves room"
        good = (gain > spread if room else gain > -spread) and bool(paired) and min(paired) > 0
        ok &= good
        details.append(
            f"{base} {a.mean:.2f} -> {b.mean:.2f} (+{gain:.2f}; std {spread:.2f}, "
            f"range {max(a.spread, b.spread):.2f}; every seed +{min(paired):.2f} or more)"
        )
    out.append(
        Finding(
            "Coulomb compensation improves every observer by more than the spread over seeds "
            "(sample std), and on every seed",
            ok,
            "; ".join(details),
        )
    )
    # the 6-state observers are best (in the compensated column, as in Table 7)
    for comp in ("coulomb", "none"):
        means = {b: cells[(b, comp)].mean for b in TABLE7_ORDER if cells.get((b, comp))}
        six = min(means.get("6L", -math.inf), means.get("6K", -math.inf))
        others = max(v for b, v in means.items() if not b.startswith("6"))
        out.append(
            Finding(
                f"the 6-state observers are best ({comp})",
                six > others,
                f"worst 6-state {six:.3f} vs best other {others:.3f}",
            )
        )
    refused = [
        r
        for r in rows
        if r["observer"][0] in "57" and "do" in r["compensation"].split("+")  # 5x/7x with DO
    ]
    good = bool(refused) and all(
        r["status"] == "failed"
        and r["error_type"] == "DesignError"
        and "infeasible" in (r["error"] or "")
        for r in refused
    )
    out.append(
        Finding(
            "the 5- and 7-state disturbance observers are refused",
            good,
            f"{sum(r['status'] == 'failed' for r in refused)}/{len(refused)} runs refused "
            "as infeasible designs",
        )
    )
    others_ok = [r for r in rows if r not in refused and r["status"] != "ok"]
    out.append(
        Finding(
            "every other run completed",
            not others_ok,
            f"{len(others_ok)} failed" + (f": {others_ok[0]['error']}" if others_ok else ""),
        )
    )
    return out


def robot_findings(rows: Sequence[Mapping[str, Any]]) -> list[Finding]:
    """Sec. 7's statements, checked (informative: our robot is not Comau's)."""
    out = []
    for traj in ("normal", "exciting"):
        rs = [r for r in rows if r["trajectory"] == traj]
        cells = summarise(rs, ("variant", "design", "preset"))
        better = []
        for v in sorted({r["variant"] for r in rs}):
            n = cells.get((v, "nominal", "simulation"))
            i = cells.get((v, "identified", "identified"))
            if n and i and n.fits and i.fits:
                better.append((v, i.mean > n.mean, n.mean, i.mean))
        out.append(
            Finding(
                f"{traj}: identified data better than nominal data (paper: 'always much better')",
                all(b for _, b, _, _ in better) and bool(better),
                ", ".join(f"{v} {n:.1f} -> {i:.1f}" for v, _, n, i in better),
            )
        )
    n_fit = summarise(rows, ("trajectory",))
    if ("normal",) in n_fit and ("exciting",) in n_fit:
        a, b = n_fit[("normal",)], n_fit[("exciting",)]
        med_a = float(np.median(a.fits)) if a.fits else math.nan
        med_b = float(np.median(b.fits)) if b.fits else math.nan
        out.append(
            Finding(
                "the normal trajectory gives higher fits than the exciting one (Remark 4)",
                med_a > med_b,
                f"median fit {med_a:.2f} (normal) vs {med_b:.2f} (exciting)",
            )
        )
    return out
