"""Fit of dq2 on the two-axis scenario (issue 18): the fixed-q0 design against the LPV design.

Scenario: 4 s, nominal parameters and arm, 20-bit encoders; axis 2 gets the default multisine
(seed s), axis 3 the seeded sweep (seed s, +-60 deg, 1-s strokes, open-loop feed-forward).
Columns: "one-axis" the variant's fit on today's scenario (axis 3 braked, the same multisine);
on the two-axis run: "fixed" today's observer designed at q0; "fixed+q3m" the same design with
the 6-state model's link-3 spring anchored at the measured motor 3 (flexobs.design.lpv
anchor_inputs; no change for 4L); "lpv M" the LPV observer scheduled on M(q3) only (spring on a
braked motor 3); "lpv lin" / "lpv near" the LPV observer with the anchor, linearly interpolated /
nearest-neighbour tables (5-deg grid over +-70 deg, scheduled every 25 ticks from q3m); "exact"
that observer re-designed exactly at each schedule (what an interpolation can at best reach).
Fits after FIT_START, in %. First it prints the tables' interpolation error: the worst over all
midpoints between grid points of ||X_interp - X_exact|| / ||X_exact|| per matrix against an exact
re-design there, and the largest shift of an observer pole (|z|), linear and nearest.

Run from the repository: ``python benchmarks/lpv_fit.py [--seeds 0 1 2] [--stop-time 4]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no BLAS threads spinning on the other core

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from flexobs.design import design_observer  # noqa: E402
from flexobs.design.lpv import LPVDesign, design_lpv, interpolation_error, pack  # noqa: E402
from flexobs.model.params import NOMINAL  # noqa: E402
from flexobs.reference import Excitation, ExcitationConfig, Plant, run_observer, run_plant  # noqa: E402
from flexobs.reference.axis3_sweep import Axis3SweepConfig  # noqa: E402
from flexobs.reference.lpv_observer import LPVObserver  # noqa: E402
from flexobs.reference.two_axis_plant import TwoAxisPlant  # noqa: E402
from flexobs.reference.two_axis_runs import run_lpv_observer, run_two_axis_plant  # noqa: E402

VARIANTS = ("4L+coulomb", "6L+coulomb", "6K+coulomb")


class ExactLPVObserver(LPVObserver):
    """The LPV observer re-designed exactly (scipy) at each schedule instead of its tables."""

    def __init__(self, lpv: LPVDesign) -> None:
        super().__init__(lpv)

    def entries_at(self, q3: float) -> list[float]:
        return [float(v) for v in pack(self.lpv.exact(q3), self.lpv.anchor)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--stop-time", type=float, default=4.0)
    ap.add_argument("--no-exact", action="store_true", help="skip the exact re-design column")
    a = ap.parse_args()
    lpvs = {v: design_lpv(v, NOMINAL) for v in VARIANTS}
    m_only = {v: design_lpv(v, NOMINAL, anchor=False) for v in VARIANTS}
    anchored = {v: design_lpv(v, NOMINAL, scheduled=False) for v in VARIANTS}
    fixed = {v: design_observer(v, NOMINAL) for v in VARIANTS}
    print("interpolation error at the midpoints (5-deg grid)")
    for v, lpv in lpvs.items():
        mids = [q + 0.5 * lpv.grid.step for q in lpv.grid.points[:-1]]
        for method in ("linear", "nearest"):
            err = interpolation_error(lpv, mids, method)
            print(f"{v:12} {method:8} " + " ".join(f"{k} {x:.1e}" for k, x in err.items()))
    heads = ("one-axis", "fixed", "fixed+q3m", "lpv M", "lpv lin", "lpv near", "exact")
    print(f"{'variant':12} {'seed':>4} " + " ".join(f"{h:>9}" for h in heads) + "  q3 [deg]")
    rows = []
    for seed in a.seeds:
        t0 = time.perf_counter()
        one = run_plant(
            Plant(NOMINAL),
            stop_time=a.stop_time,
            excitation=Excitation(ExcitationConfig(seed=seed)),
        )
        ex = Excitation(ExcitationConfig(seed=seed), axis3=Axis3SweepConfig(seed=seed))
        two = run_two_axis_plant(
            TwoAxisPlant(NOMINAL, axis3_moving=True), stop_time=a.stop_time, excitation=ex
        )
        q3 = np.degrees(two.q3)
        for v in VARIANTS:
            fits = [
                run_observer(fixed[v], one.Iref2, one.q2m).fit(one),
                run_observer(fixed[v], two.Iref2, two.q2m).fit(two),
            ]
            for obs in (
                LPVObserver(anchored[v]),
                LPVObserver(m_only[v]),
                LPVObserver(lpvs[v], "linear"),
                LPVObserver(lpvs[v], "nearest"),
            ):
                fits.append(run_lpv_observer(obs, two.Iref2, two.q2m, two.q3m).fit(two))
            if not a.no_exact:
                obs = ExactLPVObserver(lpvs[v])
                fits.append(run_lpv_observer(obs, two.Iref2, two.q2m, two.q3m).fit(two))
            else:
                fits.append(float("nan"))
            rows.append((v, seed, fits))
            print(
                f"{v:12} {seed:4d} "
                + " ".join(f"{f:9.3f}" for f in fits)
                + f"  {q3.min():.1f}..{q3.max():.1f}",
                flush=True,
            )
        print(f"  (seed {seed}: {time.perf_counter() - t0:.1f} s)", flush=True)
    print("\nmean over seeds")
    for v in VARIANTS:
        m = np.mean([f for vv, _, f in rows if vv == v], axis=0)
        print(f"{v:12} {'':4} " + " ".join(f"{f:9.3f}" for f in m))


if __name__ == "__main__":
    main()
