"""The report's two-axis section (issue 18, item 3; the paper's future work 1): with axis 3
sweeping, the fit of dq2 for the observer designed at q0 ("fixed") against the LPV observer
re-scheduled every 10 ms ("lpv"), for 4L, 6L and 6K with Coulomb compensation, seeds 0-2; the
fit per band of |q3 - q0| (does the fixed design degrade as q3 moves away, does the LPV design
hold its one-axis fit?); and the figure of dq2 against both estimates while q3 moves.

The disturbance observer is not scheduled: the one designed at q0 closes the loop around the
LPV observer ("lpv+do"). Why that suffices: the Luenberger pole rule puts the inner observer's
poles at the same places at every q3 (they differ by < 1e-9 over the grid), so the DO's
cancellation of them holds everywhere, and only the d_hat -> e gain Pv(1) moves with M22(q3)
(up to +13 % for 6L, -22..+40 % for 4L over +-70 deg), which the integral action absorbs; for
the Kalman 6K the poles move by up to 0.016 in z and Pv(1) by < 0.05 %. The check is measured,
not assumed: the +do variant's LPV fit against its one-axis fit (``two_axis_findings``).

The report's traces come from :func:`ssp_traces`: co-simulations of the two-axis .ssp's C FMUs
through our master (the Plant with axis 3 moving, the Excitation's axis-3 sweep, the LPV
Observer on its `schedule` clock); :func:`reference_traces` gives the same runs from the numpy
reference (``TwoAxisPlant``, ``run_observer`` / ``run_lpv_observer``), to the bit
(tests/test_report_two_axis.py). Everything else here works on traces wherever they came from.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.batch.report.findings import Finding, findings_md
from flexobs.batch.report.tables import _md_table
from flexobs.constants import FIT_START, TS
from flexobs.model.metrics import fit_percent

__all__ = [
    "TWO_AXIS_VARIANTS",
    "BANDS_DEG",
    "Trace",
    "reference_traces",
    "ssp_traces",
    "band_fits",
    "two_axis_markdown",
    "two_axis_findings",
    "fig_two_axis",
]

#: the issue's variants: Coulomb compensation on (the one-axis scenario's best friction handling)
TWO_AXIS_VARIANTS = ("4L+coulomb", "6L+coulomb", "6K+coulomb")
#: the designs compared on the two-axis run: today's q0 design (its 6-state model's motor 3
#: braked), the q0 design with the link-3 spring anchored at the measured q3m (what is left is
#: M(q3) alone), the LPV design
DESIGNS = ("fixed", "fixed+q3m", "lpv")
#: bands of |q3 - q0| [deg]: near the design pose, halfway, far
BANDS_DEG = (0.0, 20.0, 40.0, 90.0)
#: the +do runs: the variant with its DO on the one-axis run, the LPV observer with the q0 DO
DO_DESIGNS = ("one-axis+do", "lpv+do")
#: "holds its one-axis fit within a point" (the issue's expected result)
HOLD_POINTS = 1.0


@dataclass(frozen=True)
class Trace:
    """One observer run at the ticks: time [s], the truth dq2 and its estimate [rad/s], the link-3
    angle q3 relative to q0 [rad] (zeros on the one-axis run)."""

    t: np.ndarray
    dq2: np.ndarray
    dq2_hat: np.ndarray
    q3: np.ndarray

    def fit(self) -> float:
        """Fit % after FIT_START (Sec. 6.2)."""
        k0 = int(round(FIT_START / TS))
        return fit_percent(self.dq2[k0:], self.dq2_hat[k0:])


#: (variant, design, seed) -> Trace; design "one-axis" is the same observer on today's scenario
Traces = Mapping[tuple[str, str, int], Trace]


def reference_traces(
    variants: Sequence[str] = TWO_AXIS_VARIANTS,
    seeds: Sequence[int] = (0, 1, 2),
    stop_time: float = 4.0,
) -> dict[tuple[str, str, int], Trace]:
    """The numpy reference's runs: per seed the one-axis plant and the two-axis plant under the
    same multisine (seed s) and, on the latter, the axis-3 sweep (seed s); per variant the q0
    design on both and the LPV design (linear tables) on the two-axis run. Nominal parameters."""
    from flexobs.design import design_observer
    from flexobs.design.lpv import design_lpv
    from flexobs.model.params import NOMINAL
    from flexobs.reference import Excitation, ExcitationConfig, Plant, run_observer, run_plant
    from flexobs.reference.lpv_observer import LPVObserver
    from flexobs.reference.two_axis_runs import run_lpv_observer

    fixed = {v: design_observer(v, NOMINAL) for v in variants}
    with_do = {v: design_observer(f"{v}+do", NOMINAL) for v in variants}
    anchored = {v: design_lpv(v, NOMINAL, scheduled=False) for v in variants}
    lpv = {v: design_lpv(v, NOMINAL) for v in variants}
    out: dict[tuple[str, str, int], Trace] = {}
    for seed in seeds:
        one = run_plant(
            Plant(NOMINAL), stop_time=stop_time, excitation=Excitation(ExcitationConfig(seed=seed))
        )
        two = _two_axis_run(seed, stop_time)
        zeros = np.zeros_like(one.t)
        for v in variants:
            r1 = run_observer(fixed[v], one.Iref2, one.q2m)
            out[v, "one-axis", seed] = Trace(one.t, one.dq2, r1.dq2_hat, zeros)
            r1 = run_observer(with_do[v], one.Iref2, one.q2m)
            out[v, "one-axis+do", seed] = Trace(one.t, one.dq2, r1.dq2_hat, zeros)
            rf = run_observer(fixed[v], two.Iref2, two.q2m)
            out[v, "fixed", seed] = Trace(two.t, two.dq2, rf.dq2_hat, two.q3)
            for d, design in (("fixed+q3m", anchored[v]), ("lpv", lpv[v])):
                r = run_lpv_observer(LPVObserver(design, "linear"), two.Iref2, two.q2m, two.q3m)
                out[v, d, seed] = Trace(two.t, two.dq2, r.dq2_hat, two.q3)
            r = run_lpv_observer(
                LPVObserver(lpv[v], "linear"),
                two.Iref2,
                two.q2m,
                two.q3m,
                with_do[v].disturbance,
            )
            out[v, "lpv+do", seed] = Trace(two.t, two.dq2, r.dq2_hat, two.q3)
    return out


def _two_axis_run(seed: int, stop_time: float) -> Any:
    """The reference's two-axis run of the scenario: nominal plant with axis 3 moving, the
    multisine (seed s) on axis 2, the axis-3 sweep (seed s)."""
    from flexobs.model.params import NOMINAL
    from flexobs.reference import Excitation, ExcitationConfig
    from flexobs.reference.axis3_sweep import Axis3SweepConfig
    from flexobs.reference.two_axis_plant import TwoAxisPlant
    from flexobs.reference.two_axis_runs import run_two_axis_plant

    return run_two_axis_plant(
        TwoAxisPlant(NOMINAL, axis3_moving=True),
        stop_time=stop_time,
        excitation=Excitation(ExcitationConfig(seed=seed), axis3=Axis3SweepConfig(seed=seed)),
    )


def ssp_traces(
    ssp: str | Path,
    variants: Sequence[str] = TWO_AXIS_VARIANTS,
    seeds: Sequence[int] = (0, 1, 2),
    stop_time: float = 4.0,
    engine: str = "native",
    design_options: Mapping[str, Any] | None = None,
) -> dict[tuple[str, str, int], Trace]:
    """:func:`reference_traces`' runs as co-simulations of ``ssp`` (any flexobs .ssp: the
    one-axis runs bind ``nominal``/``multisine``, the two-axis runs ``two-axis`` for the Plant
    and the Excitation) through our master; the q0 design with the q3m anchor is the +lpv
    variant with the fixed design's tables (``design_lpv(..., scheduled=False)``).
    ``design_options`` (``simulate_ssp``'s): None runs the designs the .ssp ships; any options
    design every observer here, in this process (as the reference does)."""
    from flexobs.design.fmu_parameters import lpv_observer_parameters
    from flexobs.design.lpv import design_lpv
    from flexobs.model.params import NOMINAL
    from flexobs.ssp.simulation import LoadedSystem, simulate_ssp

    system = LoadedSystem(ssp)
    out: dict[tuple[str, str, int], Trace] = {}
    try:
        for v in variants:
            anchored = lpv_observer_parameters(design_lpv(v, NOMINAL, scheduled=False))
            runs = {
                "one-axis": (v, "nominal", None),
                "one-axis+do": (f"{v}+do", "nominal", None),
                "fixed": (v, "two-axis", None),
                "fixed+q3m": (f"{v}+lpv", "two-axis", anchored),
                "lpv": (f"{v}+lpv", "two-axis", None),
                "lpv+do": (f"{v}+do+lpv", "two-axis", None),
            }
            for seed in seeds:
                for d, (variant, plant, tables) in runs.items():
                    r = simulate_ssp(
                        system,
                        variant=variant,
                        params=plant,
                        excitation="multisine" if plant == "nominal" else "two-axis",
                        seed=seed,
                        stop_time=stop_time,
                        observer_overrides=tables,
                        engine=engine,
                        extra_signals=("Plant.q3",),
                        design_options=design_options,
                    )
                    sig = r.signals
                    q3 = sig["Plant.q3"] if plant == "two-axis" else np.zeros_like(sig["time"])
                    out[v, d, seed] = Trace(sig["time"], sig["dq2"], sig["dq2_hat"], q3)
    finally:
        system.close()
    return out


def band_fits(trace: Trace, bands_deg: Sequence[float] = BANDS_DEG) -> list[float]:
    """Fit % over the ticks after FIT_START whose |q3 - q0| lies in each band [lo, hi) deg;
    NaN for a band with fewer than 2 ticks."""
    k0 = int(round(FIT_START / TS))
    a = np.degrees(np.abs(trace.q3[k0:]))
    y, yh = trace.dq2[k0:], trace.dq2_hat[k0:]
    out = []
    for lo, hi in zip(bands_deg[:-1], bands_deg[1:], strict=True):
        m = (a >= lo) & (a < hi)
        out.append(fit_percent(y[m], yh[m]) if m.sum() >= 2 else float("nan"))
    return out


def _seeds(traces: Traces) -> list[int]:
    return sorted({s for _, _, s in traces})


def _variants(traces: Traces) -> list[str]:
    return [v for v in dict.fromkeys(v for v, _, _ in traces)]


def _mean_fit(traces: Traces, v: str, d: str) -> float:
    return float(np.mean([traces[v, d, s].fit() for s in _seeds(traces)]))


def _mean_bands(traces: Traces, v: str, d: str) -> np.ndarray:
    return np.nanmean([band_fits(traces[v, d, s]) for s in _seeds(traces)], axis=0)


def two_axis_markdown(traces: Traces, note: str = "") -> str:
    """The table of item 3: per variant and seed the one-axis fit, the fixed and the LPV fit on
    the two-axis run; then the fits per |q3 - q0| band, means over the seeds."""
    body = []
    for v in _variants(traces):
        for s in _seeds(traces):
            one, fx, fa, lp, od, ld = (
                traces[v, d, s].fit() for d in ("one-axis", *DESIGNS, *DO_DESIGNS)
            )
            body.append(
                [v, str(s), *(f"{x:.2f}" for x in (one, fx, fa, lp)), f"{lp - one:+.2f}",
                 f"{od:.2f}", f"{ld:.2f}"]
            )  # fmt: skip
    head = ["variant", "seed", "one-axis (axis 3 braked)", "fixed q0 design", "fixed + q3m",
            "LPV", "LPV - one-axis", "one-axis +do", "LPV + q0 DO"]  # fmt: skip
    bands = [f"{lo:g}-{hi:g} deg" for lo, hi in zip(BANDS_DEG[:-1], BANDS_DEG[1:], strict=True)]
    band_rows = []
    for v in _variants(traces):
        for d in DESIGNS:
            band_rows.append([v, d, *(f"{x:.2f}" for x in _mean_bands(traces, v, d))])
    parts = [
        _md_table(head, body),
        "",
        "Fit % of dq2 after 0.2 s. Fit per band of |q3 - q0| (the ticks whose link-3 angle lies "
        f"in the band), mean over seeds {_seeds(traces)}:",
        "",
        _md_table(["variant", "design", *bands], band_rows),
    ]
    if note:
        parts += ["", note]
    return "\n".join(parts)


def _holds(traces: Traces, one: str, lpv: str) -> tuple[bool, str, tuple]:
    """Does ``lpv`` hold ``one``'s fit within HOLD_POINTS on every seed? (ok, the means per
    variant and the worst seed, (variant, seed) of the worst)."""
    diffs = {
        (v, s): traces[v, lpv, s].fit() - traces[v, one, s].fit()
        for v in _variants(traces)
        for s in _seeds(traces)
    }
    worst = min(diffs, key=diffs.__getitem__)
    means = ", ".join(
        f"{v} {_mean_fit(traces, v, one):.2f} -> {_mean_fit(traces, v, lpv):.2f}"
        for v in _variants(traces)
    )
    text = (
        f"{means} (means over seeds {_seeds(traces)}; worst seed: {worst[0]} seed "
        f"{worst[1]} {diffs[worst]:+.2f})"
    )
    return diffs[worst] >= -HOLD_POINTS, text, worst


def two_axis_findings(
    traces: Traces, explain: Callable[[str, int], str] | None = None
) -> list[Finding]:
    """The issue's expected result, checked: the fixed design degrades as q3 moves away from q0
    (judged on the q0 design with the q3m anchor, which isolates M(q3): its fit in the far band
    below the near band's, for the 6-state variants; the 4-state model has no link-3 spring to
    anchor and is reported, not judged); the LPV design holds its one-axis fit within a point
    (every variant, every seed); the DO designed at q0 changes the LPV observer's fit as it
    changes the braked arm's, within a point or better (so a DO scheduled with q3 has nothing to
    win back). ``explain(variant, seed)``: a sentence on why an LPV run that does not hold falls
    short (:func:`coriolis_reason`)."""
    out = []
    details, ok = [], True
    for v in _variants(traces):
        b = _mean_bands(traces, v, "fixed+q3m")
        if v.startswith("6"):
            ok &= bool(b[-1] < b[0])
        details.append(f"{v} {b[0]:.2f} -> {b[-1]:.2f}")
    out.append(
        Finding(
            "the q0 design (q3m anchor) degrades as q3 moves away from q0 (6-state models)",
            ok,
            f"fit for |q3 - q0| < {BANDS_DEG[1]:g} deg -> >= {BANDS_DEG[-2]:g} deg: "
            + ", ".join(details),
        )
    )
    ok, text, (v, seed) = _holds(traces, "one-axis", "lpv")
    if not ok and explain is not None:
        text += "; " + explain(f"{v}+lpv", seed)
    out.append(
        Finding(
            f"the LPV design holds its one-axis fit within {HOLD_POINTS:g} point",
            ok,
            f"one-axis -> LPV on the two-axis run: {text}",
        )
    )
    # the q0 DO on the LPV observer changes the fit as it does on the braked arm (or better):
    # a DO re-designed per q3 could only win back a loss against that
    change = {
        (v, s): (traces[v, "lpv+do", s].fit() - traces[v, "lpv", s].fit())
        - (traces[v, "one-axis+do", s].fit() - traces[v, "one-axis", s].fit())
        for v in _variants(traces)
        for s in _seeds(traces)
    }
    worst = min(change, key=change.__getitem__)
    details = ", ".join(
        f"{v}+do {_mean_fit(traces, v, 'one-axis+do') - _mean_fit(traces, v, 'one-axis'):+.2f}"
        f" -> {_mean_fit(traces, v, 'lpv+do') - _mean_fit(traces, v, 'lpv'):+.2f}"
        for v in _variants(traces)
    )
    out.append(
        Finding(
            "the DO designed at q0 needs no schedule: around the LPV observer it changes the fit "
            f"as on the braked arm, within {HOLD_POINTS:g} point or better",
            change[worst] >= -HOLD_POINTS,
            f"the DO's change of the fit, one-axis -> two-axis LPV: {details} (means; worst "
            f"seed: {worst[0]}+do seed {worst[1]}, {change[worst]:+.2f} against the braked arm)",
        )
    )
    return out


def coriolis_reason(variant: str, seed: int, stop_time: float) -> str:
    """Why an LPV run falls short of its one-axis fit, measured on the numpy reference: the
    Coriolis/centrifugal torque on link 2, -beta sin(theta3) dq3 (2 dq2 + dq3), is in no
    observer model (they are linear); fed as the Observer's tau_pred from the true motion, it
    gives the fit that a coupling-torque predictor could at best reach."""
    from flexobs.design import design_observer
    from flexobs.design.lpv import design_lpv
    from flexobs.model.params import NOMINAL
    from flexobs.model.two_link import NOMINAL_ARM
    from flexobs.model.variants import Variant
    from flexobs.reference.lpv_observer import LPVObserver
    from flexobs.reference.two_axis_runs import run_lpv_observer

    v = Variant.parse(variant)
    two = _two_axis_run(seed, stop_time)
    tau_c = np.array(
        [NOMINAL_ARM.coriolis(a, b, c)[0] for a, b, c in zip(two.q3, two.dq2, two.dq3, strict=True)]
    )
    lpv = design_lpv(v.without_do(), NOMINAL)
    dd = design_observer(v.without_lpv(), NOMINAL).disturbance if v.do else None
    fits = []
    for tau in (None, tau_c):
        r = run_lpv_observer(LPVObserver(lpv), two.Iref2, two.q2m, two.q3m, dd, tau)
        fits.append(Trace(two.t, two.dq2, r.dq2_hat, two.q3).fit())
    return (
        f"the Coriolis/centrifugal torque on link 2 (up to {np.abs(tau_c).max():.1f} N m) is in "
        f"no observer model: fed as tau_pred from the true motion it takes {variant} seed "
        f"{seed} from {fits[0]:.2f} to {fits[1]:.2f} % (numpy reference)"
    )


def fig_two_axis(out: Path, traces: Traces, variant: str = "6K+coulomb", seed: int = 0):
    """dq2 against the fixed and the LPV estimate while q3 moves (upper panel), q3 (lower)."""
    from flexobs.batch.report.figures import _plt, _save

    plt = _plt()
    fx, lp = traces[variant, "fixed", seed], traces[variant, "lpv", seed]
    k0 = int(round(FIT_START / TS))
    fig, (ax, ax3) = plt.subplots(
        2, 1, figsize=(11, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.plot(fx.t[k0:], fx.dq2[k0:], lw=1.3, label="dq2 (truth)")
    ax.plot(fx.t[k0:], fx.dq2_hat[k0:], "--", lw=1.0, label=f"fixed q0 design ({fx.fit():.2f} %)")
    ax.plot(lp.t[k0:], lp.dq2_hat[k0:], ":", lw=1.2, label=f"LPV design ({lp.fit():.2f} %)")
    ax.set_ylabel("rad/s")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"two-axis run: {variant}, seed {seed}, link-2 velocity while axis 3 sweeps")
    ax3.plot(fx.t[k0:], np.degrees(fx.q3[k0:]), lw=1.0, color="k")
    ax3.set_ylabel("q3 - q0 [deg]")
    ax3.set_xlabel("time [s]")
    ax3.grid(alpha=0.3)
    png = _save(fig, out / f"fig_two_axis_{variant.replace('+', '_')}.png")
    return png, (
        f"{variant}, seed {seed}: fit {fx.fit():.2f} % (fixed) and {lp.fit():.2f} % (LPV, "
        "tables on a 5-deg grid, linear, re-scheduled every 10 ms from q3m)."
    )


if __name__ == "__main__":  # python -m flexobs.batch.report.two_axis SSP [STOP_TIME]
    import sys

    _ssp = sys.argv[1] if len(sys.argv) > 1 else "build/flexobs-fmi3.ssp"
    _stop = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0
    _traces = ssp_traces(_ssp, stop_time=_stop)
    print(two_axis_markdown(_traces))
    print()
    print(findings_md(two_axis_findings(_traces, lambda v, s: coriolis_reason(v, s, _stop))))
