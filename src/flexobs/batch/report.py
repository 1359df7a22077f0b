"""``flexobs report``: the shipped experiments, the paper's figures and tables, one Markdown file.

It builds the native C FMUs if needed, runs ``experiments/simulation.toml`` (Sec. 6, Table 7)
and ``experiments/robot.toml`` (Sec. 7, Tables 10-13) as sweeps (their results tables live in
the output folder, so a second report reuses them), makes the figures:

* Figs. 2, 3: current -> motor-speed frequency response of the 6- and 5-state models;
* Figs. 7, 8: friction -> estimation-error response |Pv| of the 5-state model, and of the 4-
  and 6-state models before and after the disturbance observer;
* Figs. 13, 14: the 5-state Luenberger reconstruction of dq2 without and with the Coulomb
  compensation;
* Fig. 15: the DO's friction estimate (6-state Luenberger inside) against the true friction;
* Figs. 16-19: link-velocity reconstructions on the robot's normal trajectory, at a motion
  reversal, against the truth ("gyroscope") and a virtual sensor (the identified linear link
  model driven by the measured motor motion, Sec. 7);

and writes ``report.md`` with every table next to the paper's numbers and the paper's
qualitative findings checked on ours.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.constants import FIT_START, TS
from flexobs.errors import InputError

__all__ = [
    "PAPER_TABLE7",
    "PAPER_ROBOT",
    "Finding",
    "ReportResult",
    "make_report",
    "experiments_folder",
    "summarise",
    "simulation_findings",
    "robot_findings",
    "table7_markdown",
    "robot_markdown",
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

TABLE7_ORDER = ("4L", "6L", "6K", "5L", "5K", "7K")  # the paper's row order
COMPENSATIONS = ("none", "coulomb", "do", "coulomb+do")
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
    rows as labelled (DO yes/no) and, where the sweep has it, with the Coulomb model too."""
    from flexobs.model.variants import Variant

    rs = [r for r in rows if r["trajectory"] == trajectory]
    cells = summarise(rs, ("variant", "design", "preset"))
    have = {r["variant"] for r in rs}
    body = []
    for v in KALMAN_ROWS if kind == "K" else LUENBERGER_ROWS:
        pv = Variant.parse(v)
        for variant in (v, str(Variant(pv.n, pv.kind, True, pv.do))):
            if variant not in have:
                continue
            line = [f"{pv.n}-state", "YES" if pv.do else "NO", variant]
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
    return _md_table(header, body)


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


# -------------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _motor_speed_response(n: int, params, f: np.ndarray) -> np.ndarray:
    from flexobs.model.models import build_model

    m = build_model(n, params)
    e = np.zeros(n)
    e[m.dq2m_index] = 1.0
    s = 2j * np.pi * f
    return np.array([e @ np.linalg.solve(si * np.eye(n) - m.A, m.B) for si in s])


def _zeros_poles_hz(n: int, params) -> tuple[list[float], list[float]]:
    """Resonance (pole) and anti-resonance (zero) frequencies of current -> motor speed."""
    from scipy.signal import ss2zpk

    from flexobs.model.models import build_model

    m = build_model(n, params)
    e = np.zeros((1, n))
    e[0, m.dq2m_index] = 1.0
    with warnings.catch_warnings():  # scipy warns about the tiny leading coefficients
        warnings.simplefilter("ignore")
        z, p, _ = ss2zpk(m.A, m.B.reshape(-1, 1), e, np.zeros((1, 1)))

    def hz(r: np.ndarray) -> list[float]:
        return sorted({round(float(abs(x)) / (2 * np.pi), 1) for x in r if abs(x.imag) > 1.0})

    return hz(z), hz(p)


def fig_frequency_response(out: Path) -> tuple[Path, str]:
    from flexobs.model.params import NOMINAL

    plt = _plt()
    f = np.logspace(0, np.log10(300), 600)
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for col, (n, others) in enumerate(((6, ()), (5, (4, 7)))):
        for k in (n, *others):
            H = _motor_speed_response(k, NOMINAL, f)
            style = "-" if k == n else "--"
            axes[0, col].semilogx(f, 20 * np.log10(np.abs(H)), style, lw=1.2, label=f"{k}-state")
            axes[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(H))), style, lw=1.2)
        axes[0, col].set_title(f"Fig. {2 if n == 6 else 3}: {n}-state model, Iref2 -> dq2m")
        axes[0, col].legend(fontsize=8)
        axes[1, col].set_xlabel("frequency [Hz]")
    axes[0, 0].set_ylabel("|dq2m/Iref2| [dB (rad/s)/A]")
    axes[1, 0].set_ylabel("phase [deg]")
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    png = out / "fig02_03_frequency_response.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    z, p = _zeros_poles_hz(6, NOMINAL)
    note = (
        f"6-state model (nominal set): zeros at {', '.join(f'{v:g}' for v in z)} Hz, poles at "
        f"{', '.join(f'{v:g}' for v in p)} Hz (DESIGN: zero 17.8, pole 22.0, zero 29.9, "
        "pole 40.6 Hz); the 4-, 5- and 7-state models have the single-resonance shape of Fig. 3."
    )
    return png, note


def _do_response(d, z: np.ndarray) -> np.ndarray:
    do = d.disturbance
    return np.array(
        [do.C @ np.linalg.solve(zz * np.eye(do.n_do) - do.A, do.B) for zz in np.atleast_1d(z)]
    )


def fig_friction_error(out: Path) -> tuple[Path, str]:
    from flexobs.design import design_observer
    from flexobs.design.disturbance import loop_gain_pv
    from flexobs.model.params import NOMINAL

    plt = _plt()
    f = np.logspace(-1, np.log10(0.45 / TS), 600)
    z = np.exp(2j * np.pi * f * TS)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    notes = []
    d5 = design_observer("5L", NOMINAL)
    Pv5 = loop_gain_pv(d5.dm, d5.L, z)
    axes[0].loglog(f, np.abs(Pv5), lw=1.2, label="|Pv|, no DO possible")
    axes[0].set_title("Fig. 7: 5-state Luenberger, d -> e")
    notes.append(f"5L: |Pv| at 0.1 Hz = {abs(Pv5[0]):.2e} (a zero at z = 1: slope +1)")
    for ax, base in zip(axes[1:], ("4L", "6L"), strict=True):
        d = design_observer(base + "+do", NOMINAL)
        Pv = loop_gain_pv(d.dm, d.L, z)
        Do = _do_response(d, z)
        after = Pv / (1.0 + Pv * Do)
        ax.loglog(f, np.abs(Pv), lw=1.2, label="before the DO: |Pv|")
        ax.loglog(f, np.abs(after), lw=1.2, label="after: |Pv / (1 + Pv Do)|")
        ax.set_title(f"Fig. 8{'' if base == '4L' else ' (6-state)'}: {base}, d -> e")
        k = int(np.argmax(np.abs(after / Pv)))
        notes.append(
            f"{base}: Pv(1) = {d.disturbance.Pv1:.3g} rad/A; with the DO the error response "
            f"falls to {abs(after[0] / Pv[0]):.1e} of its value at 0.1 Hz; peak sensitivity "
            f"|1/(1 + Pv Do)| = {abs(after[k] / Pv[k]):.2f} at {f[k]:.0f} Hz"
        )
    for ax in axes:
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("|e/d| [rad/A]")
    fig.tight_layout()
    png = out / "fig07_08_friction_error.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png, "; ".join(notes) + "."


def _window(t: np.ndarray, sig: np.ndarray, width: float, t_min: float = 0.3) -> slice:
    """A window of ``width`` s around the motion reversal with the largest |d sig/dt|."""
    k0 = int(np.searchsorted(t, t_min))
    s = np.sign(sig[k0:])
    flips = np.flatnonzero(np.diff(s) != 0) + k0
    if flips.size == 0:
        c = len(t) // 2
    else:
        acc = np.abs(np.gradient(sig, t))
        c = int(flips[np.argmax(acc[flips])])
    half = int(width / 2 / (t[1] - t[0]))
    a = max(0, c - half)
    return slice(a, min(len(t), a + 2 * half))


def fig_coulomb(out: Path, ssp: Path, stop_time: float) -> tuple[Path, str]:
    from flexobs.ssp.simulation import simulate_ssp

    plt = _plt()
    res = {
        v: simulate_ssp(ssp, variant=v, excitation="slow", stop_time=stop_time, progress=False)
        for v in ("5L", "5L+coulomb")
    }
    s = res["5L"].signals
    w = _window(s["time"], s["dq2m"], 0.5)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for ax, (v, r), title in zip(
        axes, res.items(), ("Fig. 13: without compensation", "Fig. 14: with Coulomb"), strict=True
    ):
        sg = r.signals
        ax.plot(sg["time"][w], sg["dq2"][w], lw=1.4, label="dq2 (truth)")
        ax.plot(sg["time"][w], sg["dq2_hat"][w], "--", lw=1.2, label=f"{v} (fit {r.fit:.2f} %)")
        ax.set_title(f"{title}: 5-state Luenberger, slow profile (stops and reversals)")
        ax.set_ylabel("rad/s")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    png = out / "fig13_14_coulomb.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    k0 = int(round(FIT_START / TS))
    peaks = {
        v: float(np.max(np.abs(r.signals["dq2"][k0:] - r.signals["dq2_hat"][k0:])))
        for v, r in res.items()
    }
    note = (
        f"slow excitation, {stop_time:g} s: fit {res['5L'].fit:.2f} % -> "
        f"{res['5L+coulomb'].fit:.2f} %, peak |dq2 - dq2_hat| {peaks['5L']:.4f} -> "
        f"{peaks['5L+coulomb']:.4f} rad/s"
    )
    return png, note


def fig_do_friction(out: Path, ssp: Path, stop_time: float) -> tuple[Path, str]:
    from flexobs.model.params import NOMINAL
    from flexobs.ssp.simulation import simulate_ssp

    plt = _plt()
    r = simulate_ssp(ssp, variant="6L+do", excitation="slow", stop_time=stop_time, progress=False)
    s = r.signals
    t = s["time"]
    truth = -(s["tau_f"] - NOMINAL.beta_m22 * s["dq2m"])
    est = NOMINAL.Kt2 * s["d_hat"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6))
    axes[0].plot(t, truth, lw=1.2, label="-(tau_f - beta_m22 dq2m) (true nonlinear friction)")
    axes[0].plot(t, est, "--", lw=1.2, label="Kt2 d_hat (DO estimate)")
    axes[0].set_title("Fig. 15: friction estimate of the DO, 6-state Luenberger inside, slow")
    w = _window(t, s["dq2m"], 0.4)
    axes[1].plot(t[w], truth[w], lw=1.2)
    axes[1].plot(t[w], est[w], "--", lw=1.2)
    axes[1].set_title("detail at a reversal: the DO follows at ~10 Hz (its dominant pole)")
    for ax in axes:
        ax.set_ylabel("N m")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    png = out / "fig15_do_friction.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    k0 = int(round(FIT_START / TS))
    rmse = float(np.sqrt(np.mean((truth[k0:] - est[k0:]) ** 2)))
    note = (
        f"6L+do, slow excitation: rms of the true nonlinear friction "
        f"{float(np.sqrt(np.mean(truth[k0:] ** 2))):.3f} N m, rms error of Kt2 d_hat "
        f"{rmse:.3f} N m; fit of dq2 {r.fit:.2f} %"
    )
    return png, note


def virtual_sensor(params, q2m: np.ndarray, Ts: float = TS) -> np.ndarray:
    """The "virtual sensor" of Sec. 7: the identified linear link model (6-state model's link
    rows: links 2 and 3, joint spring and damper, no friction nonlinearity, no gravity)
    driven by the measured motor position and its backward-difference velocity."""
    from scipy.signal import cont2discrete

    from flexobs.model.models import build_model

    A6 = build_model(6, params).A
    link = [0, 1, 3, 4]  # dq2, dq3, q2, q3
    motor = [2, 5]  # dq2m, q2m
    A = A6[np.ix_(link, link)]
    B = A6[np.ix_(link, motor)]
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 2))), Ts, method="zoh")
    dq2m = np.concatenate([[0.0], np.diff(q2m) / Ts])
    x = np.zeros(4)
    out = np.zeros(len(q2m))
    for k in range(len(q2m)):
        out[k] = x[0]
        x = Ad @ x + Bd @ np.array([dq2m[k], q2m[k]])
    return out


def fig_robot(out: Path, ssp: Path, spec) -> tuple[list[Path], str]:
    """Figs. 16-19 on the robot's normal trajectory (seed 0)."""
    from flexobs.batch.trajectory import trajectory_iref2
    from flexobs.model.params import get_params
    from flexobs.ssp.simulation import simulate_ssp

    plt = _plt()
    want = {
        "6L+do/nominal": ("6L+do", "nominal", "simulation"),
        "6K+do/nominal": ("6K+do", "nominal", "simulation"),
        "6K+do/identified": ("6K+do", "identified", "identified"),
        "6K+coulomb+do/identified": ("6K+coulomb+do", "identified", "identified"),
    }
    seed0 = min(x.inputs["seed"] for x in spec.runs)
    runs = {}
    for name, (v, d, p) in want.items():
        cand = [
            r
            for r in spec.runs
            if r.inputs["trajectory"] == "normal"
            and r.inputs["seed"] == seed0
            and r.inputs["design"] == d
            and r.inputs["preset"] == p
            and r.variant == v
        ]
        if cand:
            runs[name] = cand[0]
    if not runs:
        raise InputError("the robot spec has no normal-trajectory runs for Figs. 16-19")
    first = next(iter(runs.values()))
    iref2 = trajectory_iref2(first)
    res = {n: simulate_ssp(ssp, **r.simulate_kwargs(iref2)) for n, r in runs.items()}
    s0 = next(iter(res.values())).signals
    t, dq2 = s0["time"], s0["dq2"]
    vs = virtual_sensor(get_params(first.inputs["params"]), s0["q2m"])
    k0 = int(round(FIT_START / TS))
    pngs = []
    # Fig. 16: the whole trajectory
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(t[k0:], dq2[k0:], lw=1.2, label="dq2 (truth: the gyroscope)")
    ax.plot(t[k0:], vs[k0:], lw=1.0, label="virtual sensor (identified linear link model)")
    key16 = "6K+do/nominal" if "6K+do/nominal" in res else next(iter(res))
    r16 = res[key16]
    ax.plot(
        t[k0:], r16.signals["dq2_hat"][k0:], "--", lw=1.0, label=f"{key16} (fit {r16.fit:.2f} %)"
    )
    ax.set_title("Fig. 16: link-2 velocity, robot, normal trajectory")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rad/s")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    pngs.append(out / "fig16_robot_normal.png")
    fig.savefig(pngs[-1], dpi=100)
    plt.close(fig)
    w = _window(t, s0["dq2"], 0.6)
    for num, key, title in (
        (17, "6L+do/nominal", "6-state Luenberger + DO, simulation gains (nominal data)"),
        (18, "6K+do/nominal", "6-state Kalman + DO, simulation gains (nominal data)"),
    ):
        if key not in res:
            continue
        r = res[key]
        fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
        for ax, (ref, rname) in zip(
            axes, ((vs, "virtual sensor"), (dq2, "truth (gyroscope)")), strict=True
        ):
            ax.plot(t[w], ref[w], lw=1.3, label=rname)
            ax.plot(t[w], r.signals["dq2_hat"][w], "--", lw=1.2, label=f"{key} (fit {r.fit:.2f} %)")
            ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axes[0].set_ylabel("rad/s")
        fig.suptitle(f"Fig. {num}: {title}, at a motion reversal", fontsize=10)
        fig.tight_layout()
        pngs.append(out / f"fig{num}_robot_{key.split('/')[0].replace('+', '_')}.png")
        fig.savefig(pngs[-1], dpi=100)
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t[w], dq2[w], lw=1.3, label="truth (gyroscope)")
    for key in ("6K+do/identified", "6K+coulomb+do/identified"):
        if key in res:
            r = res[key]
            ax.plot(t[w], r.signals["dq2_hat"][w], "--", lw=1.2, label=f"{key} (fit {r.fit:.2f} %)")
    ax.set_title("Fig. 19: 6-state Kalman, identified data (Table 9 G: more correction)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rad/s")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    pngs.append(out / "fig19_robot_6K_identified.png")
    fig.savefig(pngs[-1], dpi=100)
    plt.close(fig)
    fit_vs = _fit(dq2[k0:], vs[k0:])
    note = (
        f"normal trajectory, seed {first.inputs['seed']}, {first.inputs['stop_time']:g} s: "
        f"virtual sensor fit {fit_vs:.2f} % against the truth (it has no link friction, so it "
        "rings where the robot is damped); "
        + ", ".join(f"{k} {r.fit:.2f} %" for k, r in res.items())
    )
    return pngs, note


def _fit(y: np.ndarray, yh: np.ndarray) -> float:
    from flexobs.model.metrics import fit_percent

    return fit_percent(y, yh)


# --------------------------------------------------------------------------------- report


@dataclass
class ReportResult:
    markdown: Path
    figures: list[Path]
    outcomes: dict[str, Any]
    findings: dict[str, list[Finding]] = field(default_factory=dict)
    seconds: float = 0.0


def _findings_md(findings: Sequence[Finding]) -> str:
    return "\n".join(
        f"- {'PASS' if f.passed else 'DIFFERS'}: {f.name} — {f.detail}" for f in findings
    )


def make_report(
    out: str | os.PathLike[str] = "report",
    *,
    quick: bool = False,
    workers: int = 2,
    scheduler: str | None = None,
    build_dir: str | os.PathLike[str] = "build",
    build: bool = True,
    fresh: bool = False,
    progress: bool | None = None,
    experiments_dir: str | os.PathLike[str] | None = None,
    engine: str = "python",
) -> ReportResult:
    """Run the experiments (resumable), make the figures, write ``out/report.md``.
    ``engine``: the master's tick loop of the sweeps (:func:`flexobs.batch.runner.run_sweep`)."""
    from flexobs.batch.runner import cluster_client, resolve_ssp, run_sweep
    from flexobs.batch.spec import load_spec

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if build:
        from flexobs.ssp.product import build_all

        build_all(build_dir, pythonfmu=False)
    folder = Path(experiments_dir) if experiments_dir is not None else experiments_folder()
    specs = {}
    for name in ("simulation", "robot"):
        path = folder / f"{name}.toml"
        if not path.is_file():
            raise InputError(f"{path}: no such experiment spec")
        specs[name] = load_spec(path, quick=quick)
    suffix = "-quick" if quick else ""
    tables = {name: out / f"{name}{suffix}.parquet" for name in specs}
    for table in tables.values():
        if fresh and table.exists():
            table.unlink()
    outcomes = {}
    with contextlib.ExitStack() as stack:
        client = None
        if workers > 0 or scheduler is not None:  # one cluster for both sweeps
            client = stack.enter_context(cluster_client(workers, scheduler))
        for name, spec in specs.items():
            outcomes[name] = run_sweep(
                spec,
                tables[name],
                workers=workers,
                scheduler=scheduler,
                build_dir=build_dir,
                progress=progress,
                client=client,
                engine=engine,
            )
    ssp = resolve_ssp(specs["simulation"].ssp, build_dir)
    fig_dir = out / "figures"
    if fig_dir.exists():
        shutil.rmtree(fig_dir)
    fig_dir.mkdir()
    stop = float(specs["simulation"].runs[0].inputs["stop_time"])
    figures: list[tuple[Path, str, str]] = []
    png, note = fig_frequency_response(fig_dir)
    figures.append((png, "Figs. 2 and 3: current -> motor speed", note))
    png, note = fig_friction_error(fig_dir)
    figures.append((png, "Figs. 7 and 8: friction -> estimation error, before/after the DO", note))
    png, note = fig_coulomb(fig_dir, ssp, stop)
    figures.append((png, "Figs. 13 and 14: 5-state Luenberger without/with Coulomb", note))
    png, note = fig_do_friction(fig_dir, ssp, stop)
    figures.append((png, "Fig. 15: the DO's friction estimate", note))
    pngs, note = fig_robot(fig_dir, resolve_ssp(specs["robot"].ssp, build_dir), specs["robot"])
    for i, p in enumerate(pngs):
        title = "Figs. 16-19: robot, link velocity at a motion reversal" if i == 0 else ""
        figures.append((p, title, note if i == len(pngs) - 1 else ""))

    sim_rows = outcomes["simulation"].rows
    rob_rows = outcomes["robot"].rows
    findings = {
        "simulation": simulation_findings(sim_rows),
        "robot": robot_findings(rob_rows),
    }
    md = _markdown(specs, outcomes, figures, findings, out, quick, time.perf_counter() - t0)
    path = out / "report.md"
    path.write_text(md)
    return ReportResult(
        path, [p for p, _, _ in figures], outcomes, findings, time.perf_counter() - t0
    )


def _markdown(specs, outcomes, figures, findings, out: Path, quick: bool, seconds: float) -> str:
    sim, rob = specs["simulation"], specs["robot"]
    so, ro = outcomes["simulation"], outcomes["robot"]
    s0 = sim.runs[0].inputs
    r0 = rob.runs[0].inputs
    lines = [
        "# flexobs report" + (" (quick)" if quick else ""),
        "",
        "Generated by `flexobs report"
        + (" --quick" if quick else "")
        + "`. Every run is one SSP co-simulation of the native C FMUs through our master; "
        "the numbers are ours (an illustrative plant, not Comau's robot) next to the paper's.",
        "",
        f"- simulation: {len(so.rows)} runs ({s0['stop_time']:g} s each, seeds "
        f"{sorted({r.inputs['seed'] for r in sim.runs})}), {so.executed} run now, {so.skipped} "
        f"reused from `{so.results.name}`, {so.wall_seconds:.1f} s",
        f"- robot: {len(ro.rows)} runs ({r0['stop_time']:g} s each, seeds "
        f"{sorted({r.inputs['seed'] for r in rob.runs})}), {ro.executed} run now, {ro.skipped} "
        f"reused from `{ro.results.name}`, {ro.wall_seconds:.1f} s",
        f"- workers: {so.scheduler or so.workers}; report total {seconds:.1f} s",
        "",
        "## Simulation (paper Sec. 6): Table 7",
        "",
        sim.title,
        "",
        table7_markdown(so.rows),
        "",
        "Paper's findings, checked:",
        "",
        _findings_md(findings["simulation"]),
        "",
        "## Robot (paper Sec. 7): Tables 10-13",
        "",
        rob.title + ". Plant: the identified set with Stribeck + viscous + Coulomb motor "
        "friction, link Coulomb friction, gravity, 18-bit encoder with noise; the observers "
        "predict gravity with the model identified by Sec. 5.3 on this robot. Trajectories: a "
        "PD position loop with gravity feed-forward (see experiments/robot.toml for why).",
        "",
    ]
    for traj, (tk, tl) in (("normal", ("10", "11")), ("exciting", ("12", "13"))):
        lines += [
            f"### Table {tk} analogue (Kalman), {traj} trajectory",
            "",
            robot_markdown(ro.rows, traj, "K"),
            "",
            f"### Table {tl} analogue (Luenberger), {traj} trajectory",
            "",
            robot_markdown(ro.rows, traj, "L"),
            "",
        ]
    lines += [
        "Paper's statements, checked:",
        "",
        _findings_md(findings["robot"]),
        "",
        "## Figures",
        "",
    ]
    for png, title, note in figures:
        rel = png.relative_to(out)
        if title:
            lines += [f"### {title}", ""]
        lines += [f"![{png.stem}]({rel.as_posix()})", ""]
        if note:
            lines += [note, ""]
    failed = [r for r in (*so.rows, *ro.rows) if r["status"] != "ok"]
    lines += [
        "## Failed runs",
        "",
        f"{len(failed)} runs did not complete" + (":" if failed else "."),
        "",
    ]
    reasons: dict[str, list[str]] = {}
    for r in failed:
        reasons.setdefault((r["error"] or "").split(" (")[0], []).append(r["variant"])
    for msg, vs in reasons.items():
        lines.append(f"- {len(vs)} x `{msg}` ({', '.join(sorted(set(vs)))})")
    return "\n".join(lines) + "\n"
