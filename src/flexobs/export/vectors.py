"""Test vectors of an exported observer from the numpy reference, and NAME_test.c.

The scenario is the default one (``flexobs table``: the seeded multisine, seed 0, the plant
with a 20-bit encoder) on the export's parameter set; an ``+lpv`` observer gets the two-axis
scenario (issue 18: the multisine on axis 2, the seeded sweep on axis 3), whose q3m drives its
schedule. The reference runs the very numbers the C tables hold (``ExportDesign``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flexobs.constants import FIT_START, TS
from flexobs.export.c_code import literal
from flexobs.export.design import ExportDesign
from flexobs.model.metrics import fit_percent
from flexobs.model.params import PlantParams
from flexobs.reference.runs import PlantRun

__all__ = ["Scenario", "scenario", "reference_outputs", "test_source", "TEST_SECONDS", "fit"]

#: the vectors of NAME_test.c: 1 s of the scenario
TEST_SECONDS = 1.0


@dataclass(frozen=True)
class Scenario:
    """A reference plant run (its Iref2, q2m and the truth dq2 the fit compares with) and the
    axis-3 encoder q3m (zeros for one axis)."""

    name: str
    run: PlantRun
    q3m: np.ndarray

    @property
    def ticks(self) -> int:
        return len(self.run.Iref2)

    def inputs(self) -> np.ndarray:
        """(K, 4): Iref2, q2m, tau_pred (0), q3m, the input struct's fields."""
        return np.column_stack([self.run.Iref2, self.run.q2m, np.zeros(self.ticks), self.q3m])


def scenario(params: PlantParams, lpv: bool, stop_time: float, seed: int = 0) -> Scenario:
    """The default scenario (one axis; two axes moving for ``lpv``) over ``stop_time``."""
    from flexobs.reference import Excitation, ExcitationConfig, Plant, run_plant

    if not lpv:
        pr = run_plant(
            Plant(params), stop_time=stop_time, excitation=Excitation(ExcitationConfig(seed=seed))
        )
        name = f"the multisine (seed {seed}), {stop_time:g} s"
        return Scenario(name, pr, np.zeros(len(pr.q2m)))
    from flexobs.reference.axis3_sweep import Axis3SweepConfig
    from flexobs.reference.two_axis_plant import TwoAxisPlant
    from flexobs.reference.two_axis_runs import run_two_axis_plant

    ex = Excitation(ExcitationConfig(seed=seed), axis3=Axis3SweepConfig(seed=seed))
    pr = run_two_axis_plant(
        TwoAxisPlant(params, axis3_moving=True), stop_time=stop_time, excitation=ex
    )
    name = f"two axes moving (multisine and axis-3 sweep, seed {seed}), {stop_time:g} s"
    return Scenario(name, pr, pr.q3m)


def reference_outputs(d: ExportDesign, sc: Scenario) -> np.ndarray:
    """(K, 3 + n): dq2_hat, d_hat, e and x_hat per tick, from the numpy reference run of the
    design ``d`` was made from."""
    from flexobs.reference.lpv_observer import LPVObserver
    from flexobs.reference.runs import run_observer
    from flexobs.reference.two_axis_runs import run_lpv_observer

    if d.lpv is not None:
        lpv, do = d.source
        r = run_lpv_observer(LPVObserver(lpv), sc.run.Iref2, sc.run.q2m, sc.q3m, do)
    else:
        r = run_observer(d.source, sc.run.Iref2, sc.run.q2m)
    return np.column_stack([r.dq2_hat, r.d_hat, r.e, r.x_hat])


def fit(sc: Scenario, dq2_hat: np.ndarray) -> float:
    """fit % of dq2 after FIT_START (the Table 7 measure)."""
    k0 = int(round(FIT_START / TS))
    return fit_percent(sc.run.dq2[k0:], np.asarray(dq2_hat, dtype=float)[k0:])


def test_source(
    d: ExportDesign,
    prefix: str,
    provenance: Sequence[str],
    sc: Scenario,
    expected: np.ndarray,
    tolerance: float | None = None,
) -> str:
    """NAME_test.c: runs NAME_step over the vectors and prints one line; exit status 0 when
    every dq2_hat, d_hat, e of every tick and x_hat of the last equal the reference's bits, or
    for a float32 build (``tolerance`` [rad/s]) when every dq2_hat lies within ``tolerance``
    of the (double) reference's."""
    P = prefix
    cols = [sc.run.Iref2, sc.run.q2m] + ([sc.q3m] if d.lpv is not None else [])
    inputs = ",\n".join(
        "    {" + ", ".join(literal(c[k]) for c in cols) + "}" for k in range(sc.ticks)
    )
    outs = ",\n".join(
        "    {" + ", ".join(literal(v) for v in expected[k, :3]) + "}" for k in range(sc.ticks)
    )
    last = ", ".join(literal(v) for v in expected[-1, 3:])
    q3 = "        in.q3m = (@REAL@)IN[k][2];\n" if d.lpv is not None else ""
    head = [f"{P}_test.c -- test vectors of {P}.c from the numpy reference: {sc.name}."]
    head += [*provenance, "Build and run with your own flags, e.g."]
    head.append(f"  cc -std=c99 -O2 {P}.c {P}_test.c -lm -o {P}_test && ./{P}_test")
    text = _TEST_MAIN if tolerance is None else _TEST_MAIN_FLOAT32
    for key, value in (
        ("@TOL@", literal(tolerance or 0.0)),
        ("@P@", P),
        ("@K@", str(sc.ticks)),
        ("@NI@", str(len(cols))),
        ("@N@", str(d.n)),
        ("@IN@", inputs),
        ("@OUT@", outs),
        ("@LAST@", last),
        ("@Q3@", q3),
        ("@REAL@", "double" if tolerance is None else "float"),
        ("@VARIANT@", str(d.variant)),
    ):
        text = text.replace(key, value)
    return "/* " + "\n * ".join(head) + "\n */\n" + text


_TEST_MAIN = r"""#include "@P@.h"

#include <stdio.h>
#include <string.h>

#define K @K@

static const double IN[K][@NI@] = {
@IN@};
/* dq2_hat, d_hat, e per tick */
static const double OUT[K][3] = {
@OUT@};
static const double X_LAST[@N@] = {@LAST@};

static int same(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

int main(void) {
    static @P@_state s;
    @P@_input in;
    @P@_output out;
    int k, i;
    @P@_init(&s);
    in.tau_pred = 0.0;
    for (k = 0; k < K; k++) {
        in.Iref2 = (@REAL@)IN[k][0];
        in.q2m = (@REAL@)IN[k][1];
@Q3@        @P@_step(&s, &in, &out);
        if (!same(out.dq2_hat, OUT[k][0]) || !same(out.d_hat, OUT[k][1]) ||
            !same(out.e, OUT[k][2])) {
            printf("@P@_test: FAIL at tick %d: dq2_hat %.17g d_hat %.17g e %.17g, "
                   "expected %.17g %.17g %.17g\n",
                   k, out.dq2_hat, out.d_hat, out.e, OUT[k][0], OUT[k][1], OUT[k][2]);
            return 1;
        }
    }
    for (i = 0; i < @N@; i++)
        if (!same(out.x_hat[i], X_LAST[i])) {
            printf("@P@_test: FAIL: x_hat[%d] = %.17g at the last tick, expected %.17g\n", i,
                   out.x_hat[i], X_LAST[i]);
            return 1;
        }
    printf("@P@_test: PASS: @VARIANT@, %d ticks equal the numpy reference bit for bit\n", K);
    return 0;
}
"""

_TEST_MAIN_FLOAT32 = r"""#include "@P@.h"

#include <math.h>
#include <stdio.h>

#define K @K@
#define TOL @TOL@ /* twice the largest deviation measured at export, over 4 s */

static const double IN[K][@NI@] = {
@IN@};
/* the double reference's dq2_hat, d_hat, e per tick */
static const double OUT[K][3] = {
@OUT@};

int main(void) {
    static @P@_state s;
    @P@_input in;
    @P@_output out;
    double worst = 0.0;
    int k;
    @P@_init(&s);
    in.tau_pred = 0.0f;
    for (k = 0; k < K; k++) {
        double dev;
        in.Iref2 = (@REAL@)IN[k][0];
        in.q2m = (@REAL@)IN[k][1];
@Q3@        @P@_step(&s, &in, &out);
        dev = fabs((double)out.dq2_hat - OUT[k][0]);
        if (!(dev <= TOL)) {
            printf("@P@_test: FAIL at tick %d: dq2_hat %.9g, the reference's %.17g "
                   "(tolerance %g)\n", k, (double)out.dq2_hat, OUT[k][0], TOL);
            return 1;
        }
        if (dev > worst) worst = dev;
    }
    printf("@P@_test: PASS: @VARIANT@ in float32, %d ticks within %.3g rad/s of the numpy "
           "reference (tolerance %.3g)\n", K, worst, TOL);
    return 0;
}
"""
