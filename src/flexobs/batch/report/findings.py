"""The paper's qualitative statements, checked on our sweeps: PASS or DIFFERS, with numbers."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexobs.batch.report.tables import TABLE7_ORDER, summarise

__all__ = ["Finding", "findings_md", "simulation_findings", "robot_findings", "cost_findings"]


# ------------------------------------------------------------------------------- findings


@dataclass(frozen=True)
class Finding:
    name: str
    passed: bool
    detail: str


def findings_md(findings: Sequence[Finding]) -> str:
    """The findings as a Markdown list, one line each: PASS or DIFFERS, name, numbers."""
    return "\n".join(
        f"- {'PASS' if f.passed else 'DIFFERS'}: {f.name} — {f.detail}" for f in findings
    )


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


#: the fit every row the paper reports must reach (issue 17; the paper's lowest is 89.4 %)
ROBOT_FIT_MIN = 80.0


def robot_findings(
    rows: Sequence[Mapping[str, Any]], runs: Mapping[str, Any] | None = None
) -> list[Finding]:
    """Sec. 7's statements, checked (informative: our robot is not Comau's). ``runs``: the
    sweep's Run objects by key; with them, a statement that differs says why, with numbers
    (``diagnosis``)."""
    from flexobs.batch.report.diagnosis import design_contrast, unmodelled_reason
    from flexobs.batch.report.tables import PAPER_ROBOT, paper_robot_variant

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
        detail = ", ".join(f"{v} {n:.1f} -> {i:.1f}" for v, _, n, i in better)
        worse = [v for v, b, _, _ in better if not b]
        if worse and runs is not None:
            why = []
            for v in worse:
                pair = [_first_run(rs, runs, v, d, p) for d, p in _PAPER_COLUMNS]
                if None not in pair:
                    why.append(f"{v}: {design_contrast(*pair)}")
            if why:
                detail += ". Why: " + "; ".join(why)
        out.append(
            Finding(
                f"{traj}: identified data better than nominal data (paper: 'always much better')",
                not worse and bool(better),
                detail,
            )
        )
    ours = {t: {paper_robot_variant(v) for v in labels} for t, labels in PAPER_ROBOT.items()}
    paper_rows = [
        r
        for r in rows
        if r["variant"] in ours.get(r["trajectory"], set())
        and (r["design"], r["preset"]) in _PAPER_COLUMNS
    ]
    if paper_rows:
        low = [r for r in paper_rows if r["status"] != "ok" or float(r["fit"]) < ROBOT_FIT_MIN]
        fits = [float(r["fit"]) for r in paper_rows if r["status"] == "ok"]
        lowest = min(fits, default=math.nan)
        detail = f"{len(paper_rows) - len(low)} of {len(paper_rows)} runs; lowest {lowest:.1f} %"
        if low:
            why = []
            for r in low:
                label = (
                    f"{r['variant']} {'identified' if r['design'] == 'identified' else 'nominal'}"
                    f" data, {r['trajectory']}, seed {r['seed']}"
                )
                if r["status"] != "ok":
                    why.append(f"{label}: {r['error']}")
                elif runs is not None and r["key"] in runs:
                    why.append(unmodelled_reason(runs[r["key"]]).sentence(label))
                else:
                    why.append(f"{label}: {float(r['fit']):.1f} %")
            detail += ". Below: " + "; ".join(why)
        out.append(
            Finding(
                f"every row the paper reports is computed and fits >= {ROBOT_FIT_MIN:g} % "
                "(the paper's lowest: 89.36 %; our rows with Eq. (27) at the encoder's velocity)",
                not low,
                detail,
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


#: the paper's two design columns: (design set, gain preset)
_PAPER_COLUMNS = (("nominal", "simulation"), ("identified", "identified"))


def _first_run(
    rows: Sequence[Mapping[str, Any]],
    runs: Mapping[str, Any],
    variant: str,
    design: str,
    preset: str,
) -> Any:
    """The Run of the first seed's row of (variant, design, preset), or None."""
    for r in sorted(rows, key=lambda r: r["seed"]):
        if (r["variant"], r["design"], r["preset"]) == (variant, design, preset) and r[
            "key"
        ] in runs:
            return runs[r["key"]]
    return None


def cost_findings(costs: Sequence[Any]) -> list[Finding]:
    """Table 1's complexity labels, checked on the measured costs (``flexobs.fmu.step_cost``)."""
    base = {c.variant: c for c in costs if "+" not in c.variant}
    low = [c for c in base.values() if c.n in (4, 5)]
    high = [c for c in base.values() if c.n in (6, 7)]
    out = []
    if low and high:
        a = max(low, key=lambda c: c.mac)
        b = min(high, key=lambda c: c.mac)
        out.append(
            Finding(
                "the 4- and 5-state observers cost less than the 6- and 7-state ones "
                "(Table 1: 'Low' vs 'Higher')",
                a.mac < b.mac,
                f"most of the low: {a.variant} {a.mac} MAC ({a.ns:.0f} ns); least of the high: "
                f"{b.variant} {b.mac} MAC ({b.ns:.0f} ns), per tick without compensation",
            )
        )
    if costs:
        worst = max(costs, key=lambda c: c.ns)
        out.append(
            Finding(
                "every observer is cheap for a robot controller (Table 1: 'still fully "
                "reasonable/cheap'): under 1 % of the 400 us tick",
                worst.share_of_ts < 0.01,
                f"the costliest, {worst.variant}: {worst.mac} MAC, {worst.ns:.0f} ns = "
                f"{100 * worst.share_of_ts:.3f} % of Ts",
            )
        )
    return out
